"""``tiremu estimate``: offline estimation over a log through the service's own core."""

from __future__ import annotations

import argparse
import csv
import gc
import sys
import tempfile
from collections import Counter
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from tiremu.common.exit_codes import FAILED, OK, CommandError, UsageError
from tiremu.common.outputs import add_force_argument, check_output
from tiremu.common.progress import Progress, add_quiet_argument
from tiremu.daemon.config import ServiceConfig
from tiremu.daemon.schema import ConfigError
from tiremu.replay import truth as truth_io
from tiremu.replay import unmatched
from tiremu.replay.accuracy import band_errors
from tiremu.replay.estimate_table import (
    COLUMNS,
    INPUT_COLUMNS,
    Columns,
    EstimateRows,
    SentFrames,
    add_log_arguments,
    column_names,
    is_recording,
    log_config,
    write_parquet,
)
from tiremu.replay.io.frames import FrameArray
from tiremu.replay.timebase import ClockPairs, is_relative, relative_note

if TYPE_CHECKING:  # the engine (scipy.signal) is imported by a run, not by --help
    from tiremu.replay.offline import OfflineResult

FRESH = ("VALID", "FULL_SLIDING")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Run the service's deterministic core over a log. A tiremu recording (MCAP) is "
        "replayed exactly: the output equals what the service sent, byte for byte, when the "
        "recording dropped nothing. Any other log (.log .asc .blf .trc .csv .mf4 .mcap) uses "
        "its timestamps as the time base."
    )
    add_log_arguments(parser)
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        help="estimates per tick and wheel: .csv, .parquet or .mcap",
    )
    add_force_argument(parser)
    parser.add_argument(
        "--inputs",
        action="store_true",
        help="also the filtered inputs of each tick, internal axes after the axis map: "
        + ", ".join(INPUT_COLUMNS.values())
        + " (empty or null where an input had none or was not healthy at the tick: timed out or "
        "invalid; MCAP: an inputs object)",
    )
    parser.add_argument("--plot", type=Path, metavar="PNG", help="figure against time and slip")
    parser.add_argument(
        "--truth", type=Path, help="ground-truth CSV (default: LOG's .truth.csv or /truth topics)"
    )
    parser.add_argument(
        "--compare-model",
        metavar="PRESET",
        help="also plot Fy/Fz and Mz against slip angle with the TreadSim sweep of PRESET "
        "(faithful, paper) for the log's pressure and wear (the paper's Fig 6), as "
        "NAME.model-WHEEL.png next to --plot (or the output)",
    )
    parser.add_argument(
        "--tolerant", action="store_true", help="skip damaged records, report counts, exit 0"
    )
    unmatched.add_strict_argument(parser, "a required input of the config")
    add_quiet_argument(parser)


def run(args: argparse.Namespace) -> int:
    log: Path = args.log
    if not log.is_file():
        raise UsageError(f"{log}: no such file")
    if args.output.suffix not in (".csv", ".parquet", ".mcap"):
        raise UsageError(f"{args.output}: unknown output format (use .csv, .parquet or .mcap)")
    truth_files = [args.truth] if args.truth is not None else [truth_io.sibling_csv(log)]
    inputs = [p for p in (log, args.config, *truth_files) if p is not None]
    for output in (args.output, args.plot):
        if output is not None:
            check_output(output, inputs, force=args.force)
    truth: truth_io.Truth = {}
    seen: Counter[tuple[str, int, bool]] = Counter()  # frames by (bus, ID, extended)
    notes: list[str] = []
    with tempfile.TemporaryDirectory() as tmp, Progress(enabled=not args.quiet) as progress:
        rows, columns, config, error = _run_core(
            log, args.config, Path(tmp), args.tolerant, truth, seen, progress, notes,
            keep_inputs=args.compare_model is not None, input_columns=args.inputs,
        )  # fmt: skip
        progress.phase("writing")
        _write(args.output, columns, column_names(args.inputs))
    for note in notes:
        print(note, file=sys.stderr)
    if args.truth is not None:
        try:
            truth = truth_io.read_csv(args.truth)
        except (OSError, ValueError) as err:
            raise UsageError(str(err)) from None
    elif not truth and truth_io.sibling_csv(log).is_file():
        truth = truth_io.read_csv(truth_io.sibling_csv(log))
    result = rows.result
    _report(result, columns, truth, rows.sent)
    if args.plot is not None or args.compare_model is not None:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise UsageError(
                "--plot and --compare-model need matplotlib: pip install 'tiremu[plot]'"
            ) from None
    if args.plot is not None:
        _plot(args.plot, columns, truth, log.name, config.gates.alpha_min_deg)
    if args.compare_model is not None:
        _compare(args, result, config)
    no_match = None if is_recording(log) else _no_match(log, config, seen, args.strict)
    if error is not None:
        print(f"tiremu estimate: error: {error}", file=sys.stderr)
        return FAILED
    return OK if no_match is None else no_match


