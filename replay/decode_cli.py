"""``tiremu decode LOG --dbc DBC... -o OUT``: a log to physical signal values.

Output by the extension of OUT:

- ``.csv`` / ``.parquet``: a long table, one row per decoded signal value, columns
  ``t`` (log time, s), ``channel``, ``message``, ``signal``, ``value`` (float64), with
  ``--choices`` also ``label`` (the raw code's ``VAL_`` text, if it has one). The log
  is read, decoded and written in batches (about 130,000 frames or an 8 MiB candump
  chunk; a Parquet row group each), so memory stays bounded; within a batch rows are
  grouped by message (DBC order), then signal, each group in frame order; a multiplexed
  signal has rows only for frames whose multiplexer selects it. Parquet compression:
  ``--compression`` (default snappy; zstd gives ~40% smaller files, slower). Pivot with e.g.
  ``df[df.message == "WFT_F_FL"].pivot_table(index="t", columns="signal", values="value")``.
- ``.mcap``: one JSON topic ``/decoded/<message>`` per DBC message (a JSON Schema per topic,
  so Foxglove plots it; docs/recording-format.md), one message per frame with ``bus`` (the
  log's channel) and the signal values
  (``codes``: the reserved code of each null; ``labels`` with ``--choices``);
  ``log_time`` is the frame time.
- ``--layout per-message`` (a directory of Parquet files, one per message) and ``--layout
  wide --raster 10ms`` (one as-of table): :mod:`replay.decode_tables`. Every Parquet
  output has each signal's unit, scaling, comment and ``VAL_`` table (field metadata;
  the long table: ``tiremu.signals`` in the file metadata) and the source log and DBC
  files with their SHA-256 in its file metadata.

``t`` is the log's own time: wall-clock time for tiremu recordings and logs of real
buses; a log whose times are relative gets a note saying so (docs/can-interface.md
section 1). LOG ``-`` reads a candump log from stdin, ``-o -`` writes the long table as
CSV to stdout. Progress (phase, rate, ETA) goes to stderr at a terminal (``--quiet``:
none; :mod:`tiremu.common.progress`).

A reserved raw code (NOT_AVAILABLE, ERROR: docs/can-interface.md section 2) is never
written as a number: it is a Parquet null, an empty CSV cell, a JSON null. A NaN float
value is kept (NaN; null in JSON). A multiplexed signal has no row where its multiplexer
does not select it. Counts of unknown IDs, error, remote and too-short frames and of
reserved codes go to stderr. A damaged log: the frames before the damage are decoded and
written, then one error line, exit 1 (``--tolerant``: damaged parts skipped and counted,
exit 0).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import os
import queue
import shutil
import sys
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tiremu.common.exit_codes import FAILED, OK, UsageError
from tiremu.common.outputs import add_force_argument, check_output
from tiremu.common.progress import Progress, add_quiet_argument
from tiremu.dbc import dbc_path
from tiremu.dbc.load import load_dbc_files
from tiremu.replay import unmatched
from tiremu.replay.decode import Decoder, DecodeResult
from tiremu.replay.decode_sinks import SINKS, STDIO, CsvSink
from tiremu.replay.decode_tables import (
    LAYOUTS,
    PerMessageSink,
    Provenance,
    SinkOptions,
    WideSink,
    parse_raster,
)
from tiremu.replay.io import SUPPORTED, LogError, ReadStats, iter_log_arrays
from tiremu.replay.timebase import is_relative, relative_note

OUTPUTS = (".csv", ".parquet", ".mcap")
COMPRESSIONS = ("snappy", "lz4", "zstd", "gzip", "none")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``tiremu decode``."""
    parser.add_argument(
        "log", help="input log (" + " ".join(SUPPORTED) + "); - : a candump log on stdin"
    )
    parser.add_argument(
        "--dbc",
        nargs="+",
        required=True,
        type=dbc_path,
        metavar="DBC",
        help="DBC file(s); 'reference' is tiremu's own (dbc/tiremu.dbc)",
    )
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        help="output .csv, .parquet or .mcap (a directory with --layout per-message); "
        "- : CSV on stdout",
    )
    add_force_argument(parser)
    parser.add_argument(
        "--signals", metavar="REGEX", help="only signals whose name or Message.Signal matches"
    )
    parser.add_argument(
        "--tolerant", action="store_true", help="skip damaged parts of the log (counted)"
    )
    parser.add_argument(
        "--compression",
        choices=COMPRESSIONS,
        default="snappy",
        help="Parquet compression (default snappy: fast; zstd: smaller files)",
    )
    parser.add_argument(
        "--include-tx", action="store_true", help="MCAP input: also the /can/<bus>/tx frames"
    )
    unmatched.add_strict_argument(parser, "the DBC's messages")
    add_quiet_argument(parser)
    parser.add_argument(
        "--layout",
        choices=LAYOUTS,
        default="long",
        help="long: a row per value (default); per-message: OUT is a directory with a "
        "Parquet file per message (.mcap: a topic per message, as long); wide: one table on "
        "--raster (.parquet or .csv), each signal's last value at each raster point",
    )
    parser.add_argument(
        "--raster", metavar="TIME", help="--layout wide: the time step, e.g. 10ms, 0.5s"
    )
    parser.add_argument(
        "--choices",
        action="store_true",
        help="also each value's VAL_ text (NOT_AVAILABLE, ERROR, enumeration names): a "
        "label column, or labels in MCAP",
    )


