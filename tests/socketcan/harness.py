"""Helpers of the SocketCAN tests: the vcan interface, raw sockets, candump captures, a
sensor sender and a ``tiremu run`` process watched through its notify socket.

Everything is sized for the test VM (QEMU/TCG: Python about 13x slower than on the host,
and slower still while the host's CPUs are busy): the transducers at 50 Hz instead of 500,
the slip sensor at 25 Hz, a 100 ms output tick (the tick costs the service most), generous
deadlines, and waits measured in seconds.
"""

from __future__ import annotations

import contextlib
import errno
import itertools
import os
import re
import select
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
IFACE = os.environ.get("TIREMU_TEST_VCAN", "vcan0")
BIN = Path(sys.executable).parent
TIREMU = str(BIN / "tiremu") if (BIN / "tiremu").exists() else shutil.which("tiremu") or "tiremu"
DBC = ROOT / "dbc" / "tiremu.dbc"
IN_VM = os.environ.get("TIREMU_IN_VM") == "1"

TICK_MS = 100.0  # the service's tick costs about 30x the host's under TCG: leave it CPU
# Input deadlines: the VM shares its host's CPU, so the service may read its inputs this late
# and still estimate; how late it read them, it says in the age (the tests check that).
DEADLINE_MS = 1000.0
EST_FR = 0x301
STATUS = 0x310
# rates of the sensor sender (and the config): 50 Hz transducer, 25 Hz slip, 5 Hz TPMS, so
# that the service under TCG keeps up with its inputs (with frames stamped at the kernel's
# receive instant a service that falls behind shows it in the age; at 260 frames/s and the
# 100 ms tick it used 100 % of a CPU here)
WFT_PERIOD_S = 0.02
SLIP_EVERY = 2
PRES_EVERY = 10

CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
CAN_ERR_BUSOFF = 0x040
CAN_ERR_RESTARTED = 0x100
_FRAME = struct.Struct("=IB3x8s")


# -- the interface ------------------------------------------------------------------------
def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


def vcan_exists(name: str = IFACE) -> bool:
    return Path("/sys/class/net", name).exists()


def vcan_add(name: str = IFACE) -> None:
    if not vcan_exists(name):
        ip("link", "add", "dev", name, "type", "vcan")
    ip("link", "set", "up", name)


def vcan_del(name: str = IFACE) -> None:
    if vcan_exists(name):
        ip("link", "del", "dev", name)


def vcan_set(up: bool, name: str = IFACE) -> None:
    ip("link", "set", name, "up" if up else "down")


def socketcan_unavailable() -> str | None:
    """Why real SocketCAN cannot be used here (None: it can)."""
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError) as err:
        return f"this kernel has no SocketCAN (AF_CAN: {err})"
    try:
        vcan_add()
    except (OSError, subprocess.CalledProcessError) as err:
        text = getattr(err, "stderr", "") or err
        return f"cannot create {IFACE} ({str(text).strip()}; needs root and the vcan module)"
    for tool in ("candump", "cangen", "canplayer", "cansend", "stdbuf"):
        if shutil.which(tool) is None:
            return f"{tool} is missing (apt-get install can-utils)"
    return None


# -- raw frames ---------------------------------------------------------------------------
def raw_socket(name: str = IFACE, timeout: float | None = None) -> socket.socket:
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, b"")  # send only: receive nothing
    s.bind((name,))
    if timeout is not None:
        s.settimeout(timeout)
    return s


def pack(can_id: int, data: bytes, dlc: int | None = None) -> bytes:
    return _FRAME.pack(can_id, len(data) if dlc is None else dlc, data.ljust(8, b"\0"))


def send_error_frame(error_class: int, name: str = IFACE) -> None:
    """Inject an error frame (CAN_ERR_FLAG | class) through a raw socket on vcan."""
    with raw_socket(name) as s:
        s.send(pack(CAN_ERR_FLAG | error_class, bytes(8)))


@dataclass(frozen=True)
class Frame:
    """One frame of a candump -L log."""

    t: float  # the kernel's (wall clock) receive time
    can_id: int  # without flags
    data: bytes
    extended: bool = False
    remote: bool = False
    error: bool = False

    def key(self) -> tuple[int, bool, bool, bytes]:
        return (self.can_id, self.extended, self.remote, self.data)


