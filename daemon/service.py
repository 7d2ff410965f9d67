"""The service loop: buses in, the deterministic core, frames out, on the monotonic clock.

A thin layer around :class:`daemon.core.Core`. Ticks are scheduled on absolute monotonic
deadlines (docs/can-interface.md section 1); a stall is not made up with a burst: the missed
ticks are counted and the next tick is the next one on the grid. Between ticks the loop
only sleeps to the next deadline (frames arriving do not wake it); at the tick it takes
every event the bus readers queued up to the tick time and hands them to the core in the
order they were queued (each bus's frames in the order read), then ticks. The core gets
each frame's kernel receive instant (daemon.supervisor), so ages and deadlines count from
when the frame arrived, not from when it was read. The systemd watchdog is pinged from
this loop after each completed tick, never from another thread.
"""

from __future__ import annotations

import logging
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import can

from tiremu.common.version import __version__
from tiremu.daemon import mcap_format as fmt
from tiremu.daemon.config import ServiceConfig, load_databases
from tiremu.daemon.core import Core, OutFrame
from tiremu.daemon.notify import Notifier
from tiremu.daemon.ratelimit import RateLimitedLog
from tiremu.daemon.supervisor import (
    QUEUE_ENTRIES,
    BusFactory,
    BusSupervisor,
    Event,
    Frames,
    open_python_can_bus,
)
from tiremu.dbc.quality import RecordingState

log = logging.getLogger("tiremu.service")
STATUS_LINE_S = 1.0
SWITCH_INTERVAL_S = 0.001
"""CPython's GIL switch interval while the service runs (default 5 ms; a setting of the
whole process, set by ``run`` and restored when it returns): the longest a
thread that holds the GIL keeps a waiting one out, so the lateness a busy thread can add
to a tick. Measured at 16,000 frames/s (BENCHMARKS.md "Daemon pipeline"): lower tick
lateness with another busy thread in the process, no difference with the bus reader
alone; it bounds the worst case at little cost."""


class Recording(Protocol):
    """What the loop feeds a recorder (daemon.recording.Recorder); it must never block."""

    def frame(self, bus: str, msg: Any, t_mono_ns: int, t_wall_ns: int) -> None: ...
    def tx(self, bus: str, msg: Any, t_mono_ns: int, t_wall_ns: int) -> None: ...
    def tick(self, t_mono_ns: int, t_wall_ns: int, missed: int) -> None: ...
    def event(self, kind: fmt.EventKind, t_mono_ns: int, t_wall_ns: int, **fields: Any) -> None: ...
    def estimate(
        self, wheel: str, t_mono_ns: int, t_wall_ns: int, fields: Mapping[str, Any]
    ) -> None: ...
    def close(self) -> None: ...
    def new_drops(self) -> int: ...
    @property
    def state(self) -> RecordingState: ...


@dataclass
class LoopStats:
    """Counts since the loop began; ``longest_tick_ns`` since the last status line."""

    ticks: int = 0
    frames: int = 0
    sent: int = 0
    send_failures: int = 0
    longest_tick_ns: int = 0
    """The longest tick's work: from taking its events to its last frame sent and the
    recorder followed."""
    tick_late_ns: list[int] = field(default_factory=list)


