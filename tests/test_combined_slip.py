"""The combined-slip correction Mz_pure = Mz + Fx Fy / KCL (docs/combined-slip.md).

Validated on TreadSim's lumped carcass (Option A, which contains the offset term
by construction) and, so that the check is not circular, on the ring-beam carcass
(Option B, sim.ring), where the lever of Fx is the ring's deflection under the actual
lateral load, not Fy / KCL.
"""

from __future__ import annotations

import numpy as np
import pytest

from tiremu.estimator import EstimatorConfig, estimate
from tiremu.estimator.combined_slip import carcass_lateral_stiffness, pure_slip_moment
from tiremu.estimator.status import Status
from tiremu.sim.combined import (
    CombinedGrid,
    combined_table,
    error_bound,
    fx_induced,
    fx_max,
    solve_at_fx_ratio,
    worst_by_level,
)
from tiremu.sim.errors import ParameterError
from tiremu.sim.model import SteadyState, solve
from tiremu.sim.options import TireParams
from tiremu.sim.presets import load_preset
from tiremu.sim.ring import (
    RingBelt,
    RingCarcass,
    patch_compliance,
    patch_load_stiffness,
    quadratic_residual,
    trapezoid_weights,
    unit_patch_compliance,
)

DEG = np.pi / 180.0
FAITHFUL = load_preset("faithful")
BASE = FAITHFUL.tire(2.4)  # KCL(2.4 bar) = 140250 N/m
RING = FAITHFUL.options.with_(ring=RingCarcass())
SIGNED = EstimatorConfig(trail_form="sign-aware")


def f(tire: TireParams, name: str) -> float:
    return float(np.asarray(getattr(tire, name)))


