"""Conditioning and confidence (docs/model.md 1.5) against finite differences and Monte Carlo."""

import numpy as np
import pytest

from tiremu.estimator import EstimatorConfig, SensorNoise, brush_forces, estimate
from tiremu.estimator.closed_form import adhesion_from_trail, trail_from_adhesion
from tiremu.estimator.conditioning import dmu_dx_over_mu, kappa_x

FZ, A, C_P = 4000.0, 0.0555, 1.2174e7


def test_derivative_against_central_difference():
    """docs/model.md 1.6: d mu/dx at lambda = 0.7 is 3.4083163 (there with |Fy|/Fz = 0.5)."""
    mu = 0.5 / (1.0 - 0.7**3)
    assert mu * float(dmu_dx_over_mu(0.7)) == pytest.approx(3.4083163, abs=1e-7)
    x0, h = float(trail_from_adhesion(0.7)), 1e-7

    def mu_of_x(x):
        return 1.0 / (1.0 - adhesion_from_trail(x) ** 3)

    numeric = (mu_of_x(x0 + h) - mu_of_x(x0 - h)) / (2 * h) / mu_of_x(x0)
    assert float(dmu_dx_over_mu(0.7)) == pytest.approx(float(numeric), rel=1e-6)


@pytest.mark.parametrize(
    ("kappa", "lam", "x_pa"),
    [
        (1.0, 0.750, 0.182),
        (1.5, 0.803, 0.211),
        (2.0, 0.837, 0.231),
        (3.0, 0.878, 0.255),
        (5.0, 0.918, 0.280),
    ],
)
def test_kappa_table_of_spec_1_5(kappa, lam, x_pa):
    assert float(kappa_x(lam)) == pytest.approx(kappa, rel=0.02)
    assert float(trail_from_adhesion(lam)) == pytest.approx(x_pa, abs=1e-3)


def test_default_gate_is_kappa_one_and_a_half():
    lam = adhesion_from_trail(EstimatorConfig().x_max)
    assert float(kappa_x(lam)) == pytest.approx(1.5, abs=0.04)


@pytest.mark.parametrize("deg", [1.0, 2.0, 4.0, 8.0])
def test_mu_std_matches_monte_carlo(deg):
    """The propagated standard deviation against the spread of noisy estimates."""
    noise = SensorNoise(fy=8.0, mz=0.3, fz=15.0, a_rel=0.005)
    cfg = EstimatorConfig(noise=noise)
    f = brush_forces(np.deg2rad(deg), 1.0, FZ, A, C_P)
    predicted = float(estimate(f.fy, FZ, f.mz, A, cfg).mu_std)
    rng = np.random.default_rng(7)
    n = 200_000
    e = estimate(
        f.fy + rng.normal(0, noise.fy, n),
        FZ + rng.normal(0, noise.fz, n),
        f.mz + rng.normal(0, noise.mz, n),
        A * (1 + rng.normal(0, noise.a_rel, n)),
        cfg,
    )
    observed = float(np.nanstd(e.mu))
    assert observed == pytest.approx(predicted, rel=0.06)


def test_spec_sensitivity_row_two_degrees():
    """docs/model.md 1.5 table at 2 deg: |Mz| 1 Nm smaller moves mu by -0.051, Fy +20 N by
    -0.0024."""
    f = brush_forces(np.deg2rad(2.0), 1.0, FZ, A, C_P)
    base = float(estimate(f.fy, FZ, f.mz, A).mu)
    less_mz = float(estimate(f.fy, FZ, f.mz - 1.0, A).mu)
    more_fy = float(estimate(f.fy - 20.0, FZ, f.mz, A).mu)
    assert less_mz - base == pytest.approx(-0.051, abs=0.002)
    assert more_fy - base == pytest.approx(-0.0024, abs=0.0005)


def test_noise_must_be_non_negative():
    with pytest.raises(ValueError, match="fy"):
        SensorNoise(fy=-1.0)
