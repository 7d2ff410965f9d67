#!/usr/bin/env python3
"""Real SocketCAN for the test suite: run the ``socketcan`` tests where vcan exists.

Standard library only (runs before anything heavy is imported). Subcommands:

``suite [PYTEST ARGS]``  (``make test-socketcan``)
    Runs every test marked ``socketcan`` in ONE pytest process: directly when this host
    has vcan (or can create it); otherwise inside a QEMU/TCG virtual machine that boots a
    Debian kernel with the host's root file system over 9p (docs/socketcan-vm.md), so
    the project's virtual environment is used as it is. The exit status and a junit XML
    (``build/socketcan-junit.xml``) come back through the shared file system. Where neither
    is possible, it prints ONE line saying why and exits 0.
``systemd [PYTEST ARGS]``  (``make test-systemd``)
    Boots systemd as PID 1 in the VM, with two kvaser_pci CAN controllers (can0, can1),
    and runs tests/vm/test_systemd_guest.py there: the service installed as
    systemd/README.md says, then checked under systemd. Skipped (one line) without the VM.
``shell [CMD]``  (``make vm-shell CMD="..."``; without arguments, ``$CMD``)
    Runs a shell command in the VM (cwd: the project), with vcan0 up; exits with its status.
``fetch``
    Downloads the kernel package (``apt-get download``, the version ``linux-image-amd64``
    depends on) and unpacks it with ``dpkg -x`` into the cache (default
    ``/var/cache/tiremu-vm``, or ``$TIREMU_VM_CACHE``); does nothing when it is there.
``check``
    Says which path ``suite`` would take, and why.

Environment: ``TIREMU_VM_CACHE`` (cache directory), ``TIREMU_VM_TIMEOUT`` (seconds before
the VM is killed; default 1500), ``TIREMU_SOCKETCAN=vm`` forces the VM even where the host
has vcan.
"""

from __future__ import annotations

import glob
import hashlib
import os
import shlex
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
CACHE = Path(os.environ.get("TIREMU_VM_CACHE", "/var/cache/tiremu-vm"))
BUILD = ROOT / "build"
JUNIT = BUILD / "socketcan-junit.xml"
SYSTEMD_JUNIT = BUILD / "systemd-junit.xml"
GUEST_OUT = "/tiremu-out"  # the out dir inside the systemd VM (tests/vm/init_systemd)
QEMU = "qemu-system-x86_64"
TIMEOUT_S = float(os.environ.get("TIREMU_VM_TIMEOUT", "1500"))
# insmod order (each needs the ones before it; docs/socketcan-vm.md)
MODULES = [
    "virtio_ring",
    "virtio",
    "virtio_pci_legacy_dev",
    "virtio_pci_modern_dev",
    "virtio_pci",
    "9pnet",
    "9pnet_virtio",
    "netfs",
    "fscache",
    "9p",
    "can",
    "can-raw",
    "can-bcm",
    "can-dev",
    "vcan",
]
# the systemd VM's extras (tests/vm/init_systemd): overlayfs, the kvaser_pci controllers,
# and the token bucket qdisc that drains can0 at a busy bus' pace (tests/vm/test_systemd_guest.py)
SYSTEMD_MODULES = ["overlay", "sja1000", "kvaser_pci", "sch_tbf"]
LOUD = "=" * 8
# systemd in the VM: no boot status noise on the console, the journal not echoed there
SYSTEMD_CMDLINE = "systemd.show_status=error systemd.journald.forward_to_console=0"


def say(text: str) -> None:
    print(f"tiremu-vm: {text}", flush=True)


# -- the kernel -------------------------------------------------------------------------
@dataclass(frozen=True)
class Kernel:
    vmlinuz: Path
    modules: dict[str, Path]
    version: str

    def __str__(self) -> str:
        return str(self.vmlinuz)


