"""``tiremu batch`` scaling: the same logs with 1 and with 2 Dask worker processes on this
machine, against the offline engine in a plain loop in one process.

The logs: ``tiremu feed`` drives of two scenarios, each copied to make ``--logs`` logs
(default 8, 20 s each). The loop: for each log, read, ``replay_log`` and the Parquet part
the workers write (what one task does, without Dask). Each cluster's start-up (until its
workers are up, with tiremu imported and the config loaded) is timed on its own and left
out of the batch time; the batch time is ``replay.batch.run_jobs`` from submission to the
last commit.

Speed-up = batch time with 1 worker / with 2; overhead = batch time with 1 worker / loop
time - 1. Run: ``.venv/bin/python bench/batch.py`` (writes the "batch" section of
BENCHMARKS.md); ``--quick``: 2 short logs, prints only.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.report import machine_line, update_section
from tiremu.daemon.config import DEFAULT_CONFIG, load_config
from tiremu.replay import batch
from tiremu.replay.estimate_table import arrow_table, estimate_columns
from tiremu.replay.io import read_log
from tiremu.replay.manifest import DEFAULT_MANIFEST
from tiremu.replay.offline import replay_log

SCENARIOS = ("skid_pad", "sine_steer")


def make_logs(d: Path, count: int, seconds: float) -> list[Path]:
    """``count`` logs, copies of one feed drive per scenario."""
    made = []
    for s in SCENARIOS:
        made.append(d / f"{s}.log")
        cmd = [sys.executable, "-m", "tiremu", "feed", "--scenario", s, "--duration"]
        subprocess.run([*cmd, str(seconds), "-o", str(made[-1])], check=True, capture_output=True)
    logs = []
    for i in range(count):
        logs.append(d / "logs" / f"run{i:02d}.log")
        logs[-1].parent.mkdir(exist_ok=True)
        shutil.copyfile(made[i % len(made)], logs[-1])
    return logs


def loop(logs: list[Path], out: Path) -> tuple[float, int, float]:
    """The offline engine over every log in one process: seconds, frames, CPU share."""
    import pyarrow.parquet as pq

    config = load_config(DEFAULT_CONFIG)
    out.mkdir()
    start, cpu = time.perf_counter(), time.process_time()
    frames = 0
    for log in logs:
        result = replay_log([(f.t_s, f.channel, f.msg) for f in read_log(log)], config)
        pq.write_table(arrow_table(estimate_columns(result)), out / f"{log.name}.parquet")
        frames += result.frames
    seconds = time.perf_counter() - start
    return seconds, frames, (time.process_time() - cpu) / seconds


def on_cluster(logs: list[Path], root: Path, workers: int) -> dict[str, Any]:
    """Start-up and batch time with ``workers`` worker processes."""
    start = time.perf_counter()
    with batch.dask_client(None, workers, None) as client:
        client.wait_for_workers(workers)
        client.run(batch._entry_config, DEFAULT_MANIFEST.entries[0])  # imports, config
        startup = time.perf_counter() - start
        jobs, _ = batch.plan([str(p) for p in logs], DEFAULT_MANIFEST, root, ["estimates"])
        cpu = client.run(time.process_time)
        start = time.perf_counter()
        progress = batch.run_jobs(client, jobs)
        seconds = time.perf_counter() - start
        cpu_s = sum(t - cpu[w] for w, t in client.run(time.process_time).items())
    assert all(log.status == "done" for log in progress.finished), progress.finished
    tasks = [log.seconds for log in progress.finished]
    share = cpu_s / seconds / workers
    return {"startup": startup, "seconds": seconds, "frames": progress.frames, "tasks": tasks,
            "cpu": share}  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--logs", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=20.0, help="drive length of a log")
    args = parser.parse_args()
    count, seconds = (2, 2.0) if args.quick else (args.logs, args.seconds)
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        logs = make_logs(d, count, seconds)
        loop_s, frames, loop_cpu = loop(logs, d / "loop")
        one = on_cluster(logs, d / "ds1", 1)
        two = on_cluster(logs, d / "ds2", 2)
    assert one["frames"] == two["frames"] == frames
    speedup = one["seconds"] / two["seconds"]
    overhead = one["seconds"] / loop_s - 1.0
    per_task = (one["seconds"] - loop_s) / count
    lines = [
        "## Batch on Dask (`tiremu batch`, 1 and 2 worker processes)",
        "",
        f"Command: `.venv/bin/python bench/batch.py{' --quick' if args.quick else ''}`; "
        f"machine: {machine_line()}; {os.cpu_count()} cores, load average before the run "
        f"{load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f} (other jobs share the cores). "
        f"{count} candump logs of {seconds:.0f} s (one instrumented wheel, "
        f"{frames // count:,} frames each, {frames:,} in all), one task per log "
        "(no log is split). One run each, in this order: loop, 1 worker, 2 workers.",
        "",
        "| run | cluster start-up [s] | batch time [s] | frames/s "
        "| CPU per process [% of a core] |",
        "|---|---|---|---|---|",
        f"| offline engine in a loop, one process | - | {loop_s:.1f} | {frames / loop_s:,.0f} "
        f"| {loop_cpu:.0%} |",
    ]
    for name, r in (("1 worker process", one), ("2 worker processes", two)):
        lines.append(
            f"| `run_jobs`, {name} | {r['startup']:.1f} | {r['seconds']:.1f} "
            f"| {r['frames'] / r['seconds']:,.0f} | {r['cpu']:.0%} |"
        )
    lines += [
        "",
        f"- Speed-up 2 vs 1 worker: {speedup:.2f}x (goal >= 1.7x). The CPU column is the CPU "
        "time each process got over the wall time: what the other jobs on the machine left "
        "it. A speed-up needs two processes each getting most of a core.",
        f"- Overhead of 1 worker against the loop: {overhead:+.1%} (goal <= 10 %); that is "
        f"{per_task:+.2f} s per task (hashing the input, shipping the outcome, commit).",
        f"- Task time per log (1 worker): {min(one['tasks']):.1f}-{max(one['tasks']):.1f} s.",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        update_section("batch", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
