"""The service as deployed: systemd as PID 1, systemd/README.md followed as a script.

Runs only inside the VM that ``tests/vm/vm.py systemd`` (``make test-systemd``) boots:
systemd 252 as PID 1 on an overlay of the host's root, two kvaser_pci controllers (can0,
can1: the sja1000 driver, a 10-frame transmit queue) on one virtual CAN bus, as root.
The tests run in file order and share the installed service:

1. the README's shell blocks of sections 1-5, each line a command, with the substitutions
   of :data:`SUBSTITUTE` (the guest has no network; the test's users and config);
2. networkd brings can0 up at the configured bit rate;
3. ``systemctl start`` returns once READY=1 came; EST frames with valid E2E on can1 while
   a feeder sends the inputs on can1; the main PID stays (watchdog pings arrive);
4. nothing listens on a port; ``systemd-analyze security`` (online) <= 1.5;
5. warnings reach the journal at priority warning (``journalctl -p warning``);
6. the controller: a flood fills can0's transmit queue, drained by a token bucket at a
   busy bus' pace (ENOBUFS): frames fail, not the bus; the bit rate read over rtnetlink
   as ``ip`` shows it, ``check-config`` failing on a mismatch; still ERROR-ACTIVE after
   the flood (QEMU produces no bus errors, no bus-off);
7. watchdog: ``kill -STOP`` of the main PID, systemd kills and restarts it within
   WatchdogSec + RestartSec (+ the measured time the killed process took to exit), the
   E2E counter restarts at 0, the journal says why;
8. ``systemctl stop`` within the stop timeout leaves a finished MCAP in the
   StateDirectory, readable by a member of tiremu-operators, not by another user;
   nothing else written by the service outside it;
9. a broken config leaves the unit failed with one journal line naming the key; a
   restart after a config change takes the new config;
10. on a small tmpfs the recordings keep to their quota (oldest deleted first, each
    logged, never the one being written); the memory peak leaves MemoryMax= headroom.

``TIREMU_UNIT_BREAK`` breaks the installation on purpose (the test must then fail):
``af_can`` removes AF_CAN from RestrictAddressFamilies=, ``watchdog`` keeps the installed
service from sending WATCHDOG=1.
"""

from __future__ import annotations

import itertools
import json
import os
import re
import shlex
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.socketcan import harness as h

pytestmark = [
    pytest.mark.socketcan,
    pytest.mark.skipif(
        os.environ.get("TIREMU_SYSTEMD_VM") != "1",
        reason="runs in the systemd VM only (make test-systemd)",
    ),
]

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "systemd" / "README.md"
OUT = Path("/tiremu-out")  # shared with the host (tests/vm/init_systemd)
UPPER = Path("/tiremu-upper/upper")  # everything the guest wrote to its root
WORK = Path("/root/systemd-test")
VENV_SITE = Path("/opt/tiremu/lib/python3.11/site-packages")
STATE = Path("/var/lib/tiremu")
UNIT = "tiremu.service"
BITRATE = 500000
IN = "can1"  # the feeder and the capture; the service is on can0
EST_FILTER = "300:7F0,310:7FF"
BREAK = os.environ.get("TIREMU_UNIT_BREAK", "")
CHECKED: list[str] = []
STATE_OF: dict[str, Any] = {}


def checked(text: str) -> None:
    CHECKED.append(text)
    print(f"[systemd] checked: {text}", flush=True)


def sh(cmd: str, check: bool = True, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        cmd, shell=True, capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"`{cmd}` exited {proc.returncode}:\n{proc.stdout}{proc.stderr}")
    return proc


def prop(name: str) -> str:
    return sh(f"systemctl show -p {name} --value {UNIT}").stdout.strip()


_SPAN = {"us": 1e-6, "ms": 1e-3, "s": 1.0, "min": 60.0, "h": 3600.0}


def span_s(name: str) -> float:
    """A time span property (``systemctl show`` prints e.g. ``5s``, ``1min 30s``) in s."""
    text = prop(name)
    parts = re.findall(r"(\d+(?:\.\d+)?)(us|ms|s|min|h)\b", text)
    assert parts, f"{name}={text!r}"
    return sum(float(n) * _SPAN[unit] for n, unit in parts)


def journal(*args: str) -> list[dict[str, Any]]:
    out = sh("journalctl --no-pager -o json " + " ".join(args)).stdout
    return [json.loads(line) for line in out.splitlines() if line.strip()]


def lines(entries: list[dict[str, Any]]) -> list[str]:
    return [str(e.get("MESSAGE", "")) for e in entries]


def mono_s(entry: dict[str, Any]) -> float:
    return int(entry["__MONOTONIC_TIMESTAMP"]) / 1e6


def wait(cond: Callable[[], Any], timeout: float, what: str) -> Any:
    return h.wait_for(cond, timeout, what, step=0.2)


# -- 1. the README as a script ----------------------------------------------------------
def readme_commands() -> list[str]:
    """Every command line of the ```sh blocks of the README's sections 1 to 5."""
    cmds = []
    for section in re.split(r"^## ", README.read_text(), flags=re.M):
        number = re.match(r"(\d+)\. ", section)
        if number is None or int(number.group(1)) > 5:
            continue
        for block in re.findall(r"```sh\n(.*?)```", section, flags=re.S):
            for line in block.splitlines():
                cmd = line.split(" #")[0].strip()
                if cmd and not cmd.startswith("#"):
                    cmds.append(cmd)
    return cmds