def find_kernel(cache: Path = CACHE) -> Kernel | None:
    """The newest unpacked kernel under ``cache`` that has every module we need."""
    for vmlinuz in sorted(glob.glob(str(cache / "*" / "boot" / "vmlinuz-*")), reverse=True):
        version = Path(vmlinuz).name.removeprefix("vmlinuz-")
        tree = Path(vmlinuz).parents[1] / "lib" / "modules" / version / "kernel"
        found = {}
        for path in tree.rglob("*.ko"):
            name = path.name.removesuffix(".ko")
            if name in MODULES or name in SYSTEMD_MODULES:
                found[name] = path
        if set(found) == set(MODULES) | set(SYSTEMD_MODULES):
            return Kernel(Path(vmlinuz), found, version)
    return None


def fetch(cache: Path = CACHE) -> int:
    """apt-get download + dpkg -x of the kernel ``linux-image-amd64`` depends on."""
    out = subprocess.run(
        ["apt-cache", "depends", "linux-image-amd64"], capture_output=True, text=True
    ).stdout
    names = [
        line.split(":", 1)[1].strip()
        for line in out.splitlines()
        if line.strip().startswith("Depends:") and "linux-image-" in line
    ]
    if not names:
        say("apt-cache knows no linux-image-amd64 (run apt-get update first)")
        return 1
    package = names[0]
    target = cache / package
    if (target / "boot").is_dir() and find_kernel(cache) is not None:
        say(f"kernel {package} already in {target}")
        return 0
    cache.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache) as tmp:
        subprocess.run(["apt-get", "download", "-q", package], cwd=tmp, check=True)
        (deb,) = glob.glob(os.path.join(tmp, "*.deb"))
        unpack = Path(tmp) / "unpacked"
        subprocess.run(["dpkg", "-x", deb, str(unpack)], check=True)
        shutil.rmtree(target, ignore_errors=True)
        unpack.rename(target)
    say(f"kernel {package} unpacked into {target}")
    return 0 if find_kernel(cache) is not None else 1


def _systemd_version() -> str | None:
    out = subprocess.run(
        ["dpkg-query", "-W", "-f", "${Version}", "systemd"], capture_output=True, text=True
    )
    return out.stdout.strip() or None if out.returncode == 0 else None


def find_udev(cache: Path = CACHE) -> Path | None:
    """The unpacked udev package of the host's systemd version (the systemd VM needs udevd:
    systemd-networkd waits for it to announce each link), or None."""
    version = _systemd_version()
    tree = cache / f"udev-{version}"
    return tree if version and (tree / "bin" / "udevadm").is_file() else None


def fetch_udev(cache: Path = CACHE) -> int:
    """apt-get download + dpkg -x of udev at the version of the host's systemd."""
    version = _systemd_version()
    if version is None:
        say("no systemd package on this host: no systemd VM")
        return 1
    if find_udev(cache) is not None:
        say(f"udev {version} already in {cache}")
        return 0
    cache.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache) as tmp:
        subprocess.run(["apt-get", "download", "-q", f"udev={version}"], cwd=tmp, check=True)
        (deb,) = glob.glob(os.path.join(tmp, "*.deb"))
        unpack = Path(tmp) / "unpacked"
        subprocess.run(["dpkg", "-x", deb, str(unpack)], check=True)
        unpack.rename(cache / f"udev-{version}")
    say(f"udev {version} unpacked into {cache}")
    return 0


def _is_static_elf(path: Path) -> bool:
    """True for an ELF executable without a program interpreter (statically linked)."""
    data = path.read_bytes()
    if data[:4] != b"\x7fELF" or data[4] != 2:
        return False
    phoff = int.from_bytes(data[32:40], "little")
    phentsize = int.from_bytes(data[54:56], "little")
    phnum = int.from_bytes(data[56:58], "little")
    for i in range(phnum):
        p_type = int.from_bytes(data[phoff + i * phentsize : phoff + i * phentsize + 4], "little")
        if p_type == 3:  # PT_INTERP
            return False
    return True