@contextmanager
def _rare_collections() -> Iterator[None]:
    """The cyclic garbage collector's young generation collected a hundred times less
    often while the core runs over a log's segments, and the caller collects everything
    after each segment; the thresholds are restored after. The per-tick objects die by
    reference counting, and with the default threshold (700) the collector's passes were
    a fifth of the CPU: 2.9 of 14.0 s on 1M frames, 2,827 passes; so 0.6 of 9.1 s, 15
    passes, peak memory 457 MB against 436 (without the collection after each segment
    the cyclic garbage stays: 535 MB, and 2.1 GB on one hour)."""
    before = gc.get_threshold()
    gc.set_threshold(100_000, *before[1:])
    try:
        yield
    finally:
        gc.set_threshold(*before)


def _no_match(
    log: Path, config: ServiceConfig, seen: Counter[tuple[str, int, bool]], strict: bool
) -> int | None:
    """Warn when required inputs never arrived (``unmatched.report``'s status)."""
    missing = unmatched.missing_inputs(config, seen)
    if not missing:
        return None
    ids: Counter[tuple[int, bool]] = Counter()
    for (_, ident, extended), n in seen.items():
        ids[ident, extended] += n
    line = (
        f"{log}: no frame of the config's required input(s) {', '.join(missing)}; "
        f"the log's most frequent IDs: {unmatched.most_frequent(ids)}"
    )
    return unmatched.report("estimate", [line], strict)


def _config(path: Path | None, log: Path, tmp: Path) -> ServiceConfig:
    try:
        return log_config(path, log, tmp)
    except ConfigError as err:
        raise UsageError(str(err)) from None


SEGMENT_FRAMES: Final = 1 << 18
"""Frames of a log run through the core at a time: each segment's rows become compact
columns before the next one runs, so memory grows only by those columns."""


