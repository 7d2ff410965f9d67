"""``tiremu batch`` scaling: the same logs with 1 and with 2 Dask worker processes on this
machine, against the offline engine in a plain loop in one process.

The logs: ``tiremu feed`` drives of two scenarios, each copied to make ``--logs`` logs
(default 8, 200 s each: a 20 s drive
repeated with shifted timestamps). The loop: the same jobs, each run by ``replay.batch.run_segment``
and committed as ``run_jobs`` commits it, in this process: exactly a task's work (hash,
read, engine, Parquet part, rename, marker), without Dask. Each cluster's start-up (until
its workers are up, with tiremu imported and the config loaded) is timed on its own and
left out of the batch time; the batch time is ``replay.batch.run_jobs`` from submission
to the last commit. ``--rounds`` rounds of loop, 1 worker, 2 workers, side by side; the
figures are the medians over the rounds. Besides the times, the voluntary context switches
of the thread that runs the tasks (the loop's, a worker's task thread): a thread that only
computes sleeps only to wait for the GIL, which the worker's event loop takes from it, or
for I/O; a count, so it does not depend on the load as times do.

Speed-up = batch time with 1 worker / with 2; overhead = batch time with 1 worker / loop
time - 1. Run: ``.venv/bin/python bench/batch.py`` (at least 60 s of engine time in all;
writes the "batch" section of BENCHMARKS.md); ``--quick``: 2 short logs, one round, prints only.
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
from unittest import mock

import dask

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.report import machine_line, nice_prefix, update_section
from tiremu.replay import batch
from tiremu.replay.manifest import DEFAULT_MANIFEST

SCENARIOS = ("sine_steer", "friction_change")  # both take a duration
DRIVE_S = 20.0  # one simulated drive, repeated to make a log
TASK_THREADS = "Dask-Default-Threads"  # the name of a Dask worker's task threads


def make_logs(d: Path, count: int, seconds: float) -> list[Path]:
    """``count`` logs of ``seconds`` each: one feed drive (20 s at most) per scenario,
    repeated end to end with its candump timestamps shifted (a cut in the signals at each
    seam, as between two runs of a drive)."""
    made = []
    drive_s = min(DRIVE_S, seconds)
    for s in SCENARIOS:
        drive = d / f"{s}.drive.log"
        cmd = [sys.executable, "-m", "tiremu", "feed", "--scenario", s, "--set"]
        subprocess.run(
            [*cmd, f"duration={drive_s}", "-o", str(drive)], check=True, capture_output=True
        )
        lines = drive.read_text().splitlines()
        made.append(d / f"{s}.log")
        with made[-1].open("w") as out:
            for k in range(max(1, round(seconds / drive_s))):
                for line in lines:
                    stamp, rest = line.split(")", 1)
                    out.write(f"({float(stamp[1:]) + k * drive_s:.6f}){rest}\n")
    logs = []
    for i in range(count):
        logs.append(d / "logs" / f"run{i:02d}.log")
        logs[-1].parent.mkdir(exist_ok=True)
        shutil.copyfile(made[i % len(made)], logs[-1])
    return logs


def waits(name: str) -> int:
    """Voluntary context switches so far of this process's threads whose name holds
    ``name`` (Linux: /proc)."""
    import threading
    from pathlib import Path

    total = 0
    for t in threading.enumerate():
        if name in t.name:
            status = Path(f"/proc/self/task/{t.native_id}/status").read_text()
            total += int(status.split("voluntary_ctxt_switches:")[1].split()[0])
    return total


def loop(logs: list[Path], root: Path) -> tuple[float, int, float, int]:
    """Every log's task run and committed in this process: seconds, frames, CPU share,
    the voluntary context switches of this (the only) thread."""
    batch._entry_config(DEFAULT_MANIFEST.entries[0])  # as the workers have it, loaded
    jobs, _ = batch.plan([str(p) for p in logs], DEFAULT_MANIFEST, root, ["estimates"])
    start, cpu, slept = time.perf_counter(), time.process_time(), waits("MainThread")
    frames = 0
    for job in jobs:
        out = batch.run_segment(job, 0, None)
        assert out.status == "done", out.error
        log = batch.LogOutcome(job, out.status, frames=out.frames, rows=out.rows, segments=1)
        batch._finish(out, log)
        frames += out.frames
    seconds = time.perf_counter() - start
    return seconds, frames, (time.process_time() - cpu) / seconds, waits("MainThread") - slept


def on_cluster(
    logs: list[Path], root: Path, workers: int, defaults: bool = False
) -> dict[str, Any]:
    """Start-up and batch time with ``workers`` worker processes; ``defaults``: with Dask's
    default monitor intervals (only the profiler off, as before LOCAL_CLUSTER_CONFIG set
    them), for the side-by-side comparison."""
    restore = {k: dask.config.get(k) for k in batch.LOCAL_CLUSTER_CONFIG if defaults}
    restore.pop("distributed.worker.profile.enabled", None)
    start = time.perf_counter()
    with (
        mock.patch.dict(batch.LOCAL_CLUSTER_CONFIG, restore),
        batch.dask_client(None, workers, None) as client,
    ):
        client.wait_for_workers(workers)
        client.run(batch._entry_config, DEFAULT_MANIFEST.entries[0])  # imports, config
        startup = time.perf_counter() - start
        jobs, _ = batch.plan([str(p) for p in logs], DEFAULT_MANIFEST, root, ["estimates"])
        cpu, slept = client.run(time.process_time), client.run(waits, TASK_THREADS)
        start = time.perf_counter()
        progress = batch.run_jobs(client, jobs)
        seconds = time.perf_counter() - start
        cpu_s = sum(t - cpu[w] for w, t in client.run(time.process_time).items())
        slept_n = sum(n - slept[w] for w, n in client.run(waits, TASK_THREADS).items())
    assert all(log.status == "done" for log in progress.finished), progress.finished
    tasks = [log.seconds for log in progress.finished]
    share = cpu_s / seconds / workers
    return {"startup": startup, "seconds": seconds, "frames": progress.frames, "tasks": tasks,
            "cpu": share, "waits": slept_n / seconds}  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--logs", type=int, default=8)
    parser.add_argument(
        "--seconds",
        type=float,
        default=200.0,
        help="drive length of a log (8 x 200 s: about 60 s of engine time)",
    )
    parser.add_argument("--rounds", type=int, default=3, help="rounds of loop, 1, 2 workers")
    args = parser.parse_args()
    count, seconds = (2, 2.0) if args.quick else (args.logs, args.seconds)
    rounds = 1 if args.quick else args.rounds
    load = os.getloadavg()
    loops: list[tuple[float, int, float, int]] = []
    ones: list[dict[str, Any]] = []
    olds: list[dict[str, Any]] = []
    twos: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        logs = make_logs(d, count, seconds)
        for k in range(rounds):
            loops.append(loop(logs, d / f"loop{k}"))
            ones.append(on_cluster(logs, d / f"one{k}", 1))
            olds.append(on_cluster(logs, d / f"old{k}", 1, defaults=True))
            twos.append(on_cluster(logs, d / f"two{k}", 2))
    load_after = os.getloadavg()
    frames = loops[0][1]
    assert all(
        x[1] == o["frames"] == t["frames"] == p["frames"] == frames
        for x, o, t, p in zip(loops, ones, twos, olds, strict=True)
    )
    loop_s = statistics.median(x[0] for x in loops)
    loop_cpu = statistics.median(x[2] for x in loops)
    loop_waits = statistics.median(x[3] / x[0] for x in loops)
    one, two, old = ({k: statistics.median(r[k] for r in rs)
                      for k in ("startup", "seconds", "cpu", "waits")}
                     for rs in (ones, twos, olds))  # fmt: skip
    tasks = [t for r in ones for t in r["tasks"]]
    speedups = [o["seconds"] / t["seconds"] for o, t in zip(ones, twos, strict=True)]
    overheads = [o["seconds"] / x[0] - 1.0 for x, o in zip(loops, ones, strict=True)]
    old_overheads = [o["seconds"] / x[0] - 1.0 for x, o in zip(loops, olds, strict=True)]
    speedup, overhead = statistics.median(speedups), statistics.median(overheads)
    per_task = statistics.median(
        (o["seconds"] - x[0]) / count for x, o in zip(loops, ones, strict=True)
    )
    options = (
        " --quick"
        if args.quick
        else "".join(
            f" --{k} {getattr(args, k)}"
            for k in ("logs", "seconds", "rounds")
            if getattr(args, k) != parser.get_default(k)
        )
    )
    command = f"{nice_prefix()}.venv/bin/python bench/batch.py{options}"
    lines = [
        "## Batch on Dask (`tiremu batch`, 1 and 2 worker processes)",
        "",
        f"Command: `{command}`; "
        f"machine: {machine_line()}; {os.cpu_count()} cores, load average (1, 5, 15 min) "
        f"{load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f} before the run and "
        f"{load_after[0]:.2f}, {load_after[1]:.2f}, {load_after[2]:.2f} after it (other jobs "
        f"share the cores). {count} candump logs ({', '.join(SCENARIOS)}, "
        f"{frames:,} frames in all), one task per log (no log is split). {rounds} rounds of: "
        "loop, 1 worker, 1 worker with Dask's default monitor intervals, 2 workers; every "
        "figure is the median over the rounds.",
        "",
        "| run | cluster start-up [s] | batch time [s] | frames/s "
        "| CPU per process [% of a core] | task thread waits [1/s] |",
        "|---|---|---|---|---|---|",
        f"| the tasks in a loop, one process, no Dask | - | {loop_s:.1f} | {frames / loop_s:,.0f} "
        f"| {loop_cpu:.0%} | {loop_waits:.1f} |",
    ]
    for name, r in (
        ("1 worker process", one),
        ("1 worker process, Dask's default intervals", old),
        ("2 worker processes", two),
    ):
        lines.append(
            f"| `run_jobs`, {name} | {r['startup']:.1f} | {r['seconds']:.1f} "
            f"| {frames / r['seconds']:,.0f} | {r['cpu']:.0%} | {r['waits']:.1f} |"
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
        "shipping the job and outcome, the worker's event loop and monitors. With Dask's "
        "default monitor intervals (only the profiler off): "
        f"{statistics.median(old_overheads):+.1%} "
        f"(per round {', '.join(f'{x:+.1%}' for x in old_overheads)}).",
        "- Task thread waits: the voluntary context switches per second of batch time of the "
        "threads that ran the tasks (summed over the workers). A thread that only computes "
        "sleeps only to wait for the GIL or for I/O; the loop's thread shows the I/O.",
        f"- Task time per log (1 worker, all rounds): {min(tasks):.1f}-{max(tasks):.1f} s; "
        f"the offline engine's time in all (the loop): {loop_s:.1f} s"
        + ("." if loop_s >= 60 else " (under the 60 s that keeps cluster start-up small)."),
    ]
    shares = [loop_cpu, one["cpu"], old["cpu"], two["cpu"]]
    if min(shares) < 0.8:
        lines.append(
            f"- A loaded machine: the processes got {min(shares):.0%}-{max(shares):.0%} of a "
            "core each, so the wall-time ratios (speed-up, overhead) test no goal in this run; "
            "the waits, a count, still compare the runs."
        )
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        update_section("batch", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
