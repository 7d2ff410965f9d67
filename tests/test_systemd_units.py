"""The files in systemd/: unit verification, sandbox exposure, and that they work as meant.

``systemd-analyze`` comes with Debian's ``systemd`` package; these tests skip (saying so)
only where it is missing. They need no running systemd.
"""

from __future__ import annotations

import configparser
import json
import os
import platform
import re
import shutil
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SYSTEMD = ROOT / "systemd"
UNIT = SYSTEMD / "tiremu.service"
EXEC_START = "/opt/tiremu/bin/tiremu"
MAX_EXPOSURE = 1.5
NETWORKD = Path("/lib/systemd/systemd-networkd")
UNISTD_64 = Path("/usr/include/x86_64-linux-gnu/asm/unistd_64.h")


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.skip(f"{name} not found (Debian package 'systemd' provides it)")
    return path


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "SYSTEMD_PAGER": "", "SYSTEMD_COLORS": "0", "LC_ALL": "C.UTF-8"}
    return subprocess.run(args, capture_output=True, text=True, env=env, timeout=120)


def _unit_settings() -> list[tuple[str, str]]:
    """The unit's ``Key=value`` lines in order (repeated keys kept)."""
    out = []
    for line in UNIT.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith(("#", ";", "[")):
            key, _, value = line.partition("=")
            out.append((key.strip(), value.strip()))
    return out


def _setting(key: str) -> list[str]:
    return [v for k, v in _unit_settings() if k == key]


# --- tiremu.service ------------------------------------------------------------------------


def test_unit_verifies(tmp_path: Path) -> None:
    """``systemd-analyze verify`` is clean.

    The only thing it may report on the unit as shipped is that /opt/tiremu/bin/tiremu does
    not exist on this machine (it exists once installed). A copy whose ExecStart points at
    an existing binary, identical otherwise, must verify without any message.
    """
    analyze = _tool("systemd-analyze")
    copy = tmp_path / UNIT.name
    text = UNIT.read_text()
    assert text.count(f"ExecStart={EXEC_START} ") == 1
    copy.write_text(text.replace(f"ExecStart={EXEC_START} ", f"ExecStart={sys.executable} "))
    result = _run(analyze, "verify", "--man=no", str(copy))
    assert (result.returncode, result.stdout + result.stderr) == (0, "")

    result = _run(analyze, "verify", "--man=no", str(UNIT))
    messages = (result.stdout + result.stderr).splitlines()
    if not Path(EXEC_START).exists():
        expected = (
            f"tiremu.service: Command {EXEC_START} is not executable: No such file or directory"
        )
        assert expected in messages
        messages.remove(expected)
    assert messages == []


def _security_report() -> tuple[float, str]:
    analyze = _tool("systemd-analyze")
    result = _run(analyze, "security", "--offline=yes", "--no-pager", str(UNIT))
    assert result.returncode == 0, result.stderr
    match = re.search(r"Overall exposure level for tiremu\.service: (\d+\.\d+)", result.stdout)
    assert match, result.stdout
    return float(match.group(1)), result.stdout


def test_security_exposure() -> None:
    score, report = _security_report()
    print(f"systemd-analyze security --offline=yes: exposure {score}")
    assert score <= MAX_EXPOSURE, report


@pytest.mark.parametrize(
    "check",
    [
        "CapabilityBoundingSet=~CAP_NET_ADMIN",
        "CapabilityBoundingSet=~CAP_SYS_ADMIN",
        "RestrictAddressFamilies=~AF_(INET|INET6)",
        "RestrictAddressFamilies=~AF_NETLINK",
        "RestrictAddressFamilies=~AF_PACKET",
        "IPAddressDeny=",
        "MemoryDenyWriteExecute=",
        "User=/DynamicUser=",
        "NotifyAccess=",
        "SystemCallFilter=~@privileged",
        "SystemCallFilter=~@resources",
        "ProtectSystem=",
        "PrivateUsers=",
    ],
)
def test_security_checks_pass(check: str) -> None:
    _, report = _security_report()
    passed = {line.split()[1] for line in report.splitlines() if line.startswith("✓")}
    assert check in passed, report