def _run_core(
    log: Path,
    config_path: Path | None,
    tmp: Path,
    tolerant: bool,
    truth: truth_io.Truth,
    seen: Counter[tuple[str, int, bool]],
    progress: Progress,
    notes: list[str],
    *,
    keep_inputs: bool = False,
    input_columns: bool = False,
) -> tuple[EstimateRows, Columns, ServiceConfig, str | None]:
    """Run the core; a damaged log gives the result up to the damage and the error line.

    Returns the run's counts (its rows, and its inputs unless ``keep_inputs``, left out:
    they are the columns), the estimate columns (:func:`estimate_table.estimate_columns`;
    a recording's ticks on its wall clock, any other log's times are wall time already),
    the config and the error. ``input_columns``: the columns hold the filtered inputs.
    ``seen`` gets a log's frames by (bus, ID, extended), as the core takes them; ``notes``
    the lines to print after the progress display. A log runs in segments
    (:data:`SEGMENT_FRAMES`): memory grows with the compact columns only. A recording is
    read record by record, none kept, a part of its ticks at a time (its rows become
    compact columns as they come)."""
    config = _config(config_path, log, tmp)
    if is_recording(log):
        out_rows = EstimateRows(keep_inputs, input_columns)
        columns, error = _run_recording(log, config, tolerant, truth, progress, out_rows)
        return out_rows, columns, config, error
    from tiremu.replay.io import LogError, iter_log_arrays
    from tiremu.replay.offline import OfflineResult, finish, replay_arrays

    failed: list[str] = []
    first: list[float] = []
    progress.phase("estimating", unit="frames")

    def parts() -> Iterator[FrameArray]:
        """The log's frames in batches (streamed: memory bounded), counted as they pass;
        damage ends them (the frames before it are estimated)."""
        done = 0
        try:
            for part in iter_log_arrays(log, tolerant=tolerant):
                if not first and len(part):
                    first.append(float(part.t[0]))
                seen.update(_frames_by_bus(config, part))
                done += len(part)
                progress.update(done)
                yield part
        except LogError as err:
            failed.append(str(err))

    rows = EstimateRows(keep_inputs, input_columns)
    state = None
    with _rare_collections():
        for segment in _segments(parts(), SEGMENT_FRAMES):  # each from the last one's state
            result, state = replay_arrays(segment, config, state, inputs=rows.wants_inputs)
            rows.add(result)
            del result  # its rows are columns now
            gc.collect()  # the segment's cyclic garbage, all generations
    result = OfflineResult()
    finish(result, state, inputs=rows.wants_inputs)
    rows.add(result)
    if log.suffix == ".mcap":
        found, problem = _truth_from_mcap(log)
        truth.update(found)
        if problem is not None:
            failed.append(problem)
    if first and is_relative(first[0]):
        notes.append(relative_note("estimate", log, first[0]))
    return rows, rows.columns(), config, failed[0] if failed else None


def _run_recording(
    log: Path,
    config: ServiceConfig,
    tolerant: bool,
    truth: truth_io.Truth,
    progress: Progress,
    out: EstimateRows,
) -> tuple[Columns, str | None]:
    """A tiremu recording replayed in one pass over its records into ``out``, a part of
    its ticks at a time (replay.offline.iter_recording; no record kept, only the clock's
    pairs), so memory is bounded as for any other log; damage ends the records."""
    from tiremu.replay.mcap_reader import RecordingError, read_records

    failed: list[str] = []
    pairs = ClockPairs()
    rows = truth_io.TruthRows()

    def records() -> Iterator[Any]:
        try:
            for rec in read_records(log, tolerant=tolerant):
                rows.add(rec.topic, rec.log_time, rec.data)
                pairs.add(rec)
                yield rec
        except RecordingError as err:
            failed.append(str(err))

    progress.phase("estimating", unit="records")
    from tiremu.replay.offline import iter_recording

    for part in iter_recording(progress.count(records()), config, inputs=out.wants_inputs):
        out.add(part)  # its times on the recording's wall clock once it is read (columns)
        out.compare_sent(part)
        del part
    truth.update(rows.truth())
    return out.columns(pairs.clock()), failed[0] if failed else None


def _segments(parts: Iterable[FrameArray], frames: int) -> Iterator[list[FrameArray]]:
    """Consecutive batches grouped into segments of at least ``frames`` frames (but the
    last)."""
    segment: list[FrameArray] = []
    n = 0
    for part in parts:
        segment.append(part)
        n += len(part)
        if n >= frames:
            yield segment
            segment, n = [], 0
    if segment:
        yield segment


def _frames_by_bus(config: ServiceConfig, part: FrameArray) -> Counter[tuple[str, int, bool]]:
    """A batch's frames by (bus, ID, extended), as the core takes them."""
    key = part.channel.astype(np.int64) << 33 | part.extended.astype(np.int64) << 32 | part.id
    codes, counts = np.unique(key, return_counts=True)
    channels = part.channels or ("",)
    frames = (
        (channels[c >> 33] or None, c & 0xFFFFFFFF, bool(c >> 32 & 1)) for c in codes.tolist()
    )
    total: Counter[tuple[str, int, bool]] = Counter()
    for frame, n in zip(frames, counts.tolist(), strict=True):
        for where in unmatched.frames_by_bus(config, [frame]):  # the channel rule's one home
            total[where] += n
    return total


