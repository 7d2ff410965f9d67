"""Residual offsets at zero slip: gates, first-order adaptation, bounds, effect on mu."""

import numpy as np
import pytest

from tiremu.estimator import brush_forces, estimate
from tiremu.estimator.residual import (
    ResidualConfig,
    ResidualOffsetEstimator,
    ResidualOffsets,
    straight_driving,
)

FS = 100.0
C_FA, A, FZ = 75.0e3, 0.0555, 4000.0
C_MA = C_FA * A / 3.0


def _straight(n, fy0=80.0, mz0=-2.0, seed=1, alpha_std_deg=0.08):
    """Straight driving on a linear tyre (1) with residual offsets and sensor noise."""
    rng = np.random.default_rng(seed)
    alpha = np.deg2rad(rng.normal(0.0, alpha_std_deg, n))
    return {
        "fx": rng.normal(40.0, 20.0, n),
        "fy": fy0 - C_FA * alpha + rng.normal(0.0, 10.0, n),
        "fz": FZ + rng.normal(0.0, 50.0, n),
        "mz": mz0 + C_MA * alpha + rng.normal(0.0, 0.5, n),
        "alpha": alpha,
        "vx": np.full(n, 25.0),
    }


def _loop_reference(x, g, y0):
    """Eq (3) written as a plain loop."""
    y = y0
    for v in x:
        y = y + g * (v - y)
    return y


def test_converges_to_the_offsets():
    cfg = ResidualConfig(sample_rate_hz=FS, time_constant_s=20.0)
    est = ResidualOffsetEstimator(cfg)
    samples = _straight(int(10 * 20.0 * FS))  # ten time constants
    out = est.update(samples)
    assert out.fy == pytest.approx(80.0, abs=3.0)
    assert out.mz == pytest.approx(-2.0, abs=0.15)
    assert out.samples == int(np.count_nonzero(straight_driving(samples, cfg)))


def test_matches_the_loop_and_does_not_depend_on_block_split():
    cfg = ResidualConfig(sample_rate_hz=FS, time_constant_s=5.0)
    samples = _straight(3000)
    whole = ResidualOffsetEstimator(cfg).update(samples)
    ok = straight_driving(samples, cfg)
    y_fy = np.clip(samples["fy"][ok] + C_FA * samples["alpha"][ok], -200.0, 200.0)
    assert whole.fy == pytest.approx(_loop_reference(y_fy, cfg.gain, 0.0), rel=1e-12)
    split = ResidualOffsetEstimator(cfg)
    for lo, hi in ((0, 7), (7, 1000), (1000, 1001), (1001, 3000)):
        part = split.update({k: v[lo:hi] for k, v in samples.items()})
    assert part.fy == pytest.approx(whole.fy, rel=1e-12)
    assert part.mz == pytest.approx(whole.mz, rel=1e-12)
    assert part.samples == whole.samples


def test_time_constant():
    """From 0 toward a constant x: after tau*fs accepted samples, x (1 - 1/e)."""
    cfg = ResidualConfig(sample_rate_hz=FS, time_constant_s=3.0, cornering_stiffness_n_per_rad=0.0)
    n = int(3.0 * FS)
    samples = {"fx": 0.0, "fy": np.full(n, 50.0), "fz": FZ, "mz": 0.0, "alpha": 0.0, "vx": 20.0}
    out = ResidualOffsetEstimator(cfg).update(samples)
    assert out.fy == pytest.approx(50.0 * (1 - np.exp(-1.0)), rel=1e-9)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("alpha", np.deg2rad(2.0)),  # cornering
        ("fy", 1500.0),  # |Fy|/Fz too large
        ("fx", -2000.0),  # braking
        ("vx", 3.0),  # too slow (or reversing)
        ("fz", 500.0),  # nearly unloaded
        ("mz", np.nan),  # invalid
    ],
)
def test_gates_reject(key, value):
    cfg = ResidualConfig(sample_rate_hz=FS)
    est = ResidualOffsetEstimator(cfg)
    samples = _straight(200)
    samples[key] = np.full(200, value)
    assert est.update(samples) == ResidualOffsets(0.0, 0.0, 0)


def test_callers_mask_keeps_it_off():
    cfg = ResidualConfig(sample_rate_hz=FS)
    est = ResidualOffsetEstimator(cfg)
    samples = _straight(200)
    assert est.update(samples, allowed=False).samples == 0
    mask = np.zeros(200, bool)
    mask[:50] = True
    expected = int(np.count_nonzero(mask & straight_driving(samples, cfg)))
    assert 40 < expected < 50  # the |Fy|/Fz gate drops the larger slip angles
    assert est.update(samples, allowed=mask).samples == expected


def test_bounded():
    cfg = ResidualConfig(sample_rate_hz=FS, time_constant_s=1.0, fy_ratio_max=0.5)
    est = ResidualOffsetEstimator(cfg)
    out = est.update(_straight(5000, fy0=1000.0, mz0=50.0, alpha_std_deg=0.0))
    assert out.fy <= cfg.fy_bound_n and out.mz <= cfg.mz_bound_nm
    assert out.fy == pytest.approx(cfg.fy_bound_n, rel=1e-6)
    # one outlier moves the state by at most g * 2 * bound
    est.reset()
    before = est.update(_straight(500, fy0=-150.0, alpha_std_deg=0.0)).fy
    spike = {"fx": 0.0, "fy": [1900.0], "fz": FZ, "mz": 0.0, "alpha": 0.0, "vx": 20.0}
    after = est.update(spike).fy
    assert 0 < after - before <= cfg.gain * 2 * cfg.fy_bound_n + 1e-12


def test_reset_initial_and_validation():
    cfg = ResidualConfig(sample_rate_hz=FS)
    est = ResidualOffsetEstimator(cfg, ResidualOffsets(30.0, 1.0, 0))
    est.update(_straight(100))
    est.reset()
    assert est.offsets == ResidualOffsets(30.0, 1.0, 0)
    with pytest.raises(ValueError, match="outside the bounds"):
        ResidualOffsetEstimator(cfg, ResidualOffsets(500.0, 0.0, 0))
    with pytest.raises(ValueError, match="time_constant_s"):
        ResidualConfig(sample_rate_hz=FS, time_constant_s=0.0)


def test_removing_the_offset_repairs_the_estimate_at_one_degree():
    """Spec 3.3: an 80 N conicity-like Fy offset: mu error 0.12 at 1 deg; subtracted, ~0.

    Spec 3.3 is in TreadSim's convention (Fy > 0 at alpha > 0) and its +80 N adds to |Fy|;
    its table reads +0.124 for mu_act - mu_est. In ISO axes at alpha = +1 deg, Fy < 0, so
    that offset is -80 N, and the estimate comes out 0.12 low.
    """
    c_p = C_FA / (2 * A * A)  # brush model: C_Fa = 2 c_p a^2 (docs/model.md 1.1)
    est = ResidualOffsetEstimator(ResidualConfig(sample_rate_hz=FS, time_constant_s=10.0))
    offsets = est.update(_straight(int(8 * 10.0 * FS), fy0=-80.0, mz0=0.0))
    f = brush_forces(np.deg2rad(1.0), 1.0, FZ, A, c_p)
    raw = float(estimate(f.fy - 80.0, FZ, f.mz, A).mu)
    fy, mz = offsets.subtract(f.fy - 80.0, f.mz)
    fixed = float(estimate(fy, FZ, mz, A).mu)
    assert 1.0 - raw == pytest.approx(0.124, abs=0.01)
    assert abs(fixed - 1.0) < 0.01