def mu_errors(s: SteadyState, tire: TireParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(raw error, corrected error, corrected VALID) against mu(|V_b|), a as simulated."""
    fz, a, kcl = (np.asarray(getattr(tire, k)) for k in ("fz", "a", "kcl"))
    raw = estimate(s.fy, fz, s.mz, a, SIGNED)
    cor = estimate(s.fy, fz, pure_slip_moment(s.mz, s.fx, s.fy, kcl), a, SIGNED)
    return s.mu_b - raw.mu, s.mu_b - cor.mu, cor.status == Status.VALID


# --- the functions --------------------------------------------------------------------------


def test_kcl_is_paper_eq5() -> None:
    kcl = carcass_lateral_stiffness(np.array([2.0, 2.4, 2.8]))
    np.testing.assert_allclose(kcl, [128850.0, 140250.0, 151650.0], rtol=1e-15)
    assert float(carcass_lateral_stiffness(2.0, slope=1000.0, offset=5.0)) == 2005.0
    assert f(BASE, "kcl") == float(carcass_lateral_stiffness(2.4))  # the simulator's value


@pytest.mark.parametrize(
    ("pressure", "kwargs", "words"),
    [
        (np.nan, {}, "finite"),
        (np.inf, {}, "finite"),
        (-3.0, {}, "not > 0"),
        (2.0, {"slope": -50000.0}, "not > 0"),
    ],
)
def test_kcl_rejects_bad_input(pressure: float, kwargs: dict[str, float], words: str) -> None:
    with pytest.raises(ValueError, match=words):
        carcass_lateral_stiffness(pressure, **kwargs)


def test_pure_slip_moment_form_and_rigid_limit() -> None:
    mz = np.array([30.0, -30.0, 5.0])
    fx = np.array([280.0, 280.0, -500.0])
    fy = np.array([-2800.0, 2800.0, 1000.0])
    np.testing.assert_allclose(pure_slip_moment(mz, fx, fy, 140000.0), mz + fx * fy / 140000.0)
    assert pure_slip_moment(mz, fx, fy, np.inf).tolist() == mz.tolist()
    assert pure_slip_moment(mz, 0.0, fy, 140000.0).tolist() == mz.tolist()
    # per-tyre stiffness broadcasts; NaN forces propagate to the estimator
    out = pure_slip_moment(mz[:, None], fx[:, None], fy[:, None], [1e5, np.inf])
    assert out.shape == (3, 2) and out[:, 1].tolist() == mz.tolist()
    assert np.isnan(pure_slip_moment(1.0, np.nan, 100.0, 1e5))


@pytest.mark.parametrize("kcl", [0.0, -1e5, np.nan])
def test_pure_slip_moment_rejects_bad_stiffness(kcl: float) -> None:
    with pytest.raises(ValueError, match="KCL must be > 0"):
        pure_slip_moment(1.0, 100.0, 100.0, kcl)


# --- sign and form, derived from TreadSim (Option A) ----------------------------------------


@pytest.mark.parametrize("kappa", [0.005, -0.005, 0.02, -0.02])
def test_sign_and_form_follow_from_the_tread_model(kappa: float) -> None:
    """With a rigid yaw carcass KCL only shifts the belt by y = Fy/KCL: Fx, Fy do not change,
    and Mz with the offset, corrected, is Mz without it. Both ISO sides (alpha of both signs).
    TreadSim's frame is ISO with alpha reversed (docs/combined-slip.md): Fx, Fy, Mz are ISO."""
    alpha = np.array([-6.0, -3.0, -1.0, 1.0, 3.0, 6.0]) * DEG
    yaw_rigid = BASE.with_(kct=np.inf)
    s_kcl = solve(alpha, yaw_rigid, FAITHFUL.options, kappa=kappa)
    s_inf = solve(alpha, yaw_rigid.with_(kcl=np.inf), FAITHFUL.options, kappa=kappa)
    np.testing.assert_allclose(s_kcl.fy, s_inf.fy, rtol=1e-8)
    np.testing.assert_allclose(s_kcl.fx, s_inf.fx, rtol=1e-8)
    np.testing.assert_allclose(s_kcl.y_m, s_kcl.fy / f(BASE, "kcl"), rtol=1e-8)
    shift = s_kcl.mz - s_inf.mz
    assert np.all(np.abs(shift) > 0.3)  # Nm: the offset term is there and not small
    # the moment of Fx at (0, y) about the contact centre is -y Fx
    np.testing.assert_allclose(shift, -s_kcl.y_m * s_kcl.fx, rtol=1e-6)
    corrected = pure_slip_moment(s_kcl.mz, s_kcl.fx, s_kcl.fy, f(BASE, "kcl"))
    np.testing.assert_allclose(corrected, s_inf.mz, rtol=1e-7, atol=1e-6)


# --- Option A: the estimator's mu error ------------------------------------------------------


def test_option_a_reproduces_the_uncorrected_errors_and_removes_them() -> None:
    alpha = np.array([2.0, 3.0]) * DEG
    kappa = np.array([[0.005], [-0.005]])
    s = solve(alpha, BASE, FAITHFUL.options, kappa=kappa)
    raw, cor, _ = mu_errors(s, BASE)
    # measured on main before the correction: -0.367 / +0.195 at 2 deg, -0.164 / +0.109 at 3
    np.testing.assert_allclose(raw, [[-0.367, -0.164], [0.195, 0.109]], atol=0.005)
    assert np.max(np.abs(cor)) <= 0.012
    # the correction lands on the tyre without the lateral offset (KCL = inf)
    rigid = solve(alpha, BASE.with_(kcl=np.inf), FAITHFUL.options, kappa=kappa)
    _, ref, _ = mu_errors(rigid, BASE.with_(kcl=np.inf))
    np.testing.assert_allclose(cor, ref, atol=0.001)


def test_option_a_grid_small_corrected_error_large_uncorrected() -> None:
    """mu 0.3/0.6/1.0 x loads 2.5/4/6 kN x alpha 1-6 deg x kappa +-0.002, +-0.005."""
    mu0 = np.array([0.3, 0.6, 1.0])[:, None, None, None]
    fz = np.array([2500.0, 4000.0, 6000.0])[None, :, None, None]
    kappa = np.array([-0.005, -0.002, 0.002, 0.005])[None, None, :, None]
    alpha = np.arange(1.0, 6.01, 0.5)[None, None, None, :] * DEG
    tire = BASE.with_(mu0=mu0, fz=fz)
    s = solve(alpha, tire, FAITHFUL.options, kappa=kappa)
    raw, cor, valid = mu_errors(s, tire)
    est_mu = s.mu_b - cor
    within = valid & (np.abs(s.fx) <= 0.3 * est_mu * fz)  # the relative gate
    fx_ok = within & (np.abs(s.fx) <= 0.05 * fz)  # the measured default fx_max
    assert fx_ok.sum() >= 100
    bound = error_bound(s.mu_b)
    assert np.all(np.abs(cor[fx_ok]) <= bound[fx_ok])
    # the same points uncorrected: up to several bounds off, and never better on the whole
    assert np.max(np.abs(raw[fx_ok]) / bound[fx_ok]) >= 3.0
    assert np.mean(np.abs(cor[within])) <= 0.2 * np.mean(np.abs(raw[within]))


def test_fx_ratio_solver_hits_its_targets() -> None:
    alpha = np.array([1.0, 3.0, 6.0]) * DEG
    target = np.array([[-0.15], [-0.05], [0.0], [0.1]])
    s, kappa = solve_at_fx_ratio(alpha, BASE, FAITHFUL.options, target)
    np.testing.assert_allclose(s.fx / f(BASE, "fz"), np.broadcast_to(target, s.fx.shape), atol=1e-5)
    assert np.all(np.sign(kappa) == np.sign(target))


def test_default_fx_max_on_a_reduced_envelope() -> None:
    """docs/combined-slip.md: corrected errors meet E2 up to |Fx|/Fz = 0.04, not at 0.05
    (mu = 0.2, 6 kN, at the low-excitation edge of VALID); uncorrected they fail at 0.02."""
    edge = tuple(round(0.18 + 0.01 * i, 2) for i in range(13))
    grid = CombinedGrid(
        mu0=(0.2, 1.0),
        fz=(6000.0,),
        fx_ratio=(-0.05, -0.04, -0.02, 0.0, 0.02, 0.04, 0.05),
        slide_fraction=(*edge, 0.4, 0.6, 0.8, 1.0),
    )
    t = combined_table(FAITHFUL, grid)
    assert fx_max(t) == 0.04
    raw = worst_by_level(t, t.err_raw, t.valid_raw)  # levels 0, 0.02, 0.04, 0.05
    cor = worst_by_level(t, t.err_cor, t.valid_cor)
    assert raw[1] > 1.5 and cor[1] < 0.5
    assert np.all(raw[1:] > 3.0 * cor[1:])
    # a tighter relative gate admits more: 0.15 mu Fz keeps the whole grid within the bound
    assert fx_max(t.regated(0.15)) == 0.05


# --- Option B: the ring-beam carcass ---------------------------------------------------------


def test_ring_reproduces_de_hooghs_patch_stiffness() -> None:
    """de Hoogh's identified ring x (0.4 + 0.6 P/2) at 2.4 bar, n = 100: 102.5 kN/m, the
    figure derived independently for docs/combined-slip.md, Option B."""
    a, n = 0.0555, 100
    unit = unit_patch_compliance(RingCarcass(), a, n) / (0.4 + 0.6 * 2.4 / 2.0)
    k = patch_load_stiffness(unit, trapezoid_weights(n, a))
    assert k == pytest.approx(102.5e3, rel=0.01)
    # converged in the free elements
    coarse = unit_patch_compliance(RingCarcass(free_elements=40), a, n) / 1.12
    assert patch_load_stiffness(coarse, trapezoid_weights(n, a)) == pytest.approx(k, rel=1e-3)


def test_ring_scaled_to_kcl() -> None:
    a, n = f(BASE, "a"), 200
    g = patch_compliance(RingCarcass(), a, n, f(BASE, "kcl"))
    assert patch_load_stiffness(g, trapezoid_weights(n, a)) == pytest.approx(f(BASE, "kcl"))
    # a point load deflects most under itself; the ring is symmetric (Maxwell)
    np.testing.assert_allclose(g, g.T, rtol=1e-6)  # to the solve accuracy
    assert np.argmax(g[:, 50]) == 50


def test_ring_rigid_limit_is_option_a_rigid() -> None:
    alpha = np.array([1.0, 3.0, 6.0]) * DEG
    b = solve(alpha, BASE.with_(kcl=np.inf), RING, kappa=0.01)
    a = solve(
        alpha, BASE.with_(kcl=np.inf, kct=np.inf, c_bend=np.inf), FAITHFUL.options, kappa=0.01
    )
    for name in ("fx", "fy", "mz"):
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name))