class _Background:
    """Runs the sink in a thread so writing batch k overlaps reading batch k + 1."""

    def __init__(self, sink: Any) -> None:
        self.sink = sink
        self.queue: queue.Queue[DecodeResult | None] = queue.Queue(maxsize=2)
        self.failure: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="tiremu-decode-writer", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while (item := self.queue.get()) is not None:
            if self.failure is None:
                try:
                    self.sink.write(item)
                except BaseException as exc:  # re-raised in the main thread by close()
                    self.failure = exc

    def put(self, result: DecodeResult) -> None:
        if self.failure is not None:
            raise self.failure
        self.queue.put(result)

    def close(self) -> None:
        self.queue.put(None)
        self.thread.join()
        try:
            if self.failure is not None:
                raise self.failure
        finally:
            self.sink.close()


def decode_file(
    log: str | os.PathLike[str],
    decoder: Decoder,
    out: str | os.PathLike[str],
    *,
    tolerant: bool = False,
    include_tx: bool = False,
    stats: ReadStats | None = None,
    options: SinkOptions | None = None,
    progress: Progress | None = None,
) -> tuple[DecodeResult, LogError | None]:
    """Read, decode and write batch by batch; a damaged log's rows before the damage are
    written before returning. The result has the counts, not the tables.

    The output is written under a temporary name (``.part``) and renamed when complete; a
    per-message directory's files are moved into ``out`` (created if need be)."""
    out_path = Path(out)
    opts = options if options is not None else SinkOptions()
    st = stats if stats is not None else ReadStats()
    part = out_path if out_path == STDIO else out_path.with_name(out_path.name + ".part")
    error: LogError | None = None
    total = DecodeResult([], ())
    shown = progress if progress is not None else Progress(enabled=False)
    by_bytes = Path(log).suffix.lower() in (".log", ".blf")
    if by_bytes:
        shown.phase("reading, decoding", total=os.path.getsize(log), unit="bytes")
    else:
        shown.phase("reading, decoding", unit="frames")
    batches = iter_log_arrays(
        log, tolerant=tolerant, stats=st, include_tx=include_tx,
        progress=shown.callback if by_bytes else None,
    )  # fmt: skip
    try:
        first: list[Any] = [next(batches)]
    except StopIteration:
        first = []
    except LogError as exc:
        first, error = [], exc
    # a recording's frames have monotonic times: a t_mono_ns column beside t
    opts = dataclasses.replace(opts, mono=bool(first) and first[0].t_mono is not None)
    try:
        sink = _Background(_sink_class(out_path, opts.layout)(part, decoder, opts))
        try:
            try:
                for frames in itertools.chain(first, batches if error is None else ()):
                    result = decoder.decode(frames)
                    sink.put(result)
                    total.absorb(result)
                    total.channels = result.channels
                    if not by_bytes:
                        shown.update(total.frames)
            except LogError as exc:
                error = exc
        finally:
            shown.phase("writing")
            sink.close()
        if out_path != STDIO:
            _commit(part, out_path)
    except OSError as exc:
        _discard(part)
        raise UsageError(f"{out_path}: cannot write: {exc.strerror or exc}") from None
    except BaseException:
        _discard(part)
        raise
    return total, error


def _sink_class(out: Path, layout: str) -> Callable[[Path, Decoder, SinkOptions], Any]:
    suffix = out.suffix.lower()
    if out == STDIO:
        return CsvSink
    if layout == "wide":
        return WideSink
    if layout == "per-message" and suffix != ".mcap":
        return PerMessageSink
    return SINKS[suffix]


def _commit(part: Path, out: Path) -> None:
    """The finished output in place: a file renamed, a directory's files moved in."""
    if not part.is_dir():
        os.replace(part, out)
        return
    out.mkdir(exist_ok=True)
    for f in part.iterdir():
        os.replace(f, out / f.name)
    part.rmdir()


