"""Sending a log's frames onto python-can buses with the original timing (``tiremu replay``).

Every frame goes out at an absolute deadline on the monotonic clock
(:class:`replay.schedule.DeadlineScheduler`: coarse sleep, then a short spin), never after
a fixed sleep per frame, so the schedule does not drift. A full transmit queue (ENOBUFS on
SocketCAN, a ``CanError`` elsewhere) is back-pressure: the frame is retried after a short
sleep and the retry counted, the replay never aborts for it. Error frames are never sent
(counted). A read error of the log propagates after the frames before it were sent.
"""

from __future__ import annotations

import contextlib
import errno
import os
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import can

from tiremu.replay.io import LogError, LogFrame
from tiremu.replay.schedule import DeadlineScheduler, Lateness

__all__ = [
    "IdFilter",
    "Progress",
    "ReadAhead",
    "ReplayStats",
    "Replayer",
    "SendError",
    "last_log_time",
]

# errno values that mean "the transmit queue is full, try again": back-pressure.
BACKPRESSURE_ERRNOS = frozenset({errno.ENOBUFS, errno.EAGAIN})
RETRY_SLEEP_S = (0.0002, 0.005)  # first and longest sleep between retries (doubling)
FATAL_AFTER_S = 2.0  # a send error that is not back-pressure and lasts this long aborts
READ_AHEAD = 4096  # frames read ahead while waiting for a deadline


class SendError(Exception):
    """A send error that is not back-pressure and did not go away."""


@dataclass(frozen=True)
class IdFilter:
    """Keeps a frame if its ID is in ``include`` (all when empty) and not in ``exclude``."""

    include: tuple[tuple[int, int], ...] = ()
    exclude: tuple[tuple[int, int], ...] = ()

    def __call__(self, arbitration_id: int) -> bool:
        """Whether the frame with ``arbitration_id`` passes."""
        if self.include and not any(lo <= arbitration_id <= hi for lo, hi in self.include):
            return False
        return not any(lo <= arbitration_id <= hi for lo, hi in self.exclude)


@dataclass
class ReplayStats:
    """Counts of one replay (all loops)."""

    sent: int = 0
    skipped_filter: int = 0  # by --ids / --exclude-ids
    skipped_channel: int = 0  # log channel not in the mapping
    skipped_window: int = 0  # before --start
    error_frames: int = 0  # never sent
    retries: int = 0  # sends repeated after back-pressure or an error
    loops: int = 0  # passes completed


class ReadAhead:
    """The log's frames with a read-ahead buffer; a read error waits until the buffer is empty."""

    def __init__(self, frames: Iterator[LogFrame], limit: int = READ_AHEAD) -> None:
        self._frames = frames
        self._limit = limit
        self._buf: deque[LogFrame] = deque()
        self._done = False
        self.error: Exception | None = None

    def fill_one(self) -> bool:
        """Read one more frame into the buffer; ``False`` if full, finished or failed."""
        if self._done or len(self._buf) >= self._limit:
            return False
        try:
            self._buf.append(next(self._frames))
        except StopIteration:
            self._done = True
            return False
        except (LogError, OSError) as exc:
            self.error = exc
            self._done = True
            return False
        return True

    def next(self) -> LogFrame | None:
        """The next frame, ``None`` at the end; raises the read error after the frames before it."""
        if not self._buf and not self.fill_one():
            if self.error is not None:
                raise self.error
            return None
        return self._buf.popleft()


class Progress(Protocol):
    """A progress display that :class:`Replayer` updates after each frame sent."""

    def update(self, sent: int, t0: float, rel: float) -> None:
        """``sent`` frames so far, ``rel`` s of log after its first frame at ``t0``."""


