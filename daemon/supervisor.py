"""The bus supervisor: opens a python-can bus, reads it on a thread, re-creates it on error.

One reader thread per bus takes what the bus holds in one go (:class:`Frames`: the frame it
waited for and every frame already queued behind it, up to ``MAX_BATCH``), stamps each
frame as it reads it with the kernel's receive instant on the monotonic clock
(:func:`receive_instant`: the read minus the frame's queueing delay, so a backlog never
makes old inputs look fresh) and hands the batch to the service loop through a bounded
queue (a full queue blocks the reader, so the kernel's receive buffer takes the
back-pressure; memory stays bounded). One queue entry and one lock per batch, not per
frame: under load the batches grow, and the cost per frame falls (BENCHMARKS.md "Daemon
pipeline").
Any receive or send error closes the bus and re-creates it with exponential backoff
(docs/can-interface.md section 6: after ENODEV a socket receives nothing, forever), except a
full transmit queue (ENOBUFS: a burst on a controller's 10-frame queue), which is the
frame's failure, not the bus's. A configured bit rate that differs from the interface's is
logged at each open (daemon.linkinfo).
"""

from __future__ import annotations

import errno
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

from tiremu.daemon.bus import Backoff, config_settings, create_bus
from tiremu.daemon.config import BusConfig
from tiremu.daemon.linkinfo import bitrate_check
from tiremu.daemon.ratelimit import RateLimitedLog

log = logging.getLogger("tiremu.bus")

RECV_TIMEOUT_S = 0.05
MAX_BATCH = 256
"""Frames a reader takes from its bus in one go (then it hands them over and reads on)."""
QUEUE_ENTRIES = 256
"""Batches and bus events the service loop's queue holds: at most
``QUEUE_ENTRIES * MAX_BATCH`` frames wait in the process, the rest in the kernel."""


class Frames(NamedTuple):
    """The frames a reader took from its bus in one go, in the order it read them.

    ``t_ns`` and ``t_wall_ns`` are each frame's kernel receive instant on the monotonic and
    the wall clock (:func:`receive_instant`), taken as the frame was read.
    """

    bus: str
    t_ns: list[int]
    t_wall_ns: list[int]
    messages: list[Any]  # can.Message


@dataclass(frozen=True, slots=True)
class BusEvent:
    """The bus opening or closing, at ``t_ns`` (monotonic) and ``t_wall_ns`` (wall)."""

    kind: str  # "opened" | "closed"
    t_ns: int
    bus: str
    t_wall_ns: int
    error: str = ""


Event = Frames | BusEvent


BusFactory = Callable[[BusConfig, list[dict[str, int | bool]]], Any]


def receive_instant(
    read_ns: int, wall_read_ns: int, kernel_wall_s: float, max_backlog_ns: int, speed: float = 1.0
) -> tuple[int, int]:
    """A frame's kernel receive instant as (monotonic ns, wall ns), from the read.

    The queueing delay is the wall time of the read minus the kernel's wall timestamp
    (``msg.timestamp``, SO_TIMESTAMPNS), clamped per frame to [0, max_backlog_ns] of the
    monotonic clock, which runs ``speed`` times faster than real time (the demo's simulated
    time). No offset between the clocks is tracked, so a wall-clock step can only move a
    frame that was queued across it, and by at most the clamp. Invariants:
    ``read_ns - max_backlog_ns <= monotonic <= read_ns``; the wall instant is the kernel's
    timestamp whenever the delay lies inside the clamp.
    """
    delay = round((wall_read_ns - round(kernel_wall_s * 1e9)) * speed)
    delay = min(max(delay, 0), max_backlog_ns)
    return read_ns - delay, wall_read_ns - round(delay / speed)


def open_python_can_bus(config: BusConfig, filters: list[dict[str, int | bool]]) -> Any:
    """The default factory: the one opener (daemon.bus) with the config's settings, kernel
    filters and receive buffer."""
    bus = create_bus(
        config_settings(config, filters),
        receive_buffer_bytes=config.receive_buffer_bytes,
        name=config.name,
    )
    if config.interface == "socketcan" and config.bitrate:
        matches, said = bitrate_check(config)
        (log.info if matches else log.warning)("%s", said)
    return bus


def queue_full(err: BaseException) -> bool:
    """Whether a send failed only because the transmit queue was full (ENOBUFS; python-can
    puts the errno in ``error_code``)."""
    code = getattr(err, "error_code", None) or getattr(err, "errno", None)
    return code == errno.ENOBUFS