def bind_dependencies() -> str:
    """The wheel's dependencies, from the project's venv (the guest has no network).

    Copying them (numpy, scipy...: 170 MB over 9p) took 3.5 min under TCG: a read-only bind
    mount of the venv's site-packages on /opt/tiremu/deps and a .pth naming it instead
    (a plain path line: the .pth files in there, e.g. the editable install, stay inert).
    """
    from importlib import metadata

    site = Path(metadata.distribution("numpy").locate_file(""))
    deps = Path("/opt/tiremu/deps")
    return (
        f"mkdir -p {deps} && mount --bind -o ro {site} {deps} && "
        f"echo {deps} > {VENV_SITE}/tiremu-deps.pth"
    )


def make_config(tick_ms: float = h.TICK_MS) -> Path:
    path = WORK / f"tiremu-{tick_ms:g}.toml"
    path.write_text(h.service_config(channel="can0", tick_ms=tick_ms, recording_dir=STATE))
    return path


def substitutions() -> dict[str, list[str | Callable[[], str]]]:
    """README line -> what runs instead (everything else runs as written, cwd: the checkout)."""
    (wheel,) = OUT.glob("tiremu-*.whl")
    breaks: list[str | Callable[[], str]] = []
    if "af_can" in BREAK:
        breaks.append(
            "sed -i 's/^RestrictAddressFamilies=AF_CAN /RestrictAddressFamilies=/' "
            "/etc/systemd/system/tiremu.service"
        )
    unit_install = "install -m 0644 systemd/tiremu.service /etc/systemd/system/"
    # the one change to the unit: start-up under TCG on a busy host took longer than the
    # default 90 s start timeout (the host's exec -> READY is under 3 s)
    dropin = Path("/etc/systemd/system/tiremu.service.d/vm-start-timeout.conf")
    slow_start = f"install -D /dev/stdin {dropin} <<EOF\n[Service]\nTimeoutStartSec=900\nEOF"
    pip = "/opt/tiremu/bin/pip install /path/to/tiremu"
    return {
        # ensurepip alone took 5 min under TCG on a busy host: the venv without pip, and
        # the wheel installed by the project's pip into it (--python)
        "python3 -m venv /opt/tiremu": ["python3 -m venv --without-pip /opt/tiremu"],
        pip: [
            f"{sys.executable} -m pip --python /opt/tiremu/bin/python install -q --no-index "
            f"--no-deps {wheel}",
            bind_dependencies,
            *(
                [f"sed -i 's/self._send(\"WATCHDOG=1\")/True/' {VENV_SITE}/tiremu/daemon/notify.py"]
                if "watchdog" in BREAK
                else []
            ),
        ],
        "usermod -aG tiremu-operators alice": [
            "useradd -M -s /usr/sbin/nologin alice",
            "useradd -M -s /usr/sbin/nologin bob",
            "usermod -aG tiremu-operators alice",
        ],
        "install -m 0644 -o root -g root tiremu.toml /etc/tiremu/tiremu.toml": [
            f"install -m 0644 -o root -g root {make_config()} /etc/tiremu/tiremu.toml"
        ],
        "install -m 0644 systemd/80-can0.network /etc/systemd/network/": [
            "install -m 0644 systemd/80-can0.network /etc/systemd/network/",
            f"sed -i 's/^BitRate=.*/BitRate={BITRATE}/' /etc/systemd/network/80-can0.network",
        ],
        unit_install: [unit_install, slow_start, *breaks],
        "journalctl -u tiremu -f": [],  # follows forever
    }


def test_readme_installs_and_starts_the_service() -> None:
    WORK.mkdir(parents=True, exist_ok=True)
    subst = substitutions()
    cmds = readme_commands()
    missing = [k for k in subst if k not in cmds]
    assert not missing, f"the README no longer has {missing}: update SUBSTITUTE"
    for line in cmds:
        for step in subst.get(line, [line]):
            cmd = step() if callable(step) else step
            t0 = time.monotonic()
            proc = sh(cmd)
            print(f"[systemd] $ {cmd}  ({time.monotonic() - t0:.1f} s)", flush=True)
            if proc.stdout.strip() and line.startswith(("ip ", "systemctl status")):
                print(proc.stdout.rstrip(), flush=True)
    checked(f"systemd/README.md sections 1-5 ran as a script ({len(cmds)} commands)")


# -- 2. the bus -------------------------------------------------------------------------
def test_networkd_brings_can0_up_at_the_bit_rate() -> None:
    def up() -> str:
        out = sh("ip -details link show can0").stdout
        return out if ",UP" in out and f"bitrate {BITRATE} " in out else ""

    out = wait(up, 120, f"can0 UP at {BITRATE} bit/s (systemd-networkd)")
    assert "restart-ms 100" in out
    assert re.search(r"can (<[^>]*> )?state ERROR-ACTIVE", out), out
    # can1, where the feeder and the capture are: by hand, as the README says for machines
    # without networkd
    sh(f"ip link set {IN} type can bitrate {BITRATE} restart-ms 100 && ip link set {IN} up")
    checked(f"networkd: can0 UP, bitrate {BITRATE}, restart-ms 100, ERROR-ACTIVE")