def build_initrd(kernel: Kernel, busybox: Path) -> Path:
    """A newc cpio: static busybox as the shell, the two inits, the modules (cached).

    ``/init`` (tests/vm/init) runs a shell script; ``/init_systemd`` (kernel command line
    ``rdinit=/init_systemd``) boots systemd.
    """
    init = (HERE / "init").read_bytes()
    init_systemd = (HERE / "init_systemd").read_bytes()
    key = hashlib.sha256(
        init + init_systemd + busybox.read_bytes() + str(kernel.vmlinuz).encode()
    ).hexdigest()
    cached = CACHE / f"initrd-{kernel.version}-{key[:12]}.cpio"
    if cached.is_file():
        return cached
    with tempfile.TemporaryDirectory() as tmp:
        stage = Path(tmp)
        (stage / "bin").mkdir()
        (stage / "modules").mkdir()
        shutil.copy(busybox, stage / "bin" / "busybox")
        for name, text in (("init", init), ("init_systemd", init_systemd)):
            (stage / name).write_bytes(text)
            (stage / name).chmod(0o755)
        for name, path in kernel.modules.items():
            shutil.copy(path, stage / "modules" / f"{name}.ko")
        files = subprocess.run(["find", "."], cwd=stage, capture_output=True, check=True).stdout
        part = cached.with_suffix(".part")
        with open(part, "wb") as fh:
            subprocess.run(
                ["cpio", "--quiet", "-o", "-H", "newc"],
                cwd=stage,
                input=files,
                stdout=fh,
                check=True,
            )
        part.rename(cached)
    for old in CACHE.glob("initrd-*.cpio"):
        if old != cached:
            old.unlink()
    return cached


# -- what is possible here --------------------------------------------------------------
def host_has_vcan() -> tuple[bool, str]:
    """Whether this host can run the tests itself: AF_CAN sockets and a vcan0 that is up."""
    if os.environ.get("TIREMU_SOCKETCAN") == "vm":
        return False, "TIREMU_SOCKETCAN=vm forces the VM"
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError) as err:
        return False, f"no AF_CAN sockets on this kernel ({err})"
    if not Path("/sys/class/net/vcan0").exists():
        subprocess.run(["modprobe", "vcan"], capture_output=True)
        add = subprocess.run(
            ["ip", "link", "add", "dev", "vcan0", "type", "vcan"], capture_output=True, text=True
        )
        if add.returncode != 0:
            return False, f"cannot create vcan0: {add.stderr.strip() or add.returncode}"
    up = subprocess.run(["ip", "link", "set", "up", "vcan0"], capture_output=True, text=True)
    if up.returncode != 0:
        return False, f"cannot bring vcan0 up: {up.stderr.strip()}"
    return True, "vcan0 on this host"


def vm_missing() -> list[str]:
    """What the VM path lacks here (empty: it can run)."""
    missing = []
    if shutil.which(QEMU) is None:
        missing.append(f"{QEMU} (apt-get install --no-install-recommends qemu-system-x86)")
    bb = Path("/bin/busybox")
    if not bb.is_file() or not _is_static_elf(bb):
        missing.append("a static /bin/busybox (apt-get install busybox-static)")
    if shutil.which("cpio") is None:
        missing.append("cpio")
    if find_kernel() is None:
        missing.append(f"a kernel with CAN under {CACHE} (python3 tests/vm/vm.py fetch)")
    for tool in ("candump", "cangen", "canplayer", "cansend"):
        if shutil.which(tool) is None:
            missing.append(f"{tool} (apt-get install can-utils)")
            break
    return missing


