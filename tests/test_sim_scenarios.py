"""Quasi-static driving scenarios: determinism, unloading of the inner wheel, ISO signs, rates."""

from __future__ import annotations

import numpy as np
import pytest

from estimator import estimate
from sim.model import solve
from sim.presets import load_preset
from sim.scenarios import ScenarioConfig, ScenarioResult, friction_change, sine_steer, skid_pad

DEG = np.pi / 180.0


@pytest.fixture(scope="module")
def pad() -> ScenarioResult:
    return skid_pad(ScenarioConfig(seed=7))


def test_skid_pad_is_deterministic_for_a_seed(pad: ScenarioResult) -> None:
    again = skid_pad(ScenarioConfig(seed=7))
    other = skid_pad(ScenarioConfig(seed=8))
    a, b, c = (r.stream("FR", "transducer") for r in (pad, again, other))
    np.testing.assert_array_equal(a.channels["fy"], b.channels["fy"])
    np.testing.assert_array_equal(a.valid, b.valid)
    assert not np.array_equal(a.channels["fy"], c.channels["fy"])


def test_skid_pad_inner_front_wheel_unloads_and_slip_grows(pad: ScenarioResult) -> None:
    fr, fl = pad.truth["FR"], pad.truth["FL"]  # clockwise: right wheels inner
    assert fr["fz"][-1] < 0.5 * fr["fz"][0]
    assert np.all(np.diff(fr["fz"]) < 0) and np.all(np.diff(fl["fz"]) > 0)
    alpha = fr["slip_angle"]
    assert np.all(np.diff(alpha) >= -1e-12) and alpha[-1] > 4 * DEG  # gradual, up to the limit
    # contact length follows the load (vertical law), shorter on the unloaded wheel
    assert fr["a"][-1] < fr["a"][0] and np.all(np.diff(fr["a"]) < 0)


def test_skid_pad_iso_signs_and_force_balance(pad: ScenarioResult) -> None:
    fr, fl = pad.truth["FR"], pad.truth["FL"]
    assert np.all(fr["slip_angle"] > 0)  # clockwise: positive ISO slip angle
    assert np.all(fr["fy"] < 0) and np.all(fr["mz"][fr["slip_angle"] < 3 * DEG] > 0)
    veh = ScenarioConfig().vehicle
    l_r = veh.wheelbase - veh.cg_to_front
    v = fr["speed"]
    demand = veh.mass * (-(v * v) / 40.0) * l_r / veh.wheelbase
    np.testing.assert_allclose(fr["fy"] + fl["fy"], demand, rtol=2e-3, atol=5.0)


def test_scenario_truth_matches_the_model_directly(pad: ScenarioResult) -> None:
    preset = load_preset("faithful")
    fr = pad.truth["FR"]
    i = [len(fr["fz"]) // 3, len(fr["fz"]) - 1]
    tire = preset.tire(2.4, "new").with_(fz=fr["fz"][i], a=fr["a"][i], v_c=fr["speed"][i])
    s = solve(-fr["slip_angle"][i], tire, preset.options)  # Pacejka alpha = -alpha_ISO
    np.testing.assert_allclose(fr["fy"][i], s.fy, rtol=0.01)
    np.testing.assert_allclose(fr["mz"][i], s.mz, rtol=0.03, atol=0.3)


def test_sensor_rates_noise_and_dropouts(pad: ScenarioResult) -> None:
    duration = pad.t[-1] - pad.t[0]
    for sensor, rate in (("transducer", 500), ("slip", 250), ("pressure", 10), ("truth", 500)):
        s = pad.stream("FR", sensor)
        assert s.t.size == pytest.approx(duration * rate + 1, abs=1)
        np.testing.assert_allclose(np.diff(s.t), 1.0 / rate)
    tr = pad.stream("FR", "transducer")
    clean = np.interp(tr.t, pad.t, pad.truth["FR"]["mz"])
    assert np.std(tr.channels["mz"] - clean) == pytest.approx(0.5, rel=0.1)
    assert 0.0 < 1 - tr.valid.mean() < 0.01
    truth = pad.stream("FR", "truth")
    assert truth.valid.all()
    np.testing.assert_allclose(
        truth.channels["fz"], np.interp(truth.t, pad.t, pad.truth["FR"]["fz"])
    )


def test_estimator_recovers_truth_mu_on_the_skid_pad(pad: ScenarioResult) -> None:
    fr = pad.truth["FR"]
    e = estimate(fr["fy"], fr["fz"], fr["mz"], fr["a"])
    ok = fr["slip_angle"] > 2.5 * DEG
    assert ok.sum() > 10
    assert np.max(np.abs(e.mu[ok] - fr["mu"][ok])) < 0.03


def test_sine_steer_alternates_sides() -> None:
    r = sine_steer(ScenarioConfig(seed=1), duration=2.0)
    fl, fr = r.truth["FL"], r.truth["FR"]
    quarter = int(np.argmin(np.abs(r.t - 0.5)))  # a_y > 0: turning left, left wheels inner
    assert fl["fz"][quarter] < fr["fz"][quarter] and fl["slip_angle"][quarter] < 0
    three = int(np.argmin(np.abs(r.t - 1.5)))
    assert fl["fz"][three] > fr["fz"][three] and fl["slip_angle"][three] > 0


def test_friction_change_front_then_rear() -> None:
    r = friction_change(ScenarioConfig(seed=2), t_change=1.0, duration=2.0)
    fr, rr = r.truth["FR"], r.truth["RR"]
    before, after = r.t < 1.0, r.t > 1.5
    assert np.all(fr["mu0"][before] == 1.0) and np.all(fr["mu0"][after] == pytest.approx(0.6))
    assert np.all(np.abs(fr["slip_angle"][after]) > np.abs(fr["slip_angle"][before]).max())
    first_wet = lambda ch: r.t[np.argmax(ch["mu0"] < 1.0)]  # noqa: E731
    assert first_wet(rr) > first_wet(fr)