def _truth_from_mcap(log: Path) -> tuple[truth_io.Truth, str | None]:
    """The ``/truth/<wheel>`` records of an MCAP log, in a second pass that parses only them;
    and one error line for the first malformed one (the records before it are kept)."""
    from tiremu.replay.io import LogError
    from tiremu.replay.mcap_reader import RecordingError, read_records

    rows = truth_io.TruthRows()
    try:
        for rec in read_records(log, tolerant=True, topic_prefix=truth_io.TRUTH_PREFIX):
            try:
                rows.add(rec.topic, rec.log_time, rec.data)
            except (KeyError, TypeError, ValueError) as err:
                what = f"a malformed truth record on {rec.topic} ({type(err).__name__}: {err})"
                return rows.truth(), str(LogError(log, what, f"log time {rec.log_time} ns"))
    except RecordingError:
        pass
    return rows.truth(), None


_CSV_ROWS: Final = 1 << 16  # rows converted to Python values at a time


def _write(path: Path, columns: Columns, names: tuple[str, ...]) -> None:
    """Write the ``names`` columns to ``path`` through ``PATH.part``, renamed when
    complete; a failed write (a full disk) removes the ``.part`` file and is one line,
    exit status FAILED."""
    part = path.with_name(path.name + ".part")
    try:
        if path.suffix == ".csv":
            with part.open("w", newline="") as f:
                w = csv.writer(f, lineterminator="\n")
                w.writerow(names)
                for cols in columns.values():
                    for k in range(0, cols["t_s"].size, _CSV_ROWS):  # bounded lists
                        lists = [cols[c][k : k + _CSV_ROWS].tolist() for c in names]
                        for row in zip(*lists, strict=True):
                            w.writerow(["" if v != v else v for v in row])  # NaN: empty
        elif path.suffix == ".parquet":
            write_parquet(columns, part)
        else:
            _write_mcap(part, columns)
        part.replace(path)
    except OSError as err:
        part.unlink(missing_ok=True)
        raise CommandError(f"{path}: {err.strerror or err}") from None


def _write_mcap(path: Path, columns: Columns) -> None:
    """The ``tiremu.Estimate`` records of the columns, a topic per wheel; the gate and, if
    the columns have them, the filtered inputs (an ``inputs`` object) included."""
    from tiremu.daemon import mcap_format as fmt
    from tiremu.daemon.mcap_writer import McapWriter

    with path.open("wb") as f:
        writer = McapWriter(f, header=fmt.header_metadata())
        seq = 0
        for wheel, cols in columns.items():
            topic = fmt.estimate_topic(wheel)
            writer.channel(topic)  # also for a wheel without rows
            inputs = [c for c in INPUT_COLUMNS.values() if c in cols]
            for i in range(cols["t_s"].size):
                seq += 1
                t = round(float(cols["t_s"][i]) * 1e9)
                codes = dict(c.split("=") for c in str(cols["codes"][i]).split(";") if c)
                fields = {c: codes.get(c, _plain(cols[c][i])) for c in _RECORD_FIELDS}
                if inputs:
                    values = {c: float(cols[c][i]) for c in inputs}
                    fields["inputs"] = {c: v if v == v else None for c, v in values.items()}
                writer.message(
                    topic,
                    log_time=t,
                    sequence=seq,
                    data=fmt.estimate_json(wheel, int(cols["t_mono_ns"][i]), fields),
                )
        writer.finish()


# the columns that are fields of the tiremu.Estimate record (daemon/mcap_format.py)
_RECORD_FIELDS: Final = tuple(c for c in COLUMNS if c not in ("t_s", "t_mono_ns", "wheel", "codes"))