# -- running the VM ---------------------------------------------------------------------
def run_vm(
    script: str,
    timeout_s: float = TIMEOUT_S,
    out: Path | None = None,
    systemd: bool = False,
    cmdline: str = "",
) -> tuple[int, Path]:
    """Boot the VM, run ``script`` (sh) in it; return its exit status and the out dir.

    ``systemd``: boot systemd as PID 1 (tests/vm/init_systemd) on an overlay of the host's
    root (read only) with two kvaser_pci CAN controllers on one virtual bus; ``script``
    then runs as a unit and the out dir is shared read-write as /tiremu-out. ``cmdline``:
    more of the kernel command line.
    """
    kernel = find_kernel()
    if kernel is None:
        raise SystemExit(f"tiremu-vm: no kernel under {CACHE}; run: python3 tests/vm/vm.py fetch")
    initrd = build_initrd(kernel, Path("/bin/busybox"))
    BUILD.mkdir(exist_ok=True)
    out = out or Path(tempfile.mkdtemp(prefix="vm-", dir=BUILD))
    (out / "cmd.sh").write_text(script)
    kernel_args = (
        f"console=ttyS0 quiet loglevel=3 panic=-1 tiremu.guest={HERE / 'guest.sh'} tiremu.out={out}"
        f" {cmdline}"
    ).strip()
    root_fs = "local,id=r,path=/,security_model=none,multidevs=remap"
    extra: list[str] = []
    if systemd:
        kernel_args += f" rdinit=/init_systemd {SYSTEMD_CMDLINE}"
        root_fs += ",readonly=on"
        extra = [
            "-fsdev", f"local,id=o,path={out},security_model=none",
            "-device", "virtio-9p-pci,fsdev=o,mount_tag=tiremuout",
            "-object", "can-bus,id=cb0",
            "-device", "kvaser_pci,canbus=cb0",
            "-device", "kvaser_pci,canbus=cb0",
        ]  # fmt: skip
    cmd = [
        QEMU,
        "-accel", "tcg,thread=multi",
        "-cpu", "max",
        "-m", "2048",
        "-smp", "2",
        "-display", "none",
        "-monitor", "none",
        "-serial", "stdio",
        "-no-reboot",
        "-nic", "none",
        "-kernel", str(kernel.vmlinuz),
        "-initrd", str(initrd),
        "-fsdev", root_fs,
        "-device", "virtio-9p-pci,fsdev=r,mount_tag=hostroot",
        *extra,
        "-append", kernel_args,
    ]  # fmt: skip
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE)
    assert proc.stdout is not None
    timer = threading.Timer(timeout_s, proc.kill)
    timer.start()
    try:
        for raw in proc.stdout:
            # the serial console: CR LF line ends, maybe some terminal escapes
            sys.stdout.write(raw.decode("utf-8", "replace").replace("\r", ""))
            sys.stdout.flush()
        proc.wait()
    finally:
        timer.cancel()
        if proc.poll() is None:
            proc.kill()
    elapsed = time.monotonic() - t0
    status_file = out / "status"
    if not status_file.is_file():
        why = "killed after the timeout" if elapsed >= timeout_s else f"qemu exit {proc.returncode}"
        say(f"{LOUD} the VM ended without an exit status ({why}, {elapsed:.0f} s) {LOUD}")
        return 125, out
    status = int(status_file.read_text().strip() or 1)
    say(f"VM done in {elapsed:.1f} s, command exit status {status}")
    return status, out


def _venv_python() -> str:
    venv = ROOT / ".venv" / "bin" / "python"
    if sys.prefix != sys.base_prefix:
        return sys.executable
    return str(venv)


def snapshot(dest: Path) -> Path:
    """A copy of the checkout's files (tracked, and untracked but not ignored; symlinks as
    symlinks) in ``dest``, which the VM runs instead of the checkout.

    The VM reads the host's files over 9p with ``cache=loose`` while people keep editing
    the checkout: a file rewritten during a run was once read with NUL bytes in it (a
    SyntaxError at import). The copy is one consistent tree for the whole run: a file
    whose size or mtime changed while it was copied is copied again. Without git (not a
    checkout), the checkout itself is used.
    """
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
    )
    if listed.returncode != 0:
        say(f"not a git checkout ({listed.stderr.decode().strip()}): the VM reads {ROOT}")
        return ROOT
    for rel in sorted(set(listed.stdout.split(b"\0")) - {b""}):
        src, dst = ROOT / os.fsdecode(rel), dest / os.fsdecode(rel)
        if not os.path.lexists(src):
            continue  # deleted in the working tree
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            os.symlink(os.readlink(src), dst)
            continue
        for _ in range(20):
            before = src.stat()
            shutil.copy2(src, dst)
            after = src.stat()
            if (before.st_size, before.st_mtime_ns) == (after.st_size, after.st_mtime_ns):
                break
            time.sleep(0.05)
    return dest