class Replayer:
    """Sends log frames to buses on a :class:`DeadlineScheduler` (or as fast as possible).

    ``route(frame)`` names the bus (a key of ``buses``) of a frame, ``None`` = skip it.
    ``start_s``/``end_s`` are seconds after the log's first frame. ``sleep`` and the
    scheduler's clock are injectable for tests.
    """

    def __init__(
        self,
        buses: Mapping[str, can.BusABC],
        route: Callable[[LogFrame], str | None],
        *,
        scheduler: DeadlineScheduler | None,
        id_filter: IdFilter | None = None,
        start_s: float = 0.0,
        end_s: float | None = None,
        sleep: Callable[[float], None] = time.sleep,
        progress: Progress | None = None,
    ) -> None:
        self.buses = buses
        self.route = route
        self.scheduler = scheduler
        self.id_filter = id_filter if id_filter is not None else IdFilter()
        self.start_s = start_s
        self.end_s = end_s
        self.sleep = sleep
        self.progress = progress
        self.stats = ReplayStats()
        self.lateness = scheduler.lateness if scheduler is not None else Lateness()
        self._clock = scheduler.clock if scheduler is not None else time.monotonic_ns

    def play(self, frames: Iterator[LogFrame]) -> None:
        """One pass over ``frames``; a read error propagates after the frames before it."""
        source = ReadAhead(frames)
        sched = self.scheduler
        if sched is not None:
            sched.reset()  # each pass starts at once
        stats, keep = self.stats, self.id_filter
        t0: float | None = None
        while True:
            frame = source.next()
            if frame is None:
                break
            if t0 is None:
                t0 = frame.t_s
            rel = frame.t_s - t0
            if self.end_s is not None and rel > self.end_s:
                break
            if self.start_s > 0 and rel < self.start_s:  # frames before the first: sent
                stats.skipped_window += 1
                continue
            msg = frame.msg
            if msg.is_error_frame:
                stats.error_frames += 1
                continue
            if not keep(msg.arbitration_id):
                stats.skipped_filter += 1
                continue
            name = self.route(frame)
            if name is None:
                stats.skipped_channel += 1
                continue
            bus = self.buses[name]
            if sched is not None:
                t = frame.t_s if frame.t_mono_ns is None else frame.t_mono_ns / 1e9
                deadline = sched.wait(t, source.fill_one)
                at = self._send(bus, msg, name)
                sched.sent(deadline, at)
            else:
                self._send(bus, msg, name)
            stats.sent += 1
            if self.progress is not None:
                self.progress.update(stats.sent, t0, rel)
        stats.loops += 1

    def _send(self, bus: can.BusABC, msg: can.Message, name: str) -> int:
        """Send ``msg``, retrying on back-pressure; returns the clock at the successful try."""
        clock = self._clock
        pause = RETRY_SLEEP_S[0]
        failing_since: int | None = None
        while True:
            at = clock()
            try:
                bus.send(msg)
                return at
            except can.CanError as exc:
                self.stats.retries += 1
                code = getattr(exc, "error_code", None)
                if code is not None and code not in BACKPRESSURE_ERRNOS:
                    if failing_since is None:
                        failing_since = at
                    elif at - failing_since > FATAL_AFTER_S * 1e9:
                        raise SendError(
                            f"sending to bus {name} failed for {FATAL_AFTER_S:g} s: {exc}"
                        ) from None
                self.sleep(pause)
                pause = min(pause * 2, RETRY_SLEEP_S[1])


def last_log_time(path: Path) -> float | None:
    """The log time of the last frame, read cheaply (candump tail, MCAP summary), or ``None``."""
    suffix = path.suffix.lower()
    with contextlib.suppress(Exception):
        if suffix == ".log":
            with open(path, "rb") as f:
                f.seek(max(0, f.seek(0, os.SEEK_END) - 4096))
                lines = f.read().splitlines()
            for line in reversed(lines):
                head = line.split(b")", 1)[0]
                if line.startswith(b"(") and b")" in line:
                    return float(head[1:])
        elif suffix == ".mcap":
            from mcap.reader import make_reader

            with open(path, "rb") as f:
                summary = make_reader(f).get_summary()
            if summary is not None and summary.statistics is not None:
                return float(summary.statistics.message_end_time) / 1e9
    return None
