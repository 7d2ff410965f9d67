"""``tiremu batch`` as a library: plan a campaign's logs, run one Dask task per log (a
chain of tasks for a log split into segments), commit each finished log to the dataset
(docs/campaign.md).

Planning (:func:`plan`) expands the inputs into :class:`LogJob` objects; the workers run
:func:`run_segment`, which needs nothing but the job, the dataset directory (a shared
file system on a cluster) and the previous segment's outcome; the client
(:func:`run_jobs`) submits the next segment of a log when one finishes, passing the
previous segment's future, so its checkpoint goes from worker to worker, and commits a
log when its last segment is written.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import functools
import glob
import itertools
import logging
import tempfile
import time
import uuid
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np

from tiremu.common.units import NS
from tiremu.daemon.config import ServiceConfig
from tiremu.replay import dataset
from tiremu.replay.estimate_table import (
    Columns,
    EstimateRows,
    arrow_table,
    estimate_columns,
    is_recording,
    log_config,
)
from tiremu.replay.io import SUPPORTED
from tiremu.replay.manifest import Manifest, VehicleEntry
from tiremu.replay.offline import Checkpoint, OfflineResult, finish, replay_segment
from tiremu.replay.timebase import EPOCH_MIN_S, ClockPairs

DEFAULT_SEGMENT_FRAMES: Final = 500_000  # a few minutes of a 4-wheel drive
# The local cluster's workers: no statistical profiler (it samples the task's stack every
# 10 ms for the dashboard's Profile page), no GIL sampler, and the event loop's periodic
# callbacks (loop tick, memory and system monitors) once a second or less instead of up to
# 50 times: each one takes the GIL from the task's thread, which then waits for it
# (docs/campaign.md, "What limits scaling").
LOCAL_CLUSTER_CONFIG: Final = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.system-monitor.disk": False,
}
TRUTH_SUFFIX: Final = ".truth.csv"
Status = Literal["more", "done", "skipped", "failed"]


@dataclass(frozen=True)
class LogJob:
    """One log of the campaign and where its output goes."""

    path: Path
    entry: VehicleEntry
    root: Path  # the dataset
    kind: str  # "estimates" or "decoded" (dataset.KINDS)
    segment_frames: int = DEFAULT_SEGMENT_FRAMES
    force: bool = False
    run: str = "run"  # this run's staging directory (dataset module docstring)

    @property
    def key(self) -> str:
        return dataset.log_key(self.entry.vehicle, self.path.name)


@dataclass
class SegmentOutcome:
    """What one task did; ``checkpoint`` is set while the log has more segments."""

    job: LogJob
    index: int
    status: Status
    error: str | None = None
    checkpoint: Checkpoint | None = None
    frames: int = 0  # frames fed in this segment
    ticks: int = 0
    rows: int = 0
    seconds: float = 0.0  # time the task took
    input_hash: str = ""
    config_hash: str = ""
    wall_origin_s: float = 0.0  # wall time [s since the epoch] = this + log time
    t_first_s: float = 0.0
    t_last_s: float = 0.0
    date: str = ""


def plan(
    inputs: Sequence[str],
    manifest: Manifest,
    root: Path,
    kinds: Sequence[str],
    *,
    segment_frames: int = DEFAULT_SEGMENT_FRAMES,
    force: bool = False,
) -> tuple[list[LogJob], list[tuple[Path, str]]]:
    """The jobs for every log named, found in a directory or matched by a glob, and the
    logs that cannot be run with why (no manifest entry); raises ValueError for an input
    that names nothing or two logs that would share a partition."""
    run = uuid.uuid4().hex[:12]
    jobs: list[LogJob] = []
    unmatched: list[tuple[Path, str]] = []
    seen: dict[tuple[str, str], Path] = {}
    for path in _expand(inputs, root):
        entry = manifest.entry_for(path)
        if entry is None:
            unmatched.append((path, "no manifest entry matches this log"))
            continue
        other = seen.setdefault((entry.vehicle, path.name), path)
        if other != path:
            raise ValueError(
                f"{path} and {other}: same vehicle {entry.vehicle!r} and file name; "
                "rename one or give them different vehicles in the manifest"
            )
        jobs.extend(LogJob(path, entry, root, k, segment_frames, force, run) for k in kinds)
    return jobs, unmatched


def _expand(inputs: Sequence[str], root: Path) -> Iterator[Path]:
    """Logs in input order, each once; directories recursively (supported suffixes, not
    truth CSVs, not the dataset itself)."""
    done: set[Path] = set()
    for item in inputs:
        if glob.has_magic(item):
            found = [Path(p) for p in sorted(glob.glob(item, recursive=True))]
            found = [p for p in found if p.is_file()]
        elif Path(item).is_dir():
            found = [p for p in sorted(Path(item).rglob("*")) if _is_log(p, root)]
        elif Path(item).is_file():
            found = [Path(item)]
        else:
            raise ValueError(f"{item}: no such file or directory")
        if not found:
            raise ValueError(f"{item}: no logs found")
        for p in found:
            if p.resolve() not in done:
                done.add(p.resolve())
                yield p


def _is_log(p: Path, root: Path) -> bool:
    if not p.is_file() or p.suffix.lower() not in SUPPORTED or p.name.endswith(TRUTH_SUFFIX):
        return False
    return root.resolve() not in p.resolve().parents


# --- the workers' side -------------------------------------------------------------


@functools.lru_cache(maxsize=16)
def _entry_config(entry: VehicleEntry) -> ServiceConfig:
    """An entry's config, loaded once per worker process."""
    return entry.service_config()


