"""TreadSim speed: the Fig 10 sweep, one operating point, and the per-element Python loop.

.venv/bin/python bench/treadsim.py           # writes the TreadSim section of BENCHMARKS.md
.venv/bin/python bench/treadsim.py --quick   # fewer repeats, no BENCHMARKS.md update
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: set before numpy loads its BLAS

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.report import machine_line, update_section  # noqa: E402
from tiremu.sim.assessment import PRESSURES, WEARS, fig10_alpha  # noqa: E402
from tiremu.sim.model import solve  # noqa: E402
from tiremu.sim.presets import load_preset  # noqa: E402
from tiremu.sim.reference import solve_point  # noqa: E402
from tiremu.sim.sweep import cases_of, run_sweep  # noqa: E402

GOAL_S = 0.5


def _times(fn: Callable[[], object], repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="fewer repeats, no BENCHMARKS.md update"
    )
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    repeats = 3 if args.quick else 9
    preset = load_preset("paper")
    cases, alpha = cases_of(PRESSURES, WEARS), fig10_alpha()

    sweep = run_sweep(preset, cases, alpha)  # warm-up and the convergence check
    it = sweep.state.iterations
    converged = bool(
        np.all(it <= preset.options.max_iter) and np.nanmax(sweep.state.residual) < 1e-9
    )
    t_sweep = _times(lambda: run_sweep(preset, cases, alpha), repeats)

    tire = preset.tire(2.4, "new")
    one = 4.0 * np.pi / 180
    t_one = _times(lambda: solve(one, tire, preset.options), 5 * repeats)

    loop_alpha = np.radians([0.5, 2.0, 8.0])
    vec = solve(loop_alpha, tire, preset.options)
    t_loop, diffs = [], []
    for i, al in enumerate(loop_alpha):
        t0 = time.perf_counter()
        _, fy, mz, _ = solve_point(float(al), tire, preset.options)
        t_loop.append(time.perf_counter() - t0)
        diffs.append(max(abs(fy / vec.fy[i] - 1), abs(mz / vec.mz[i] - 1)))
    n_points = len(cases) * alpha.size
    med_sweep, med_one = statistics.median(t_sweep), statistics.median(t_one)
    loop_per_point = statistics.median(t_loop)
    spread = (max(t_sweep) - min(t_sweep)) / med_sweep
    lines = [
        "## TreadSim",
        "",
        f"Command: `.venv/bin/python bench/treadsim.py`; one core (affinity and BLAS threads 1); "
        f"machine: {machine_line()}.",
        "",
        "| what | preset | points | median time | per point | spread |",
        "|---|---|---|---|---|---|",
        f"| Fig 10 sweep, 0-15 deg step 0.05 deg x 3 pressures x new/worn | paper (3 rows x 150) "
        f"| {n_points} | {1e3 * med_sweep:.0f} ms | {1e6 * med_sweep / n_points:.0f} us "
        f"| {100 * spread:.0f}% ({repeats} runs) |",
        f"| one operating point (new 2.4 bar, 4 deg) | paper | 1 | {1e3 * med_one:.1f} ms "
        f"| {1e3 * med_one:.1f} ms | {5 * repeats} runs |",
        f"| per-element Python loop (0.5, 2, 8 deg) | paper | 3 | - "
        f"| {1e3 * loop_per_point:.0f} ms "
        "| median of 3 points |",
        "",
        f"Sweep: every point converged: {converged} (iterations {it.min()}-{it.max()}, "
        f"max relative residual {np.nanmax(sweep.state.residual):.1e}). "
        f"Goal: sweep < {GOAL_S} s: {'met' if med_sweep < GOAL_S else 'NOT met'}.",
        f"Vectorised sweep vs the per-element loop: {loop_per_point * n_points / med_sweep:,.0f}x "
        f"faster per point; max relative difference of Fy, Mz = {max(diffs):.1e}.",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        update_section("treadsim", text)
    return 0 if converged and med_sweep < GOAL_S and max(diffs) < 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main())