class BusSupervisor:
    """Keeps one bus open; frames and state changes go into ``events``."""

    def __init__(
        self,
        config: BusConfig,
        filters: list[dict[str, int | bool]],
        events: queue.Queue[Event],
        factory: BusFactory = open_python_can_bus,
        clock: Callable[[], int] = time.monotonic_ns,
        stamp_lock: threading.Lock | None = None,
        *,
        max_backlog_s: float,
        wall_clock: Callable[[], int] = time.time_ns,
        speed: float = 1.0,
    ) -> None:
        """``clock``: monotonic ns, running ``speed`` times faster than ``wall_clock``
        (wall ns); ``max_backlog_s`` clamps a frame's queueing delay (:func:`receive_instant`)."""
        self.config = config
        self.stamp_lock = stamp_lock or threading.Lock()
        self.filters = filters
        self.events = events
        self.factory = factory
        self.clock = clock
        self.wall_clock = wall_clock
        self.max_backlog_ns = round(max_backlog_s * 1e9)
        self.speed = speed
        self._warn = RateLimitedLog(log)
        self.bus: Any = None
        self.recreations = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._failed = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"bus-{config.name}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._close("stopped")

    def send(self, message: Any) -> None:
        """Send on this bus from the service loop; an error marks the bus for re-creation,
        unless only the transmit queue was full (:func:`queue_full`)."""
        bus = self.bus
        if bus is None:
            raise OSError(f"bus {self.config.name} is not open")
        try:
            bus.send(message, timeout=0.005)
        except Exception as err:
            if not queue_full(err):
                self._failed.set()
            raise

    def _close(self, why: str) -> None:
        with self._lock:
            bus, self.bus = self.bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except Exception as err:
                log.debug("bus %s: shutdown failed: %s", self.config.name, err)
            self._put_event("closed", error=why)

    def _put(self, make: Callable[[], Event]) -> None:
        """Queue an event, under the lock the service loop holds while it reads its tick time
        and takes the queue: a tick takes exactly the events queued before it. A batch being
        gathered when the tick comes (at most ``MAX_BATCH`` frames read without waiting) goes
        to the next tick. ``make()`` builds the event under the lock (a bus event reads its
        instant there). A full queue makes the reader wait (bounded memory)."""
        while not self._stop.is_set():
            with self.stamp_lock:
                try:
                    self.events.put_nowait(make())
                    return
                except queue.Full:
                    pass
            self._stop.wait(0.0005)

    def _put_event(self, kind: str, error: str = "") -> None:
        name = self.config.name
        self._put(lambda: BusEvent(kind, self.clock(), name, self.wall_clock(), error))

    def _put_frames(self, frames: Frames) -> None:
        self._put(lambda: frames)

    def _read(self, msg: Any, batch: Frames) -> None:
        """Add a frame just read to ``batch``, stamped with its kernel receive instant."""
        read_ns = self.clock()
        t_ns, wall_ns = receive_instant(
            read_ns, self.wall_clock(), msg.timestamp, self.max_backlog_ns, self.speed
        )
        if self.max_backlog_ns and t_ns == read_ns - self.max_backlog_ns:
            self._warn_clamped()
        batch.t_ns.append(t_ns)
        batch.t_wall_ns.append(wall_ns)
        batch.messages.append(msg)

    def _warn_clamped(self) -> None:
        self._warn.warning(
            "clamped",
            "bus %s: a frame was read %g s or more after its kernel timestamp; taken as "
            "that old (a backlog, a wall-clock step, or an interface whose timestamps are "
            "not wall-clock time)",
            self.config.name,
            self.max_backlog_ns / 1e9 / self.speed,
        )

    def _run(self) -> None:
        backoff = Backoff()
        name = self.config.name
        while not self._stop.is_set():
            if self.bus is None:
                try:
                    bus = self.factory(self.config, self.filters)
                except Exception as err:
                    log.warning(
                        "bus %s: cannot open %s %s: %s (retry in %.1f s)",
                        name,
                        self.config.interface,
                        self.config.channel,
                        err,
                        backoff.delay,
                    )
                    self._stop.wait(backoff.failed())
                    continue
                with self._lock:
                    self.bus = bus
                self._failed.clear()
                self._put_event("opened")
                self.recreations += 1
                log.info("bus %s: open (%s %s)", name, self.config.interface, self.config.channel)
            batch = Frames(name, [], [], [])
            try:
                msg = self.bus.recv(timeout=RECV_TIMEOUT_S)
                while msg is not None:
                    self._read(msg, batch)
                    if len(batch.messages) == MAX_BATCH:
                        break
                    msg = self.bus.recv(timeout=0)  # what is queued already, no wait
                if self._failed.is_set():
                    raise OSError("a send on this bus failed")
            except Exception as err:
                if batch.messages:  # read before the error: like any other frames
                    self._put_frames(batch)
                log.warning("bus %s: %s; re-creating it in %.1f s", name, err, backoff.delay)
                self._close(str(err))
                self._stop.wait(backoff.failed())
                continue
            if batch.messages:
                backoff.reset()
                self._put_frames(batch)
