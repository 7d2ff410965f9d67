"""Estimator throughput: the closed form and the whole estimate vs per-sample root finders.

    .venv/bin/python bench/estimator.py          # 10^6 and 10^7 samples; writes BENCHMARKS.md
.venv/bin/python bench/estimator.py --quick   # a smoke run: small sizes, checks agreement only
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.report import machine_line, update_section
from tiremu.estimator import adhesion_from_trail, brush_forces, estimate

FZ, A, C_P = 4000.0, 0.0555, 1.2174e7


def _inputs(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Brush-model forces over 0.1-12 deg and mu 0.3-1.2 with a little noise."""
    rng = np.random.default_rng(seed)
    alpha = np.deg2rad(rng.uniform(0.1, 12.0, n))
    mu = rng.uniform(0.3, 1.2, n)
    f = brush_forces(alpha, mu, FZ, A, C_P)
    return f.fy + rng.normal(0, 5, n), f.mz + rng.normal(0, 0.2, n), -f.mz / (A * f.fy)


def _median_time(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), max(times) - min(times)


def _roots_reference(x: np.ndarray) -> np.ndarray:
    out = np.empty_like(x)
    for i, xi in enumerate(x):
        r = np.roots([1.0, -xi, -xi, -xi])
        out[i] = r[np.argmin(np.abs(r.imag))].real
    return out


def _brentq_reference(x: np.ndarray) -> np.ndarray:
    return np.array([brentq(lambda lam, v=v: lam**3 - v * (lam * lam + lam + 1), 0, 1) for v in x])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, no BENCHMARKS.md update")
    args = parser.parse_args()
    sizes = [10_000, 100_000] if args.quick else [1_000_000, 10_000_000]
    repeats = 2 if args.quick else 5
    sub = 500 if args.quick else 5_000
    rows = []
    for n in sizes:
        fy, mz, x = _inputs(n)
        x = np.clip(x, 1e-9, 1 / 3 - 1e-9)
        adhesion_from_trail(x[:4096])  # warm up
        t_cf, s_cf = _median_time(lambda x=x: adhesion_from_trail(x), repeats)
        t_est, s_est = _median_time(lambda fy=fy, mz=mz: estimate(fy, FZ, mz, A), repeats)
        rows.append((n, n / t_cf, s_cf / t_cf, n / t_est, s_est / t_est))
    xs = x[:sub]
    t_roots, _ = _median_time(lambda: _roots_reference(xs), 1)
    t_brent, _ = _median_time(lambda: _brentq_reference(xs), 1)
    lam = adhesion_from_trail(xs)
    err_roots = float(np.max(np.abs(lam - _roots_reference(xs))))
    err_brent = float(np.max(np.abs(lam - _brentq_reference(xs))))
    assert err_roots < 1e-12 and err_brent < 1e-9, (err_roots, err_brent)
    cf_rate, est_rate = rows[-1][1], rows[-1][3]
    lines = [
        "## Estimator throughput (one core)",
        "",
        f"Command: `.venv/bin/python bench/estimator.py{' --quick' if args.quick else ''}`; "
        f"machine: {machine_line()}. Medians of {repeats} runs; spread = (max - min)/median.",
        "",
        "| samples | closed form [M samples/s] | spread | whole estimate (status, mu_std) "
        "[M samples/s] | spread |",
        "|---|---|---|---|---|",
    ]
    for n, cf, scf, est, sest in rows:
        lines.append(f"| {n:,} | {cf / 1e6:.1f} | {scf:.0%} | {est / 1e6:.1f} | {sest:.0%} |")
    lines += [
        "",
        f"Per-sample references on {sub:,} samples of the same data (timed once):",
        f"numpy.roots {sub / t_roots:,.0f} samples/s, scipy brentq {sub / t_brent:,.0f} samples/s. "
        f"Ratios in this run: closed form / numpy.roots = {cf_rate / (sub / t_roots):,.0f}x, "
        f"closed form / brentq = {cf_rate / (sub / t_brent):,.0f}x, "
        f"whole estimate / numpy.roots = {est_rate / (sub / t_roots):,.0f}x.",
        f"Agreement: max |lambda - numpy.roots| = {err_roots:.1e}, "
        f"max |lambda - brentq| = {err_brent:.1e}.",
        "",
        "Goals: closed form >= 20 M samples/s, whole estimate >= 10 M samples/s.",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        update_section("estimator", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
