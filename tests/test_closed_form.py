"""Spec test I1: the closed form (paper eqs 2, 4) against independent root finders."""

import numpy as np
import pytest
from scipy.optimize import brentq

from tiremu.estimator.closed_form import adhesion_from_trail, cubic_residual, trail_from_adhesion

X_GRID = np.concatenate([np.geomspace(1e-6, 0.1, 300), np.linspace(0.1, 1 / 3 - 1e-9, 300)])


def _cubic(lam: float, x: float) -> float:
    return lam**3 - x * (lam * lam + lam + 1.0)


def test_residual_of_the_cubic_is_at_round_off():
    lam = adhesion_from_trail(X_GRID)
    assert np.max(np.abs(cubic_residual(lam, X_GRID))) <= 1e-14


def test_agrees_with_brentq_on_the_physical_domain():
    lam = adhesion_from_trail(X_GRID)
    ref = np.array([brentq(_cubic, 0.0, 1.0, args=(x,), xtol=1e-300, rtol=8.9e-16) for x in X_GRID])
    assert np.max(np.abs(lam - ref)) <= 1e-14


def test_agrees_with_numpy_roots_real_root():
    xs = X_GRID[::20]
    lam = adhesion_from_trail(xs)
    for x, got in zip(xs, lam, strict=True):
        roots = np.roots([1.0, -x, -x, -x])
        real = roots[np.argmin(np.abs(roots.imag))].real
        assert abs(got - real) <= 1e-14


def test_negative_trail_uses_the_real_cube_root():
    """x < 0 (noise, Mz reversal): the single real root is negative, not a complex value."""
    xs = np.array([-1e-3, -0.05, -0.3])
    lam = adhesion_from_trail(xs)
    assert np.all(lam < 0)
    assert np.max(np.abs(cubic_residual(lam, xs))) < 1e-15


@pytest.mark.parametrize("x, lam", [(0.0, 0.0), (1e-6, 0.010034)])
def test_edge_values_from_spec_1_4(x, lam):
    assert adhesion_from_trail(x) == pytest.approx(lam, abs=1e-6)


def test_inverse_of_eq_3():
    lam = np.linspace(0.0, 0.999, 500)
    assert np.max(np.abs(adhesion_from_trail(trail_from_adhesion(lam)) - lam)) < 1e-13


def test_hyperbolic_form_cross_check():
    """docs/model.md 1.3: lambda = x/3 + 2 sqrt(|p|/3) cosh(arccosh((3|q|/(2|p|))
    sqrt(3/|p|))/3)."""
    x = X_GRID
    p = np.abs(-x * (x + 3) / 3)
    q = np.abs(-x * (2 * x**2 + 9 * x + 27) / 27)
    ref = x / 3 + 2 * np.sqrt(p / 3) * np.cosh(np.arccosh(3 * q / (2 * p) * np.sqrt(3 / p)) / 3)
    assert np.max(np.abs(adhesion_from_trail(x) - ref)) <= 1e-14


def test_scalar_and_shape_are_kept():
    assert adhesion_from_trail(0.2).shape == ()
    assert adhesion_from_trail(np.full((2, 3), 0.2)).shape == (2, 3)
