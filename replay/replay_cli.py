"""``tiremu replay LOG``: send a log's frames onto python-can buses with the original timing.

Every frame goes out at an absolute deadline on the monotonic clock
(:class:`replay.schedule.DeadlineScheduler`: coarse sleep, then a short spin), never after
a fixed sleep per frame, so the schedule does not drift. A gap in the log longer than
``--max-gap`` is shortened to it; ``--speed`` scales the time. A full transmit queue
(ENOBUFS on SocketCAN, a ``CanError`` elsewhere) is back-pressure: the frame is retried
after a short sleep and the retry counted, the replay never aborts for it. Error frames
are never sent (counted). A damaged or truncated log is replayed up to the damage, then
the error is printed as one line and the exit status is 1.

Channel mapping works like canplayer's: ``vcan0=can0`` sends the frames logged on
``vcan0`` to the bus ``can0``; with any mapping, frames of unmapped channels are skipped.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import math
import os
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import can

from replay.bus_options import BusOpenError, add_bus_arguments, bus_settings, open_bus
from replay.logs import SUPPORTED, LogError, LogFrame, read_log
from replay.schedule import DeadlineScheduler, Lateness
from tiremu.cli import UsageError

__all__ = [
    "IdFilter",
    "ReplayStats",
    "Replayer",
    "SendError",
    "add_arguments",
    "parse_channel_map",
    "run",
]

# errno values that mean "the transmit queue is full, try again": back-pressure.
BACKPRESSURE_ERRNOS = frozenset({errno.ENOBUFS, errno.EAGAIN})
RETRY_SLEEP_S = (0.0002, 0.005)  # first and longest sleep between retries (doubling)
FATAL_AFTER_S = 2.0  # a send error that is not back-pressure and lasts this long aborts
READ_AHEAD = 4096  # frames read ahead while waiting for a deadline


class SendError(Exception):
    """A send error that is not back-pressure and did not go away."""


def parse_ids(text: str) -> list[tuple[int, int]]:
    """``"0x101,0x120-0x12F,200"`` -> inclusive ranges; ``UsageError`` on bad input."""
    ranges: list[tuple[int, int]] = []
    for part in text.split(","):
        item = part.strip()
        if not item:
            continue
        lo_s, sep, hi_s = item.partition("-")
        try:
            lo = int(lo_s.strip(), 0)
            hi = int(hi_s.strip(), 0) if sep else lo
        except ValueError:
            raise UsageError(f"bad CAN ID {item!r} in {text!r} (use 0x101,0x120-0x12F)") from None
        if not 0 <= lo <= hi <= 0x1FFFFFFF:
            raise UsageError(f"bad CAN ID range {item!r} (0 <= low <= high <= 0x1FFFFFFF)")
        ranges.append((lo, hi))
    if not ranges:
        raise UsageError(f"no CAN IDs in {text!r}")
    return ranges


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


def parse_channel_map(items: Sequence[str]) -> dict[str, str]:
    """``["vcan0=can0", "vcan1=can1,vcan2=can2"]`` -> log channel -> bus channel."""
    mapping: dict[str, str] = {}
    for item in items:
        for part in item.split(","):
            if not part.strip():
                continue
            src, sep, dst = part.partition("=")
            src, dst = src.strip(), dst.strip()
            if not sep or not src or not dst:
                raise UsageError(
                    f"bad channel mapping {part!r} (use LOGCHANNEL=BUS, e.g. vcan0=can0)"
                )
            if src in mapping and mapping[src] != dst:
                raise UsageError(f"log channel {src!r} is mapped twice")
            mapping[src] = dst
    return mapping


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


class _Source:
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


class _Progress:
    """A one-line progress display on a terminal, redrawn at most 4 times a second.

    ``last_t`` is the log time of the last frame when it is known cheaply (see
    :func:`_last_time`): then a bar over the log time, else counters only.
    """

    def __init__(
        self,
        stream: TextIO | None,
        last_t: float | None,
        label: str,
        end_s: float | None = None,
    ) -> None:
        self.stream = stream
        self.last_t = last_t
        self.end_s = end_s
        self.label = label
        self._next = 0.0
        self._shown = False

    def update(self, sent: int, t0: float, rel: float) -> None:
        """Redraw if a quarter of a second has passed (``rel`` s after the first frame ``t0``)."""
        if self.stream is None:
            return
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + 0.25
        span = None if self.last_t is None else self.last_t - t0
        if self.end_s is not None:
            span = self.end_s if span is None else min(span, self.end_s)
        text = f"{sent:,} frames, {rel:,.1f} s of log"
        if span is not None and span > 0:
            frac = min(1.0, max(0.0, rel / span))
            bar = "#" * int(frac * 30)
            text = f"[{bar:<30}] {frac:4.0%} {sent:,} frames, {rel:,.1f}/{span:,.1f} s of log"
        self.stream.write(f"\r{self.label}: {text}\x1b[K")
        self.stream.flush()
        self._shown = True

    def close(self) -> None:
        """End the progress line."""
        if self.stream is not None and self._shown:
            self.stream.write("\r\x1b[K")
            self.stream.flush()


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
        progress: _Progress | None = None,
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
        source = _Source(frames)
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


def _last_time(path: Path) -> float | None:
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


def _positive(name: str, value: float) -> float:
    if not (value > 0 and math.isfinite(value)):
        raise UsageError(f"{name} must be a positive number, got {value:g}")
    return value


def _loops(text: str) -> float:
    if text.strip().lower() in ("inf", "infinite", "forever"):
        return math.inf
    try:
        n = int(text)
    except ValueError:
        raise UsageError(f"--loop must be a whole number or inf, got {text!r}") from None
    if n < 1:
        raise UsageError(f"--loop must be >= 1, got {n}")
    return float(n)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``tiremu replay``."""
    parser.add_argument("log", type=Path, help=f"the log ({', '.join(sorted(SUPPORTED))})")
    parser.add_argument(
        "mapping",
        nargs="*",
        metavar="LOGCH=BUS",
        help="send the frames of log channel LOGCH to bus BUS (like canplayer's vcan0=can0)",
    )
    parser.add_argument(
        "--map", action="append", default=[], metavar="LOGCH=BUS", help="a channel mapping"
    )
    parser.add_argument("--speed", type=float, default=1.0, help="time factor (2 = twice as fast)")
    parser.add_argument("--loop", default="1", help="passes over the log: N or inf")
    parser.add_argument("--start", type=float, default=0.0, help="start S s after the first frame")
    parser.add_argument("--end", type=float, default=None, help="stop S s after the first frame")
    parser.add_argument("--ids", default=None, help="send only these IDs: 0x101,0x120-0x12F")
    parser.add_argument("--exclude-ids", default=None, help="never send these IDs")
    parser.add_argument(
        "--max-gap",
        type=float,
        default=1.0,
        help="shorten log gaps longer than S s to S s (and re-anchor the schedule)",
    )
    parser.add_argument("--ignore-timestamps", action="store_true", help="send as fast as possible")
    add_bus_arguments(
        parser, interface="socketcan", channel="vcan0", channel_note="(without a mapping)"
    )
    parser.add_argument(
        "--tolerant", action="store_true", help="skip damaged parts of the log instead of stopping"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress line")


class _FatalError(Exception):
    """A one-line error with exit status 1."""


def _open_buses(args: argparse.Namespace, channels: Sequence[str]) -> dict[str, can.BusABC]:
    buses: dict[str, can.BusABC] = {}
    try:
        for ch in channels:
            buses[ch] = open_bus(args, channel=ch)
    except BusOpenError as exc:
        for bus in buses.values():
            bus.shutdown()
        raise _FatalError(str(exc)) from None
    return buses


def run(args: argparse.Namespace) -> int:
    """Run ``tiremu replay``; returns the exit status."""
    path: Path = args.log
    if path.suffix.lower() not in SUPPORTED:
        raise UsageError(
            f"{path}: unsupported log type (supported: {', '.join(sorted(SUPPORTED))})"
        )
    if not path.is_file():
        raise UsageError(f"{path}: no such file")
    speed = _positive("--speed", args.speed)
    max_gap = _positive("--max-gap", args.max_gap)
    loops = _loops(args.loop)
    if args.start < 0:
        raise UsageError(f"--start must be >= 0, got {args.start:g}")
    if args.end is not None and args.end < args.start:
        raise UsageError(f"--end ({args.end:g}) is before --start ({args.start:g})")
    id_filter = IdFilter(
        tuple(parse_ids(args.ids)) if args.ids else (),
        tuple(parse_ids(args.exclude_ids)) if args.exclude_ids else (),
    )
    mapping = parse_channel_map([*args.mapping, *args.map])
    channel = str(bus_settings(args).get("channel"))
    targets = sorted(set(mapping.values())) if mapping else [channel]
    try:
        buses = _open_buses(args, targets)
    except _FatalError as exc:
        print(f"tiremu replay: error: {exc}", file=sys.stderr)
        return 1
    if mapping:

        def route(frame: LogFrame) -> str | None:
            return mapping.get(str(frame.channel)) if frame.channel is not None else None

    else:
        only: str = channel

        def route(frame: LogFrame) -> str | None:
            return only

    show = not args.no_progress and sys.stderr.isatty()
    progress = _Progress(
        sys.stderr if show else None, _last_time(path) if show else None, "replay", args.end
    )
    scheduler = (
        None if args.ignore_timestamps else DeadlineScheduler(speed=speed, max_gap_s=max_gap)
    )
    replayer = Replayer(
        buses,
        route,
        scheduler=scheduler,
        id_filter=id_filter,
        start_s=args.start,
        end_s=args.end,
        progress=progress,
    )
    status, error = 0, None
    began = time.monotonic()
    try:
        n = 0
        while n < loops:
            replayer.play(read_log(path, tolerant=args.tolerant))
            n += 1
    except (LogError, OSError) as exc:
        status, error = 1, str(exc).splitlines()[0] if str(exc) else repr(exc)
    except SendError as exc:
        status, error = 1, str(exc)
    except KeyboardInterrupt:
        status = 130
    finally:
        progress.close()
        for bus in buses.values():
            with contextlib.suppress(Exception):
                bus.shutdown()
    _report(replayer, targets, time.monotonic() - began)
    if error is not None:
        print(f"tiremu replay: error: {error}", file=sys.stderr)
    return status


def _report(replayer: Replayer, targets: Sequence[str], elapsed: float) -> None:
    s = replayer.stats
    out = sys.stderr
    print(
        f"tiremu replay: sent {s.sent:,} frames to {', '.join(targets)} in {elapsed:,.2f} s"
        f" ({s.loops} pass{'es' if s.loops != 1 else ''}); skipped {s.skipped_filter:,} by"
        f" ID filter, {s.skipped_channel:,} unmapped, {s.skipped_window:,} before --start,"
        f" {s.error_frames:,} error frames; {s.retries:,} send retries",
        file=out,
    )
    sched = replayer.scheduler
    if sched is None:
        print("tiremu replay: lateness: not measured (--ignore-timestamps)", file=out)
        return
    summary = replayer.lateness.summary()
    extra = f"; {sched.gaps:,} gaps shortened, {sched.stalls:,} stalls re-anchored"
    print(f"tiremu replay: lateness {summary.line()}{extra}", file=out)