def _passthrough(src: Path = ROOT) -> str:
    """Environment the VM's command inherits from ours (the VM starts with a clean one);
    ``src`` (the tree the VM runs) comes first on PYTHONPATH, before the editable install's
    mapping to the checkout, also for the ``tiremu`` processes the tests start."""
    env = {"PYTHONPATH": ":".join(p for p in (str(src), os.environ.get("PYTHONPATH")) if p)}
    if os.environ.get("TIREMU_TEST_VCAN"):
        env["TIREMU_TEST_VCAN"] = os.environ["TIREMU_TEST_VCAN"]
    return "".join(f"export {k}={shlex.quote(v)}\n" for k, v in env.items())


def _vcan_setup() -> str:
    return "ip link add dev vcan0 type vcan && ip link set up vcan0\n"


def junit_summary(path: Path) -> str:
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as err:
        return f"no junit XML ({err})"
    suite = root if root.tag == "testsuite" else root.find("testsuite")
    if suite is None:
        return "junit XML without a testsuite"
    a = suite.attrib
    return (
        f"{a.get('tests')} tests, {a.get('failures')} failures, {a.get('errors')} errors, "
        f"{a.get('skipped')} skipped, {float(a.get('time', 0)):.1f} s in pytest"
    )


def suite(pytest_args: list[str]) -> int:
    BUILD.mkdir(exist_ok=True)
    # -s: the tests print their measurements (start-up time, jitter, lateness, losses)
    base = ["-m", "socketcan", "-s", "-p", "no:cacheprovider", "tests/socketcan", *pytest_args]
    ok, why = host_has_vcan()
    if ok:
        say(f"running the SocketCAN tests on this host ({why})")
        env = dict(os.environ, TIREMU_SOCKETCAN="host")
        cmd = [_venv_python(), "-m", "pytest", *base, f"--junitxml={JUNIT}"]
        return subprocess.run(cmd, cwd=ROOT, env=env).returncode
    missing = vm_missing()
    if missing:
        print(
            f"{LOUD} SOCKETCAN TESTS SKIPPED: {why}, and no VM: missing "
            f"{'; '.join(missing)} {LOUD}",
            flush=True,
        )
        return 0
    say(f"{why}: running the SocketCAN tests in a QEMU/TCG VM ({find_kernel() or CACHE})")
    t0 = time.monotonic()
    out = Path(tempfile.mkdtemp(prefix="vm-", dir=BUILD))
    src = snapshot(out / "src")
    junit = out / "junit.xml"
    args = " ".join(shlex.quote(a) for a in [*base, f"--junitxml={junit}"])
    script = (
        f"cd {shlex.quote(str(src))} || exit 1\n"
        "export TIREMU_SOCKETCAN=vm PYTHONUNBUFFERED=1\n"
        f"{_passthrough(src)}"
        f"exec {shlex.quote(_venv_python())} -m pytest {args}\n"
    )
    status, out = run_vm(script, out=out)
    if junit.is_file():
        shutil.copy(junit, JUNIT)
    say(f"SocketCAN suite in the VM: {junit_summary(junit)}; {time.monotonic() - t0:.0f} s wall")
    shutil.rmtree(out, ignore_errors=True)
    return status


def _kept_through_tmpfs() -> str:
    """` tiremu.keep=ROOT` when the checkout lies under /tmp or /var/tmp, which the systemd
    guest covers with a tmpfs (tests/vm/init_systemd keeps ROOT visible through it)."""
    under = any(ROOT.is_relative_to(d) for d in (Path("/tmp"), Path("/var/tmp")))
    return f" tiremu.keep={ROOT}" if under else ""