def run_segment(job: LogJob, index: int, previous: SegmentOutcome | None) -> SegmentOutcome:
    """Run segment ``index`` of a log (0: also decide whether the log is done already) and
    write its part; damage or a bad config is a ``failed`` outcome with the reason."""
    from tiremu.daemon.schema import ConfigError
    from tiremu.replay.io import LogError
    from tiremu.replay.mcap_reader import RecordingError

    start = time.perf_counter()
    try:
        if job.kind == "decoded":
            out = _decode(job)
        elif index == 0 and is_recording(job.path):
            out = _recording(job)
        else:
            out = _log_segment(job, index, previous)
    except (LogError, RecordingError, ConfigError, OSError, ValueError) as err:
        text = str(err) if isinstance(err, LogError | RecordingError) else f"{job.path}: {err}"
        out = SegmentOutcome(job, index, "failed", error=" ".join(text.split()))
    out.seconds = time.perf_counter() - start
    return out


def _first_outcome(job: LogJob, config: ServiceConfig) -> SegmentOutcome:
    """Segment 0's hashes, and ``skipped`` when the marker says the output is done."""
    out = SegmentOutcome(job, 0, "more")
    out.input_hash = dataset.file_sha256(job.path)
    out.config_hash = job.entry.config_hash(config)
    if not job.force and dataset.is_done(
        job.root, job.kind, job.key, out.input_hash, out.config_hash
    ):
        out.status = "skipped"
    else:
        dataset.reset_staging(job.root, job.kind, job.key, job.run)
    return out


def _log_segment(job: LogJob, index: int, previous: SegmentOutcome | None) -> SegmentOutcome:
    from tiremu.replay.io import read_log

    config = _entry_config(job.entry)
    if previous is None:
        out = _first_outcome(job, config)
        if out.status == "skipped":
            return out
        checkpoint = None
    else:
        out = SegmentOutcome(job, index, "more")
        for name in ("input_hash", "config_hash", "wall_origin_s", "t_first_s", "date"):
            setattr(out, name, getattr(previous, name))
        checkpoint = previous.checkpoint
    skip = 0 if checkpoint is None else checkpoint.frames
    frames = ((f.t_s, f.channel, f.msg) for f in read_log(job.path))
    segment = itertools.islice(frames, skip, skip + job.segment_frames)
    result, state = replay_segment(segment, config, checkpoint)
    more = next(frames, None) is not None
    del frames  # the reader closes its file
    if not more:
        finish(result, state)
    if index == 0:
        if state is None:  # no frames
            out.date = _date(job.path.stat().st_mtime)
        else:
            t0 = out.t_first_s = state.core.start_ns / NS
            out.wall_origin_s = 0.0 if t0 >= EPOCH_MIN_S else job.path.stat().st_mtime - t0
            out.date = _date(out.wall_origin_s + t0)
    out.checkpoint = state if more else None
    out.t_last_s = out.t_first_s if state is None else state.gap.last_frame_ns / NS
    _write_estimates(out, estimate_columns(result), result, recording=False)
    out.status = "more" if more else "done"
    return out


