"""``tiremu batch LOG_OR_DIR_OR_GLOB... -o DATASET``: a campaign of logs on Dask into one
partitioned Parquet dataset and its report (docs/campaign.md). Argument parsing and
printing only; the work is in :mod:`replay.batch`."""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from tiremu.common.exit_codes import FAILED, OK, UsageError
from tiremu.common.progress import add_quiet_argument

BAR_WIDTH = 24


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Estimate (and decode) every log of a campaign with Dask, one task per log, into a "
        "hive-partitioned Parquet dataset DATASET/estimates/vehicle=/date=/log=/ and a report "
        "in DATASET/report/. A re-run skips the logs already done with the same input, config "
        "and tiremu version. Needs tiremu[batch]."
    )
    parser.add_argument("inputs", nargs="*", metavar="LOG_OR_DIR_OR_GLOB", help="the logs")
    parser.add_argument("-o", "--output", type=Path, metavar="DATASET", help="the dataset")
    parser.add_argument(
        "--estimate", action="store_true", help="estimate mu per tick and wheel (the default)"
    )
    parser.add_argument(
        "--decode", action="store_true", help="decode to physical signals into DATASET/decoded/"
    )
    parser.add_argument(
        "--manifest", type=Path, help="TOML or CSV: vehicle, log globs, config, calibration, DBC"
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS_OR_FILE",
        help="an existing Dask scheduler (tcp://HOST:8786) or its scheduler file "
        "(default: a local cluster)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="worker processes of the local cluster (default: one per CPU)",
    )
    parser.add_argument(
        "--dashboard",
        default="127.0.0.1:8787",
        metavar="HOST:PORT",
        help="local cluster's dashboard address (default 127.0.0.1:8787; 'none': off)",
    )
    parser.add_argument(
        "--segment-frames",
        type=int,
        default=None,
        help="split a log into segments of this many frames (default 500,000)",
    )
    parser.add_argument(
        "--force", action="store_true", help="redo logs whose output is complete already"
    )
    parser.add_argument(
        "--report-only", type=Path, metavar="DATASET", help="only (re)write DATASET/report/"
    )
    add_quiet_argument(parser)


def run(args: argparse.Namespace) -> int:
    from tiremu.replay.campaign_report import write_report

    if args.report_only is not None:
        if args.inputs or args.output:
            raise UsageError("--report-only DATASET takes no logs and no -o")
        if not (args.report_only / "_markers").is_dir():
            raise UsageError(f"{args.report_only}: not a tiremu batch dataset")
        print(f"tiremu batch: wrote {write_report(args.report_only)}", file=sys.stderr)
        return OK
    if not args.inputs or args.output is None:
        raise UsageError("give the logs and -o DATASET (or --report-only DATASET)")
    if args.workers < 1 or (args.segment_frames is not None and args.segment_frames < 1):
        raise UsageError("--workers and --segment-frames must be at least 1")
    try:
        from tiremu.replay import batch
        from tiremu.replay.manifest import DEFAULT_MANIFEST, load_manifest
    except ImportError as err:
        raise UsageError(f"tiremu batch needs Dask: pip install 'tiremu[batch]' ({err})") from None
    from tiremu.daemon.schema import ConfigError

    root: Path = args.output
    if root.exists() and not root.is_dir():
        raise UsageError(f"{root}: exists and is not a directory")
    kinds = [
        k
        for k, on in (("estimates", args.estimate or not args.decode), ("decoded", args.decode))
        if on
    ]
    segment = args.segment_frames or batch.DEFAULT_SEGMENT_FRAMES
    try:
        manifest = DEFAULT_MANIFEST if args.manifest is None else load_manifest(args.manifest)
        for entry in manifest.entries:
            entry.service_config()  # a bad config is one error line before any work
        jobs, unmatched = batch.plan(
            args.inputs, manifest, root, kinds, segment_frames=segment, force=args.force
        )
    except (ConfigError, ValueError) as err:
        raise UsageError(str(err)) from None
    root.mkdir(parents=True, exist_ok=True)
    for path, reason in unmatched:
        print(f"tiremu batch: {path}: {reason}; not run", file=sys.stderr)
    started = time.perf_counter()
    with _client(args) as client:
        if args.scheduler is None and _dashboard(args) is None:
            link = "off" if args.dashboard == "none" else "off (it needs bokeh: tiremu[batch])"
        else:
            link = client.dashboard_link
        print(f"tiremu batch: dashboard {link}", file=sys.stderr)
        bar = None if args.quiet else _Bar(sys.stderr.isatty())
        progress = batch.run_jobs(client, jobs, None if bar is None else bar.update)
        if bar is not None:
            bar.close()
    write_report(root)
    return _summary(progress, time.perf_counter() - started, root, len(unmatched))


@contextlib.contextmanager
def _client(args: argparse.Namespace) -> Iterator[Any]:
    """The Dask client of ``--scheduler`` (a bad one is a UsageError), else a local one."""
    from tiremu.replay.batch import SchedulerError, dask_client

    try:
        with dask_client(args.scheduler, args.workers, _dashboard(args)) as client:
            yield client
    except SchedulerError as err:
        raise UsageError(f"--scheduler {args.scheduler}: {err}") from None


def _dashboard(args: argparse.Namespace) -> str | None:
    """The local cluster's dashboard address, None when off or bokeh is missing."""
    if args.dashboard == "none" or importlib.util.find_spec("bokeh") is None:
        return None
    return str(args.dashboard)


class _Bar:
    """Logs done, frames/s and ETA: a bar redrawn in place on a terminal, else a line per
    finished log."""

    def __init__(self, tty: bool) -> None:
        self.tty = tty

    def update(self, out: Any, progress: Any) -> None:
        done = len(progress.finished)
        elapsed = time.perf_counter() - progress.started
        rate = progress.frames / elapsed if elapsed > 0 else 0.0
        eta = elapsed / done * (progress.logs - done) if done else float("nan")
        eta_text = "?" if eta != eta else f"{eta:.0f} s"
        if self.tty:
            fill = round(BAR_WIDTH * done / max(progress.logs, 1))
            bar = "#" * fill + "-" * (BAR_WIDTH - fill)
            print(
                f"\r[{bar}] {done}/{progress.logs} logs, {rate:,.0f} frames/s, ETA {eta_text} ",
                end="",
                file=sys.stderr,
            )
        elif out.status != "more":
            print(
                f"tiremu batch: {done}/{progress.logs} {out.status} {out.job.path} "
                f"({rate:,.0f} frames/s, ETA {eta_text})",
                file=sys.stderr,
            )

    def close(self) -> None:
        if self.tty:
            print(file=sys.stderr)


def _summary(progress: Any, seconds: float, root: Path, unmatched: int) -> int:
    counts = {s: 0 for s in ("done", "skipped", "failed")}
    for log in progress.finished:
        counts[log.status] += 1
    print(
        f"tiremu batch: {progress.logs} logs: {counts['done']} done, {counts['skipped']} "
        f"skipped, {counts['failed']} failed in {seconds:.1f} s "
        f"({progress.frames:,} frames); dataset {root}, report {root / 'report' / 'report.md'}",
        file=sys.stderr,
    )
    for log in progress.finished:
        if log.status == "failed":
            print(f"tiremu batch: failed: {log.error}", file=sys.stderr)
    return FAILED if counts["failed"] or unmatched else OK