# -- 3. READY, frames, watchdog pings ---------------------------------------------------
@pytest.fixture(scope="module")
def feeder() -> Iterator[h.Feeder]:
    from tests.brush_frames import Point

    f = h.Feeder(Point(4.0, 0.9), name=IN)
    f.start()
    yield f
    f.stop()


def start_service() -> float:
    """``systemctl start`` (returns at READY=1); exec -> READY from systemd's timestamps."""
    sh(f"systemctl start {UNIT}", timeout=600)
    exec_us = int(prop("ExecMainStartTimestampMonotonic"))
    ready_us = int(prop("ActiveEnterTimestampMonotonic"))
    return (ready_us - exec_us) / 1e6


def est_frames(seconds: float, n_min: int = 20) -> list[h.Frame]:
    with h.Candump(WORK / "est.log", EST_FILTER, name=IN) as cap:
        wait(lambda: len(h.of_id(cap.frames(), h.EST_FR)) >= n_min, 300, f"{n_min} EST frames")
        time.sleep(seconds)
        return cap.stop()


def check_e2e(frames: list[h.Frame], data_id: int) -> None:
    states = h.e2e_statuses(frames, data_id)
    bad = [(i, s) for i, s in enumerate(states[1:], 1) if s != "OK"]
    assert states and states[0] == "INITIAL" and not bad, f"E2E {bad[:5]}"
    cs = h.counters(frames)
    assert all((b - a) % 15 == 1 for a, b in itertools.pairwise(cs)), cs[:30]


@pytest.fixture(autouse=True)
def _journal_after() -> Iterator[None]:
    """After each test, the service's last journal lines (what happened inside)."""
    yield
    tail = sh(f"journalctl --no-pager -u {UNIT} -b -n 25 -o short-monotonic", check=False)
    print(f"\n[systemd] the journal of {UNIT}, last lines:\n{tail.stdout}", flush=True)


def test_ready_and_estimates_with_valid_e2e(feeder: h.Feeder) -> None:
    ready_s = start_service()
    STATE_OF["ready_s"] = [ready_s]
    pid = int(prop("MainPID"))
    assert prop("ActiveState") == "active" and pid > 0
    frames = est_frames(3.0)
    est = h.of_id(frames, h.EST_FR)
    check_e2e(est, h.EST_FR)
    check_e2e(h.of_id(frames, h.STATUS), h.STATUS)
    STATE_OF["tick_ms"] = statistics.median(h.intervals_ms(est))
    qualities = sorted({h.quality(f) for f in est})
    # the watchdog: pinged, the same process after more than WatchdogSec + RestartSec
    watchdog_s = span_s("WatchdogUSec")
    restart_s = span_s("RestartUSec")
    time.sleep(max(0.0, watchdog_s + restart_s + 1 - 3.0))
    assert int(prop("MainPID")) == pid and prop("NRestarts") == "0", "restarted while fed"
    assert prop("ActiveState") == "active"
    STATE_OF.update(pid=pid, watchdog_s=watchdog_s, restart_s=restart_s)
    checked(
        f"systemctl start returned at READY=1, exec -> READY {ready_s:.1f} s; {len(est)} EST "
        f"frames on {IN}, E2E OK, counters +1, tick {STATE_OF['tick_ms']:.0f} ms, quality "
        f"{qualities}; same PID after {watchdog_s + restart_s + 1:.0f} s (watchdog pinged); "
        f"status {prop('StatusText')!r}"
    )


# -- 4. the sandbox ---------------------------------------------------------------------
def test_sandbox_no_port_and_security_score(feeder: h.Feeder) -> None:
    pid = int(prop("MainPID"))
    sockets = sh("ss -H -a -p -A inet,packet,netlink,unix").stdout
    mine = [line for line in sockets.splitlines() if f"pid={pid}," in line]
    inet = ("tcp", "udp", "raw", "sctp", "mptcp")
    listening = [line for line in mine if "LISTEN" in line or line.split()[0] in inet]
    assert not listening, listening
    out = sh(f"systemd-analyze security --no-pager {UNIT}", check=False).stdout
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d+)", out)
    assert m is not None, out[-2000:]
    score = float(m.group(1))
    assert score <= 1.5, out
    checked(
        f"no listening socket, no IP socket (ss: {len(mine)} sockets of the service, none "
        f"inet); online systemd-analyze security: {score}"
    )


# -- 5. journald levels -----------------------------------------------------------------
def test_warnings_reach_the_journal_at_priority_warning(feeder: h.Feeder) -> None:
    since = time.monotonic()
    sh("ip link set can0 down")
    time.sleep(2.0)
    sh("ip link set can0 up")

    def warned() -> list[dict[str, Any]]:
        return [
            e
            for e in journal(f"-u {UNIT}", "-p warning", "-b")
            if mono_s(e) >= since and "WARNING tiremu." in str(e.get("MESSAGE"))
        ]

    entries = wait(warned, 120, "a WARNING line of the service in journalctl -p warning")
    assert {e["PRIORITY"] for e in entries} == {"4"}
    shown = sh(f"journalctl --no-pager -u {UNIT} -p warning -b -o cat").stdout
    assert "INFO tiremu." not in shown, "info lines at priority warning"
    info = sh(f"journalctl --no-pager -u {UNIT} -b -o cat").stdout
    assert "INFO tiremu." in info
    assert not re.search(r"^<\d>", shown + info, flags=re.M), "prefix not parsed by journald"
    est_frames(1.0, n_min=5)  # and it is back
    checked(
        f"can0 down/up: journalctl -u tiremu -p warning shows {len(entries)} WARNING lines "
        f"(PRIORITY=4), no INFO lines; e.g. {str(entries[0]['MESSAGE'])[:90]!r}"
    )