def systemd(pytest_args: list[str]) -> int:
    """tests/vm/test_systemd_guest.py in a VM that boots systemd (``make test-systemd``).

    The wheel of the checkout is built here (the guest has no network); the guest installs
    it as systemd/README.md says. ``TIREMU_UNIT_BREAK`` passes through (a deliberately
    broken unit must make the test fail: see the test's docstring).
    """
    missing = vm_missing()
    udev = find_udev()
    if udev is None:
        missing.append(f"udev of the host's systemd under {CACHE} (python3 tests/vm/vm.py fetch)")
    if missing:
        print(f"{LOUD} SYSTEMD VM TEST SKIPPED: missing {'; '.join(missing)} {LOUD}", flush=True)
        return 0
    t0 = time.monotonic()
    BUILD.mkdir(exist_ok=True)
    out = Path(tempfile.mkdtemp(prefix="vm-systemd-", dir=BUILD))
    src = snapshot(out / "src")
    subprocess.run(
        [_venv_python(), "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
         "-w", str(out), str(src)],
        check=True,
    )  # fmt: skip
    junit = out / "junit.xml"
    args = " ".join(
        shlex.quote(a)
        for a in [
            "-s",
            "-p",
            "no:cacheprovider",
            "tests/vm/test_systemd_guest.py",
            f"--junitxml={GUEST_OUT}/junit.xml",
            *pytest_args,
        ]
    )
    breaks = os.environ.get("TIREMU_UNIT_BREAK", "")
    script = (
        f"cd {shlex.quote(str(src))} || exit 1\n"
        f"export TIREMU_SYSTEMD_VM=1 TIREMU_UNIT_BREAK={shlex.quote(breaks)} "
        "PYTHONUNBUFFERED=1 HOME=/root LANG=C.UTF-8\n"
        f"{shlex.quote(_venv_python())} -m pytest {args}\n"
        f"echo $? > {GUEST_OUT}/status\n"
        "sync\n"
        "systemctl --no-block poweroff\n"
    )
    say("booting systemd in a QEMU/TCG VM for tests/vm/test_systemd_guest.py")
    # under TCG on a busy host one run took more than 25 min (the suite's default timeout)
    timeout_s = float(os.environ.get("TIREMU_VM_TIMEOUT", "3600"))
    status, out = run_vm(
        script,
        timeout_s=timeout_s,
        out=out,
        systemd=True,
        cmdline=f"tiremu.udev={udev}{_kept_through_tmpfs()}",
    )
    if junit.is_file():
        shutil.copy(junit, SYSTEMD_JUNIT)
    say(f"systemd VM test: {junit_summary(junit)}; {time.monotonic() - t0:.0f} s wall")
    shutil.rmtree(out, ignore_errors=True)
    return status


def shell(command: str) -> int:
    if vm_missing():
        say(f"cannot start the VM: missing {'; '.join(vm_missing())}")
        return 1
    script = f"cd {shlex.quote(str(ROOT))} || exit 1\n{_passthrough()}{_vcan_setup()}{command}\n"
    status, out = run_vm(script)
    shutil.rmtree(out, ignore_errors=True)
    return status


def check() -> int:
    ok, why = host_has_vcan()
    if ok:
        say(f"suite would run on this host: {why}")
        return 0
    missing = vm_missing()
    if missing:
        say(f"{why}; no VM: missing {'; '.join(missing)}")
        return 1
    say(f"{why}; suite would run in the VM ({find_kernel() or CACHE})")
    return 0


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    cmd, rest = argv[0], argv[1:]
    if cmd == "suite":
        return suite(rest)
    if cmd == "systemd":
        return systemd(rest)
    if cmd == "shell":
        default = "uname -a; ip -details link show vcan0"
        return shell(" ".join(rest) or os.environ.get("CMD") or default)
    if cmd == "fetch":
        return fetch() or fetch_udev()
    if cmd == "check":
        return check()
    print(f"unknown subcommand {cmd!r}\n{__doc__}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
