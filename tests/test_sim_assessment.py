"""The paper's findings (docs/model.md 3.2, P1-P10) on config R, from the model and the
estimator."""

from __future__ import annotations

import numpy as np
import pytest

from tiremu.estimator import EstimatorConfig, estimate
from tiremu.estimator.contact import contact_half_length
from tiremu.sim.assessment import (
    Assessment,
    Evaluation,
    assess,
    evaluate,
    fig10_alpha,
    mu_actual,
    summary,
)
from tiremu.sim.derived import characteristics
from tiremu.sim.presets import load_preset
from tiremu.sim.sweep import Sweep, cases_of, run_sweep

DEG = np.pi / 180.0
PRESSURES = (2.0, 2.4, 2.8)


@pytest.fixture(scope="module")
def paper_sweep() -> Sweep:
    return run_sweep(load_preset("paper"), cases_of(PRESSURES, ["new", "worn"]), fig10_alpha())


@pytest.fixture(scope="module")
def faithful_sweep() -> Sweep:
    return run_sweep(load_preset("faithful"), cases_of(PRESSURES, ["new", "worn"]), fig10_alpha())


@pytest.fixture(scope="module")
def err(paper_sweep: Sweep) -> np.ndarray:
    """mu_act - mu_est (paper eq 6), magnitude form of x_pa, computed here from scratch."""
    sw, s = paper_sweep, paper_sweep.state
    a = np.array([[contact_half_length(c.pressure, str(c.wear))] for c in sw.cases])
    mu0 = np.array([[0.92 if c.wear == "worn" else 1.0] for c in sw.cases])
    act = mu0 / (1.0 + 0.03 * 16.7 * np.sin(sw.alpha))  # docs/model.md 2.11
    est = estimate(s.fy, 4000.0, s.mz, a, EstimatorConfig(trail_form="magnitude")).mu
    return act - est


def window(sw: Sweep, lo: float, hi: float) -> np.ndarray:
    d = sw.alpha / DEG
    return (d >= lo - 1e-9) & (d <= hi + 1e-9)


def rows(sw: Sweep, wear: str) -> list[int]:
    return [sw.index(p, wear) for p in PRESSURES]


def test_p1_under_estimation_at_small_slip(paper_sweep: Sweep, err: np.ndarray) -> None:
    assert np.all(err[:, window(paper_sweep, 0.25, 1.5)] > 0)


def test_p2_error_largest_at_small_slip(paper_sweep: Sweep, err: np.ndarray) -> None:
    small = np.abs(err[:, window(paper_sweep, 0.25, 1.0)]).max(axis=1)
    large = np.abs(err[:, window(paper_sweep, 2.0, 15.0)]).max(axis=1)
    assert np.all(small >= 3 * large)


def test_p3_stable_from_2_deg(paper_sweep: Sweep, err: np.ndarray) -> None:
    assert np.abs(err[:, window(paper_sweep, 2.0, 15.0)]).max() <= 0.10
    assert np.abs(err[:, window(paper_sweep, 3.0, 15.0)]).max() <= 0.05


def test_p4_slight_over_estimation_above_10_deg(paper_sweep: Sweep, err: np.ndarray) -> None:
    e = err[:, window(paper_sweep, 10.0, 15.0)]
    assert np.all(e < 0) and np.all(e >= -0.05)


def test_p4_needs_the_magnitude_form(paper_sweep: Sweep) -> None:
    # docs/model.md 3.4: sign-aware x_pa reads the reversed Mz as full sliding, |err| tiny at >= 8
    # deg
    ev = evaluate(paper_sweep, trail_form="sign-aware")
    assert np.abs(ev.err[:, window(paper_sweep, 8.0, 15.0)]).max() <= 0.005


@pytest.mark.parametrize("alpha_deg", [0.25, 0.5])
@pytest.mark.parametrize("wear", ["new", "worn"])
def test_p5_lower_pressure_better_at_small_slip(
    paper_sweep: Sweep, err: np.ndarray, alpha_deg: float, wear: str
) -> None:
    i = int(np.argmin(np.abs(paper_sweep.alpha / DEG - alpha_deg)))
    e = np.abs(err[rows(paper_sweep, wear), i])
    assert e[0] < e[1] < e[2]


@pytest.mark.parametrize("wear", ["new", "worn"])
def test_p6_higher_pressure_better_at_large_slip(
    paper_sweep: Sweep, err: np.ndarray, wear: str
) -> None:
    e = np.abs(err[rows(paper_sweep, wear)][:, window(paper_sweep, 10.0, 15.0)])
    assert np.all(e[2] < e[1]) and np.all(e[1] < e[0])