def _discard(part: Path) -> None:
    if part == STDIO:
        return
    if part.is_dir():
        shutil.rmtree(part, ignore_errors=True)
    else:
        part.unlink(missing_ok=True)


def _options(args: argparse.Namespace, out: Path, log: Path, dbcs: list[Path]) -> SinkOptions:
    """The output's options, after checking that the layout fits OUT and OUT may be
    written (tiremu.common.outputs' policy; for a per-message directory: new, or ``--force``)."""
    suffix = out.suffix.lower()
    directory = args.layout == "per-message" and suffix != ".mcap"
    if out == STDIO:
        if args.layout != "long":
            raise UsageError("-o -: standard output takes the long table (CSV)")
        suffix = ".csv"
    elif directory:
        if suffix in OUTPUTS:
            raise UsageError(f"{out}: --layout per-message writes a directory (or use .mcap)")
        if out.exists() and not out.is_dir():
            raise UsageError(f"{out}: exists and is not a directory")
        if out.is_dir() and not args.force:
            raise UsageError(f"{out}: exists already (give --force to replace its files)")
    elif suffix not in OUTPUTS:
        raise UsageError(f"{out}: unknown output format; use one of " + " ".join(OUTPUTS))
    else:
        check_output(out, [log, *dbcs] if log != STDIO else dbcs, force=args.force)
    if args.layout == "wide" and suffix not in (".parquet", ".csv"):
        raise UsageError(f"{out}: --layout wide writes .parquet or .csv")
    if (args.layout == "wide") != (args.raster is not None):
        raise UsageError("--raster goes with --layout wide, and --layout wide needs it")
    try:
        raster = parse_raster(args.raster) if args.raster is not None else None
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    parquet = directory or suffix == ".parquet"
    return SinkOptions(
        compression=args.compression,
        choices=args.choices,
        layout=args.layout,
        raster_ns=raster,
        csv=suffix == ".csv",
        provenance=Provenance(log, dbcs, args.layout, raster) if parquet else None,
    )


def run(args: argparse.Namespace) -> int:
    """Run ``tiremu decode``; LOG ``-``: a candump log on standard input (copied to a
    temporary file, then decoded like any log, its name shown as ``<stdin>``)."""
    if Path(args.log) != STDIO:
        return _run(args, Path(args.log), str(args.log))
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "stdin.log"
        with copy.open("wb") as f:
            shutil.copyfileobj(sys.stdin.buffer, f, 1 << 20)
        return _run(args, copy, "<stdin>")


def _run(args: argparse.Namespace, log: Path, shown: str) -> int:
    out = Path(args.output)
    if log.suffix.lower() not in SUPPORTED:
        raise UsageError(
            f"{log}: unknown log format {log.suffix or '(none)'!r}; supported: "
            + " ".join(SUPPORTED)
        )
    if not log.is_file():
        raise UsageError(f"{log}: no such file")
    dbcs = [Path(p) for p in args.dbc]
    options = _options(args, out, log if shown == str(log) else STDIO, dbcs)
    try:
        decoder = Decoder([load_dbc_files(dbcs)], args.signals)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    except Exception as exc:  # re.error from a bad --signals
        raise UsageError(f"--signals: {' '.join(str(exc).split())}") from None
    stats = ReadStats()
    with Progress(enabled=not args.quiet) as progress:
        result, error = decode_file(
            log, decoder, out, tolerant=args.tolerant, include_tx=args.include_tx,
            stats=stats, options=options, progress=progress,
        )  # fmt: skip
    print(f"tiremu decode: {out}: {result.values} values; {result.summary()}", file=sys.stderr)
    if result.first_t is not None and is_relative(result.first_t):
        print(relative_note("decode", shown, result.first_t), file=sys.stderr)
    if stats.skipped:
        first = (stats.errors[0] if stats.errors else "?").replace(str(log), shown)
        print(
            f"tiremu decode: skipped {stats.skipped} damaged parts of {shown}; first: {first}",
            file=sys.stderr,
        )
    no_match = None
    if result.decoded == 0 and not result.bad_length and not result.wrong_kind:
        expected = [(p.name, p.frame_id, p.extended) for p in decoder.plans.values()]
        line = unmatched.no_dbc_message(shown, expected, result.unknown)
        no_match = unmatched.report("decode", [line], args.strict)
    if error is not None:
        print(f"tiremu decode: error: {str(error).replace(str(log), shown)}", file=sys.stderr)
        return FAILED
    return OK if no_match is None else no_match