# -- 6. the controller: a full transmit queue, the bit rate, restart ---------------------
# can0's transmit queue as a busy bus leaves it. QEMU's controllers send each frame at once
# (no arbitration, no bit timing: docs/socketcan-vm.md), so a queue would stay full only
# while a flood out-ran the guest's CPU, which is chance. A token bucket (tc tbf) in place
# of can0's qdisc drains it at DRAIN_FPS, well below what the service alone sends (an EST
# and a status frame per 100 ms tick: 20 frames/s; about 12 when a starved VM misses
# ticks), and holds QUEUE_FRAMES: ENOBUFS then comes on every run, whatever the host load.
# The queue is shorter than the controller's own (txqueuelen 10) so that a frame's wait in
# it, and with it the test's margin, stays well under the hold time (2 s): the frames that
# get out while the held value is fresh must say BUS_FAULT, later ones NOT_AVAILABLE
# (docs/can-interface.md section 3). Afterwards the bucket is made fast before it
# goes, so that the frames queued in it reach the bus (deleting it would drop them: a gap
# in the E2E counter that no receiver counted).
CAN_SKB_BYTES = 16  # CAN_MTU: a classic frame's length in the qdisc
DRAIN_FPS = 5
QUEUE_FRAMES = 2
FLOOD_S = 12.0  # the flood runs this long after the first failure the journal shows


