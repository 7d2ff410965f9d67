"""``tiremu record`` (a bus into MCAP or a candump log) and ``tiremu recover`` (repair MCAP).

``tiremu record -o OUT.mcap`` writes raw frames in the section 7 format through
:class:`daemon.recording.Recorder` (never blocks the receive loop, flushed every 0.5 s,
finished segments renamed from ``.part``), each frame with its monotonic receive time and
its wall time. ``--dbc FILE...`` adds one JSON topic per DBC message,
``/decoded/<message>``, with a JSON Schema of its signals (physical values, choices not
applied), in the same file and the same sequence as the frames; the DBC files are attached.

``tiremu record -o OUT.log`` writes a candump log (``(sec.usec) bus ID#DATA``), flushed at
least every 0.5 s. With ``--rotate-mb``/``--rotate-s`` the files are ``OUT-0000.mcap``,
``OUT-0001.mcap``, ...; without, exactly ``OUT``. Existing files are never overwritten.
SIGINT/SIGTERM or ``--duration`` stop cleanly with finished files; a SIGKILL loses at most
about a second (an MCAP ``.part`` file is then repaired with ``tiremu recover``). What it
writes to is :class:`replay.record.RecordSink`.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType

import can

from tiremu.common.exit_codes import FAILED, OK, UsageError
from tiremu.common.outputs import add_force_argument, check_output
from tiremu.daemon import mcap_format as fmt
from tiremu.daemon.bus import Backoff, BusOpenError, describe, open_bus
from tiremu.dbc import dbc_path
from tiremu.dbc.load import DbcError
from tiremu.replay.bus_options import add_bus_arguments, bus_settings
from tiremu.replay.mcap_reader import RecordingError, recover
from tiremu.replay.record import RecordSink, segment_path

__all__ = ["add_arguments", "add_recover_arguments", "record", "run", "run_recover"]

# -- the command -------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``tiremu record``."""
    add_bus_arguments(parser, interface="socketcan", channel="vcan0")
    parser.add_argument(
        "--bus-name", default=None, help="bus name in the recording (default: channel)"
    )
    parser.add_argument(
        "-o", "--output", type=Path, required=True, help="OUT.mcap or OUT.log (candump)"
    )
    add_force_argument(parser)
    parser.add_argument(
        "--dbc",
        nargs="+",
        action="extend",
        default=[],
        type=dbc_path,
        metavar="FILE",
        help="MCAP only: add /decoded/<message> topics decoded with these DBC files "
        "('reference': tiremu's own)",
    )
    parser.add_argument("--rotate-mb", type=float, default=None, help="new file every MB megabytes")
    parser.add_argument("--rotate-s", type=float, default=None, help="new file every S seconds")
    parser.add_argument("--duration", type=float, default=None, help="stop after S seconds")


def _wall_ns(msg: can.Message) -> int:
    """The frame's wall-clock time: the bus timestamp if it is a wall time, else now."""
    now = time.time_ns()
    ts = msg.timestamp
    if ts and abs(ts * 1e9 - now) < 86_400e9:  # hardware timestamps on another base: use now
        return round(ts * 1e9)
    return now


def _check_args(args: argparse.Namespace) -> tuple[str, str, int | None, float | None]:
    out: Path = args.output
    kind = out.suffix.lower()
    if kind not in (".mcap", ".log"):
        raise UsageError(f"{out}: the output must end in .mcap or .log")
    if args.dbc and kind != ".mcap":
        raise UsageError("--dbc needs an .mcap output (a candump log holds raw frames only)")
    channel = bus_settings(args).get("channel")
    bus_name = args.bus_name if args.bus_name is not None else str(channel)
    if not fmt.is_name(bus_name):
        raise UsageError(f"bus name must match [A-Za-z0-9_.-]+, got {bus_name!r} (use --bus-name)")
    for name, value in (("--rotate-mb", args.rotate_mb), ("--rotate-s", args.rotate_s),
                        ("--duration", args.duration)):  # fmt: skip
        if value is not None and not (value > 0 and math.isfinite(value)):
            raise UsageError(f"{name} must be a positive number, got {value:g}")
    rotate_bytes = None if args.rotate_mb is None else max(4096, int(args.rotate_mb * 2**20))
    rotating = args.rotate_mb is not None or args.rotate_s is not None
    first = segment_path(out, rotating, 0)
    if not out.parent.is_dir():
        raise UsageError(f"{out.parent}: no such directory")
    check_output(first, list(args.dbc), force=args.force)
    part = first.with_name(first.name + ".part")
    if part.exists() or part.is_symlink():
        raise UsageError(
            f"{part}: an unfinished recording exists (tiremu recover it, or remove it)"
        )
    if rotating and any(
        out.parent.glob(f"{glob_escape(out.stem)}-[0-9][0-9][0-9][0-9]{out.suffix}")
    ):
        raise UsageError(f"{out.parent}: has segments named {out.stem}-NNNN{out.suffix} already")
    return kind, bus_name, rotate_bytes, args.rotate_s