class Service:
    """Runs the core against live buses until :meth:`stop` (or SIGTERM/SIGINT)."""

    def __init__(
        self,
        config: ServiceConfig,
        *,
        bus_factory: BusFactory = open_python_can_bus,
        clock: Callable[[], int] = time.monotonic_ns,
        wall_clock: Callable[[], int] = time.time_ns,
        notifier: Notifier | None = None,
        recorder: Recording | None = None,
        keep_tick_lateness: bool = False,
        speed: float = 1.0,
    ) -> None:
        """``clock`` gives monotonic ns, ``wall_clock`` wall ns (recorded alongside, and the
        clock of the frames' kernel timestamps); ``speed`` says how much faster than real
        time ``clock`` runs (the demo's simulated time), so that waits and the frames'
        queueing delays can be converted."""
        self.config = config
        self.clock = clock
        self.wall_clock = wall_clock
        self.speed = speed
        self.notifier = notifier or Notifier.from_environment()
        self.recorder = recorder
        self.events: queue.Queue[Event] = queue.Queue(maxsize=QUEUE_ENTRIES)
        self._stamp_lock = threading.Lock()  # see BusSupervisor._put
        self.start_ns = clock()
        self.core = Core(config, load_databases(config.buses), self.start_ns)
        self.supervisors = {
            name: BusSupervisor(
                bus,
                [
                    {"can_id": fid, "can_mask": 0x1FFFFFFF if ext else 0x7FF, "extended": ext}
                    for fid, ext in config.input_ids(name)
                ],
                self.events,
                bus_factory,
                clock,
                self._stamp_lock,
                wall_clock=wall_clock,
                max_backlog_s=config.max_backlog_s,
                speed=speed,
            )
            for name, bus in config.buses.items()
        }
        self.stats = LoopStats()
        self._keep_lateness = keep_tick_lateness
        self._stop = threading.Event()
        self._warn = RateLimitedLog(log)

    def stop(self) -> None:
        self._stop.set()

    def install_signal_handlers(self) -> None:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self.stop())

    def run(self, duration_s: float | None = None) -> LoopStats:
        """The main loop; returns when stopped (or after ``duration_s``)."""
        for sup in self.supervisors.values():
            sup.start()
        switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        tick_ns = int(self.config.tick_s * 1e9)
        # the grid counts from the core's start; the ticks before the loop began (building
        # the core, starting the readers) are not stalls of the loop, so not missed ones
        next_tick = self.start_ns + ((self.clock() - self.start_ns) // tick_ns + 1) * tick_ns
        end = None if duration_s is None else self.start_ns + int(duration_s * 1e9)
        last_status = self.start_ns
        if self.recorder is not None:  # offline estimation starts the core at this time
            self.recorder.event(
                fmt.START, self.start_ns, self.wall_clock(), tick_ns=tick_ns, version=__version__
            )
        self.notifier.ready()
        try:
            while not self._stop.is_set():
                now = self.clock()
                if end is not None and now >= end:
                    break
                if now < next_tick:
                    self._stop.wait((next_tick - now) / 1e9 / self.speed)
                    continue
                t_tick, events = self._take()
                for ev in events:
                    self._handle(ev)
                missed = (t_tick - next_tick) // tick_ns
                self._tick(t_tick, int(missed), t_tick - next_tick)
                next_tick += (missed + 1) * tick_ns
                self.notifier.watchdog(self.clock())
                if t_tick - last_status >= STATUS_LINE_S * 1e9:
                    last_status = t_tick
                    self.notifier.status(self.status_line())
                    self.stats.longest_tick_ns = 0
        finally:
            sys.setswitchinterval(switch_interval)
            self.notifier.stopping()
            for sup in self.supervisors.values():
                sup.stop()
            if self.recorder is not None:
                self.recorder.close()
        return self.stats

    def _take(self) -> tuple[int, list[Event]]:
        """The tick time and every event queued before it: read under the lock the readers
        queue under (daemon.supervisor), so none queued before the tick is left out and none
        queued after it is taken."""
        events = []
        with self._stamp_lock:
            t_tick = self.clock()
            while True:
                try:
                    events.append(self.events.get_nowait())
                except queue.Empty:
                    return t_tick, events

    def _handle(self, ev: Event) -> None:
        if isinstance(ev, Frames):
            self.stats.frames += len(ev.messages)
            bus, frame = ev.bus, self.core.frame
            if self.recorder is None:
                for t_ns, msg in zip(ev.t_ns, ev.messages, strict=True):
                    frame(t_ns, bus, msg)
                return
            for t_ns, wall, msg in zip(ev.t_ns, ev.t_wall_ns, ev.messages, strict=True):
                self.recorder.frame(bus, msg, t_ns, wall)
                frame(t_ns, bus, msg)
            return
        if self.recorder is not None:
            kind = fmt.BUS_EVENTS[ev.kind]
            self.recorder.event(kind, ev.t_ns, ev.t_wall_ns, bus=ev.bus, error=ev.error)
        if ev.kind == "opened":
            self.core.bus_opened(ev.t_ns, ev.bus)
        elif ev.kind == "closed":
            self.core.bus_closed(ev.t_ns, ev.bus)

    def _tick(self, t_tick: int, missed: int, late_ns: int) -> None:
        self.stats.ticks += 1
        if self._keep_lateness:
            self.stats.tick_late_ns.append(late_ns)
        wall = self.wall_clock()
        if self.recorder is not None:
            self.recorder.tick(t_tick, wall, missed)
        if missed:
            self._warn.warning("missed", "missed %d output tick(s): the loop stalled", missed)
        out: list[OutFrame] = self.core.tick(t_tick, missed)
        if self.supervisors[self.config.output_bus].bus is not None:
            self._send(out, t_tick, wall)
        # else nothing can be sent; the wheels report BUS_FAULT (bus not open)
        if self.recorder is not None:
            self._follow_recorder(t_tick)
        self.stats.longest_tick_ns = max(self.stats.longest_tick_ns, self.clock() - t_tick)

    def _send(self, out: list[OutFrame], t_tick: int, wall: int) -> None:
        sup = self.supervisors[self.config.output_bus]
        for frame in out:
            msg = can.Message(
                arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False
            )
            try:
                sup.send(msg)
                ok = True
                self.stats.sent += 1
            except Exception as err:
                ok = False
                self.stats.send_failures += 1
                self._warn.warning("send", "send of %#x failed: %s", frame.arbitration_id, err)
            t_sent = self.clock()
            self.core.send_result(t_sent, frame.arbitration_id, ok)
            if self.recorder is None:
                continue
            if ok:
                self.recorder.tx(self.config.output_bus, msg, t_sent, self.wall_clock())
            else:
                self.recorder.event(
                    fmt.SEND_FAILED, t_sent, self.wall_clock(), arbitration_id=frame.arbitration_id
                )
            if frame.fields is not None and frame.wheel is not None:
                record = fmt.estimate_record(frame.fields)
                if frame.gate is not None:
                    record["gate"] = frame.gate.name
                self.recorder.estimate(frame.wheel, t_tick, wall, record)

    def _follow_recorder(self, t_ns: int) -> None:
        """Recording state changes are events for the core (status frame), and recorded."""
        assert self.recorder is not None
        drops = self.recorder.new_drops()
        if drops:
            if self.recorder.state is RecordingState.ON:  # a stopped one said why, once
                self._warn.warning(
                    "drops", "recording dropped %d record(s): the writer is behind", drops
                )
            self.recorder.event(fmt.RECORDING_DROPS, t_ns, self.wall_clock(), count=drops)
        state = self.recorder.state
        if state is not self.core.recording:
            self.core.recording_state(t_ns, state)
            self.recorder.event(fmt.RECORDING_STATE, t_ns, self.wall_clock(), state=state.name)

    def status_line(self) -> str:
        """The wheels' qualities, the buses, the counts, and the longest tick's work (taking
        its events to its last frame sent) since the previous status line."""
        parts = []
        for w in self.core.wheels:
            parts.append(f"{w.config.position} {w.report.quality.name}")
        rejected = sum(self.core.rejected.values())
        buses = ", ".join(
            f"{b} {'open' if o else 'not open'}" for b, o in self.core.bus_open.items()
        )
        return (
            f"{'; '.join(parts)}; buses: {buses}; {self.stats.frames} frames in, "
            f"{rejected} rejected, {self.core.missed_ticks} ticks missed, "
            f"longest tick {self.stats.longest_tick_ns / 1e6 / self.speed:.1f} ms"
        )