def _recording(job: LogJob) -> SegmentOutcome:
    """A tiremu recording in one task, exactly as ``tiremu estimate`` replays it: a part
    of its ticks at a time (replay.offline.iter_recording), no record kept."""
    from tiremu.daemon import mcap_format as fmt
    from tiremu.replay.mcap_reader import read_records
    from tiremu.replay.offline import iter_recording

    with tempfile.TemporaryDirectory() as tmp:
        attached = None if job.entry.config else log_config(None, job.path, Path(tmp))
        config = job.entry.service_config(attached)
        out = _first_outcome(job, config)
    if out.status == "skipped":
        return out
    pairs = ClockPairs()
    starts: list[Any] = []

    def records() -> Iterator[Any]:
        for r in read_records(job.path):
            pairs.add(r)
            if not starts and r.topic == fmt.EVENTS_TOPIC and r.data.get("kind") == fmt.START:
                starts.append(r)
            yield r

    rows = EstimateRows(keep_inputs=False)
    for part in iter_recording(records(), config):
        rows.add(part)
    if starts:
        out.wall_origin_s = (starts[0].log_time - int(starts[0].data["t_mono_ns"])) / NS
    columns = rows.columns(pairs.clock())
    mono = [c["t_mono_ns"] for c in columns.values()]  # a wheel's columns have rows
    if mono:  # int / NS: one rounding, as the rows' times had it
        out.t_first_s = min(int(m.min()) for m in mono) / NS
        out.t_last_s = max(int(m.max()) for m in mono) / NS
    out.date = _date(out.wall_origin_s + out.t_first_s)
    _write_estimates(out, columns, rows.result, recording=True)
    out.status = "done"
    return out


def _write_estimates(
    out: SegmentOutcome, columns: Columns, counts: OfflineResult, *, recording: bool
) -> None:
    """The segment's rows as part ``out.index``: the estimate table plus wall time (no
    part for no rows: a file without columns would break a reader's schema). A
    ``recording``'s ``t_s`` is wall time already; ``counts``: the run's frames and ticks."""
    import pyarrow as pa

    table = arrow_table(columns)
    out.frames, out.ticks, out.rows = counts.frames, counts.ticks, table.num_rows
    if not table.num_rows:
        return
    t = table.column("t_s").to_numpy()
    origin = 0.0 if recording else out.wall_origin_s
    wall_us = np.round((origin + t) * 1e6).astype(np.int64)
    table = table.append_column("wall_time", pa.array(wall_us, pa.timestamp("us", "UTC")))
    job = out.job
    dataset.write_part(dataset.staging_dir(job.root, job.kind, job.key, job.run), out.index, table)


def _decode(job: LogJob) -> SegmentOutcome:
    """The log decoded with the entry's DBC files (``tiremu decode``'s long table)."""
    from tiremu.dbc.load import load_dbc_files
    from tiremu.replay.decode import Decoder
    from tiremu.replay.decode_cli import decode_file
    from tiremu.replay.io import read_log

    config = _entry_config(job.entry)
    out = _first_outcome(job, config)
    if out.status == "skipped":
        return out
    first = next(iter(read_log(job.path)), None)
    t0 = 0.0 if first is None else first.t_s
    out.wall_origin_s = 0.0 if t0 >= EPOCH_MIN_S else job.path.stat().st_mtime - t0
    out.t_first_s = t0
    out.date = _date(out.wall_origin_s + t0)
    decoder = Decoder([load_dbc_files(list(job.entry.decode_dbcs(config)))], None)
    part = dataset.staging_dir(job.root, job.kind, job.key, job.run) / dataset.PART_FORMAT.format(0)
    result, error = decode_file(job.path, decoder, part)
    if error is not None:
        raise error
    out.rows = result.values
    out.status = "done"
    return out


def _date(wall_s: float) -> str:
    return dt.datetime.fromtimestamp(wall_s, dt.UTC).date().isoformat()