_LINE = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]+)#(R\d?|[0-9A-Fa-f]*)\s*$")


def parse_candump(lines: Iterable[str]) -> list[Frame]:
    out = []
    for line in lines:
        m = _LINE.match(line)
        if m is None:
            continue
        t, _iface, ident, payload = m.groups()
        raw_id = int(ident, 16)
        extended = len(ident) == 8
        error = extended and bool(raw_id & CAN_ERR_FLAG)
        can_id = raw_id & (0x1FFFFFFF if extended else 0x7FF)
        if error:
            can_id = raw_id & 0x1FFFFFFF
        remote = payload.startswith("R")
        data = b"" if remote else bytes.fromhex(payload)
        out.append(Frame(float(t), can_id, data, extended and not error, remote, error))
    return out


def candump_line(t: float, can_id: int, data: bytes, name: str = IFACE) -> str:
    return f"({t:.6f}) {name} {can_id:03X}#{data.hex().upper()}"


class Candump:
    """``candump -L`` of the interface (optionally filtered) into a file, line-buffered."""

    def __init__(self, path: Path, filters: str = "", name: str = IFACE) -> None:
        self.path = path
        spec = f"{name},{filters}" if filters else name
        self._fh = open(path, "w")  # noqa: SIM115
        self.proc = subprocess.Popen(
            ["stdbuf", "-oL", "candump", "-L", "-D", spec],
            stdout=self._fh,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(0.3)  # candump has bound its socket (a C program: fast, also in the VM)

    def frames(self) -> list[Frame]:
        self._fh.flush()
        return parse_candump(self.path.read_text().splitlines())

    def stop(self) -> list[Frame]:
        time.sleep(0.2)
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._fh.close()
        return parse_candump(self.path.read_text().splitlines())

    def __enter__(self) -> Candump:
        return self

    def __exit__(self, *exc: object) -> None:
        if not self._fh.closed:
            self.stop()


# -- the sensor sender ------------------------------------------------------------------
def point_frames(point: Any, wheel: str = "FR") -> tuple[list[bytes], bytes, bytes]:
    """Packed frames of an operating point: (WFT_F, WFT_M), SLIP, PRES (tests.brush_frames)."""
    from tests.brush_frames import wheel_frames

    frames = wheel_frames(wheel, point, 0.0)  # k = 0: all four frames
    by_name = {}
    from tests.brush_frames import DB

    for m in frames:
        by_name[DB.get_message_by_frame_id(m.arbitration_id).name] = pack(
            m.arbitration_id, bytes(m.data)
        )
    return (
        [by_name[f"WFT_F_{wheel}"], by_name[f"WFT_M_{wheel}"]],
        by_name[f"SLIP_{wheel}"],
        by_name[f"PRES_{wheel}"],
    )


class Feeder(threading.Thread):
    """Sends one wheel's sensor frames on deadlines (50 Hz WFT, 25 Hz slip, 5 Hz TPMS).

    Survives the interface going down or away: send errors are counted and the socket is
    re-created. ``point`` can be changed while it runs; :meth:`pause` stops sending.
    """

    def __init__(self, point: Any, wheel: str = "FR", name: str = IFACE) -> None:
        super().__init__(daemon=True, name="feeder")
        self.wheel, self.iface = wheel, name
        self._lock = threading.Lock()
        self._frames = point_frames(point, wheel)
        self.point = point
        self.sent = 0
        self.errors = 0
        self._halt = threading.Event()
        self._paused = threading.Event()

    def set_point(self, point: Any) -> None:
        frames = point_frames(point, self.wheel)
        with self._lock:
            self._frames, self.point = frames, point

    def pause(self) -> None:
        self._paused.set()

    def resume(self) -> None:
        self._paused.clear()

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5)

    def run(self) -> None:
        sock: socket.socket | None = None
        t0 = time.monotonic()
        k = 0
        while not self._halt.is_set():
            k += 1
            delay = t0 + k * WFT_PERIOD_S - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.5:  # far behind (a stall): no burst, restart the grid
                t0, k = time.monotonic(), 0
            if self._paused.is_set():
                continue
            with self._lock:
                wft, slip, pres = self._frames
            batch = list(wft)
            if k % SLIP_EVERY == 0:
                batch.append(slip)
            if k % PRES_EVERY == 0:
                batch.append(pres)
            try:
                if sock is None:
                    sock = raw_socket(self.iface)
                for b in batch:
                    sock.send(b)
                    self.sent += 1
            except OSError as err:
                self.errors += 1
                if sock is not None and err.errno != errno.ENOBUFS:
                    sock.close()
                    sock = None
                time.sleep(0.05)
        if sock is not None:
            sock.close()