def test_full_transmit_queue_fails_frames_not_the_bus(feeder: h.Feeder) -> None:
    """can0 drains at DRAIN_FPS while a cangen flood (another sender on the service's
    controller, 10 frames/s) keeps its short queue full: the service's sends fail with
    ENOBUFS. It keeps its bus and its PID, logs the failures, its E2E counter advances only
    for frames that went out (+1 from each received frame to the next), the frames that do
    get out say BUS_FAULT while the held value is fresh and NOT_AVAILABLE after the hold
    time, never VALID, and it is VALID again after the flood."""
    from tiremu.daemon.config import load_config
    from tiremu.daemon.core import SEND_FAULT_S
    from tiremu.dbc.quality import Quality

    pid, restarts = int(prop("MainPID")), prop("NRestarts")
    since = time.monotonic()
    rx0 = rx_lost(IN)
    tick_s = h.TICK_MS / 1000
    bits_per_s = DRAIN_FPS * CAN_SKB_BYTES * 8
    with h.Candump(WORK / "enobufs.log", EST_FILTER, name=IN) as cap:
        time.sleep(2.0)
        t0 = time.time()
        # the service alone must out-send the drain, or its sends would not keep failing
        out_fps = sum(f.can_id in (h.EST_FR, h.STATUS) and f.t > t0 - 2.0
                      for f in cap.frames()) / 2.0  # fmt: skip
        assert out_fps > DRAIN_FPS, (out_fps, DRAIN_FPS)
        bucket = f"burst {4 * CAN_SKB_BYTES} limit {QUEUE_FRAMES * CAN_SKB_BYTES}"
        sh(f"tc qdisc replace dev can0 root tbf rate {bits_per_s}bit {bucket}")
        rx_packets0 = rx_packets(IN)
        # -i: cangen ignores its own ENOBUFS and keeps the queue full; lowest priority
        flood = subprocess.Popen(["nice", "-n", "19", "cangen", "can0", "-g", "100", "-i",
                                  "-I", "7FF", "-L", "8", "-D", "i"])  # fmt: skip

        def failed() -> list[dict[str, Any]]:
            return [
                e
                for e in journal(f"-u {UNIT}", "-b")
                if mono_s(e) >= since and "failed" in str(e.get("MESSAGE"))
                and "[Error Code 105]" in str(e.get("MESSAGE"))
            ]  # fmt: skip

        try:
            failures = wait(failed, 120, "a send failure with ENOBUFS in the journal")
            time.sleep(FLOOD_S)
        finally:
            flood.terminate()
            flood.wait(timeout=30)
            t_drained = time.time()
            drained = rx_packets(IN) - rx_packets0
            sh(f"tc qdisc change dev can0 root tbf rate 1mbit {bucket}")  # the queue drains
        t1 = time.time()
        # the longest a frame waited in can0's queue, from the drain rate measured on can1
        # (twice: the bucket is a timer, and TCG delays timers)
        drain_fps = drained / (t_drained - t0)
        queue_s = 2 * QUEUE_FRAMES / drain_fps

        # back to what it said before the flood: VALID if it was (under a loaded host the
        # starved service may not have been), else at least no longer BUS_FAULT
        before = {h.quality(f) for f in h.of_id(cap.frames(), h.EST_FR) if f.t <= t0}
        target = {"VALID"} if "VALID" in before else {q.name for q in Quality} - {"BUS_FAULT"}

        def recovered() -> bool:
            late = t1 + SEND_FAULT_S + queue_s
            return any(h.quality(f) in target for f in h.of_id(cap.frames(), h.EST_FR)
                       if f.t > late)  # fmt: skip

        wait(recovered, 300, f"one of {sorted(target)} after the flood")
        frames = cap.stop()
    wait(lambda: queued("can0") == 0, 60, "can0's bucket empty")
    sh("tc qdisc del dev can0 root")  # back to the controller's pfifo_fast
    lost_rx = rx_lost(IN) - rx0
    assert (int(prop("MainPID")), prop("NRestarts")) == (pid, restarts)  # never restarted
    said = lines([e for e in journal(f"-u {UNIT}", "-b") if mono_s(e) >= since])
    recreated = [s for s in said if "re-creating" in s]
    assert not recreated, recreated  # the bus stayed open: a full queue is not its fault
    est = h.of_id(frames, h.EST_FR)
    # no counter step for a frame that was not sent: with no loss on can1 every step is +1;
    # where can1 says it lost frames (its receive FIFO overruns under the flood), the gaps
    # (a lower bound: counters wrap at 15) are at most that; never a repeat or a bad CRC
    states = h.e2e_statuses(est, h.EST_FR)
    cs = h.counters(est)
    assert "ERROR" not in states and all((b - a) % 15 for a, b in itertools.pairwise(cs)), cs
    gaps = sum((b - a) % 15 - 1 for a, b in itertools.pairwise(cs))
    if lost_rx == 0:
        assert set(states[1:]) == {"OK"}, states
    assert gaps <= lost_rx, (gaps, lost_rx, cs)
    # a frame that gets out while a send failed less than SEND_FAULT_S ago is BUS_FAULT
    # with the held value, or NOT_AVAILABLE without one (docs/can-interface.md section 3).
    # Judged: the frames that reached can1 after the queue time (queue_s) plus a tick past
    # the first failure the journal shows (the journal stamps a line when it reads it, so
    # never before the failure) and before the bucket went: they were decided after a
    # failure, and sends kept failing until then (the service alone out-sends the drain).
    to_wall = time.time() - time.monotonic()
    t_fail = min(mono_s(e) for e in failed()) + to_wall
    fault = [(f.t, h.quality(f)) for f in est if t_fail + queue_s + tick_s < f.t <= t_drained]
    assert fault, f"no EST frame got out from {t_fail + queue_s + tick_s} to {t_drained}"
    assert {q for _, q in fault} <= {"BUS_FAULT", "NOT_AVAILABLE"}, fault[:20]
    hold_s = load_config(make_config(), check_permissions=False).hold_time_s
    last_valid = max((f.t for f in est if f.t < t_fail and h.quality(f) == "VALID"), default=None)
    # decided less than the hold time after the last VALID one (whose decision was at most
    # queue_s before it reached can1): BUS_FAULT with the held value
    fresh = [
        (t, q) for t, q in fault if last_valid is not None and t + queue_s < last_valid + hold_s
    ]
    assert all(q == "BUS_FAULT" for _, q in fresh), fresh
    stats = json.loads(sh("ip -details -statistics -json link show can0").stdout)[0]
    tx = stats["stats64"]["tx"]
    checked(
        f"ENOBUFS: can0 drained at {drain_fps:.1f} frames/s (tbf, {QUEUE_FRAMES}-frame "
        f"queue) under a cangen flood for {t_drained - t0:.1f} s: {len(failures)} journal "
        f"line(s) like {str(failures[0]['MESSAGE'])[:80]!r}; same PID, bus not re-created; "
        f"{len(fault)} EST frames out while sends failed, all "
        f"{sorted({q for _, q in fault})} ({len(fresh)} while the held value was fresh: "
        f"BUS_FAULT); E2E counters +1 ({gaps} gaps, can1 lost "
        f"{lost_rx}); {sorted(target)} after it; can0 tx packets {tx['packets']}, "
        f"dropped {tx['dropped']}"
    )


def queued(iface: str) -> int:
    """Frames waiting in an interface's root qdisc."""
    (qdisc,) = [q for q in json.loads(sh(f"tc -s -j qdisc show dev {iface}").stdout)
                if q.get("root")]  # fmt: skip
    return int(qdisc.get("qlen", 0))


def rx_stats(iface: str) -> dict[str, Any]:
    """An interface's receive counters, as ``ip -statistics -json`` shows them."""
    rx: dict[str, Any] = json.loads(sh(f"ip -statistics -json link show {iface}").stdout)[0][
        "stats64"
    ]["rx"]
    return rx


def rx_packets(iface: str) -> int:
    """Frames an interface received."""
    return int(rx_stats(iface)["packets"])


def rx_lost(iface: str) -> int:
    """Frames an interface says it lost on receive (errors, drops, FIFO overruns)."""
    rx = rx_stats(iface)
    return int(rx["errors"]) + int(rx["dropped"]) + int(rx.get("over_errors", 0))


