"""The input-chain sensitivity study and its acceptance scenario.

References independent of the study's code: the rows of docs/model.md 3.3's mechanism table
(config F), a closed-form full-sliding error for camber, and, for the acceptance scenario,
an estimate built here from the sampled (noisy) transducer streams.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tiremu.cli import main
from tiremu.estimator import EstimatorConfig, Status, estimate
from tiremu.estimator.chain import ChainSteps, InputChain
from tiremu.estimator.contact_load import ContactLoadModel, contact_half_length_at_load
from tiremu.sim.assessment import mu_actual
from tiremu.sim.faults import sensor_values
from tiremu.sim.model import solve
from tiremu.sim.presets import load_preset
from tiremu.sim.scenarios import ScenarioConfig, ScenarioResult
from tiremu.sim.sensitivity import (
    TOL_2,
    TOL_3,
    SensitivityReport,
    acceptance_scenario,
    matched_contact_law,
    run_sensitivity,
)

DEG = np.pi / 180.0
ACCEPTED = (int(Status.VALID), int(Status.FULL_SLIDING))


@pytest.fixture(scope="module")
def report() -> SensitivityReport:
    return run_sensitivity()


@pytest.fixture(scope="module")
def scenario() -> tuple[ScenarioResult, ScenarioConfig]:
    return acceptance_scenario(seed=3)


def _curve(report: SensitivityReport, study: str, label_start: str):  # type: ignore[no-untyped-def]
    st = next(s for s in report.studies if s.key == study)
    return next(c for c in st.curves if c.label.startswith(label_start))


# docs/model.md 3.3, config F (faithful, new, 2.4 bar): mu_err at 0.25, 0.5, 1, 2, 4, 8, 10, 15 deg
SPEC_33 = {
    ("camber", "clean"): [0.005, 0.002, -0.001, -0.001, -0.001, 0.000, 0.000, 0.000],
    ("fy_offset", "Fy0 = +80 N, ignored"): [0.721, 0.418, 0.124, 0.002, -0.02, -0.02, -0.02, -0.02],
    ("mz_offset", "Mz0 = +2 Nm, ignored"): [0.856, 0.611, 0.283, 0.087, 0.023, 0.0, 0.0, 0.0],
    ("contact_length", "a +5 %"): [0.460, 0.282, 0.140, 0.050, 0.007, 0.0, 0.0, 0.0],
    ("contact_length", "a -5 %"): [-29.9, -0.804, -0.230, -0.067, -0.010, 0.0, 0.0, 0.0],
}  # fmt: skip
SPEC_ALPHA = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 10.0, 15.0)


@pytest.mark.parametrize("key", list(SPEC_33))
def test_single_faults_reproduce_spec_33(report: SensitivityReport, key: tuple[str, str]) -> None:
    """Fy +80 N, |Mz| 2 Nm too small, a +-5 %: the mechanism table's rows (Fy > 0, Mz < 0)."""
    c = _curve(report, *key)
    for a, want in zip(SPEC_ALPHA, SPEC_33[key], strict=True):
        tol = 0.1 if abs(want) > 10 else 1.2e-3  # the table gives 3 decimals (3 digits)
        assert c.at(a) == pytest.approx(want, abs=tol), a


def test_compensated_curves_equal_the_clean_case(report: SensitivityReport) -> None:
    clean = report.studies[0].curves[0]
    for st in report.studies:
        for c in st.curves:
            if c.kind == "compensated" and st.key != "load":
                np.testing.assert_allclose(c.err, clean.err, atol=1e-9, err_msg=c.label)
                assert c.check(st.key, "", "").passed


def test_ignored_camber_in_full_sliding_matches_the_tilted_projection(
    report: SensitivityReport,
) -> None:
    """At full sliding mu_est = |Fy_W|/Fz_W with Fy_W = c Fy + s Fz, Fz_W = c Fz - s Fy."""
    preset = load_preset("faithful")
    tire = preset.tire(2.4, "new")
    al = 15.0 * DEG
    st = solve(al, tire, preset.options)
    fy, fz = float(np.asarray(st.fy)), float(np.asarray(tire.fz))
    mu_act = float(mu_actual(np.asarray(al), np.asarray(tire.mu0), preset.options.a_mu,
                             np.asarray(tire.v_c)))  # fmt: skip
    phi = 1.0 * DEG  # FR: phi = +gamma
    fy_w = np.cos(phi) * fy + np.sin(phi) * fz
    fz_w = np.cos(phi) * fz - np.sin(phi) * fy
    c = _curve(report, "camber", "γ = +1°, ignored")
    assert c.at(15.0) == pytest.approx(mu_act - abs(fy_w) / fz_w, abs=2e-4)
    assert c.at(15.0) == pytest.approx(-np.sin(phi) * (1 + (fy / fz) ** 2), abs=3e-3)


