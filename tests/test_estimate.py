"""Spec test I2 (brush round trip) and the estimator's statuses (docs/model.md 1.2-1.5)."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tiremu.estimator import EstimatorConfig, Status, brush_forces, estimate, sliding_limit_angle
from tiremu.estimator.axes import CONVENTIONS, AxisMap

FZ, A = 4000.0, 0.0555
C_P = 1.2174e7  # N/m^2: C_Falpha = 75 kN/rad (docs/model.md 1.5)


def _grid(mu: float) -> np.ndarray:
    alpha_sl = float(np.rad2deg(sliding_limit_angle(mu, FZ, A, C_P)))
    deg = np.arange(0.1, alpha_sl + 1e-9, 0.1)
    return np.deg2rad(np.concatenate([deg, -deg]))


@pytest.mark.parametrize("mu", [0.3, 0.6, 1.0])
@pytest.mark.parametrize("convention", CONVENTIONS)
def test_brush_round_trip_in_every_convention(mu, convention):
    """I2: analytic brush -> sensor axes -> axis map -> estimator recovers mu to 1e-12."""
    alpha = _grid(mu)
    f = brush_forces(alpha, mu, FZ, A, C_P)
    axes = AxisMap.named(convention)
    sensor = axes.inverse().apply({"fy": f.fy, "fz": np.full_like(f.fy, FZ), "mz": f.mz})
    internal = axes.apply(sensor)
    e = estimate(internal["fy"], internal["fz"], internal["mz"], A)
    assert np.max(np.abs(e.mu - mu)) <= 1e-12
    assert np.max(np.abs(e.lam - f.lam)) <= 1e-12


def test_mixing_frames_is_detected_as_negative_trail():
    """ISO Fy with SAE Mz makes x_pa negative at small slip (docs/model.md 0)."""
    f = brush_forces(np.deg2rad(1.0), 1.0, FZ, A, C_P)
    e = estimate(f.fy, FZ, -f.mz, A)
    assert e.x_pa < 0
    assert e.status == Status.FULL_SLIDING


def test_statuses():
    f = brush_forces(np.deg2rad(np.array([0.3, 3.0, 12.0])), 1.0, FZ, A, C_P)
    e = estimate(f.fy, FZ, f.mz, A)
    assert list(e.status) == [Status.LOW_EXCITATION, Status.VALID, Status.FULL_SLIDING]
    assert e.mu[2] == pytest.approx(abs(f.fy[2]) / FZ)  # lower bound |Fy|/Fz


@pytest.mark.parametrize(
    "fy, fz, mz, a",
    [
        (np.nan, FZ, 1.0, A),
        (-1000.0, np.inf, 1.0, A),
        (-1000.0, 0.0, 1.0, A),
        (-1000.0, -5.0, 1.0, A),
        (-1000.0, FZ, np.nan, A),
        (-1000.0, FZ, 1.0, 0.0),
        (-1000.0, FZ, 1.0, np.nan),
    ],
)
def test_invalid_inputs(fy, fz, mz, a):
    e = estimate(fy, fz, mz, a)
    assert e.status == Status.INVALID_INPUT
    assert np.isnan(e.mu) and np.isnan(e.mu_std)


def test_trail_at_or_above_one_third_is_low_excitation_not_invalid():
    e = estimate([-100.0, -100.0, 0.0], FZ, [A * 100 / 3, A * 200 / 3, 0.0], A)
    assert list(e.status) == [Status.LOW_EXCITATION] * 3
    assert np.all(np.isnan(e.mu))


def test_conditioning_gate_is_configurable():
    f = brush_forces(np.deg2rad(1.8), 1.0, FZ, A, C_P)  # x_pa about 0.21..0.23
    x = float(estimate(f.fy, FZ, f.mz, A).x_pa)
    loose = EstimatorConfig(x_max=min(x + 0.01, 0.33), std_max=1.0)
    tight = EstimatorConfig(x_max=x - 0.01, std_max=1.0)
    assert estimate(f.fy, FZ, f.mz, A, loose).status == Status.VALID
    assert estimate(f.fy, FZ, f.mz, A, tight).status == Status.LOW_EXCITATION


def test_std_gate():
    f = brush_forces(np.deg2rad(3.0), 1.0, FZ, A, C_P)
    e = estimate(f.fy, FZ, f.mz, A)
    assert e.status == Status.VALID
    strict = EstimatorConfig(std_max=float(e.mu_std) / 2)
    assert estimate(f.fy, FZ, f.mz, A, strict).status == Status.LOW_EXCITATION


def test_magnitude_form_overestimates_when_the_moment_reverses():
    """docs/model.md 3.4: a reversed Mz read as |Mz| looks like partial adhesion: mu > |Fy|/Fz."""
    fy, mz = -3800.0, -5.0  # Mz reversed in full sliding (resultant ahead of the centre)
    sign_aware = estimate(fy, FZ, mz, A)
    magnitude = estimate(fy, FZ, mz, A, EstimatorConfig(trail_form="magnitude"))
    assert sign_aware.status == Status.FULL_SLIDING
    assert sign_aware.mu == pytest.approx(3800 / FZ)
    assert magnitude.mu > 3800 / FZ


def test_block_boundaries_do_not_change_results():
    rng = np.random.default_rng(3)
    n = 10_001
    fy = rng.uniform(-4000, 4000, n)
    mz = rng.uniform(-30, 30, n)
    whole = estimate(fy, FZ, mz, A)
    parts = [estimate(fy[i : i + 777], FZ, mz[i : i + 777], A) for i in range(0, n, 777)]
    np.testing.assert_array_equal(whole.mu, np.concatenate([p.mu for p in parts]))
    np.testing.assert_array_equal(whole.status, np.concatenate([p.status for p in parts]))


def test_broadcasting_and_shapes():
    e = estimate(np.full((3, 4), -2000.0), FZ, np.full((1, 4), 20.0), np.full((3, 1), A))
    assert e.mu.shape == e.status.shape == (3, 4)
    assert estimate(-2000.0, FZ, 20.0, A).mu.shape == ()


floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None)
@given(
    arrays(np.float64, st.integers(1, 50), elements=floats),
    arrays(np.float64, st.integers(1, 50), elements=floats),
    floats,
    floats,
    st.sampled_from(["sign-aware", "magnitude"]),
)
# found by a random run: a * Fy underflows to 0, the trail is 0/0 and mu came out NaN, VALID
@example(np.array([2.2e-309]), np.array([0.0]), 1.0, 2.2e-309, "sign-aware")
@example(np.array([-2.2e-309]), np.array([1e-320]), 1.0, 2.2e-309, "sign-aware")
@example(np.array([1e308]), np.array([-1e308]), 1e-300, 1e308, "sign-aware")
@example(np.array([-1e-200]), np.array([1e-200]), 1.0, 1e-200, "magnitude")
def test_never_raises_and_always_gives_a_status(fy, mz, fz, a, form):
    n = min(fy.size, mz.size)
    e = estimate(fy[:n], fz, mz[:n], a, EstimatorConfig(trail_form=form))
    assert e.status.shape == (n,)
    assert set(np.unique(e.status)) <= {int(s) for s in Status}
    # NaN never travels as a value without a status that says why
    nan_mu = np.isnan(e.mu)
    assert np.all(np.isin(e.status[nan_mu], [Status.LOW_EXCITATION, Status.INVALID_INPUT]))
    ok = np.isin(e.status, [Status.VALID, Status.FULL_SLIDING])
    assert np.all(np.isfinite(e.mu[ok]))
    assert not np.any(np.isnan(e.mu_std[ok]))  # may be inf for absurd inputs (a ~ 1e-300 m)
    assert np.all(e.mu[ok] >= 0)