def glob_escape(text: str) -> str:
    """``text`` with glob metacharacters escaped."""
    return re.sub(r"([*?\[])", r"[\1]", text)


def _open_bus(args: argparse.Namespace) -> can.BusABC:
    """The one opener (daemon.bus: the receive buffer raised on SocketCAN)."""
    return open_bus(bus_settings(args))


def record(
    args: argparse.Namespace,
    *,
    stop: threading.Event | None = None,
    ready: threading.Event | None = None,
) -> int:
    """Record until ``stop`` is set, SIGINT/SIGTERM (main thread only) or ``--duration``."""
    kind, bus_name, rotate_bytes, rotate_s = _check_args(args)
    stop = stop if stop is not None else threading.Event()
    try:
        sink = RecordSink(kind, args.output, bus_name, rotate_bytes, rotate_s, args.dbc)
    except DbcError as exc:
        raise UsageError(str(exc)) from None
    where = describe(bus_settings(args))
    bus: can.BusABC | None = _open_bus(args)  # BusOpenError: exit status BUS_UNAVAILABLE
    problem = sink.start()
    if problem is not None:
        assert bus is not None
        bus.shutdown()
        sink.close()
        print(f"tiremu record: error: {problem}", file=sys.stderr)
        return FAILED
    restore = _install_signals(stop)
    print(f"tiremu record: recording {where} as {bus_name} into {args.output}", file=sys.stderr)
    frames = bus_errors = 0
    began = time.monotonic()
    end = None if args.duration is None else began + args.duration
    backoff = Backoff()  # as the service's supervisor: wait after every failure

    def wait() -> None:
        delay = backoff.failed()
        stop.wait(delay if end is None else max(0.0, min(delay, end - time.monotonic())))

    if ready is not None:
        ready.set()
    try:
        while not stop.is_set():
            now = time.monotonic()
            if end is not None and now >= end:
                break
            if bus is None:  # lost: re-create it
                try:
                    bus = _open_bus(args)
                except BusOpenError as exc:  # names the bus
                    print(f"tiremu record: {exc}; retrying", file=sys.stderr)
                    wait()
                    continue
            timeout = 0.2 if end is None else max(0.0, min(0.2, end - now))
            try:
                msg = bus.recv(timeout)
            except can.CanError as exc:
                bus_errors += 1
                print(f"tiremu record: receive error on {where}: {exc}", file=sys.stderr)
                with contextlib.suppress(Exception):
                    bus.shutdown()
                bus = None
                wait()
                continue
            if msg is not None:
                backoff.reset()
                sink.frame(msg, time.monotonic_ns(), _wall_ns(msg))
                frames += 1
            sink.poll()
            if sink.error is not None:
                break
        frames += _drain(bus, sink)
    except KeyboardInterrupt:
        pass
    finally:
        restore()
        if bus is not None:
            with contextlib.suppress(Exception):
                bus.shutdown()
        files, written, dropped = sink.close()
    elapsed = time.monotonic() - began
    names = ", ".join(str(p) for p in files) or "no file"
    extra = f"; {dropped:,} records dropped" if dropped else ""
    if sink.decoder is not None:
        extra += f"; {sink.decoder.undecodable:,} frames not decodable with the DBC"
    if bus_errors:
        extra += f"; {bus_errors:,} receive errors"
    print(
        f"tiremu record: {frames:,} frames in {elapsed:,.1f} s ({written:,} records) into "
        f"{names}{extra}",
        file=sys.stderr,
    )
    if sink.error is not None:
        print(f"tiremu record: error: {sink.error}", file=sys.stderr)
        return FAILED
    return OK


def _drain(bus: can.BusABC | None, sink: RecordSink, limit_s: float = 0.5) -> int:
    """Record the frames already received when stopping (up to ``limit_s`` seconds)."""
    n = 0
    end = time.monotonic() + limit_s
    with contextlib.suppress(can.CanError):
        while bus is not None and time.monotonic() < end:
            msg = bus.recv(0)
            if msg is None:
                break
            sink.frame(msg, time.monotonic_ns(), _wall_ns(msg))
            n += 1
    return n


