"""The real service loop on python-can's virtual bus (and on a failing test bus)."""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections import Counter

import can
import pytest

from tests.brush_frames import Point, decode_estimate, wheel_frames
from tests.daemon_configs import write_config
from tiremu.daemon.config import load_config
from tiremu.daemon.core import Core
from tiremu.daemon.notify import Notifier
from tiremu.daemon.service import Service
from tiremu.daemon.supervisor import (
    MAX_BATCH,
    BusEvent,
    BusSupervisor,
    Event,
    Frames,
)
from tiremu.dbc.e2e import E2EReceiver, E2EStatus

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ALLOWED = {0x300, 0x301, 0x310}
LOOSE = (100.0, 100.0, 150.0, 1000.0)  # deadlines for threaded tests on a shared machine


class Feeder(threading.Thread):
    """Sends the reference schedule for some wheels on a virtual channel, on deadlines."""

    def __init__(self, channel: str, points: dict[str, Point], seconds: float) -> None:
        super().__init__(daemon=True)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.points, self.seconds = points, seconds
        self.stop_event = threading.Event()
        self.sent: Counter[int] = Counter()  # frames sent, by ID

    def run(self) -> None:
        t0 = time.monotonic()
        k = 0
        while not self.stop_event.is_set() and k * 0.002 < self.seconds:
            k += 1
            delay = t0 + k * 0.002 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            for wheel, p in self.points.items():
                for msg in wheel_frames(wheel, p, k * 0.002):
                    self.bus.send(msg)
                    self.sent[msg.arbitration_id] += 1
        self.bus.shutdown()


