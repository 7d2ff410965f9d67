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
import math
import sys
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

import can

from tiremu.common.exit_codes import FAILED, INTERRUPTED, OK, UsageError
from tiremu.daemon.bus import BusOpenError, open_bus
from tiremu.replay import unmatched
from tiremu.replay.bus_options import add_bus_arguments, bus_settings
from tiremu.replay.io import SUPPORTED, LogError, LogFrame, read_log
from tiremu.replay.replayer import IdFilter, Replayer, SendError, last_log_time
from tiremu.replay.schedule import DeadlineScheduler

__all__ = ["add_arguments", "parse_channel_map", "parse_ids", "run"]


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


class _Progress:
    """A one-line progress display on a terminal, redrawn at most 4 times a second.

    ``last_t`` is the log time of the last frame when it is known cheaply (see
    :func:`replay.replayer.last_log_time`): then a bar over the log time, else counters only.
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
    unmatched.add_strict_argument(parser, "a channel mapping")


def _open_buses(args: argparse.Namespace, channels: Sequence[str]) -> dict[str, can.BusABC]:
    """One bus per channel; :class:`BusOpenError` (exit status BUS_UNAVAILABLE) after
    closing those already open."""
    buses: dict[str, can.BusABC] = {}
    try:
        for ch in channels:
            buses[ch] = open_bus({**bus_settings(args), "channel": ch})
    except BusOpenError:
        for bus in buses.values():
            bus.shutdown()
        raise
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
    buses = _open_buses(args, targets)
    channels: Counter[str | None] = Counter()  # frames routed, by log channel
    if mapping:

        def route(frame: LogFrame) -> str | None:
            channels[frame.channel] += 1
            return mapping.get(str(frame.channel)) if frame.channel is not None else None

    else:
        only: str = channel

        def route(frame: LogFrame) -> str | None:
            return only

    show = not args.no_progress and sys.stderr.isatty()
    progress = _Progress(
        sys.stderr if show else None, last_log_time(path) if show else None, "replay", args.end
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
    status, error, no_match = OK, None, None
    began = time.monotonic()
    try:
        n = 0
        while n < loops:
            replayer.play(read_log(path, tolerant=args.tolerant))
            n += 1
            if n == 1 and mapping:  # after the whole log, once
                unused = unmatched.unmatched_mappings(mapping, channels)
                line = f"{path}: no frame on the channel of mapping(s) {', '.join(unused)}"
                line += f"; the log's channels: {unmatched.channel_list(channels)}"
                no_match = unmatched.report("replay", [line] if unused else [], args.strict)
    except (LogError, OSError) as exc:
        status, error = FAILED, str(exc).splitlines()[0] if str(exc) else repr(exc)
    except SendError as exc:
        status, error = FAILED, str(exc)
    except KeyboardInterrupt:
        status = INTERRUPTED
    finally:
        progress.close()
        for bus in buses.values():
            with contextlib.suppress(Exception):
                bus.shutdown()
    _report(replayer, targets, time.monotonic() - began)
    if error is not None:
        print(f"tiremu replay: error: {error}", file=sys.stderr)
    return no_match if status == OK and no_match is not None else status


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