# --- the client's side -------------------------------------------------------------


@dataclass
class LogOutcome:
    """A log's end: done (committed), skipped or failed, with its totals."""

    job: LogJob
    status: Status
    error: str | None = None
    frames: int = 0
    rows: int = 0
    segments: int = 0
    seconds: float = 0.0  # task time summed over the segments


@dataclass
class BatchProgress:
    """What the client has seen so far (for a progress bar)."""

    logs: int
    finished: list[LogOutcome] = field(default_factory=list)
    frames: int = 0
    started: float = field(default_factory=time.perf_counter)


def run_jobs(
    client: Any,
    jobs: Iterable[LogJob],
    on_segment: Callable[[SegmentOutcome, BatchProgress], None] | None = None,
) -> BatchProgress:
    """Run every job on the Dask ``client``; commit each log whose last segment is written
    and record the failures. Returns the progress with every log's outcome."""
    from distributed import as_completed

    jobs = list(jobs)
    progress = BatchProgress(len(jobs))
    totals: dict[tuple[Path, str], LogOutcome] = {}
    tasks: dict[str, tuple[LogJob, int]] = {}

    def submit(job: LogJob, index: int, previous: Any) -> Any:
        key = f"tiremu-{job.kind}-{job.key}-{index}-{job.run}"
        tasks[key] = (job, index)
        return client.submit(run_segment, job, index, previous, pure=False, key=key)

    pending = as_completed([submit(j, 0, None) for j in jobs])
    for future in pending:
        if future.status == "error":
            job, index = tasks[future.key]
            exc = future.exception()
            out = SegmentOutcome(job, index, "failed", error=f"{type(exc).__name__}: {exc}")
        else:
            out = future.result()
        job = out.job
        log = totals.setdefault((job.path, job.kind), LogOutcome(job, out.status))
        log.frames += out.frames
        log.rows += out.rows
        log.segments += 1
        log.seconds += out.seconds
        progress.frames += out.frames
        if out.status == "more":
            pending.add(submit(job, out.index + 1, future))
        else:
            log.status, log.error = out.status, out.error
            _finish(out, log)
            progress.finished.append(log)
        future.release()
        if on_segment is not None:
            on_segment(out, progress)
    return progress


def _finish(out: SegmentOutcome, log: LogOutcome) -> None:
    job = out.job
    if out.status == "failed":
        dataset.record_failure(job.root, job.kind, job.key, job.path, out.error or "failed")
    elif out.status == "done":
        dataset.commit(
            job.root,
            job.kind,
            job.key,
            job.run,
            {
                "source": str(job.path.resolve()),
                "vehicle": job.entry.vehicle,
                "log": job.path.name,
                "partition": dataset.partition(
                    job.kind, job.entry.vehicle, out.date, job.path.name
                ),
                "input_sha256": out.input_hash,
                "config_sha256": out.config_hash,
                "frames": log.frames,
                "rows": log.rows,
                "segments": log.segments,
                "wall_start_s": out.wall_origin_s + out.t_first_s,
                "duration_s": out.t_last_s - out.t_first_s,
                "seconds": log.seconds,
            },
        )


class SchedulerError(Exception):
    """A Dask scheduler that cannot be reached."""


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int, dashboard: str | None) -> Iterator[Any]:
    """A Dask client: of ``scheduler`` (an address or a scheduler file; SchedulerError when
    it cannot be reached), else of a new local cluster of ``workers`` processes on the
    loopback interface (``dashboard``: its address, ``None`` for none)."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            if Path(scheduler).is_file():
                client = Client(scheduler_file=scheduler, timeout=30)
            else:
                client = Client(scheduler, timeout=30)
        except (OSError, ValueError, TimeoutError) as err:
            raise SchedulerError(str(err)) from None
        with client:
            yield client
        return
    with warnings.catch_warnings():
        # 8787 taken: the cluster takes a free port, whose address the caller prints
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        with (
            dask.config.set(LOCAL_CLUSTER_CONFIG),
            LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=dashboard,
                silence_logs=logging.ERROR,
            ) as cluster,
            Client(cluster) as client,
        ):
            yield client