def test_unit_contract() -> None:
    """What the daemon and the install instructions rely on."""
    assert _setting("Type") == ["notify"]
    assert _setting("ExecStart") == [f"{EXEC_START} run --config /etc/tiremu/tiremu.toml"]
    assert _setting("WatchdogSec") == ["5"]
    assert _setting("NotifyAccess") == ["main"]
    assert _setting("Restart") == ["on-failure"]
    assert _setting("User") == ["tiremu"]
    assert _setting("Group") == ["tiremu-operators"]
    assert _setting("StateDirectory") == ["tiremu"]
    assert _setting("StateDirectoryMode") == ["0750"]
    assert _setting("UMask") == ["0027"]
    # A private network namespace would hide can0; DynamicUser would put the recordings
    # under /var/lib/private (0700), out of the operators' reach.
    assert _setting("PrivateNetwork") == []
    assert _setting("DynamicUser") == []
    assert _setting("RestrictAddressFamilies") == ["AF_CAN AF_UNIX"]
    assert _setting("MemoryMax") == ["512M"]  # headroom measured in the systemd VM test


# --- the unit's sandbox, reproduced in a child process ------------------------------------

_AF = {"AF_UNIX": 1, "AF_INET": 2, "AF_INET6": 10, "AF_NETLINK": 16, "AF_CAN": 29}


@cache
def _expand(group: str) -> frozenset[str]:
    """The system call names in a systemd syscall group, recursively."""
    result = _run(_tool("systemd-analyze"), "syscall-filter", group)
    assert result.returncode == 0, result.stderr
    names: set[str] = set()
    for line in result.stdout.splitlines()[1:]:
        item = line.strip()
        if item and not item.startswith("#"):
            names |= _expand(item) if item.startswith("@") else {item}
    return frozenset(names)


def _allowed_syscalls() -> frozenset[str]:
    """The allow list that the unit's SystemCallFilter= lines build, in order."""
    allowed: set[str] = set()
    for value in _setting("SystemCallFilter"):
        deny = value.startswith("~")
        names: set[str] = set()
        for item in value.lstrip("~").split():
            names |= _expand(item) if item.startswith("@") else {item}
        if deny:
            allowed -= names
        else:
            allowed |= names
    return frozenset(allowed)


