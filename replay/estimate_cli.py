"""``tiremu estimate``: offline estimation over a log through the service's own core."""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tiremu.common.exit_codes import FAILED, OK, UsageError
from tiremu.common.outputs import add_force_argument, check_output
from tiremu.daemon.config import ServiceConfig
from tiremu.daemon.schema import ConfigError
from tiremu.replay import truth as truth_io
from tiremu.replay import unmatched
from tiremu.replay.accuracy import band_errors
from tiremu.replay.estimate_table import (
    COLUMNS,
    add_log_arguments,
    arrow_table,
    estimate_columns,
    is_recording,
    log_config,
)
from tiremu.replay.io.frames import FrameArray
from tiremu.replay.offline import OfflineResult, replay_recording
from tiremu.replay.progress import Progress, add_quiet_argument
from tiremu.replay.timebase import WallClock, is_relative, relative_note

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
        result, config, clock, error = _run_core(
            log, args.config, Path(tmp), args.tolerant, truth, seen, progress, notes
        )
        columns = estimate_columns(result, clock)
        progress.phase("writing")
        _write(args.output, columns)
    for note in notes:
        print(note, file=sys.stderr)
    if args.truth is not None:
        try:
            truth = truth_io.read_csv(args.truth)
        except (OSError, ValueError) as err:
            raise UsageError(str(err)) from None
    elif not truth and truth_io.sibling_csv(log).is_file():
        truth = truth_io.read_csv(truth_io.sibling_csv(log))
    _report(result, columns, truth)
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


def _run_core(
    log: Path,
    config_path: Path | None,
    tmp: Path,
    tolerant: bool,
    truth: truth_io.Truth,
    seen: Counter[tuple[str, int, bool]],
    progress: Progress,
    notes: list[str],
) -> tuple[OfflineResult, ServiceConfig, WallClock | None, str | None]:
    """Run the core; a damaged log gives the result up to the damage and the error line.
    A recording also gives its wall clock (any other log's times are wall time already).
    ``seen`` gets a log's frames by (bus, ID, extended), as the core takes them; ``notes``
    the lines to print after the progress display."""
    config = _config(config_path, log, tmp)
    if is_recording(log):
        from tiremu.replay.mcap_reader import RecordingError, read_records

        records = []
        error = None
        progress.phase("reading", unit="records")
        try:
            for rec in progress.count(read_records(log, tolerant=tolerant)):
                records.append(rec)
        except RecordingError as err:
            error = str(err)
        truth.update(_truth_from_records(records))
        progress.phase("estimating", total=len(records), unit="records")
        result = replay_recording(progress.count(records, len(records)), config)
        return result, config, WallClock.from_records(records), error
    from tiremu.replay.io import LogError, iter_log_arrays
    from tiremu.replay.offline import finish, replay_arrays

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

    result, state = replay_arrays(parts(), config, None)
    finish(result, state)
    if log.suffix == ".mcap":
        truth.update(_truth_from_mcap(log))
    if first and is_relative(first[0]):
        notes.append(relative_note("estimate", log, first[0]))
    return result, config, None, failed[0] if failed else None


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


def _truth_from_records(records: list[Any]) -> truth_io.Truth:
    rows: dict[str, dict[str, list[float]]] = {}
    for rec in records:
        if rec.topic.startswith(truth_io.TRUTH_PREFIX):
            d = rec.data
            cols = rows.setdefault(d["wheel"], {c: [] for c in truth_io.COLUMNS if c != "wheel"})
            cols["t_s"].append(rec.log_time / 1e9)
            for c in truth_io.COLUMNS[2:]:
                cols[c].append(float(d[c]))
    return {w: {c: np.asarray(v) for c, v in cols.items()} for w, cols in rows.items()}


def _truth_from_mcap(log: Path) -> truth_io.Truth:
    from tiremu.replay.mcap_reader import RecordingError, read_records

    try:
        return _truth_from_records(list(read_records(log, tolerant=True)))
    except RecordingError:
        return {}


def _write(path: Path, columns: dict[str, dict[str, np.ndarray]]) -> None:
    part = path.with_name(path.name + ".part")
    try:
        if path.suffix == ".csv":
            with part.open("w", newline="") as f:
                w = csv.writer(f, lineterminator="\n")
                w.writerow(COLUMNS)
                for cols in columns.values():
                    lists = [cols[c].tolist() for c in COLUMNS]
                    for row in zip(*lists, strict=True):
                        w.writerow(["" if v != v else v for v in row])  # NaN: empty
        elif path.suffix == ".parquet":
            import pyarrow.parquet as pq

            pq.write_table(arrow_table(columns), part)
        else:
            _write_mcap(part, columns)
        part.replace(path)
    except OSError as err:
        part.unlink(missing_ok=True)
        raise UsageError(f"{path}: {err.strerror or err}") from None


def _write_mcap(path: Path, columns: dict[str, dict[str, np.ndarray]]) -> None:
    from tiremu.daemon import mcap_format as fmt
    from tiremu.daemon.mcap_writer import McapWriter

    with path.open("wb") as f:
        writer = McapWriter(f, header=fmt.header_metadata())
        seq = 0
        for wheel, cols in columns.items():
            topic = fmt.estimate_topic(wheel)
            writer.channel(topic)  # also for a wheel without rows
            for i in range(cols["t_s"].size):
                seq += 1
                t = round(float(cols["t_s"][i]) * 1e9)
                codes = dict(c.split("=") for c in str(cols["codes"][i]).split(";") if c)
                fields = {
                    c: codes.get(c, _plain(cols[c][i]))
                    for c in COLUMNS
                    if c not in ("t_s", "t_mono_ns", "wheel", "gate", "codes")
                }
                writer.message(
                    topic,
                    log_time=t,
                    sequence=seq,
                    data=fmt.estimate_json(wheel, int(cols["t_mono_ns"][i]), fields),
                )
        writer.finish()


def _plain(v: Any) -> Any:
    """A numpy scalar as a Python value (NaN stays: estimate_json writes it as null)."""
    return v.item() if isinstance(v, np.generic) else v


def _report(
    result: OfflineResult, columns: dict[str, dict[str, np.ndarray]], truth: truth_io.Truth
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
    if result.reproduced is not None:
        same = "identical to" if result.reproduced else "DIFFERENT from"
        print(
            f"output frames: {len(result.sent)}, {same} the {len(result.recorded_tx)} the "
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