def test_ring_belt_is_close_to_its_quadratic_projection() -> None:
    alpha = np.array([1.0, 3.0, 6.0]) * DEG
    s = solve(alpha, BASE, RING, nodes=True)
    assert s.nodes is not None
    a, kcl = np.full(3, f(BASE, "a")), np.full(3, f(BASE, "kcl"))
    ring = RingBelt(RingCarcass(), a, kcl, RING.n)
    w = ring.deflection(s.nodes.p_y[:, 0, :] * trapezoid_weights(RING.n, a[0]), np.arange(3))
    assert np.all(quadratic_residual(w, RING.n) <= 1e-3 * np.abs(w).mean(axis=1))
    # unlike Option A, KCL matters in pure side slip, and the lever is not Fy / KCL
    stiff = solve(alpha, BASE.with_(kcl=2.0 * f(BASE, "kcl")), RING)
    assert np.all(np.abs(stiff.fy - s.fy) > 20.0)
    assert np.max(np.abs(s.y_m * f(BASE, "kcl") / s.fy - 1.0)) > 0.003


def test_ring_rejects_rows_and_bad_shape() -> None:
    with pytest.raises(ParameterError, match="one tread row"):
        load_preset("paper").options.with_(ring=RingCarcass())
    with pytest.raises(ParameterError, match="free_elements"):
        RingCarcass(free_elements=2)
    with pytest.raises(ParameterError, match="finite"):
        RingCarcass(bending=-1.0)


def test_option_b_correction_removes_the_fx_induced_error() -> None:
    """The ring's own pure-slip bias stays (x_pa > 1/3 at small slip, docs/combined-slip.md);
    what Fx adds to it is removed to within the E2 floor, from up to 0.2 uncorrected."""
    grid = CombinedGrid(
        mu0=(0.3, 0.6, 1.0),
        fz=(2500.0, 6000.0),
        fx_ratio=(-0.05, -0.025, 0.0, 0.025, 0.05),
        slide_fraction=(0.3, 0.45, 0.6, 0.75, 0.9),
    )
    t = combined_table(FAITHFUL, grid, options=RING)
    both = t.valid_raw & t.valid_cor
    raw, cor = np.abs(fx_induced(t, t.err_raw))[both], np.abs(fx_induced(t, t.err_cor))[both]
    assert both.sum() >= 50
    assert np.max(cor) <= 0.02
    assert np.max(raw) >= 0.15
    assert np.mean(cor) <= 0.1 * np.mean(raw)