# Runs in the child: install the filter, then import and exercise the daemon's libraries.
_PROBE = r"""
import ctypes, json, mmap, os, socket, struct, sys, tempfile, threading, time
cfg = json.loads(sys.argv[1])
libc = ctypes.CDLL(None, use_errno=True)
assert libc.prctl(38, 1, 0, 0, 0) == 0  # PR_SET_NO_NEW_PRIVS
ALLOW, KILL = 0x7FFF0000, 0x80000000
def errno(e): return 0x00050000 | e
prog = []
def op(code, k, jt=0, jf=0): prog.append(struct.pack("HBBI", code, jt, jf, k))
LD, JEQ, JSET, AND, RET = 0x20, 0x15, 0x45, 0x54, 0x06
op(LD, 4); op(JEQ, 0xC000003E, 1, 0); op(RET, KILL)  # SystemCallArchitectures=native
op(LD, 0)
def special(nr, body):  # body: list of (code, k, jt, jf), ending with the nr reloaded
    op(JEQ, nr, 0, len(body))
    for ins in body: op(*ins)
P = 32  # offsetof(struct seccomp_data, args[2])
# MemoryDenyWriteExecute= as systemd 252 installs it.
special(cfg["nr"]["mmap"], [(LD, P, 0, 0), (AND, 6, 0, 0), (JEQ, 6, 0, 1),
                            (RET, errno(1), 0, 0), (LD, 0, 0, 0)])
for name in ("mprotect", "pkey_mprotect"):
    special(cfg["nr"][name], [(LD, P, 0, 0), (JSET, 4, 0, 1), (RET, errno(1), 0, 0),
                              (LD, 0, 0, 0)])
special(cfg["nr"]["shmat"], [(LD, P, 0, 0), (JSET, 0o100000, 0, 1), (RET, errno(1), 0, 0),
                             (LD, 0, 0, 0)])
# RestrictAddressFamilies=
fams = cfg["families"]
body = [(LD, 16, 0, 0)]
for fam in fams: body += [(JEQ, fam, 0, 1), (RET, ALLOW, 0, 0)]
body += [(RET, errno(97), 0, 0)]  # EAFNOSUPPORT, as systemd
special(cfg["nr"]["socket"], body)
for nr in cfg["allowed"]:  # SystemCallFilter=, SystemCallErrorNumber=EPERM
    op(JEQ, nr, 0, 1); op(RET, ALLOW)
op(RET, errno(1))
code = b"".join(prog)
buf = ctypes.create_string_buffer(code)
fprog = struct.pack("HxxxxxxQ", len(prog), ctypes.addressof(buf))
fbuf = ctypes.create_string_buffer(fprog)
assert libc.prctl(22, 2, fbuf, 0, 0) == 0, ctypes.get_errno()  # PR_SET_SECCOMP

# The filter is active: refused calls fail, they do not kill.
try:
    mmap.mmap(-1, 4096, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC)
    raise SystemExit("W+X mapping allowed")
except PermissionError:
    pass
try:
    os.sched_setaffinity(0, {0})  # @resources
    raise SystemExit("sched_setaffinity allowed")
except PermissionError:
    pass
try:
    socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raise SystemExit("AF_INET allowed")
except OSError as exc:
    assert exc.errno == 97, exc

# The daemon's stack.
import numpy as np, scipy.signal as ss, can, cantools, mcap.writer
import tiremu.cli
from tiremu import dbc, estimator
from tiremu.daemon.notify import Notifier
sos = ss.butter(2, 0.05, output="sos")
x = np.random.default_rng(0).normal(size=20000)
y, _ = ss.sosfilt(sos, x, zi=ss.sosfilt_zi(sos) * x[0])
np.linalg.svd(np.random.default_rng(1).normal(size=(300, 300)))
tx = can.Bus(interface="virtual", channel="probe", receive_own_messages=False)
rx = can.Bus(interface="virtual", channel="probe")
for i in range(200):
    tx.send(can.Message(arbitration_id=0x100 + i % 8, data=bytes(8), is_extended_id=False))
got = 0
while rx.recv(0.0) is not None: got += 1
assert got == 200, got
tx.shutdown(); rx.shutdown()
with tempfile.TemporaryDirectory() as d:
    with open(os.path.join(d, "r.mcap"), "wb") as f:
        w = mcap.writer.Writer(f); w.start()
        ch = w.register_channel("/can/x", "json", w.register_schema("s", "jsonschema", b"{}"))
        for i in range(2000): w.add_message(ch, log_time=i, publish_time=i, data=b"{}")
        w.finish()
name = "tiremu-probe-%d" % os.getpid()
sink = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM); sink.bind("\0" + name)
n = Notifier.from_environment({"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "5000000"})
assert n.ready() and n.watchdog(time.monotonic_ns()), n.last_error
t = threading.Thread(target=lambda: np.dot(x, x)); t.start(); t.join()
print("PROBE OK", float(y[-1]))
"""


