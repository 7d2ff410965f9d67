"""Ages and deadlines count from the kernel's receive instant, not from the read.

The service runs on a scripted bus that plays a kernel socket queue: frame k arrives at a
fixed monotonic instant, the "kernel" stamps it on an injected wall clock, and ``recv``
hands it over after a chosen lag (the backlog). The wall clock can step by an hour between
two frames. Old inputs must not look fresh: a 0.5 s backlog shows as a missed deadline or
as an age of at least 0.5 s, and a wall-clock step changes nothing.
"""

from __future__ import annotations

import queue
import time
from dataclasses import dataclass, field
from pathlib import Path

import can
import pytest

from tests.brush_frames import Point, wheel_frames
from tests.daemon_configs import write_config
from tiremu.common.units import NS
from tiremu.daemon.config import BusConfig, ConfigError, load_config
from tiremu.daemon.core import OutFrame
from tiremu.daemon.frames import Code, EstimateFields
from tiremu.daemon.notify import Notifier
from tiremu.daemon.service import Service
from tiremu.daemon.supervisor import BusSupervisor, Event, Frames, receive_instant
from tiremu.dbc.quality import Quality

EPOCH_NS = 1_700_000_000 * NS  # the wall clock reads monotonic + this (+ any step)
HOUR_NS = 3600 * NS
PERIOD_NS = 2_000_000  # the reference schedule's grid (tests.brush_frames)
BACKLOG_NS = NS // 2
POINT = Point(4.0, 0.9)
FRESH_S = 0.3  # an age below this is fresh (one tick, the filter's group delay, scheduling)


# -- the formula --------------------------------------------------------------------------
def test_the_receive_instant_is_the_read_minus_the_queueing_delay() -> None:
    read, wall = 50 * NS, EPOCH_NS + 50 * NS
    kernel_s = (wall - BACKLOG_NS) / NS
    assert receive_instant(read, wall, kernel_s, 2 * NS) == (read - BACKLOG_NS, wall - BACKLOG_NS)
    # a monotonic clock running 4x faster than real time (the demo): 0.5 s are 2 s of it
    assert receive_instant(read, wall, kernel_s, 5 * NS, 4.0) == (
        read - 4 * BACKLOG_NS,
        wall - BACKLOG_NS,
    )


@pytest.mark.parametrize("step_ns", [HOUR_NS, -HOUR_NS])
def test_a_wall_step_while_a_frame_is_queued_moves_it_by_at_most_the_clamp(step_ns: int) -> None:
    """Stamped by the kernel before the step, read after it: never in the future, never older
    than max_backlog; a step before the kernel's stamp changes nothing."""
    read, wall = 50 * NS, EPOCH_NS + 50 * NS
    kernel_s = (wall - BACKLOG_NS) / NS
    t_mono, _ = receive_instant(read, wall + step_ns, kernel_s, 2 * NS)
    assert t_mono == (read - 2 * NS if step_ns > 0 else read)
    assert receive_instant(read, wall + step_ns, kernel_s + step_ns / NS, 2 * NS) == (
        read - BACKLOG_NS,
        wall + step_ns - BACKLOG_NS,
    )


class OneFrameBus:
    """Hands out one frame stamped on another time base (0.0: not wall-clock time)."""

    def __init__(self) -> None:
        self.frames = [can.Message(arbitration_id=0x101, data=bytes(8), timestamp=0.0)]

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self.frames:
            return self.frames.pop()
        time.sleep(timeout or 0.0)
        return None

    def shutdown(self) -> None:
        pass