class Listener:
    """Everything the service sends, as seen by another participant on the channel."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.frames: list[can.Message] = []

    def collect(self) -> list[can.Message]:
        while (m := self.bus.recv(timeout=0)) is not None:
            self.frames.append(m)
        return self.frames


def test_service_estimates_each_wheel_and_sends_only_its_frames(tmp_path):
    channel = uuid.uuid4().hex
    cfg = load_config(
        write_config(tmp_path, wheels=("FL", "FR"), channel=channel, timeouts_ms=LOOSE)
    )
    listener = Listener(channel)
    feeder = Feeder(channel, {"FL": Point(3.0, 0.7), "FR": Point(5.0, 1.05)}, seconds=1.6)
    service = Service(cfg, notifier=Notifier(None))
    feeder.start()
    t_run = time.monotonic_ns()
    stats = service.run(duration_s=1.5)
    grid = (service.start_ns + 1_500_000_000 - t_run) // 10_000_000  # ticks from the run on
    feeder.stop_event.set()
    feeder.join(5)
    received = listener.collect()
    frames = [m for m in received if m.arbitration_id in ALLOWED]
    # nothing outside the allow-list is ever sent: every other frame on the channel is one
    # of the feeder's, frame for frame (a service frame on an input ID would be one more)
    others = Counter(m.arbitration_id for m in received if m.arbitration_id not in ALLOWED)
    assert others == feeder.sent and not set(feeder.sent) & ALLOWED
    assert {m.arbitration_id for m in frames} == ALLOWED
    for wheel, fid, mu in (("FL", 0x300, 0.7), ("FR", 0x301, 1.05)):
        mine = [m for m in frames if m.arbitration_id == fid]
        decoded = [decode_estimate(bytes(m.data), wheel) for m in mine]
        assert [d["Quality"] for d in decoded[:3]] == ["INITIALISING"] * 3
        assert decoded[-1]["Quality"] == "VALID"
        assert decoded[-1]["Mu"] == pytest.approx(mu, abs=0.005)
        rx = E2EReceiver(fid)
        states = [rx.receive(bytes(m.data)) for m in mine]
        assert states[0] is E2EStatus.INITIAL and set(states[1:]) == {E2EStatus.OK}
    # the tick grid is kept: processed ticks plus the counted missed ones cover the run
    assert stats.ticks + service.core.missed_ticks >= grid - 1 and stats.send_failures == 0


def test_malformed_frames_do_not_stop_the_service(tmp_path):
    channel = uuid.uuid4().hex
    cfg = load_config(write_config(tmp_path, channel=channel, timeouts_ms=LOOSE))
    feeder = Feeder(channel, {"FR": Point(4.0, 0.9)}, seconds=2.1)
    junk = can.Bus(interface="virtual", channel=channel)
    service = Service(cfg, notifier=Notifier(None))

    def send_junk() -> None:
        time.sleep(0.5)
        for _ in range(50):
            junk.send(can.Message(arbitration_id=0x101, data=b"\x01\x02", is_extended_id=False))
            junk.send(can.Message(arbitration_id=0x109, data=os.urandom(8), is_extended_id=False))
        junk.send(can.Message(arbitration_id=0x040, data=bytes(8), is_error_frame=True))
        junk.send(can.Message(arbitration_id=0x100, data=bytes(8), is_error_frame=True))

    after_junk: list[tuple[str, object]] = []
    original = service.core.tick

    def tick(t_ns: int, missed: int = 0):  # type: ignore[no-untyped-def]
        out = original(t_ns, missed)
        if service.core.error_frames == 2:  # the junk has been handled
            report = service.core.wheels[0].report
            after_junk.append((f"{report.quality.name}/{report.gate.name}", out[0].fields))
        return out

    service.core.tick = tick  # type: ignore[method-assign]
    feeder.start()
    threading.Thread(target=send_junk, daemon=True).start()
    # random moments decoded as valid samples: the transient gate holds until the filters
    # forgot them (docs/excitation.md), so the run lasts past that
    service.run(duration_s=2.0)
    assert service.core.rejected.most_common(1)[0][1] == 50
    assert service.core.error_frames == 2
    valid = [f for q, f in after_junk if q.startswith("VALID/")]
    assert valid, [q for q, _ in after_junk]  # the service kept estimating after the junk
    assert valid[-1].mu == pytest.approx(0.9, abs=0.01)  # type: ignore[union-attr]
    junk.shutdown()


class FailingBus:
    """A bus whose recv raises what python-can raises when the interface goes away."""

    def __init__(self, error_code: int, fail_after: int) -> None:
        self.error_code, self.calls, self.fail_after = error_code, 0, fail_after

    def recv(self, timeout: float | None = None) -> None:
        self.calls += 1
        if self.calls > self.fail_after:
            raise can.CanOperationError("Failed to receive", error_code=self.error_code)
        time.sleep(timeout or 0)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def shutdown(self) -> None:
        pass


@pytest.mark.parametrize("error_code", [100, 19])  # ENETDOWN, ENODEV
def test_receive_error_makes_the_supervisor_recreate_the_bus(tmp_path, error_code):
    cfg = load_config(write_config(tmp_path))
    created: list[FailingBus] = []

    def factory(config, filters):
        created.append(FailingBus(error_code, fail_after=3))
        return created[-1]

    service = Service(cfg, bus_factory=factory, notifier=Notifier(None))
    service.run(duration_s=1.5)  # fail after 3 receives (0.15 s), back off 0.1, 0.2, 0.4 s
    assert len(created) >= 3  # opened, failed, re-created (with backoff), ...
    assert service.supervisors["meas"].recreations == len(created)


def test_service_waits_for_a_missing_bus_and_reports_bus_fault(tmp_path):
    cfg = load_config(write_config(tmp_path))
    attempts = []

    def factory(config, filters):
        attempts.append(time.monotonic())
        if len(attempts) < 3:
            raise OSError(19, "No such device")
        return FailingBus(0, fail_after=10**9)

    service = Service(cfg, bus_factory=factory, notifier=Notifier(None))
    seen = []
    original = Core.tick

    def spy(self, t_ns, missed=0):
        out = original(self, t_ns, missed)
        seen.append(self.wheels[0].report.quality.name)
        return out

    Core.tick = spy  # type: ignore[method-assign]
    try:
        service.run(duration_s=1.5)  # two failed opens back off 0.1 + 0.2 s first
    finally:
        Core.tick = original  # type: ignore[method-assign]
    # BUS_FAULT until the bus opens, then INITIALISING: no input has ever been received
    opened = seen.index("INITIALISING")
    assert opened >= 1 and set(seen[:opened]) == {"BUS_FAULT"}
    assert set(seen[opened:]) == {"INITIALISING"}
    assert len(attempts) == 3


def test_the_ticks_before_the_loop_began_are_not_missed_ones(tmp_path):
    """A service built 0.3 s before its loop starts: the first tick is the next one on the
    grid from the core's start, with none of the 30 before it counted as missed (the
    status frame's count is the loop's stalls)."""
    cfg = load_config(write_config(tmp_path))
    service = Service(cfg, bus_factory=lambda c, f: QueuedBus(0), notifier=Notifier(None))
    first: list[tuple[int, int]] = []
    original = service.core.tick

    def tick(t_ns: int, missed: int = 0):  # type: ignore[no-untyped-def]
        if not first:
            first.append((t_ns, missed))
        return original(t_ns, missed)

    service.core.tick = tick  # type: ignore[method-assign]
    time.sleep(0.3)
    service.run(duration_s=0.5)
    t_ns, missed = first[0]
    assert t_ns - service.start_ns >= 300_000_000
    assert missed < 10  # counted from the core's start it would be 30 or more


def test_a_stall_is_counted_as_missed_ticks_not_made_up_with_a_burst(tmp_path):
    """The clock jumps 10.5 ticks during a tick (a stall): the next tick counts the slots it
    passed as missed and takes the latest one; no slot is taken a tick or more late (a
    burst making them up would). The status line reports the longest tick's work since
    the line before it."""
    cfg = load_config(write_config(tmp_path))
    tick_ns = int(cfg.tick_s * 1e9)
    jump = [0]
    statuses: list[str] = []

    class Statuses(Notifier):
        def status(self, text: str) -> bool:
            statuses.append(text)
            return True

    service = Service(
        cfg,
        bus_factory=lambda c, f: QueuedBus(0),
        clock=lambda: time.monotonic_ns() + jump[0],
        notifier=Statuses(None),
    )
    taken: list[tuple[int, int]] = []  # (tick time, missed before it)
    original = service.core.tick

    def tick(t_ns: int, missed: int = 0):  # type: ignore[no-untyped-def]
        taken.append((t_ns, missed))
        if len(taken) == 5:
            jump[0] += 21 * tick_ns // 2
        return original(t_ns, missed)

    service.core.tick = tick  # type: ignore[method-assign]
    service.run(duration_s=2.5)
    assert taken[5][1] >= 9, taken[:8]  # the stall's slots counted as missed
    slot = service.start_ns + (taken[0][0] - service.start_ns) // tick_ns * tick_ns
    for k, (t_ns, missed) in enumerate(taken):
        if k:
            slot += (1 + missed) * tick_ns
        assert slot <= t_ns < slot + tick_ns, (k, (t_ns - slot) / tick_ns)
    assert service.core.missed_ticks == sum(m for _, m in taken)
    # the jump happened inside a tick of the first status line's second: that tick's work
    # took 10.5 ticks (105 ms); the next line covers only the ticks after it (each under a
    # millisecond of work here, unless the machine stalls the test for 100 ms)
    assert len(statuses) >= 2, statuses
    longest = [float(s.rsplit("longest tick ", 1)[1].split()[0]) for s in statuses]
    assert longest[0] >= 10.5 * tick_ns / 1e6 > longest[1], statuses


class QueuedBus:
    """A bus holding ``n`` frames already received (frame k carries k, stamped by the
    kernel half a second before the bus was made), then only waits; sends go nowhere."""

    def __init__(self, n: int) -> None:
        stamp = time.time() - 0.5
        self.frames = [
            can.Message(arbitration_id=0x7F0, data=k.to_bytes(4, "big"), timestamp=stamp)
            for k in range(n)
        ]

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self.frames:
            return self.frames.pop(0)
        time.sleep(timeout or 0)
        return None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def shutdown(self) -> None:
        pass


def test_the_reader_takes_what_is_queued_in_batches_each_frame_stamped(tmp_path):
    """600 frames waiting: three queue entries of at most MAX_BATCH frames, in order, each
    frame with its receive instant (the kernel's stamp, 0.5 s before: not the read)."""
    cfg = load_config(write_config(tmp_path))
    events: queue.Queue[Event] = queue.Queue()
    t0 = time.monotonic_ns()
    bus = QueuedBus(600)
    sup = BusSupervisor(cfg.buses["meas"], [], events, lambda c, f: bus, max_backlog_s=2.0)
    sup.start()
    try:
        got = [events.get(timeout=10) for _ in range(4)]  # opened, then the frames
    finally:
        sup.stop()
    assert isinstance(got[0], BusEvent) and got[0].kind == "opened"
    batches = [e for e in got[1:] if isinstance(e, Frames)]
    assert [len(b.messages) for b in batches] == [MAX_BATCH, MAX_BATCH, 600 - 2 * MAX_BATCH]
    sent = [int.from_bytes(m.data, "big") for b in batches for m in b.messages]
    assert sent == list(range(600))
    for b in batches:
        assert all(t0 - 600_000_000 <= t <= t0 - 400_000_000 for t in b.t_ns)
        assert len(b.t_ns) == len(b.t_wall_ns) == len(b.messages)


class StreamBus:
    """Frames arriving back to back at ``rate`` per second (numbered in their data), each
    returned as soon as it is due: the reader hardly ever waits for its bus."""

    def __init__(self, rate: float) -> None:
        self.period_ns, self.k = round(1e9 / rate), 0
        self.t0_ns = time.monotonic_ns()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        wait_ns = self.t0_ns + (self.k + 1) * self.period_ns - time.monotonic_ns()
        if wait_ns > 0:
            time.sleep(min(wait_ns / 1e9, timeout or 0))
            if wait_ns > (timeout or 0) * 1e9:
                return None
        self.k += 1
        return can.Message(arbitration_id=0x7F0, data=self.k.to_bytes(4, "big"))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def shutdown(self) -> None:
        pass


def test_a_stream_of_frames_leaves_the_ticks_on_their_grid_and_reaches_the_core_in_order(
    tmp_path,
):
    """Frames arriving without pause (5,000/s of an ID no input has): the loop still ticks
    on its grid (it sleeps to the deadline; the frames do not wake it), and the core gets
    every frame in order, each at the first tick after it was read."""
    cfg = load_config(write_config(tmp_path, extra="[service]\nmax_backlog_s = 0\n"))
    bus = StreamBus(5000.0)
    service = Service(cfg, bus_factory=lambda c, f: bus, notifier=Notifier(None))
    handed: list[int] = []
    at_tick: list[tuple[int, int, float]] = []  # frames handed, read, arrived since t_ns
    original_frame, original_tick = service.core.frame, service.core.tick

    def frame(t_ns: int, name: str, msg: can.Message) -> None:
        handed.append(int.from_bytes(msg.data, "big"))
        original_frame(t_ns, name, msg)

    def tick(t_ns: int, missed: int = 0):  # type: ignore[no-untyped-def]
        at_tick.append((len(handed), bus.k, (time.monotonic_ns() - t_ns) / bus.period_ns))
        return original_tick(t_ns, missed)

    service.core.frame = frame  # type: ignore[method-assign]
    service.core.tick = tick  # type: ignore[method-assign]
    t_run = time.monotonic_ns()
    stats = service.run(duration_s=1.5)
    grid = (service.start_ns + 1_500_000_000 - t_run) // 10_000_000
    assert handed == list(range(1, len(handed) + 1))  # none lost, none reordered
    assert len(handed) >= 1500  # at least a fifth of the stream (a loaded machine)
    # the processed ticks and the counted missed ones cover the run; most ticks ran
    assert stats.ticks + service.core.missed_ticks >= grid - 1 and stats.ticks >= grid // 4
    # a tick hands over no frame not read yet, and leaves behind only the batch the reader
    # had in hand at the tick time and the frames that arrived after it
    assert all(n <= read <= n + MAX_BATCH + since + 1 for n, read, since in at_tick)


def test_watchdog_pings_stop_when_the_loop_hangs(tmp_path):
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(0.05)
    cfg = load_config(write_config(tmp_path, channel=uuid.uuid4().hex))
    hang = threading.Event()
    release = threading.Event()
    holder: dict[str, Service] = {}

    def run() -> None:
        env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000"}
        service = Service(cfg, notifier=Notifier.from_environment(env))
        holder["s"] = service
        original = service.core.tick

        def tick(t_ns, missed=0):
            if hang.is_set():
                release.wait(5)
            return original(t_ns, missed)

        service.core.tick = tick  # type: ignore[method-assign]
        service.run(duration_s=3.0)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()

    def pings(seconds: float) -> list[bytes]:
        end, got = time.monotonic() + seconds, []
        while time.monotonic() < end:
            with contextlib.suppress(TimeoutError):
                got.append(sock.recv(4096))
        return got

    before = pings(0.6)
    assert any(b"READY=1" in m for m in before)
    assert sum(m == b"WATCHDOG=1" for m in before) >= 4  # every 50 ms
    hang.set()
    # drain: the iteration under way when the hang was set may still ping once, and a ping
    # sent before may still wait in the socket (it failed a fresh-clone run once)
    pings(0.2)
    during = pings(0.6)
    assert b"WATCHDOG=1" not in during
    release.set()
    hang.clear()
    assert b"WATCHDOG=1" in pings(0.5)
    holder["s"].stop()
    thread.join(5)


def _run_cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tiremu", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def test_bad_config_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[buses.meas]\ninterface = "virtual"\nchannle = "x"\n')
    for command in (["check-config", str(bad)], ["run", "--config", str(bad)]):
        r = _run_cli(*command)
        assert r.returncode == 2
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1, r.stderr
        assert "bad.toml: buses.meas.channle: unknown key (did you mean 'channel'?)" in lines[0]


def test_world_writable_config_is_refused(tmp_path):
    path = write_config(tmp_path)
    path.chmod(0o666)
    r = _run_cli("check-config", str(path))
    assert r.returncode == 2 and "writable by others" in r.stderr


def test_check_config_prints_the_mapping(tmp_path):
    r = _run_cli("check-config")
    assert r.returncode == 0, r.stderr
    assert "WFT_F_FR 0x101" in r.stdout and "estimate 0x301" in r.stdout


@pytest.mark.slow
def test_run_subprocess_stops_on_sigterm_and_leaves_a_finished_recording(tmp_path):
    from tiremu.replay.mcap_reader import read_records

    cfg = write_config(tmp_path, channel="idle")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tiremu",
            "run",
            "--config",
            str(cfg),
            "--record",
            str(tmp_path / "rec"),
        ],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not list((tmp_path / "rec").glob("*.part")):
        time.sleep(0.05)
    time.sleep(1.0)  # an idle bus: the service still sends every tick
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    proc.wait(10)
    # SIGTERM wakes the loop at once; what is left is finishing the recording. Bound: well
    # inside systemd's stop timeout (90 s by default), not a speed goal (a loaded machine
    # took 1.1 s here)
    assert time.monotonic() - t0 < 5.0
    assert proc.returncode == 0, proc.stderr.read() if proc.stderr else ""
    files = list((tmp_path / "rec").glob("*.mcap"))
    assert len(files) == 1 and not list((tmp_path / "rec").glob("*.part"))
    records = list(read_records(files[0]))
    tx = [r for r in records if r[0] == "/can/meas/tx"]
    assert len(tx) >= 50
    ids = {r[3]["id"] for r in tx}
    assert ids == {0x301, 0x310}