def test_bit_rate_as_ip_shows_it_and_a_mismatch_fails_check_config(feeder: h.Feeder) -> None:
    """daemon.linkinfo reads can0 as `ip -details -json link` shows it; `tiremu check-config`
    passes at can0's bit rate and fails, naming the key, at another. QEMU's controllers
    have no bit timing and no acknowledgement errors: a mismatched controller would still
    exchange frames there, and bus-off (hence restart-ms) cannot be reached: after the
    flood of the test before, can0 is still ERROR-ACTIVE with error counters 0."""
    from tiremu.daemon.linkinfo import read_link

    shown = json.loads(sh("ip -details -json link show can0").stdout)[0]
    info = shown["linkinfo"]["info_data"]
    link = read_link("can0")
    assert link is not None and link.kind == shown["linkinfo"]["info_kind"] == "can"
    assert link.bitrate == info["bittiming"]["bitrate"] == BITRATE, (link, info)
    assert link.state == info["state"] and link.restart_ms == info["restart_ms"] == 100
    tiremu = "/opt/tiremu/bin/tiremu"
    results = {}
    for rate in (BITRATE, BITRATE // 2):
        cfg = WORK / f"bitrate-{rate}.toml"
        cfg.write_text(h.service_config(channel="can0", extra=f"bitrate = {rate}"))
        results[rate] = sh(f"{tiremu} check-config {cfg}", check=False)
    good, bad = results[BITRATE], results[BITRATE // 2]
    assert good.returncode == 0 and f"can0 at {BITRATE} bit/s as configured" in good.stdout
    err = bad.stderr.strip().splitlines()
    assert bad.returncode == 2 and len(err) == 1, (bad.returncode, bad.stderr)
    assert "buses.meas.bitrate" in err[0] and f"runs at {BITRATE} bit/s" in err[0], err
    # after the flood (the test before): still no error at all on the emulated bus
    berr = info.get("berr_counter", {"tx": 0, "rx": 0})
    assert link.state == "ERROR-ACTIVE" and (berr["tx"], berr["rx"]) == (0, 0), info
    checked(
        f"can0 over rtnetlink as ip shows it: {link}; check-config passes at {BITRATE}, "
        f"fails at {BITRATE // 2} with {err[0]!r}; after the flood still {link.state}, "
        f"error counters {berr} (QEMU: no bus errors, so no bus-off and no restart-ms)"
    )


# -- 7. the watchdog --------------------------------------------------------------------
def test_watchdog_kills_a_hung_service_and_restarts_it(feeder: h.Feeder) -> None:
    pid = int(prop("MainPID"))
    with h.Candump(WORK / "restart.log", EST_FILTER, name=IN) as cap:
        time.sleep(1.0)
        t_stop, t_stop_wall = time.monotonic(), time.time()
        os.kill(pid, signal.SIGSTOP)
        # a stopped process dies of the watchdog's SIGABRT only at the SIGKILL that follows
        # after TimeoutAbortSec; then RestartSec; and exec takes its time on a loaded host
        dies_s = STATE_OF["watchdog_s"] + span_s("TimeoutAbortUSec") + STATE_OF["restart_s"]
        wait(lambda: int(prop("MainPID")) not in (0, pid), dies_s + 300, "a new main PID")
        wait(lambda: prop("ActiveState") == "active", 600, "READY=1 of the new process")
        exec_s = int(prop("ExecMainStartTimestampMonotonic")) / 1e6
        ready_s = int(prop("ActiveEnterTimestampMonotonic")) / 1e6 - exec_s
        STATE_OF["ready_s"].append(ready_s)
        wait(lambda: [f for f in h.of_id(cap.frames(), h.EST_FR) if f.t > t_stop_wall], 300,
             "EST frames of the new process")  # fmt: skip
        time.sleep(2.0)
        frames = cap.stop()
    entries = [e for e in journal(f"-u {UNIT}", "-b") if mono_s(e) >= t_stop]
    said = lines(entries)
    timeout = [e for e in entries if "Watchdog timeout" in str(e.get("MESSAGE"))]
    assert timeout, f"no 'Watchdog timeout' in the journal: {said}"
    exited = [e for e in entries if "Main process exited" in str(e.get("MESSAGE"))]
    assert exited and "ABRT" in str(exited[0]["MESSAGE"]), said
    to_kill = mono_s(timeout[0]) - t_stop
    to_exit = mono_s(exited[0]) - mono_s(timeout[0])
    to_exec = exec_s - t_stop
    limit = STATE_OF["watchdog_s"] + STATE_OF["restart_s"]
    assert to_kill <= STATE_OF["watchdog_s"] + 0.5, f"killed {to_kill:.2f} s after the STOP"
    assert to_exec <= limit + to_exit + 0.5, (to_kill, to_exit, to_exec)
    new = [f for f in h.of_id(frames, h.EST_FR) if f.t > t_stop_wall]
    assert h.counters(new)[0] == 0, h.counters(new)[:10]
    check_e2e(new, h.EST_FR)
    checked(
        f"kill -STOP: 'Watchdog timeout' {to_kill:.1f} s later, process gone (SIGABRT) "
        f"{to_exit:.1f} s after that, new exec {to_exec:.1f} s after the STOP (limit "
        f"WatchdogSec+RestartSec = {limit:.0f} s + the exit); new READY after {ready_s:.1f} s; "
        f"E2E counter restarted at 0; journal: {timeout[0]['MESSAGE']!r}"
    )


# -- 8. stop and the recording ----------------------------------------------------------
def can_read(user: str, path: Path) -> bool:
    return sh(f"runuser -u {user} -- head -c 1 {path} >/dev/null", check=False).returncode == 0


def test_stop_leaves_a_finished_recording_for_operators(feeder: h.Feeder) -> None:
    from mcap.reader import make_reader

    timeout_s = span_s("TimeoutStopUSec")
    t0 = time.monotonic()
    sh(f"systemctl stop {UNIT}", timeout=timeout_s + 60)
    took = time.monotonic() - t0
    assert took <= timeout_s and prop("ActiveState") == "inactive"
    assert prop("Result") == "success", prop("Result")
    files = sorted(STATE.rglob("*.mcap"), key=lambda p: p.stat().st_mtime)
    assert files, f"no recording in {STATE}"
    last = files[-1]
    with open(last, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count > 0
    st, dst = last.stat(), STATE.stat()
    assert (oct(st.st_mode & 0o777), oct(dst.st_mode & 0o777)) == ("0o640", "0o750")
    assert can_read("alice", last), "a member of tiremu-operators cannot read it"
    assert not can_read("bob", last), "another user can read it"
    # the service wrote nothing to the root file system but its StateDirectory
    owned = sh(f"find {UPPER} -user tiremu").stdout.split()
    outside = [p for p in owned if not p.startswith(f"{UPPER}{STATE}")]
    assert not outside, outside
    # (the checkout under test, when it lies under /tmp: tiremu.keep=, tests/vm/init_systemd)
    keep = re.search(r"tiremu\.keep=(\S+)", Path("/proc/cmdline").read_text())
    prune = f"-path {shlex.quote(keep[1])} -prune -o " if keep else ""
    assert not sh(f"find /tmp /var/tmp {prune}-name '*.mcap' -print").stdout.split()
    checked(
        f"systemctl stop in {took:.1f} s (limit {timeout_s:.0f} s), Result=success; "
        f"{last.name}: finished MCAP, {summary.statistics.message_count} messages, 0640 in a "
        f"0750 StateDirectory; readable by alice (tiremu-operators), not by bob; nothing "
        f"written outside {STATE} ({len(owned)} files of user tiremu)"
    )


# -- 9. configs -------------------------------------------------------------------------
def test_broken_config_fails_the_unit_and_a_changed_config_is_taken(feeder: h.Feeder) -> None:
    good = make_config().read_text()
    bad = good.replace(f"tick_ms = {h.TICK_MS}", 'tick_ms = "fast"')
    assert bad != good
    Path("/etc/tiremu/tiremu.toml").write_text(bad)
    assert sh(f"systemctl start {UNIT}", check=False).returncode != 0
    wait(lambda: prop("ActiveState") == "failed", 120, "the unit failed")
    # NRestarts counts automatic restarts since the last manual start: none
    assert prop("ExecMainStatus") == "2" and prop("NRestarts") == "0"
    pid = prop("ExecMainPID")
    said = [s for s in lines(journal(f"_PID={pid}")) if s.strip()]
    assert len(said) == 1 and "service.tick_ms" in said[0], said
    # a changed config, taken at the next start
    Path("/etc/tiremu/tiremu.toml").write_text(make_config(2 * h.TICK_MS).read_text())
    sh(f"systemctl reset-failed {UNIT}")
    try:
        STATE_OF["ready_s"].append(start_service())
        tick = statistics.median(h.intervals_ms(h.of_id(est_frames(3.0), h.EST_FR)))
    finally:
        sh(f"systemctl stop {UNIT}")
    from mcap.reader import make_reader

    # what the service ran with is in its recording (the config file, attached as read);
    # the EST interval only confirms it where the service keeps its tick under TCG
    newest = max(STATE.rglob("*.mcap"), key=lambda p: p.stat().st_mtime)
    with open(newest, "rb") as fh:
        ran = [a.data.decode() for a in make_reader(fh).iter_attachments()
               if a.name.endswith(".toml")]  # fmt: skip
    assert any(f"tick_ms = {2 * h.TICK_MS}" in c for c in ran), (newest, ran)
    assert tick >= 0.8 * 2 * h.TICK_MS, (tick, STATE_OF["tick_ms"])
    checked(
        f"broken config: unit failed, exit 2, no restart, one journal line: {said[0]!r}; "
        f"tick_ms {h.TICK_MS:g} -> {2 * h.TICK_MS:g} after a restart: EST every "
        f"{tick:.0f} ms (was {STATE_OF['tick_ms']:.0f})"
    )


# -- 10. retention on a small disk, and memory -------------------------------------------
QUOTA_MB = 4
OLD_MB = 0.9  # five older recordings of this size: 4.5 MiB, over the quota on their own
SUMMARY_SLACK = 64 * 1024


def recording_sizes() -> dict[str, int]:
    """The recordings in the StateDirectory and their sizes (a file renamed or deleted
    while listed is left out)."""
    sizes = {}
    with os.scandir(STATE) as entries:
        for entry in entries:
            if ".mcap" in entry.name:
                try:
                    sizes[entry.name] = entry.stat().st_size
                except FileNotFoundError:
                    continue
    return sizes


def peak_rss_bytes(pid: str) -> int:
    """A process's peak resident set (VmHWM)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    raise AssertionError(f"no VmHWM for {pid}")


def test_recordings_keep_to_the_quota_on_a_small_tmpfs(feeder: h.Feeder) -> None:
    """The StateDirectory on a 6 MiB tmpfs holding five older recordings (4.5 MiB), a
    4 MiB quota, 1 MiB segments cut every 3 s: the service deletes the oldest finished
    recordings first, each deletion in the journal, never the segment being written; the
    directory stays within the quota at every look and the tmpfs never fills. The
    service's memory peak (its cgroup's memory.peak) leaves MemoryMax= a 2x headroom."""
    sh(f"systemctl stop {UNIT}")
    sh(f"mount -t tmpfs -o size=6m,mode=0750,uid=tiremu,gid=tiremu-operators tmpfs {STATE}")
    quota = QUOTA_MB * 2**20
    try:
        old = [STATE / f"old-{i}.mcap" for i in range(5)]
        now = time.time()
        for i, path in enumerate(old):
            path.write_bytes(os.urandom(round(OLD_MB * 2**20)))
            os.chown(path, int(sh("id -u tiremu").stdout), -1)
            os.utime(path, (now - 600 + i, now - 600 + i))
        config = (
            make_config()
            .read_text()
            .replace(
                f'directory = "{STATE}"\n',
                f'directory = "{STATE}"\nmax_megabytes = 1\nmax_seconds = 3\n'
                f"quota_megabytes = {QUOTA_MB}\n",
            )
        )
        assert "quota_megabytes" in config
        Path("/etc/tiremu/tiremu.toml").write_text(config)
        since = time.monotonic()
        looks = [recording_sizes()]  # before the service opened its first segment
        start_service()

        def rotated() -> bool:
            looks.append(recording_sizes())
            return sum(n.startswith("tiremu") and n.endswith(".mcap") for n in looks[-1]) >= 3

        wait(rotated, 300, "three finished segments of the service")
        # the cgroup's peak counts page cache too (the venv read at import, the tmpfs the
        # service writes), which the kernel reclaims before MemoryMax= bites; the
        # headroom is judged on the process's own peak resident set
        cgroup = Path(f"/sys/fs/cgroup/system.slice/{UNIT}")
        cgroup_peak = int((cgroup / "memory.peak").read_text())
        memory_max = int(prop("MemoryMax"))
        pid = prop("MainPID")
        peak = peak_rss_bytes(pid)
        sh(f"systemctl stop {UNIT}")
        looks.append(recording_sizes())
        said = lines([e for e in journal(f"-u {UNIT}", "-b") if mono_s(e) >= since])
        df = sh(f"df -B1 --output=size,used {STATE}").stdout.split()
    finally:
        sh(f"systemctl stop {UNIT}", check=False)
        sh(f"umount {STATE}", check=False)
        Path("/etc/tiremu/tiremu.toml").write_text(make_config().read_text())
    # from the service's first segment on (the first look is the older recordings alone);
    # a segment's closing summary may add a few kilobytes to its reserve (daemon/retention.py)
    assert sum(looks[0].values()) > quota  # the set-up forces deletions
    over = [look for look in looks[1:] if sum(look.values()) > quota + SUMMARY_SLACK]
    assert not over, over[:3]
    deleted = [
        s.split("deleted ", 1)[1].split(" ", 1)[0] for s in said if "recording: deleted" in s
    ]
    # oldest first: the older recordings in age order, then the service's own segments
    assert deleted[: len(old)] == [p.name for p in old][: len(deleted)], deleted
    assert len(deleted) >= 2, deleted  # 4.5 MiB + room for a 1 MiB segment > 4 MiB
    gone = {n for look in looks for n in look if n.endswith(".mcap")} - set(looks[-1])
    assert gone == set(deleted), (gone, deleted)  # every deletion logged, nothing else went
    writing = {n.removesuffix(".part") for look in looks for n in look if n.endswith(".part")}
    # a deleted segment of the service's own was finished (seen as .mcap) before it went
    finished = {n for look in looks for n in look if n.endswith(".mcap")}
    assert writing and all(n in finished for n in deleted), (writing, deleted)
    assert not [s for s in said if "No space left" in s or "disk full" in s.lower()], said
    assert memory_max < 2**62 and 2 * peak <= memory_max, (peak, memory_max)
    checked(
        f"retention: {QUOTA_MB} MiB quota on a 6 MiB tmpfs, 5 x {OLD_MB} MiB older recordings: "
        f"{len(deleted)} deleted oldest first ({', '.join(deleted)}), each logged; at most "
        f"{max(sum(look.values()) for look in looks[1:]) / 2**20:.2f} MiB in {len(looks) - 1} "
        f"looks while it ran; "
        f"tmpfs {int(df[-1]) / 2**20:.2f} of {int(df[-2]) / 2**20:.0f} MiB used at the end; "
        f"service {pid}: peak RSS (VmHWM) {peak / 2**20:.0f} MiB, cgroup memory.peak "
        f"{cgroup_peak / 2**20:.0f} MiB (page cache included), MemoryMax "
        f"{memory_max / 2**20:.0f} MiB ({memory_max / peak:.1f}x the peak RSS)"
    )


def test_summary() -> None:
    """What was checked (the lines above), and the start-up times measured."""
    print("[systemd] ===== what the systemd VM test checked =====")
    for line in CHECKED:
        print(f"[systemd] - {line}")
    ready = ", ".join(f"{s:.1f}" for s in STATE_OF.get("ready_s", []))
    print(f"[systemd] exec -> READY=1 under TCG: {ready} s", flush=True)
    assert len(CHECKED) == 11, "a check above failed"
    sys.stdout.flush()