# -- the service --------------------------------------------------------------------------
def service_config(
    channel: str = IFACE,
    tick_ms: float = TICK_MS,
    extra: str = "",
    recording_dir: Path | None = None,
) -> str:
    """A one-wheel (FR) service config for the VM's rates, deadlines DEADLINE_MS."""
    rec = ""
    if recording_dir is not None:
        rec = f'[recording]\nenabled = true\ndirectory = "{recording_dir}"\n'
    return f"""
[service]
tick_ms = {tick_ms}
max_backlog_s = {2 * DEADLINE_MS / 1000}
startup_window_s = 0.2
hold_time_s = 2.0
status_cycle_ms = 100

[buses.meas]
interface = "socketcan"
channel = "{channel}"
{extra}
{rec}
[wheels.FR]
[wheels.FR.inputs.forces]
message = "WFT_F_FR"
rate_hz = 50.0
timeout_ms = {DEADLINE_MS}
signals = {{ fx = "Fx", fy = "Fy", fz = "Fz" }}
[wheels.FR.inputs.moments]
message = "WFT_M_FR"
rate_hz = 50.0
timeout_ms = {DEADLINE_MS}
signals = {{ mx = "Mx", my = "My", mz = "Mz" }}
[wheels.FR.inputs.slip]
message = "SLIP_FR"
rate_hz = 25.0
timeout_ms = {DEADLINE_MS}
signals = {{ speed = "Speed", vx = "Vx", vy = "Vy", alpha = "SlipAngle" }}
[wheels.FR.inputs.pressure]
message = "PRES_FR"
rate_hz = 5.0
timeout_ms = {2 * DEADLINE_MS}
signals = {{ pressure = "Pressure" }}
"""


SETTLE_TOL = 0.01  # a filter has settled once its step response stays within 1 %
AGE_LSB_S = 0.01  # the estimate frame's Age: 10 ms per bit, rounded


@dataclass(frozen=True)
class FilterTiming:
    """What the service's input filters take, from its config: the group delay at low
    frequency that its ages include, and how long their step response takes to settle."""

    group_delay_s: float
    settle_s: float  # from the step's first sample to the first one of the settled rest


def filter_timing(config: Path) -> FilterTiming:
    """The slowest required filtered input of the config (as daemon.wheel filters them)."""
    import numpy as np

    from tiremu.daemon.config import load_config
    from tiremu.estimator.filters import StreamingLowPass

    cfg = load_config(config, check_permissions=False)
    delays, settles = [0.0], [0.0]
    for wheel in cfg.wheels:
        for i in wheel.inputs:
            if not i.required or set(i.signals) <= {"pressure", "camber"}:
                continue  # slow inputs are not filtered
            f = StreamingLowPass(cfg.filter_cutoff_hz, i.rate_hz, cfg.filter_order)
            step = f.process(np.r_[0.0, np.ones(round(10 * i.rate_hz))])
            outside = np.nonzero(np.abs(step - 1.0) > SETTLE_TOL)[0]
            settles.append(float(outside[-1]) / i.rate_hz if outside.size else 0.0)
            delays.append(f.group_delay_s)
    return FilterTiming(max(delays), max(settles))


@dataclass
class Notify:
    """What the service said on its notify socket, with monotonic receive times."""

    ready_at: float | None = None
    statuses: list[tuple[float, str]] = field(default_factory=list)
    other: list[tuple[float, str]] = field(default_factory=list)