def _install_signals(stop: threading.Event) -> Callable[[], None]:
    """SIGINT/SIGTERM set ``stop`` (main thread only); returns the undo function."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for s, h in old.items():
            signal.signal(s, h)

    return restore


def run(args: argparse.Namespace) -> int:
    """Run ``tiremu record``; returns the exit status."""
    return record(args)


# -- recover ----------------------------------------------------------------------------------


def add_recover_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``tiremu recover``."""
    parser.add_argument("file", type=Path, help="a damaged or unfinished (.part) MCAP file")
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        help="the repaired file (default: FILE without .part, else FILE.recovered.mcap)",
    )
    add_force_argument(parser)


def _default_output(src: Path) -> Path:
    if src.name.endswith(".mcap.part"):
        plain = src.with_name(src.name[: -len(".part")])
        if not plain.exists():
            return plain
    stem = src.name.removesuffix(".part").removesuffix(".mcap")
    return src.with_name(f"{stem}.recovered.mcap")


def run_recover(args: argparse.Namespace) -> int:
    """Run ``tiremu recover``: 0 if something was recovered, 1 if nothing could be."""
    src: Path = args.file
    dst: Path = args.output if args.output is not None else _default_output(src)
    if not src.is_file():
        raise UsageError(f"{src}: no such file")
    check_output(dst, [src], force=args.force)
    # recover() writes DST.part first: for SRC = X.mcap.part and DST = X.mcap that would be
    # the source itself, so go through a temporary name and rename at the end.
    tmp = dst.with_name(f".{dst.name}.recovering")
    if src.resolve() in (tmp.resolve(), tmp.with_name(tmp.name + ".part").resolve(), dst.resolve()):
        raise UsageError(f"{dst}: would overwrite the source (give another -o)")
    for leftover in (tmp, tmp.with_name(tmp.name + ".part")):
        leftover.unlink(missing_ok=True)
    try:
        report = recover(src, tmp)
    except (RecordingError, OSError) as exc:  # OSError: writing DST (a full disk)
        for leftover in (tmp, tmp.with_name(tmp.name + ".part")):
            leftover.unlink(missing_ok=True)
        text = f"{dst}: {exc.strerror or exc}" if isinstance(exc, OSError) else str(exc)
        print(f"tiremu recover: error: {text}".replace(str(tmp), str(dst)), file=sys.stderr)
        return FAILED
    out = sys.stderr
    if report.kept == 0:
        tmp.unlink(missing_ok=True)
        kept = (
            f" (only the attachments {', '.join(report.attachments)})" if report.attachments else ""
        )
        print(
            f"tiremu recover: error: {src}: nothing to recover: no complete message{kept}", file=out
        )
        return FAILED
    if dst.exists() and not args.force:  # appeared meanwhile: never overwrite
        print(f"tiremu recover: error: {dst}: exists already; the result is in {tmp}", file=out)
        return FAILED
    os.rename(tmp, dst)
    total = "" if report.expected is None else f" of the {report.expected:,} the source holds"
    lost = [f"at least {report.lost_at_least:,} messages lost{total}"]
    if report.dropped:
        lost.append(f"{report.dropped:,} in corrupt chunks")
    if report.corrupt_chunks:
        lost.append(f"{report.corrupt_chunks:,} corrupt chunks")
    if report.damaged_ranges:
        lost.append(
            f"{report.skipped_bytes:,} damaged bytes skipped in {report.damaged_ranges:,} places"
        )
    if report.truncated_at is not None:
        lost.append(f"truncated at byte {report.truncated_at:,} (what follows is unknown)")
    if report.sequence_gaps:
        lost.append(f"{report.sequence_gaps:,} sequence numbers missing")
    source = "indexed" if report.indexed else "no index, read sequentially"
    print(f"tiremu recover: {src} ({source}) -> {dst}", file=out)
    print(
        f"tiremu recover: kept {report.kept:,} messages, {len(report.attachments)} attachments"
        f" ({', '.join(report.attachments) or 'none'}), {len(report.metadata)} metadata records",
        file=out,
    )
    print(f"tiremu recover: dropped: {'; '.join(lost)}", file=out)
    for problem in report.problems[:20]:
        print(f"tiremu recover:   {problem}", file=out)
    if len(report.problems) > 20:
        print(f"tiremu recover:   ... and {len(report.problems) - 20} more problems", file=out)
    return OK
