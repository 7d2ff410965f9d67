"""``tiremu batch`` scaling: the same logs with 1 and with 2 Dask worker processes on this
machine, against the offline engine in a plain loop in one process.

The logs: ``tiremu feed`` drives of two scenarios, each copied to make ``--logs`` logs
(default 8, 20 s each). The loop: the same jobs, each run by ``replay.batch.run_segment``
and committed as ``run_jobs`` commits it, in this process: exactly a task's work (hash,
read, engine, Parquet part, rename, marker), without Dask. Each cluster's start-up (until
its workers are up, with tiremu imported and the config loaded) is timed on its own and
left out of the batch time; the batch time is ``replay.batch.run_jobs`` from submission
to the last commit. ``--rounds`` rounds of loop, 1 worker, 2 workers, side by side; the
figures are the medians over the rounds.

Speed-up = batch time with 1 worker / with 2; overhead = batch time with 1 worker / loop
time - 1. Run: ``nice -n 10 .venv/bin/python bench/batch.py`` (writes the "batch" section
of BENCHMARKS.md); ``--quick``: 2 short logs, one round, prints only.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.report import machine_line, update_section
from tiremu.replay import batch
from tiremu.replay.manifest import DEFAULT_MANIFEST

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


def loop(logs: list[Path], root: Path) -> tuple[float, int, float]:
    """Every log's task run and committed in this process: seconds, frames, CPU share."""
    batch._entry_config(DEFAULT_MANIFEST.entries[0])  # as the workers have it, loaded
    jobs, _ = batch.plan([str(p) for p in logs], DEFAULT_MANIFEST, root, ["estimates"])
    start, cpu = time.perf_counter(), time.process_time()
    frames = 0
    for job in jobs:
        out = batch.run_segment(job, 0, None)
        assert out.status == "done", out.error
        log = batch.LogOutcome(job, out.status, frames=out.frames, rows=out.rows, segments=1)
        batch._finish(out, log)
        frames += out.frames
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
    parser.add_argument("--rounds", type=int, default=3, help="rounds of loop, 1, 2 workers")
    args = parser.parse_args()
    count, seconds = (2, 2.0) if args.quick else (args.logs, args.seconds)
    rounds = 1 if args.quick else args.rounds
    load = os.getloadavg()
    loops: list[tuple[float, int, float]] = []
    ones: list[dict[str, Any]] = []
    twos: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        logs = make_logs(d, count, seconds)
        for k in range(rounds):
            loops.append(loop(logs, d / f"loop{k}"))
            ones.append(on_cluster(logs, d / f"one{k}", 1))
            twos.append(on_cluster(logs, d / f"two{k}", 2))
    load_after = os.getloadavg()
    frames = loops[0][1]
    assert all(
        x[1] == o["frames"] == t["frames"] == frames
        for x, o, t in zip(loops, ones, twos, strict=True)
    )
    loop_s = statistics.median(x[0] for x in loops)
    loop_cpu = statistics.median(x[2] for x in loops)
    one, two = ({k: statistics.median(r[k] for r in rs) for k in ("startup", "seconds", "cpu")}
                for rs in (ones, twos))  # fmt: skip
    tasks = [t for r in ones for t in r["tasks"]]
    speedups = [o["seconds"] / t["seconds"] for o, t in zip(ones, twos, strict=True)]
    overheads = [o["seconds"] / x[0] - 1.0 for x, o in zip(loops, ones, strict=True)]
    speedup, overhead = statistics.median(speedups), statistics.median(overheads)
    per_task = statistics.median(
        (o["seconds"] - x[0]) / count for x, o in zip(loops, ones, strict=True)
    )
    lines = [
        "## Batch on Dask (`tiremu batch`, 1 and 2 worker processes)",
        "",
        f"Command: `nice -n 10 .venv/bin/python bench/batch.py{' --quick' if args.quick else ''}`; "
        f"machine: {machine_line()}; {os.cpu_count()} cores, load average (1, 5, 15 min) "
        f"{load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f} before the run and "
        f"{load_after[0]:.2f}, {load_after[1]:.2f}, {load_after[2]:.2f} after it (other jobs "
        f"share the cores). {count} candump logs ({', '.join(SCENARIOS)}, "
        f"{frames:,} frames in all), one task per log (no log is split). {rounds} rounds of: "
        "loop, 1 worker, 2 workers; every figure is the median over the rounds.",
        "",
        "| run | cluster start-up [s] | batch time [s] | frames/s "
        "| CPU per process [% of a core] |",
        "|---|---|---|---|---|",
        f"| the tasks in a loop, one process, no Dask | - | {loop_s:.1f} | {frames / loop_s:,.0f} "
        f"| {loop_cpu:.0%} |",
    ]
    for name, r in (("1 worker process", one), ("2 worker processes", two)):
        lines.append(
            f"| `run_jobs`, {name} | {r['startup']:.1f} | {r['seconds']:.1f} "
            f"| {frames / r['seconds']:,.0f} | {r['cpu']:.0%} |"
        )
    lines += [
        "",
        f"- Speed-up 2 vs 1 worker: {speedup:.2f}x (goal >= 1.7x; per round "
        f"{', '.join(f'{x:.2f}' for x in speedups)}). The CPU column is the CPU "
        "time each process got over the wall time: what the other jobs on the machine left "
        "it. A speed-up needs two processes each getting most of a core.",
        f"- Overhead of 1 worker against the loop: {overhead:+.1%} (goal <= 10 %; per round "
        f"{', '.join(f'{x:+.1%}' for x in overheads)}); that is {per_task:+.2f} s per task. "
        "The loop does a task's whole work, so this is Dask's own cost: scheduling, "
        "shipping the job and outcome, the worker's event loop and monitors.",
        f"- Task time per log (1 worker, all rounds): {min(tasks):.1f}-{max(tasks):.1f} s.",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        update_section("batch", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