def test_a_timestamp_on_another_base_is_clamped_and_said(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """``[service] max_backlog_s`` is the clamp; a frame clamped at it is logged."""
    cfg = load_config(write_config(tmp_path, extra="[service]\nmax_backlog_s = 0.25\n"))
    service = Service(cfg, bus_factory=lambda c, f: OneFrameBus(), notifier=Notifier(None))
    assert service.supervisors["meas"].max_backlog_ns == NS // 4
    events: queue.Queue[Event] = queue.Queue()
    sup = BusSupervisor(
        cfg.buses["meas"], [], events, lambda c, f: OneFrameBus(), max_backlog_s=cfg.max_backlog_s
    )
    before = time.monotonic_ns()
    sup.start()
    try:
        got = [events.get(timeout=10), events.get(timeout=10)]
    finally:
        after = time.monotonic_ns()
        sup.stop()
    frames = next(e for e in got if isinstance(e, Frames))
    (t_ns,) = frames.t_ns  # its read minus the clamp
    assert before - NS // 4 <= t_ns <= after - NS // 4
    assert "read 0.25 s or more after its kernel timestamp" in caplog.text


def test_max_backlog_out_of_range_names_the_key(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"service\.max_backlog_s: -1.0 is out of range"):
        load_config(write_config(tmp_path, extra="[service]\nmax_backlog_s = -1\n"))


# -- the service on a scripted kernel queue -----------------------------------------------
@dataclass
class Script:
    """The phases, counted from the first VALID estimate (the estimator's own start-up time
    varies): fresh frames, a wall-clock step between two frames (if ``step_ns``), then from
    ``stall_s`` on every frame is read BACKLOG_NS after it arrived, until ``end_s``."""

    step_ns: int = 0
    step_s: float = 0.3
    stall_s: float = 1.0
    end_s: float = 2.5
    valid_at_ns: int | None = None  # the tick of the first VALID estimate
    offset_ns: int = 0  # the wall clock's current step

    def wall(self) -> int:
        return time.monotonic_ns() + EPOCH_NS + self.offset_ns

    def since_valid_s(self, t_ns: int) -> float:
        return -1.0 if self.valid_at_ns is None else (t_ns - self.valid_at_ns) / NS


class ScriptedBus:
    """A kernel queue of the reference schedule: frame k arrives k grid steps after the bus
    opened, is stamped on the script's wall clock as it arrives, and ``recv`` returns it at
    its read time (the arrival, plus BACKLOG_NS once the script's stall began)."""

    def __init__(self, script: Script) -> None:
        self.script = script
        self.k = 0
        self.pending: list[can.Message] = []
        self.t0_ns = time.monotonic_ns()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        s = self.script
        if not self.pending:
            self.k += 1
            self.pending = wheel_frames("FR", POINT, self.k * PERIOD_NS / NS)
        arrival = self.t0_ns + self.k * PERIOD_NS
        since = s.since_valid_s(arrival)
        if s.step_ns and since >= s.step_s and not s.offset_ns:
            s.offset_ns = s.step_ns  # every frame before was read; none has arrived since
        lag = BACKLOG_NS if since >= s.stall_s else 0
        wait_ns = arrival + lag - time.monotonic_ns()
        if wait_ns > 0:
            time.sleep(min(wait_ns / NS, timeout or 0.0))
            if arrival + lag > time.monotonic_ns():
                return None
        msg = self.pending.pop(0)
        msg.timestamp = (arrival + EPOCH_NS + s.offset_ns) / NS  # the kernel's stamp
        return msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def shutdown(self) -> None:
        pass


@dataclass
class Seen:
    """The FR estimate at each tick from the first VALID one, by seconds since it."""

    ticks: list[tuple[float, EstimateFields]] = field(default_factory=list)

    def between(self, a_s: float, b_s: float = float("inf")) -> list[EstimateFields]:
        return [f for t, f in self.ticks if a_s <= t < b_s]


def run_scripted(tmp_path: Path, script: Script, timeouts_ms: float) -> Seen:
    """The service on a ScriptedBus until the script's end (at most 30 s)."""
    t = timeouts_ms
    cfg = load_config(write_config(tmp_path, timeouts_ms=(t, t, t, 1000.0)))

    def factory(config: BusConfig, filters: list[dict[str, int | bool]]) -> ScriptedBus:
        return ScriptedBus(script)

    service = Service(cfg, bus_factory=factory, wall_clock=script.wall, notifier=Notifier(None))
    seen = Seen()
    original = service.core.tick

    def tick(t_ns: int, missed: int = 0) -> list[OutFrame]:
        out = original(t_ns, missed)
        fields = out[0].fields
        assert fields is not None
        if script.valid_at_ns is None and fields.quality is Quality.VALID:
            script.valid_at_ns = t_ns
        since = script.since_valid_s(t_ns)
        if since >= 0:
            seen.ticks.append((since, fields))
        if since >= script.end_s:
            service.stop()
        return out

    service.core.tick = tick  # type: ignore[method-assign]
    service.run(duration_s=30.0)
    assert script.valid_at_ns is not None, "never VALID on fresh frames"
    return seen


def ages(fields: list[EstimateFields]) -> list[float]:
    return [f.age_s for f in fields if not isinstance(f.age_s, Code)]


def assert_fresh_and_valid(fields: list[EstimateFields]) -> None:
    assert len(fields) >= 10  # ticks (a loaded machine misses some; each one is checked)
    assert all(f.quality is Quality.VALID for f in fields), [f.quality.name for f in fields]
    assert max(ages(fields)) < FRESH_S


def test_a_backlog_misses_the_deadlines(tmp_path: Path) -> None:
    """Deadlines of 100 ms, then every frame is read 0.5 s after it arrived: the inputs are
    late, whatever the read time says (stamped at the read, they would look fresh)."""
    seen = run_scripted(tmp_path, Script(), timeouts_ms=100.0)
    assert_fresh_and_valid(seen.between(0.0, 1.0))
    backlogged = seen.between(1.8)  # frames flow again from 1.5 s, all 0.5 s late
    assert len(backlogged) >= 10
    held = {Quality.HELD_INPUT_TIMEOUT, Quality.NOT_AVAILABLE}
    assert {f.quality for f in backlogged} <= held, [f.quality.name for f in backlogged]


def test_a_backlog_shows_in_the_age(tmp_path: Path) -> None:
    """Deadlines of 2 s, then a 0.5 s backlog: still VALID, but at least 0.5 s old."""
    seen = run_scripted(tmp_path, Script(), timeouts_ms=2000.0)
    assert_fresh_and_valid(seen.between(0.0, 1.0))
    backlogged = seen.between(1.8)
    assert len(backlogged) >= 10
    assert all(f.quality is Quality.VALID for f in backlogged), [f.quality for f in backlogged]
    assert min(ages(backlogged)) >= BACKLOG_NS / NS


@pytest.mark.parametrize("step_ns", [HOUR_NS, -HOUR_NS])
def test_a_wall_clock_step_between_frames_changes_nothing(tmp_path: Path, step_ns: int) -> None:
    """The wall clock steps by an hour between two frames: the estimate stays VALID and
    fresh, and a 0.5 s backlog after the step still shows as 0.5 s (no offset between the
    clocks is kept)."""
    script = Script(step_ns=step_ns)
    seen = run_scripted(tmp_path, script, timeouts_ms=2000.0)
    assert script.offset_ns == step_ns
    assert_fresh_and_valid(seen.between(0.0, 1.0))
    backlogged = seen.between(1.8)
    assert len(backlogged) >= 10
    assert all(f.quality is Quality.VALID for f in backlogged), [f.quality for f in backlogged]
    assert min(ages(backlogged)) >= BACKLOG_NS / NS
