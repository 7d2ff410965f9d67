"""TreadSim steady-state model: docs/model.md 3.1 (I3-I10) and its agreement with independent
references."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from tiremu.estimator import EstimatorConfig, brush_forces, estimate
from tiremu.estimator.contact import contact_half_length, contact_half_width
from tiremu.sim.errors import ConvergenceError, ParameterError
from tiremu.sim.model import solve
from tiremu.sim.options import ModelOptions, TireParams
from tiremu.sim.presets import load_preset, preset_names
from tiremu.sim.pressure import PressureShape
from tiremu.sim.reference import solve_point
from tiremu.sim.sweep import cases_of, run_sweep

DEG = np.pi / 180.0
FAITHFUL = load_preset("faithful")
PAPER = load_preset("paper")
BASE = FAITHFUL.tire(2.4, "new")  # new tyre at 2.4 bar, config F (docs/model.md 2.11)
RIGID = BASE.with_(kcl=np.inf, kct=np.inf, c_bend=np.inf)
TABLE1 = [(p, w) for p in (2.0, 2.4, 2.8) for w in ("new", "worn")]


def scalar(tire: TireParams, name: str) -> float:
    return float(np.asarray(getattr(tire, name)))


def brush_error(alpha: np.ndarray, n: int) -> tuple[float, float]:
    """Fy and Mz errors of rigid TreadSim vs the analytic brush, scaled by mu Fz and mu Fz a."""
    s = solve(alpha, RIGID, FAITHFUL.options.with_(n=n, a_mu=0.0))
    mu, fz, a, cp = (scalar(RIGID, k) for k in ("mu0", "fz", "a", "c_p"))
    # brush_forces is ISO: alpha_ISO = -alpha_Pacejka gives the same physical Fy and Mz
    ref = brush_forces(-alpha, mu, fz, a, cp)
    return (
        float(np.max(np.abs(s.fy - ref.fy)) / (mu * fz)),
        float(np.max(np.abs(s.mz - ref.mz)) / (mu * fz * a)),
    )


I3_ALPHA = np.array([0.5, 1.0, 2.0, 4.0, 6.0, 8.0]) * DEG


def test_i3_rigid_model_matches_analytic_brush_at_n100() -> None:
    fy_err, mz_err = brush_error(I3_ALPHA, 100)
    assert fy_err <= 1e-3
    assert mz_err <= 1e-3


def test_i3_error_falls_with_n() -> None:
    errs = np.array([brush_error(I3_ALPHA, n) for n in (50, 100, 200, 400)])
    # 3x per doubling on average from 50 to 400, for Fy and for Mz
    assert np.all(errs[0] / errs[-1] >= 27.0)
    assert np.all(np.diff(errs, axis=0) < 0)


def test_rigid_model_signs_and_odd_symmetry() -> None:
    alpha = np.array([1.0, 3.0]) * DEG
    pos, neg = solve(alpha, RIGID, FAITHFUL.options), solve(-alpha, RIGID, FAITHFUL.options)
    assert np.all(pos.fy > 0) and np.all(pos.mz < 0)  # Pacejka convention (docs/model.md 0)
    np.testing.assert_allclose(neg.fy, -pos.fy, rtol=1e-12)
    np.testing.assert_allclose(neg.mz, -pos.mz, rtol=1e-12)


def test_adhesion_fraction_matches_brush_lambda() -> None:
    alpha = np.array([0.5, 1.0, 2.0, 4.0, 6.0]) * DEG
    s = solve(alpha, RIGID, FAITHFUL.options.with_(a_mu=0.0))
    ref = brush_forces(alpha, *(scalar(RIGID, k) for k in ("mu0", "fz", "a", "c_p")))
    np.testing.assert_allclose(s.lam, ref.lam, atol=1.0 / FAITHFUL.options.n)
    np.testing.assert_allclose(s.sliding_fraction, 1.0 - ref.lam, atol=1.0 / FAITHFUL.options.n)


def test_i4_lateral_carcass_stiffness_is_inert_in_pure_side_slip() -> None:
    alpha = np.array([0.5, 2.0, 6.0, 12.0]) * DEG
    stiff = solve(alpha, BASE.with_(kcl=np.inf), FAITHFUL.options)
    soft = solve(alpha, BASE.with_(kcl=128850.0), FAITHFUL.options)
    np.testing.assert_allclose(soft.fy, stiff.fy, rtol=1e-9)
    np.testing.assert_allclose(soft.mz, stiff.mz, rtol=1e-9)
    assert np.all(np.abs(soft.y_m) > 0)  # the belt does move


def test_i5_yaw_compliance_lowers_cornering_stiffness() -> None:
    a0 = 0.05 * DEG
    a, cp, kct = scalar(BASE, "a"), scalar(BASE, "c_p"), scalar(BASE, "kct")
    c0 = 2.0 * cp * a * a
    expected = c0 / (1.0 + c0 * a / (3.0 * kct))
    got = float(solve(a0, BASE, FAITHFUL.options).fy) / a0
    assert got == pytest.approx(expected, rel=0.01)
    assert got < 0.9 * c0


def test_i6_belt_bending_raises_trail_above_a_over_3() -> None:
    s = solve(0.1 * DEG, BASE.with_(c_bend=4000.0), FAITHFUL.options)
    assert float(s.x_pa) > 1.0 / 3.0
    assert float(s.c_c) < 0.0


def test_i7_full_sliding_follows_speed_dependent_friction() -> None:
    alpha = np.array([10.0, 12.0, 15.0]) * DEG
    s = solve(alpha, BASE, FAITHFUL.options)
    ref = scalar(BASE, "mu0") / (1.0 + FAITHFUL.options.a_mu * scalar(BASE, "v_c") * np.sin(alpha))
    np.testing.assert_allclose(s.fy / scalar(BASE, "fz"), ref, atol=2e-3)
    np.testing.assert_allclose(s.sliding_fraction, 1.0, atol=1e-12)


@pytest.mark.parametrize("eps", [0.0, 0.05, 0.072, 0.3])
def test_i8_skewed_parabola_load_and_centroid(eps: float) -> None:
    shape, a, fz = PressureShape("skewed"), 0.0555, 4000.0
    total, _ = integrate.quad(lambda x: float(shape.line_load(x, fz, a, eps)), -a, a, epsrel=1e-12)
    moment, _ = integrate.quad(
        lambda x: x * float(shape.line_load(x, fz, a, eps)), -a, a, epsrel=1e-12
    )
    assert total == pytest.approx(fz, rel=1e-6)
    assert moment / total == pytest.approx(eps * a / 5.0, rel=1e-6, abs=1e-15)


def test_dehoogh_trapezoid_integral_and_centroid() -> None:
    shape, a = PressureShape("dehoogh"), 0.0555
    kinks = [a * (1 - 2 * shape.c1), a * (1 - 2 * (1 - shape.c2))]
    total, _ = integrate.quad(lambda x: float(shape.line_load(x, 1.0, a)), -a, a, points=kinks)
    moment, _ = integrate.quad(lambda x: x * float(shape.line_load(x, 1.0, a)), -a, a, points=kinks)
    assert total == pytest.approx(1.0, rel=1e-9)
    assert moment / total / a == pytest.approx(0.063, abs=1e-3)  # docs/model.md 2.4 [D]: +0.063 a


def test_discrete_load_converges_to_fz_in_full_sliding() -> None:
    # the trapezoidal sum of mu q over the patch: relative error 1/n^2 for the parabola
    alpha = 12.0 * DEG
    for n in (100, 200):
        s = solve(alpha, RIGID, FAITHFUL.options.with_(n=n, a_mu=0.0))
        assert float(s.fy) / scalar(RIGID, "fz") == pytest.approx(1.0, abs=1.5 / n**2)


def test_i9_faithful_estimator_recovers_base_speed_friction() -> None:
    alpha = np.round(np.arange(0.5, 6.0 + 1e-9, 0.25), 10) * DEG
    sw = run_sweep(
        FAITHFUL,
        cases_of([2.0, 2.4, 2.8], ["new", "worn"]),
        alpha,
        options=FAITHFUL.options.with_(n=400),
    )
    a = np.array([[contact_half_length(c.pressure, str(c.wear))] for c in sw.cases])
    est = estimate(
        sw.state.fy, sw.column("fz"), sw.state.mz, a, EstimatorConfig(trail_form="sign-aware")
    )
    assert np.max(np.abs(est.mu - sw.state.mu_b)) <= 0.002
    assert np.max(np.abs(est.lam - sw.state.lam)) <= 0.005


@pytest.mark.parametrize("name", ["faithful", "paper"])
def test_i10_iteration_converges_on_all_table1_cases(name: str) -> None:
    preset = load_preset(name)
    alpha = np.round(np.arange(0.0, 15.0 + 1e-9, 0.05), 10) * DEG
    sw = run_sweep(preset, cases_of([2.0, 2.4, 2.8], ["new", "worn"]), alpha)
    assert sw.state.iterations.max() <= 30
    assert np.nanmax(sw.state.residual) < 1e-9


def test_non_convergence_raises() -> None:
    with pytest.raises(ConvergenceError, match="did not converge"):
        solve(np.array([1.0, 2.0]) * DEG, BASE, FAITHFUL.options.with_(max_iter=3))


def test_rigid_carcass_needs_one_pass() -> None:
    s = solve(np.array([0.0, 2.0]) * DEG, RIGID, FAITHFUL.options)
    assert np.all(s.iterations == 1)


@pytest.mark.parametrize(
    ("preset", "opts", "kappa"),
    [
        (FAITHFUL, {}, 0.0),
        (PAPER, {}, 0.0),
        (FAITHFUL, {"mu_static_ratio": 1.1}, 0.0),
        (PAPER, {"n": 40}, 0.02),
        (FAITHFUL, {"n": 60, "shape": PressureShape("dehoogh")}, 0.0),
    ],
)
def test_vectorised_model_matches_per_element_loop(preset, opts, kappa) -> None:  # type: ignore[no-untyped-def]
    opt = preset.options.with_(**opts)
    tire = preset.tire(2.0, "worn").with_(c_bend=8000.0)
    alpha = np.array([0.3, 2.0, 7.0]) * DEG
    vec = solve(alpha, tire, opt, kappa=kappa)
    for i, al in enumerate(alpha):
        fx, fy, mz, it = solve_point(float(al), tire, opt, kappa=kappa)
        assert vec.fy[i] == pytest.approx(fy, rel=1e-10)
        assert vec.mz[i] == pytest.approx(mz, rel=1e-9, abs=1e-9)
        assert vec.fx[i] == pytest.approx(fx, rel=1e-9, abs=1e-9)
        assert vec.iterations[i] == it
    if kappa:
        assert np.all(vec.fx > 0)  # driving slip gives a forward force on the tyre


def test_static_friction_split_changes_partial_sliding_only() -> None:
    alpha = np.array([2.0, 12.0]) * DEG
    plain = solve(alpha, BASE, FAITHFUL.options)
    split = solve(alpha, BASE, FAITHFUL.options.with_(mu_static_ratio=1.2))
    assert split.fy[0] > plain.fy[0]  # more adhesion
    assert split.lam[0] > plain.lam[0]
    assert split.fy[1] == pytest.approx(plain.fy[1], rel=1e-9)  # full sliding: kinetic only


def test_node_outputs_integrate_to_forces() -> None:
    s = solve(np.array([1.0, 4.0]) * DEG, PAPER.tire(2.4, "new"), PAPER.options, nodes=True)
    nd = s.nodes
    assert nd is not None and nd.p_y.shape == (2, 3, PAPER.options.n + 1)
    x = nd.x
    fy = sum(np.trapezoid(nd.p_y[:, j], x[:, j], axis=-1) for j in range(3))
    np.testing.assert_allclose(-fy, s.fy, rtol=1e-12)  # x runs from +a to -a
    fz = sum(np.trapezoid(nd.q[:, j], x[:, j], axis=-1) for j in range(3))
    np.testing.assert_allclose(-fz, 4000.0, rtol=2e-4)
    limit = nd.mu * nd.q
    assert np.all(np.abs(nd.p_y) <= limit * (1 + 1e-12) + 1e-9)  # friction bound holds
    assert np.all(nd.v_g[~nd.sliding] == 0.0)


def test_sanity_values_of_spec_2_7() -> None:
    s = solve(np.array([1.0, 2.0, 4.0]) * DEG, BASE, FAITHFUL.options, nodes=True)
    np.testing.assert_allclose(s.sliding_fraction, [0.11, 0.23, 0.50], atol=0.01)
    assert s.nodes is not None
    np.testing.assert_allclose(s.nodes.e_y.max(axis=(1, 2)) * 1e3, [1.49, 2.71, 3.76], atol=0.01)
    np.testing.assert_allclose(np.degrees(s.c_s), [-0.136, -0.184, -0.107], atol=0.001)


@pytest.mark.parametrize(("p", "w"), TABLE1)
def test_presets_table1_agrees_with_estimator_contact(p: float, w: str) -> None:
    for preset in (FAITHFUL, PAPER):
        a, b = preset.half_sizes(p, w)
        assert a == pytest.approx(float(contact_half_length(p, w)), rel=1e-12)
        assert b == pytest.approx(float(contact_half_width(p, w)), rel=1e-12)


def test_paper_extensions_eq5_eq6_and_tread_stiffness() -> None:
    t = FAITHFUL.tire(2.0, "new")
    assert scalar(t, "kcl") == pytest.approx(128850.0)  # docs/model.md 2.10 table
    assert scalar(t, "kct") == pytest.approx(7541.8)
    assert scalar(FAITHFUL.tire(2.8, "worn"), "kct") == pytest.approx(6711.0, abs=0.5)
    assert scalar(t, "c_p") == pytest.approx(1.389e7, rel=1e-3)  # docs/model.md 2.5 table
    assert scalar(FAITHFUL.tire(2.0, "worn"), "c_p") == pytest.approx(2.019e7, rel=1e-3)
    assert scalar(FAITHFUL.tire(2.0, "worn"), "mu0") == pytest.approx(0.92)
    assert scalar(PAPER.tire(2.0), "epsilon") == pytest.approx(0.05 * 1.44)


def test_pressure_outside_table_needs_extrapolation() -> None:
    with pytest.raises(ParameterError, match="outside the contact table"):
        PAPER.tire(3.0, "new")
    a, _ = PAPER.half_sizes(3.0, "new", extrapolate=True)
    assert a < PAPER.half_sizes(2.8, "new")[0]


@pytest.mark.parametrize(
    "change",
    [{"fz": -100.0}, {"a": 0.0}, {"mu0": np.nan}, {"kct": -1.0}, {"epsilon": 1.5}],
)
def test_bad_tire_parameters_raise(change: dict[str, float]) -> None:
    with pytest.raises(ParameterError):
        solve(1.0 * DEG, BASE.with_(**change), FAITHFUL.options)


def test_bad_options_and_presets_raise() -> None:
    with pytest.raises(ParameterError):
        ModelOptions(n=1)
    with pytest.raises(ParameterError):
        ModelOptions(omega=1.5)
    with pytest.raises(ParameterError, match="unknown preset"):
        load_preset("nope")
    assert {"faithful", "paper"} <= set(preset_names())


def test_vertical_law_reproduces_table1_at_reference_load() -> None:
    law = PAPER.vertical
    a_ref = PAPER.half_sizes(2.4, "new")[0]
    assert float(law.half_length(law.fz_ref, a_ref)) == pytest.approx(a_ref, rel=1e-12)
    a = law.half_length(np.array([1000.0, 3000.0, 5000.0]), a_ref)
    assert np.all(np.diff(a) > 0)
    assert a[0] < 0.6 * a_ref  # roughly a ~ sqrt(Fz) at small deflection
