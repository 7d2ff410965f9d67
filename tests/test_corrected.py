"""The pressure-corrected estimator (docs/model.md 1.7) on the analytic skewed-parabola brush."""

import numpy as np
import pytest
from scipy.integrate import quad

from tiremu.estimator import Status, brush_forces, estimate
from tiremu.estimator.corrected import estimate_skewed, force_and_trail, skewed_brush_forces

FZ, A, C_P = 4000.0, 0.0555, 1.2174e7
ALPHA = np.deg2rad(np.arange(0.25, 10.01, 0.05))


@pytest.mark.parametrize("eps", [0.1, 0.27, -0.1])
@pytest.mark.parametrize("mu", [0.3, 0.6, 1.0])
def test_recovers_mu_where_eqs_1_to_4_do_not(eps, mu):
    f = skewed_brush_forces(ALPHA, mu, FZ, A, C_P, eps)
    corrected = estimate_skewed(f.fy, FZ, f.mz, A, eps)
    plain = estimate(f.fy, FZ, f.mz, A)
    assert np.max(np.abs(corrected.mu - mu)) <= 1e-6
    assert np.max(np.abs(plain.mu - mu)) > 0.02


def test_equals_eqs_1_to_4_at_zero_skew():
    f = brush_forces(ALPHA, 1.0, FZ, A, C_P)
    g = skewed_brush_forces(ALPHA, 1.0, FZ, A, C_P, 0.0)
    np.testing.assert_allclose(g.fy, f.fy, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(g.mz, f.mz, rtol=1e-12, atol=1e-9)
    a = estimate_skewed(f.fy, FZ, f.mz, A, 0.0)
    b = estimate(f.fy, FZ, f.mz, A)
    np.testing.assert_allclose(a.mu, b.mu, atol=1e-9)
    np.testing.assert_array_equal(a.status, b.status)


@pytest.mark.parametrize("eps", [0.0, 0.1, 0.3])
def test_force_and_trail_against_numerical_integration(eps):
    """f and g from the closed-form integrals against quadrature of the brush (docs/model.md
    1.7)."""

    def phi(xi):
        return 0.75 * (1 - xi**2) * (1 + eps * xi)

    for zeta in (0.2, 0.8, 1.2):
        # adhesion where zeta (1 - xi) <= phi(xi); the tip deflection is zeta (1 - xi)
        def load(xi, zeta=zeta):
            return min(zeta * (1 - xi), phi(xi))

        # the kink where sliding starts, from the quadratic of docs/model.md 1.7
        c = 1 - 4 * zeta / 3
        kink = [(-(1 + eps) + np.sqrt((1 + eps) ** 2 - 4 * eps * c)) / (2 * eps)] if eps else [-c]
        f_num = quad(load, -1, 1, points=kink, epsabs=1e-14, epsrel=1e-12)[0]
        m_num = -quad(lambda xi, z=zeta: xi * load(xi, z), -1, 1, points=kink, epsabs=1e-14)[0]
        f, g = force_and_trail(zeta, eps)
        assert float(f) == pytest.approx(f_num, rel=1e-7)
        assert float(g) == pytest.approx(m_num / f_num, rel=1e-6)


def test_full_sliding_trail_is_minus_centroid():
    _, g = force_and_trail(10.0, 0.2)
    assert float(g) == pytest.approx(-0.2 / 5)


def test_full_sliding_status_and_bad_epsilon():
    f = skewed_brush_forces(np.deg2rad([12.0]), 0.5, FZ, A, C_P, 0.1)
    e = estimate_skewed(f.fy, FZ, f.mz, A, 0.1)
    assert e.status[0] == Status.FULL_SLIDING
    assert e.mu[0] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="epsilon"):
        estimate_skewed(f.fy, FZ, f.mz, A, 0.4)


def test_absurd_magnitudes_are_invalid_not_valid_infinity():
    e = estimate_skewed([-2000.0], [1e-310], [20.0], A, 0.1)
    assert e.status[0] == Status.INVALID_INPUT
    assert np.isnan(e.mu[0])