def test_daemon_libraries_run_in_the_unit_sandbox() -> None:
    """numpy, scipy, python-can, cantools, mcap and tiremu's packages work under the unit's
    SystemCallFilter= (with EPERM), MemoryDenyWriteExecute= and RestrictAddressFamilies=,
    reproduced as the seccomp filter systemd 252 installs (x86-64 only)."""
    if platform.machine() != "x86_64" or not UNISTD_64.exists():
        pytest.skip(f"needs x86-64 and {UNISTD_64} (Debian package linux-libc-dev)")
    numbers = {
        m.group(1): int(m.group(2))
        for m in re.finditer(r"#define __NR_(\w+) (\d+)", UNISTD_64.read_text())
    }
    allowed = _allowed_syscalls()
    assert {"read", "mmap", "socket", "sendto"} <= allowed
    assert not {"setuid", "sched_setaffinity", "mount", "ptrace"} & allowed
    families = [_AF[f] for f in _setting("RestrictAddressFamilies")[0].split()]
    cfg = {
        "nr": numbers,
        "allowed": sorted(numbers[s] for s in allowed if s in numbers),
        "families": families,
    }
    result = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(cfg)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "PROBE OK" in result.stdout


# --- sysusers.d, sysctl.d, networkd --------------------------------------------------------


def test_sysusers_creates_user_and_operator_group(tmp_path: Path) -> None:
    sysusers = _tool("systemd-sysusers")
    (tmp_path / "etc").mkdir()
    conf = SYSTEMD / "tiremu.sysusers.conf"
    result = _run(sysusers, f"--root={tmp_path}", str(conf))
    assert result.returncode == 0, result.stderr
    groups = {
        line.split(":")[0]: line.split(":")[2]
        for line in (tmp_path / "etc/group").read_text().splitlines()
    }
    users = [line.split(":") for line in (tmp_path / "etc/passwd").read_text().splitlines()]
    (user,) = (u for u in users if u[0] == "tiremu")
    assert user[3] == groups["tiremu-operators"]  # primary group: the operator group
    assert int(user[2]) < 1000  # a system user
    assert user[6].endswith("nologin")


def test_sysctl_allows_a_4_mib_receive_buffer() -> None:
    settings = {}
    for line in (SYSTEMD / "60-tiremu-can.conf").read_text().splitlines():
        line = line.strip()
        if line and not line.startswith(("#", ";")):
            key, _, value = line.partition("=")
            settings[key.strip()] = value.strip()
    assert int(settings.pop("net.core.rmem_max")) >= 4 * 1024 * 1024
    assert settings == {}
    # The key names a real tunable of this kernel (sysctl.d silently ignores typos).
    assert Path("/proc/sys/net/core/rmem_max").exists()


def _ini(name: str) -> configparser.ConfigParser:
    parser = configparser.ConfigParser(strict=True, interpolation=None)
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    parser.read_string((SYSTEMD / name).read_text())
    return parser


@cache
def _networkd_directives() -> frozenset[str]:
    """``Section.Key`` names that this systemd-networkd parses (from its gperf tables)."""
    if not NETWORKD.exists():
        pytest.skip(f"{NETWORKD} not found (Debian package 'systemd' provides it)")
    data = NETWORKD.read_bytes()
    return frozenset(
        m.decode()
        for m in re.findall(rb"(?<![\w.])[A-Z][A-Za-z0-9]*\.[A-Z][A-Za-z0-9]*(?=\0)", data)
    )


@pytest.mark.parametrize("name", ["80-can0.network", "80-vcan0.netdev", "80-vcan0.network"])
def test_networkd_files_use_known_directives(name: str) -> None:
    known = _networkd_directives()
    assert {"CAN.BitRate", "NetDev.Kind", "Match.Name"} <= known  # the scan works
    parser = _ini(name)
    used = {f"{s}.{k}" for s in parser.sections() for k in parser[s]}
    assert used, name
    assert used <= known, used - known


def test_can0_network() -> None:
    p = _ini("80-can0.network")
    assert p["Match"]["Name"] == "can0"
    assert p["CAN"]["BitRate"] in {"125000", "250000", "500000", "1000000"}
    assert p["CAN"]["RestartSec"] == "100ms"
    assert p["Link"]["RequiredForOnline"] == "no"


def test_vcan0_netdev_and_network() -> None:
    netdev = _ini("80-vcan0.netdev")
    assert dict(netdev["NetDev"]) == {"Name": "vcan0", "Kind": "vcan"}
    assert _ini("80-vcan0.network")["Match"]["Name"] == "vcan0"