class Daemon:
    """``tiremu run`` as a separate process, with a NOTIFY_SOCKET that we bind."""

    def __init__(self, config: Path, workdir: Path, args: Sequence[str] = ()) -> None:
        self.workdir = workdir
        self.notify = Notify()
        self.notify_path = workdir / "notify.sock"
        with contextlib.suppress(FileNotFoundError):
            self.notify_path.unlink()
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._sock.bind(str(self.notify_path))
        self._stop = threading.Event()
        self.log_path = workdir / "tiremu-run.log"
        self._log = open(self.log_path, "w")  # noqa: SIM115
        env = dict(os.environ, NOTIFY_SOCKET=str(self.notify_path), PYTHONUNBUFFERED="1")
        env.pop("WATCHDOG_USEC", None)
        self.t_exec = time.monotonic()
        self.proc = subprocess.Popen(
            [TIREMU, "run", "--config", str(config), *args],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=env,
            cwd=workdir,
        )
        self.pid = self.proc.pid
        self._thread = threading.Thread(target=self._listen, daemon=True, name="notify")
        self._thread.start()

    def _listen(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self._sock], [], [], 0.2)
            if not r:
                continue
            data = self._sock.recv(65536).decode("utf-8", "replace")
            now = time.monotonic()
            for line in data.splitlines():
                if line == "READY=1" and self.notify.ready_at is None:
                    self.notify.ready_at = now
                elif line.startswith("STATUS="):
                    self.notify.statuses.append((now, line[7:]))
                else:
                    self.notify.other.append((now, line))

    def wait_ready(self, timeout: float) -> float:
        """Seconds from exec to READY=1."""
        wait_for(lambda: self.notify.ready_at is not None or not self.alive(), timeout, "READY=1")
        assert self.alive(), f"tiremu run exited: {self.log()}"
        assert self.notify.ready_at is not None
        return self.notify.ready_at - self.t_exec

    def alive(self) -> bool:
        return self.proc.poll() is None

    def rss_kb(self) -> int:
        for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
        raise AssertionError("no VmRSS")

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text()

    def stop(self, timeout: float = 30.0) -> int:
        if self.alive():
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._stop.set()
        self._thread.join(timeout=2)
        self._sock.close()
        self._log.close()
        return self.proc.returncode


def wait_for(cond: Callable[[], object], timeout: float, what: str, step: float = 0.1) -> Any:
    end = time.monotonic() + timeout
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(step)


# -- decoding the output ----------------------------------------------------------------
def decode(frame: Frame) -> dict[str, Any]:
    """In-process decode of an output frame (choices as names)."""
    from tests.brush_frames import DB

    return dict(DB.decode_message(frame.can_id, frame.data, decode_choices=True))


def quality(frame: Frame) -> str:
    return str(decode(frame)["Quality"])


def cantools_decode(log: Path) -> list[tuple[float, int, dict[str, str]]]:
    """``python -m cantools decode --single-line dbc/tiremu.dbc < log``: the tool's view."""
    with open(log) as fh:
        out = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC)],
            stdin=fh,
            capture_output=True,
            text=True,
            check=True,
            timeout=600,
        ).stdout
    rows = []
    for line in out.splitlines():
        m = re.match(r"^\((\d+\.\d+)\)\s+\S+\s+([0-9A-F]+)#\S*\s+::\s+(\w+)\((.*)\)$", line)
        if m is None:
            continue
        signals = {}
        for part in m.group(4).split(", "):
            name, _, value = part.partition(": ")
            signals[name] = value.split(" ")[0] if value else value
        rows.append((float(m.group(1)), int(m.group(2), 16), signals))
    return rows


def e2e_statuses(frames: Sequence[Frame], data_id: int) -> list[str]:
    from tiremu.dbc.e2e import E2EReceiver

    rx = E2EReceiver(data_id)
    return [rx.receive(f.data).name for f in frames]


def counters(frames: Sequence[Frame]) -> list[int]:
    return [f.data[1] & 0x0F for f in frames]


def of_id(frames: Iterable[Frame], can_id: int) -> list[Frame]:
    return [f for f in frames if f.can_id == can_id and not f.extended and not f.error]


def status_pages(frames: Iterable[Frame], page: int) -> list[dict[str, Any]]:
    out = []
    for f in of_id(frames, STATUS):
        d = decode(f)
        if int(d["Page"]) == page:
            d["_t"] = f.t
            out.append(d)
    return out


def intervals_ms(frames: Sequence[Frame]) -> list[float]:
    return [(b.t - a.t) * 1000 for a, b in itertools.pairwise(frames)]
