"""``tiremu demo --brush-table``: the estimator on the analytic brush model, and why small
slip is hard.

For a 205/55 R16 at 2.4 bar (Table 1: a = 55.5 mm), Fz = 4 kN, C_Falpha = 75 kN/rad and a
chosen mu, it prints per slip angle: the brush model's Fy and Mz (docs/model.md 1.1), the exact
estimate, the conditioning kappa_x and the predicted mu_std (docs/model.md 1.5), and the scatter of
the estimate when the inputs carry the configured sensor noise (seeded Monte Carlo), so the
predicted and the observed spread can be compared, and where the gates let estimates through.
"""

from __future__ import annotations

import argparse

import numpy as np

from tiremu.common.exit_codes import OK, UsageError
from tiremu.estimator import EstimatorConfig, Status, brush_forces, estimate, sliding_limit_angle

FZ_N = 4000.0
A_M = 0.0555
C_FALPHA = 75_000.0  # N/rad: c_p = C / (2 a^2) (docs/model.md 1.1)
SLIP_DEG = (0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0)


def print_table(args: argparse.Namespace) -> int:
    """Print the table (``args``: mu, samples, seed)."""
    if not 0.05 <= args.mu <= 2.0:
        raise UsageError(f"--mu must lie in 0.05..2.0, got {args.mu}")
    if args.samples < 2:
        raise UsageError("--samples must be at least 2")
    config = EstimatorConfig()
    noise = config.noise
    c_p = C_FALPHA / (2.0 * A_M**2)
    alpha = np.deg2rad(np.array(SLIP_DEG))
    exact = brush_forces(alpha, args.mu, FZ_N, A_M, c_p)
    clean = estimate(exact.fy, FZ_N, exact.mz, A_M, config)
    rng = np.random.default_rng(args.seed)
    shape = (args.samples, alpha.size)
    noisy = estimate(
        exact.fy + rng.normal(0.0, noise.fy, shape),
        FZ_N + rng.normal(0.0, noise.fz, shape),
        exact.mz + rng.normal(0.0, noise.mz, shape),
        A_M * (1.0 + rng.normal(0.0, noise.a_rel, shape)),
        config,
    )
    sliding_deg = float(np.rad2deg(sliding_limit_angle(args.mu, FZ_N, A_M, c_p)))
    print(
        f"tiremu demo: brush model, mu = {args.mu}, Fz = {FZ_N:.0f} N, a = {A_M * 1e3:.1f} mm, "
        f"C_Falpha = {C_FALPHA / 1e3:.0f} kN/rad (full sliding from {sliding_deg:.2f} deg)"
    )
    print(
        f"sensor noise (1 sigma): Fy {noise.fy} N, Mz {noise.mz} Nm, Fz {noise.fz} N, "
        f"a {noise.a_rel:.0%}; gates x_pa <= {config.x_max}, mu_std <= {config.std_max}; "
        f"{args.samples} noisy samples per row, seed {args.seed}"
    )
    header = (
        f"{'alpha':>6} {'Fy':>8} {'Mz':>7} {'x_pa':>7} {'lambda':>7} {'mu_est':>8} {'kappa':>7} "
        f"{'std_pred':>8} {'noisy_mean':>10} {'noisy_std':>9} {'passed':>7}  status"
    )
    print(header)
    print(f"{'[deg]':>6} {'[N]':>8} {'[Nm]':>7}")
    for j, deg in enumerate(SLIP_DEG):
        mu_noisy = noisy.mu[:, j]
        usable = np.isfinite(mu_noisy)
        passed = np.isin(noisy.status[:, j], (Status.VALID, Status.FULL_SLIDING)).mean()
        mean = float(np.mean(mu_noisy[usable])) if usable.any() else float("nan")
        spread = float(np.std(mu_noisy[usable])) if usable.sum() > 1 else float("nan")
        print(
            f"{deg:6.2f} {exact.fy[j]:8.1f} {exact.mz[j]:7.2f} {clean.x_pa[j]:7.4f} "
            f"{clean.lam[j]:7.4f} {clean.mu[j]:8.5f} {clean.kappa_x[j]:7.2f} "
            f"{clean.mu_std[j]:8.4f} {mean:10.4f} {spread:9.4f} {passed:7.0%}  "
            f"{Status(int(clean.status[j])).word}"
        )
    print(
        "mu_est is exact on the brush model. Below about 2 deg the estimate is a 0/0 form "
        "(x_pa -> 1/3, kappa_x large): the same sensor noise spreads it widely, so the gates "
        "hold it back; in full sliding mu = |Fy|/Fz is reported as a lower bound."
    )
    return OK
