"""The envelope harness (docs/envelope.md): it measures what it claims, on cases whose answer
is known, and ``tiremu sim envelope --quick`` writes the report."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tiremu.cli import main
from tiremu.sim.envelope import STEP_T, WARM_UP_S, Job, Run, execute
from tiremu.sim.envelope_checks import (
    check_c4,
    check_e4,
    check_e6,
    e2_bound,
    low_mu,
    mu_std_step,
    within,
)
from tiremu.sim.envelope_drives import (
    Offsets,
    Point,
    Segment,
    drive_truth,
    ramps,
    sampled,
    solve_points,
)
from tiremu.sim.envelope_run import Ticks
from tiremu.sim.sensors import NOISE_TYPES

EST = ("E1", "E2", "E3", "E4", "E5", "E6")


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("envelope")
    assert main(["sim", "envelope", "--quick", "-o", str(out)]) == 0
    return out, json.loads((out / "summary.json").read_text())


def _points(data: dict[str, Any], **want: Any) -> list[dict[str, Any]]:
    return [p for p in data["points"] if all(p[k] == v for k, v in want.items())]


def test_quick_report_has_every_check_and_figure(report):
    out, data = report
    names = [c["name"] for c in data["checks"]]
    assert all(any(n.startswith(e) for n in names) for e in EST)
    for c in data["checks"]:
        assert set(c) >= {"name", "finding", "measured", "bound", "pass"}
    json.loads((out / "summary.json").read_text(), parse_constant=pytest.fail)  # no NaN
    for png in ("coverage", "error", "noise", "tracking"):
        assert (out / f"envelope_{png}.png").stat().st_size > 10_000
    assert "E1 coverage" in (out / "report.md").read_text()


def test_noise_free_treadsim_drive_is_recovered_through_the_core(report):
    # config F recovers mu(V_b) within 0.002 (sim assess I9); the core adds its filter and
    # the frame's 0.001 step. A wrong truth alignment or sign would show far above that.
    _, data = report
    clean = _points(data, family="grid", config="new", noise=0.0, fx_fz=0.0)
    assert clean and all(p["valid_ticks"] > 50 for p in clean)
    assert max(p["max_abs_err"] for p in clean) <= 0.005


def test_the_old_2_deg_gate_misses_the_low_mu_band(report):
    # at mu = 0.3 the band 0.3 <= lambda <= 0.75 lies below 2 deg: none of it can be VALID
    _, data = report
    (old,) = _points(data, family="grid", config="old", noise=1.0, fx_fz=0.0, mu=0.3)
    (new,) = _points(data, family="grid", config="new", noise=1.0, fx_fz=0.0, mu=0.3)
    assert old["band_ticks"] > 30 and old["coverage_band"] == 0.0
    assert new["coverage_band"] > 0.5


def test_uncorrected_drive_force_error_is_measured(report):
    # Fx at the carcass offset Fy/KCL: about 0.1 in mu at mu = 1, |Fx|/Fz = 0.04 uncorrected
    _, data = report
    (old,) = _points(data, family="grid", config="old", noise=1.0, fx_fz=0.04, mu=1.0)
    assert old["p99_abs_err"] > 0.05
    assert data["combined_slip"]["uncorrected_p99_abs_err"]["0.04"] == old["p99_abs_err"]


def test_drive_force_at_the_shipped_fx_max_is_served(report):
    # the grid's level 0.04 equals the shipped gate: E3 judges VALID driven ticks
    _, data = report
    (new,) = _points(data, family="grid", config="new", noise=1.0, fx_fz=0.04, mu=1.0)
    assert new["valid_ticks"] > 20 and new["p99_abs_err"] <= new["bound"]


def test_the_service_is_configured_for_the_tyres_wear():
    # the worn tyre's contact is 11 % shorter than the new one's (Table 1): configured for
    # a new tyre, the estimate near the conditioning limit is far off; configured worn, it
    # is recovered as the new tyre is (within 0.005, see the noise-free test above)
    pt = Point("faithful", 1.0, 0.0, 4000.0, wear="worn")
    (c,) = solve_points([pt])
    segs = tuple(ramps([c], 1.5, WARM_UP_S))
    errs = {}
    for wear in ("", "new"):
        (r,) = execute(Job("variant", ("worn",), (pt,), segs, 0.0, "new", configured_wear=wear))
        errs[wear] = float(np.max(np.abs(r.err[r.ticks.valid])))
    assert errs[""] <= 0.005 < e2_bound("faithful", 1.0) < errs["new"]


def test_drive_force_points_hold_their_fx_and_sensor_errors_are_applied():
    (c,) = solve_points([Point("faithful", 1.0, 0.05, 4000.0)])
    assert np.allclose(c.fx / 4000.0, 0.05, atol=0.005)
    truth = drive_truth(ramps([c], 1.0, 0.2))
    for off in (Offsets(flip="mz", mz0=1.0), Offsets(lever=0.005)):
        result = sampled(truth, 0.0, 0, off)
        wft = result.stream("FR", "transducer")
        mz = np.interp(wft.t, truth.t, truth.mz)
        fx = np.interp(wft.t, truth.t, truth.fx)
        want = -mz + 1.0 if off.flip else mz + 0.005 * fx
        assert np.allclose(wft.channels["mz"], want, atol=1e-9)


def _run(
    family: str,
    t: np.ndarray,
    mu: np.ndarray,
    std: np.ndarray,
    mu_act: np.ndarray,
    segments: tuple[Segment, ...] = (),
    noise: float = 1.0,
    raw: tuple[np.ndarray, np.ndarray] | None = None,
) -> Run:
    """A synthetic run of VALID ticks; ``raw``: the unrounded (mu, mu_std), else the same."""
    n = t.size
    mu_raw, std_raw = (mu, std) if raw is None else raw
    ticks = Ticks(
        t, mu, std, np.full(n, 0.005), np.full(n, 2), np.zeros(n, dtype=np.int64), mu_raw, std_raw
    )
    nan = np.full(n, np.nan)
    return Run(
        family,
        "synthetic",
        Point("brush", 1.0),
        noise,
        "new",
        Offsets(),
        segments,
        ticks,
        mu_act,
        nan,
        nan,
        nan,
    )


def test_calibration_shares_of_gaussian_errors_are_the_normal_ones():
    (c,) = solve_points([Point("brush", 1.0)])
    segs = (Segment(c, -0.02, -0.02, 200.0),)  # one band, 20 000 ticks
    t = np.arange(20_000) * 0.01
    rng = np.random.default_rng(7)
    std = np.full(t.size, 0.01)
    clean = _run("calib", t, np.full(t.size, 1.0), std, t, segs, noise=0.0)
    noisy = _run("calib", t, 1.0 + 0.01 * rng.standard_normal(t.size), std, t, segs)
    chk, table = check_e4([noisy, clean])
    (band,) = table.values()
    assert band["n"] == 1995  # every 10th tick (0.1 s) of the hold after its first 0.5 s
    assert abs(band["within_1_sigma"] - 0.683) < 0.03
    assert abs(band["within_2_sigma"] - 0.954) < 0.015
    assert not chk.passed and "not run: white x0.5" in chk.finding
    every = [replace(noisy, kind=k, noise=lvl) for k in NOISE_TYPES for lvl in (0.5, 1.0, 2.0)]
    assert check_e4([*every, clean])[0].passed


def test_unquantised_check_sees_what_the_frame_rounding_hides():
    # sigma 0.0008 (the frame sends 0.002): decoded, nearly every error lies within 1
    # mu_std and E4 fails; on the unrounded values (C4) the shares are the normal ones
    (c,) = solve_points([Point("brush", 1.0)])
    segs = (Segment(c, -0.02, -0.02, 200.0),)
    t = np.arange(20_000) * 0.01
    rng = np.random.default_rng(11)
    sigma = np.full(t.size, 0.0008)
    d = sigma * rng.standard_normal(t.size)
    sent = np.full(t.size, mu_std_step())
    clean = _run("calib", t, np.full(t.size, 1.0), sent, t, segs, 0.0, (np.ones(t.size), sigma))
    noisy = _run("calib", t, np.round(1.0 + d, 3), sent, t, segs, 1.0, (1.0 + d, sigma))
    every = [replace(noisy, kind=k, noise=lvl) for k in NOISE_TYPES for lvl in (0.5, 1.0, 2.0)]
    decoded, table = check_e4([*every, clean])
    unquantised, raw_table = check_c4([*every, clean])
    assert not decoded.passed and "at resolution" in decoded.finding
    assert unquantised.passed and unquantised.name.startswith("C4")
    band = next(iter(raw_table.values()))
    assert abs(band["within_1_sigma"] - 0.683) < 0.035 and band["median_mu_std"] == 0.0008
    assert next(iter(table.values()))["within_1_sigma"] > 0.95


def test_the_core_reports_its_unrounded_mu_std_next_to_the_frame():
    # the frame's MuStd is the unrounded value rounded up to its 0.002 step, never 0;
    # its mu the unrounded one to the nearest 0.001
    pt = Point("brush", 1.0)
    (c,) = solve_points([pt])
    segs = tuple(ramps([c], 1.5, WARM_UP_S))
    (r,) = execute(Job("grid", ("brush",), (pt,), segs, 1.0, "new", seed=3))
    v = r.ticks.valid
    step = mu_std_step()
    raw, sent = r.ticks.mu_std_raw[v], r.ticks.mu_std[v]
    assert v.sum() > 50 and np.all(raw > 0.0)
    assert np.all(sent >= raw - 1e-12) and np.all(sent < np.maximum(raw, 1e-12) + step + 1e-9)
    assert np.all(np.abs(r.ticks.mu[v] - r.ticks.mu_raw[v]) <= 0.0005 + 1e-9)
    assert np.all(np.isnan(r.ticks.mu_raw[np.isnan(r.ticks.mu)]))


def test_a_tie_counts_half_within():
    # decoded errors are multiples of 0.001 and k mu_std of 0.002: an error exactly at the
    # limit is as likely inside as outside it
    d = np.array([0.0, 0.001, -0.002, 0.003])
    std = np.full(4, 0.002)
    assert within(d, std, 1.0) == pytest.approx((1 + 1 + 0.5 + 0) / 4)
    assert within(d, std, 2.0) == 1.0
    assert math.isnan(within(d[:0], std[:0], 1.0))


def test_low_mu_names_the_lowest_mu_served():
    def row(mu: float, err: float) -> dict[str, Any]:
        b = e2_bound("faithful", mu)
        return {
            "family": "low_mu",
            "mu": mu,
            "label": f"mu={mu:g}",
            "valid_ticks": 50,
            "p99_abs_err": err * b,
            "bound": b,
        }

    # mu 0.3 fails, 0.2 passes: 0.2 is not the lowest served, since 0.3 above it is not
    chk, info = low_mu([row(0.2, 0.5), row(0.3, 1.5), row(0.5, 0.9)])
    assert info["lowest_mu_served"] == 0.5 and not chk.passed
    chk, info = low_mu([row(0.2, 0.5), row(0.3, 0.8)])
    assert info["lowest_mu_served"] == 0.2 and chk.passed


def test_tracking_check_times_the_first_close_estimate():
    t = np.round(np.arange(800) * 0.01, 10)
    truth = np.where((t >= STEP_T[0]) & (t < STEP_T[1]), 0.5, 1.0)
    # the estimate follows each step from 0.13 s on (ticks every 0.01 s), VALID throughout
    est = np.where((t >= STEP_T[0] + 0.125) & (t < STEP_T[1] + 0.125), 0.5, 1.0)
    chk, info = check_e6([_run("step", t, est, np.full(t.size, 0.01), truth)])
    delays = [v["first_close_valid_s"] for v in info.values()]
    assert np.allclose(delays, 0.13, atol=1e-9)
    # the old value, VALID after the step with an age (5 ms) that does not reach back: stray
    assert [v["stray_valid_ticks"] for v in info.values()] == [12, 12]
    assert chk.passed is False and math.isclose(chk.measured[0], 0.13, abs_tol=1e-9)


def test_envelope_bad_workers_is_one_line(tmp_path, capsys):
    assert main(["sim", "envelope", "--quick", "--workers", "0", "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--workers" in err[0]