def _noisy_errors(
    result: ScenarioResult, cfg: ScenarioConfig, wheel: str, chain_on: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """mu_err per transducer sample from the sampled (noisy, with dropouts) stream."""
    s = result.stream(wheel, "transducer")
    ok = s.valid
    sensor = {k: v[ok] for k, v in s.channels.items()}
    t = s.t[ok]
    faults = cfg.faults[wheel]
    if chain_on:
        law = matched_contact_law(cfg.preset, cfg.pressure, str(cfg.wear))
        chain = InputChain.from_calibration(faults.calibration(law), wheel)
    else:
        law = ContactLoadModel(law="fixed")
        chain = InputChain.from_calibration(faults.calibration(), wheel, steps=ChainSteps.none())
    c = chain.to_contact(sensor)
    a = contact_half_length_at_load(c["fz"], cfg.pressure, str(cfg.wear), law).a
    est = estimate(c["fy"], c["fz"], c["mz"], a, EstimatorConfig())
    truth = result.truth[wheel]
    alpha = np.interp(t, result.t, np.abs(truth["slip_angle"])) / DEG
    mu = np.interp(t, result.t, truth["mu"])
    return alpha, mu - est.mu, est.status


def test_acceptance_chain_on_stays_within_the_clean_tolerance(
    scenario: tuple[ScenarioResult, ScenarioConfig],
) -> None:
    """Camber, offsets, mounting tilt, lever and load transfer, chain configured correctly."""
    result, cfg = scenario
    law = matched_contact_law(cfg.preset, cfg.pressure, str(cfg.wear))
    for wheel, faults in cfg.faults.items():
        truth = result.truth[wheel]
        c = InputChain.from_calibration(faults.calibration(law), wheel).to_contact(
            sensor_values(result, wheel, faults)
        )
        a = contact_half_length_at_load(c["fz"], cfg.pressure, str(cfg.wear), law).a
        est = estimate(c["fy"], c["fz"], c["mz"], a)
        alpha = np.abs(truth["slip_angle"]) / DEG
        ok = np.isin(est.status, ACCEPTED)
        err = np.abs(truth["mu"] - est.mu)
        assert np.count_nonzero(ok & (alpha >= 2.0)) > 0.95 * np.count_nonzero(alpha >= 2.0)
        assert err[ok & (alpha >= 2.0)].max() <= TOL_2
        assert err[ok & (alpha >= 3.0)].max() <= TOL_3
        # and on the noisy 500 Hz stream: the median per 0.5 deg bin
        al, e, st = _noisy_errors(result, cfg, wheel, chain_on=True)
        for lo in np.arange(2.0, al.max() - 0.5, 0.5):
            m = (al >= lo) & (al < lo + 0.5) & np.isin(st, ACCEPTED)
            assert abs(np.median(e[m])) <= (TOL_2 if lo < 3.0 else TOL_3), (wheel, lo)


def test_acceptance_chain_off_shows_the_combined_case_errors(
    report: SensitivityReport, scenario: tuple[ScenarioResult, ScenarioConfig]
) -> None:
    """The noisy stream, chain off, follows the report's combined chain-off curve."""
    result, cfg = scenario
    outside = False
    for cw in report.combined:
        al, e, st = _noisy_errors(result, cfg, cw.wheel, chain_on=False)
        pred = cw.chain_off
        for lo in np.arange(2.0, al.max() - 0.5, 0.5):
            m = (al >= lo) & (al < lo + 0.5) & np.isin(st, ACCEPTED)
            if m.sum() < 50:
                continue
            centre = float(np.median(al[m]))
            assert np.median(e[m]) == pytest.approx(pred.at(centre), abs=0.02), (cw.wheel, lo)
        outside |= pred.max_abs(2.0, 15.0) > TOL_2
        on = cw.chain_on
        assert on.max_abs(2.0, 15.0) <= TOL_2 and on.max_abs(3.0, 15.0) <= TOL_3
    assert outside  # the faults matter: without the chain the tolerance is broken


def test_errors_do_not_simply_add(report: SensitivityReport) -> None:
    fr = next(cw for cw in report.combined if cw.wheel == "FR")
    assert fr.gap() > 0.02
    manual = fr.clean.err + sum(s.err - fr.clean.err for s in fr.singles)
    np.testing.assert_allclose(fr.superposition.err, manual, equal_nan=True)


def test_sensitivity_cli_writes_figures_and_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["sim", "sensitivity", "-o", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "summary.json").read_text())
    assert data["compensated_pass"] is True
    for check in data["checks"]:
        assert {"name", "measured", "bound", "pass"} <= set(check)
    names = {c["name"]: c for c in data["checks"]}
    assert not names["lever: d = 55 mm, Fx = +0.02 Fz, ignored"]["pass"]
    assert names["combined FR: all faults, chain compensates"]["pass"]
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert "sensitivity_combined.png" in pngs and len(pngs) == 10
    assert "compensated and clean cases pass" in capsys.readouterr().out