def _plain(v: Any) -> Any:
    """A numpy scalar as a Python value (NaN stays: estimate_json writes it as null)."""
    return v.item() if isinstance(v, np.generic) else v


def _report(
    result: OfflineResult,
    columns: dict[str, dict[str, np.ndarray]],
    truth: truth_io.Truth,
    sent: SentFrames,
) -> None:
    err = sys.stderr
    print(f"tiremu estimate: {result.frames} frames, {result.ticks} ticks", file=err)
    if result.unknown_bus_frames:
        print(
            f"tiremu estimate: {result.unknown_bus_frames} frames on buses the config does not "
            "have: passed over",
            file=err,
        )
    if result.skipped_ticks:
        print(
            f"tiremu estimate: {result.skipped_ticks} ticks of repeated output in "
            f"{result.gaps} gaps not run and not written (docs/fuzzing.md, Gaps)",
            file=err,
        )
    if sent.recorded:
        same = "identical to" if sent.same else "DIFFERENT from"
        print(
            f"output frames: {sent.built}, {same} the {sent.recorded} the "
            f"service sent (recording gaps: {result.dropped_records} records)",
            file=err,
        )
    for wheel, cols in columns.items():
        q = cols["quality"]
        counts = {name: int((q == name).sum()) for name in np.unique(q)}
        print(f"{wheel}: " + ", ".join(f"{n} {k}" for k, n in sorted(counts.items())), file=err)
        t = truth_io.at(truth, wheel, cols["t_s"])
        if t is None:
            continue
        for band in band_errors(t["slip_angle_deg"], cols["mu"], t["mu"], np.isin(q, FRESH)):
            print(f"  {band.line()}", file=err)


def _plot(
    path: Path,
    columns: dict[str, dict[str, np.ndarray]],
    truth: truth_io.Truth,
    title: str,
    alpha_min_deg: float,
) -> None:
    from tiremu.replay.estimate_plot import plot_estimates

    wheels = {}
    for wheel, cols in columns.items():
        t_s = cols["t_s"]
        wall = t_s.size and not is_relative(float(t_s[0]))  # wall-clock time: UTC dates
        d = {
            "t_s": (t_s * 1e6).astype("datetime64[us]") if wall else t_s,
            "mu": cols["mu"].astype(float),
            "quality": cols["quality"],
            "slip_deg": cols["slip_angle"].astype(float),
        }
        t = truth_io.at(truth, wheel, cols["t_s"])
        if t is not None:
            d["mu_true"] = t["mu"]
            d["slip_true_deg"] = t["slip_angle_deg"]
        wheels[wheel] = d
    plot_estimates(path, wheels, f"tiremu estimate: {title}", alpha_min_deg)


def _compare(args: argparse.Namespace, result: OfflineResult, config: ServiceConfig) -> None:
    from tiremu.replay.model_compare import measured_curves, plot_comparison
    from tiremu.sim.errors import ParameterError

    base = args.plot or args.output
    for wheel in config.wheels:
        measured = measured_curves(result.inputs, wheel.position, wheel.nominal_pressure_bar)
        if measured.alpha_deg.size == 0:
            print(
                f"tiremu estimate: {wheel.position}: no complete inputs to compare", file=sys.stderr
            )
            continue
        png = base.with_name(f"{base.stem}.model-{wheel.position}.png")
        fz = float(
            np.median(
                np.asarray(
                    [
                        v[wheel.position]["fz"]
                        for _, v in result.inputs
                        if v[wheel.position]["fz"] is not None
                    ]
                )
            )
        )
        try:
            plot_comparison(
                png, measured, args.compare_model, wheel.contact.wear, wheel.position, fz
            )
        except ParameterError as err:
            raise UsageError(f"--compare-model {args.compare_model}: {err}") from None
        print(f"tiremu estimate: wrote {png}", file=sys.stderr)
