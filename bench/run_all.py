"""Run every benchmark, in order, each in its own process with its own timeout.

    .venv/bin/python bench/run_all.py           # `make bench`: full runs, rewrites BENCHMARKS.md
    .venv/bin/python bench/run_all.py --quick   # `make bench-quick`: the CI smoke run

A failing (or timed-out) benchmark is reported and the next one runs; the exit status is
non-zero at the end if any failed. The full run writes the "header" section of
BENCHMARKS.md (machine, versions, date, command, what ran and how long it took); each
benchmark writes its own section. ``--quick`` leaves BENCHMARKS.md alone: every benchmark
still runs briefly and asserts that the tools it compares agree on their results.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import signal
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.report import update_section  # noqa: E402

# (script, timeout of the full run [s], timeout of the quick run [s])
BENCHMARKS: list[tuple[str, float, float]] = [
    ("bench/estimator.py", 180, 60),
    ("bench/treadsim.py", 120, 60),
    ("bench/decode.py", 300, 90),
    ("bench/decode_compare.py", 480, 90),
    ("bench/replay.py", 180, 60),
    ("bench/daemon.py", 180, 60),
    ("bench/offline.py", 3600, 90),  # estimate beside decode, 1M frames; a one-hour log
    ("bench/startup.py", 240, 90),  # tiremu run: exec to READY=1
    ("bench/vm.py", 1000, 180),  # one QEMU/TCG boot (tests/vm); prints one line without it
    ("bench/batch.py", 900, 240),  # tiremu batch on a Dask LocalCluster, 1 and 2 workers
]
PACKAGES = ("numpy", "scipy", "python-can", "cantools", "mcap", "asammdf", "pyarrow")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _memory() -> str:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return f"{int(line.split()[1]) / 1024**2:.1f} GiB"
    except OSError:
        pass
    return "?"


def _version(pkg: str) -> str:
    try:
        return metadata.version(pkg)
    except metadata.PackageNotFoundError:
        return "not installed"


def _git() -> str:
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=ROOT,
            capture_output=True,
            text=True,
        ).stdout.strip()
    except OSError:
        return "?"
    return f"{head}{' + uncommitted changes' if dirty else ''}" if head else "?"


def header(results: list[tuple[str, str, float]], total_s: float, started: str, load: str) -> str:
    """The machine, versions, date, command, and the list of what ran."""
    cores = os.cpu_count() or 0
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = cores
    versions = ", ".join(f"{p} {_version(p)}" for p in PACKAGES)
    lines = [
        "## Machine, versions, command",
        "",
        f"- Date: {started} (UTC); tiremu {_version('tiremu')}, git {_git()}.",
        f"- Command: `make bench` (= `.venv/bin/python bench/run_all.py`), {total_s / 60:.1f} "
        "min in all. `make bench-quick` (`bench/run_all.py --quick`) is the CI smoke run: "
        "each benchmark briefly, asserting only that it ran and that the compared tools "
        "agree; it leaves this file alone.",
        f"- CPU: {_cpu_model()}, {cores} logical cores ({usable} usable); memory "
        f"{_memory()}; kernel {platform.system()} {platform.release()} ({platform.machine()}).",
        f"- Python {platform.python_version()} ({platform.python_implementation()}); {versions}.",
        f"- Load average (1, 5, 15 min) before the run: {load}.",
        "",
        "Every comparison is side by side in one run: the compared tools run on the same "
        "input, interleaved where the benchmark repeats, and each ratio is computed from "
        "numbers of that same run (never against a figure from another day). Times are "
        "medians of several runs with their spread ((max - min) / median) unless a section "
        "says otherwise. Each section can be rewritten alone by the command it names.",
        "",
        "| benchmark | status | duration [s] |",
        "|---|---|---|",
    ]
    lines += [f"| `{script}` | {status} | {secs:.0f} |" for script, status, secs in results]
    return "\n".join(lines)


def run(cmd: list[str], timeout: float, env: dict[str, str]) -> str:
    """Run one benchmark in its own process group; the whole group is killed on timeout."""
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, start_new_session=True)
    try:
        rc = proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return f"FAILED (timeout {timeout:.0f} s)"
    except BaseException:
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    return "ok" if rc == 0 else f"FAILED (exit {rc})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--quick", action="store_true", help="brief runs, no BENCHMARKS.md update")
    ap.add_argument("--only", nargs="*", help="run only these scripts (e.g. bench/daemon.py)")
    args = ap.parse_args()
    started = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M")
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    results: list[tuple[str, str, float]] = []
    t_all = time.perf_counter()
    for script, full_timeout, quick_timeout in BENCHMARKS:
        if args.only and script not in args.only:
            continue
        cmd = [sys.executable, str(ROOT / script)] + (["--quick"] if args.quick else [])
        timeout = quick_timeout if args.quick else full_timeout
        print(f"=== {script}{' --quick' if args.quick else ''} (timeout {timeout:.0f} s)",
              flush=True)  # fmt: skip
        t0 = time.perf_counter()
        status = run(cmd, timeout, env)
        secs = time.perf_counter() - t0
        results.append((script, status, secs))
        print(f"=== {script}: {status} in {secs:.0f} s", flush=True)
    total = time.perf_counter() - t_all
    print("\n".join(f"{s}: {st} ({d:.0f} s)" for s, st, d in results))
    print(f"total {total:.0f} s")
    if not args.quick and not args.only:
        update_section("header", header(results, total, started, load))
    failed = [s for s, st, _ in results if st != "ok"]
    if failed:
        print("FAILED: " + ", ".join(failed), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