@pytest.mark.parametrize("which", ["paper", "faithful"])
def test_p7_worn_tyre_stiffer_but_less_grip(
    which: str, paper_sweep: Sweep, faithful_sweep: Sweep
) -> None:
    sw = paper_sweep if which == "paper" else faithful_sweep
    ratio = sw.state.fy / sw.column("fz")
    ch = characteristics(sw.alpha, sw.state.fy, sw.state.mz, sw.column("fz")[:, 0])
    i10 = int(np.argmin(np.abs(sw.alpha / DEG - 10)))
    low = window(sw, 0.05, 1.0)
    high = window(sw, 8.0, 15.0)
    for p in PRESSURES:
        n, w = sw.index(p, "new"), sw.index(p, "worn")
        assert ch.c_f_alpha[w] > ch.c_f_alpha[n]
        assert ch.peak_fy_fz[w] < ch.peak_fy_fz[n]
        assert ratio[w, i10] < ratio[n, i10]
        assert np.all(ratio[w, low] > ratio[n, low]) and np.all(ratio[w, high] < ratio[n, high])


@pytest.mark.parametrize("which", ["paper", "faithful"])
def test_p8_pressure_trends(which: str, paper_sweep: Sweep, faithful_sweep: Sweep) -> None:
    sw = paper_sweep if which == "paper" else faithful_sweep
    ratio = sw.state.fy / sw.column("fz")
    ch = characteristics(sw.alpha, sw.state.fy, sw.state.mz, sw.column("fz")[:, 0])
    for wear in ("new", "worn"):
        r = rows(sw, wear)
        assert np.all(np.diff(ch.c_f_alpha[r]) < 0)
        assert np.all(np.diff(ch.c_m_alpha[r]) < 0)
        assert np.all(np.diff(ch.peak_mz[r]) < 0)
        assert np.ptp(ratio[r][:, window(sw, 10.0, 15.0)], axis=0).max() <= 1e-3
        assert np.ptp(ch.peak_fy_fz[r]) < 0.02


def test_p9_large_error_only_below_2_deg(paper_sweep: Sweep, err: np.ndarray) -> None:
    over = np.abs(err) > 0.1
    assert over.any()
    assert np.all(paper_sweep.alpha[over.any(axis=0)] < 2.0 * DEG)


def test_p10_case_spread_small_slip_vs_large(paper_sweep: Sweep, err: np.ndarray) -> None:
    i = int(np.argmin(np.abs(paper_sweep.alpha / DEG - 0.5)))
    spread_small = np.ptp(err[:, i])
    spread_large = np.ptp(err[:, window(paper_sweep, 10.0, 15.0)], axis=0).max()
    assert spread_small >= 5 * spread_large


def test_faithful_config_reproduces_no_paper_error(faithful_sweep: Sweep) -> None:
    # docs/model.md 2.11: the estimator is exact for config F up to discretisation
    ev = evaluate(faithful_sweep, trail_form="sign-aware")
    assert np.abs(ev.err[:, window(faithful_sweep, 0.5, 15.0)]).max() <= 0.006
    i = faithful_sweep.index(2.4, "new")
    assert np.abs(ev.err[i, window(faithful_sweep, 0.25, 15.0)]).max() <= 0.006


def test_corrected_estimator_reduces_large_slip_error(paper_sweep: Sweep) -> None:
    ev = evaluate(paper_sweep)
    mid = window(paper_sweep, 2.0, 15.0)
    assert np.abs(ev.err_corrected[:, mid]).max() < np.abs(ev.err[:, mid]).max()


def test_mu_actual_formula() -> None:
    alpha = np.array([0.0, 10.0]) * DEG
    got = mu_actual(alpha, np.array(1.0), 0.03, np.array(16.7))
    assert got[0] == 1.0 and got[1] == pytest.approx(1 / (1 + 0.03 * 16.7 * np.sin(alpha[1])))


@pytest.fixture(scope="module")
def assessment() -> Assessment:
    return assess(load_preset("paper"))


def test_summary_has_every_check_and_all_pass(assessment: Assessment) -> None:
    data = summary(assessment)
    names = {c["name"] for c in data["checks"]}
    assert names == {f"P{i}" for i in range(1, 11)} | {f"I{i}" for i in range(3, 11)}
    failed = [c for c in data["checks"] if not c["pass"]]
    assert not failed, failed
    assert len(data["cases"]) == 6


def test_summary_measures_agree_with_direct_computation(
    assessment: Assessment, err: np.ndarray, paper_sweep: Sweep
) -> None:
    ev: Evaluation = assessment.evaluation
    np.testing.assert_allclose(ev.err, err, rtol=0, atol=1e-12, equal_nan=True)
    by = {c.name: c for c in assessment.checks}
    assert by["P1"].measured == pytest.approx(err[:, window(paper_sweep, 0.25, 1.5)].min())


def test_faithful_assessment_flags_missing_paper_features() -> None:
    checks = {c.name: c for c in assess(load_preset("faithful")).checks}
    assert not checks["P1"].passed and not checks["P4"].passed
    assert checks["P7"].passed and checks["P8"].passed
