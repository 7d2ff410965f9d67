"""Quasi-static driving scenarios: determinism, unloading of the inner wheel, ISO signs, rates,
the dry-wet-icy drive's friction and excitation per stretch, and the parameters' one definition."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from tiremu.estimator import estimate
from tiremu.sim.model import solve
from tiremu.sim.presets import load_preset
from tiremu.sim.scenarios import (
    SCENARIOS,
    DryWetIcy,
    ScenarioConfig,
    ScenarioResult,
    Setup,
    dry_wet_icy,
    friction_change,
    params,
    scenario,
    sine_steer,
    skid_pad,
)

DEG = np.pi / 180.0
G = 9.81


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


@pytest.fixture(scope="module")
def tour() -> ScenarioResult:
    return dry_wet_icy(ScenarioConfig(seed=3, instrumented=("FR",)))


def _steady(r: ScenarioResult, start: float, end: float) -> NDArray[np.bool_]:
    """Base steps on a stretch away from its ramps (t_ramp = 1 s before a slipperier one)."""
    return (r.t >= start + 0.05) & (r.t < end - DryWetIcy().t_ramp - 0.05)


def test_dry_wet_icy_has_the_road_friction_of_each_stretch(tour: ScenarioResult) -> None:
    d = DryWetIcy()
    assert [(s.name, s.mu) for s in d.surfaces()] == [("dry", 1.0), ("wet", 0.6), ("icy", 0.3)]
    delay = ScenarioConfig().vehicle.wheelbase / d.speed
    for wheel, lag in (("FR", 0.0), ("FL", 0.0), ("RR", delay), ("RL", delay)):
        mu0 = tour.truth[wheel]["mu0"]
        for s in d.surfaces(wheel):
            on = (tour.t >= s.start) & (tour.t < s.end)
            assert on.sum() > 700 and np.all(mu0[on] == s.mu), (wheel, s.name)
        changes = tour.t[np.flatnonzero(np.diff(mu0)) + 1]
        np.testing.assert_allclose(changes, [8.0 + lag, 16.0 + lag], atol=0.011)
    assert not tour.at_limit.any()


def test_dry_wet_icy_excites_each_surface_within_what_it_carries(tour: ScenarioResult) -> None:
    """Independent reference: the brush model (docs/model.md 1.1), where an axle carrying a_y at the
    friction mu has Fy / (mu Fz) = a_y / (mu g) = 1 - lambda^3 on both its wheels."""
    for s in DryWetIcy().surfaces():
        steady = _steady(tour, s.start, s.end) if s.name != "icy" else tour.t >= s.start
        for wheel in ("FL", "FR"):
            tr = tour.truth[wheel]
            use = s.a_y / (tr["mu"][steady] * G)
            assert np.all((use > 0.6) & (use < 0.9)), (s.name, use.min(), use.max())
            lam_brush = np.cbrt(1.0 - use)
            lam = tr["lam"][steady]
            assert np.all((lam >= 0.3) & (lam <= 0.75)), (s.name, wheel)
            np.testing.assert_allclose(lam, lam_brush, atol=0.04)
            # above the service's slip-angle floor (0.5 deg) with E1's margin of 0.1 deg
            alpha = np.abs(tr["slip_angle"][steady]) / DEG
            assert np.all(alpha >= 0.6), (s.name, wheel, alpha.min())


def test_dry_wet_icy_eases_off_before_a_slipperier_surface(tour: ScenarioResult) -> None:
    d = DryWetIcy()
    p = d.profile(ScenarioConfig().vehicle, 100.0)
    for old, new in zip(d.surfaces()[:-1], d.surfaces()[1:], strict=True):
        ramp = (p.t >= old.end - d.t_ramp) & (p.t < old.end)
        ay = np.abs(p.a_y[ramp])
        assert np.all(np.diff(ay) <= 1e-12) and ay[0] == pytest.approx(old.a_y, abs=0.05)
        assert np.abs(p.a_y[p.t >= old.end][0]) == pytest.approx(new.a_y)
        assert np.all(p.mu_front[ramp] == old.mu)  # the ramp lies on the grippier surface
    assert np.all(p.a_y < 0)  # clockwise: ISO a_y < 0


def test_scenario_parameters_parse_typed_values_over_the_defaults() -> None:
    drive, setup = scenario(
        "dry_wet_icy",
        {"mu_icy": "0.2", "clockwise": "false", "t_dry": "3", "noise": "0", "wear": "worn"},
    )
    assert drive == DryWetIcy(mu_icy=0.2, clockwise=False, t_dry=3.0)
    assert setup == Setup(noise=0.0, wear="worn")
    assert scenario("skid_pad", {}) == (SCENARIOS["skid_pad"](), Setup())


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"mu": "1"}, "mu: not a parameter of dry_wet_icy (valid: speed, mu_dry, mu_wet"),
        ({"mu_wet": "wet"}, "mu_wet=wet: expected a number > 0"),
        ({"mu_wet": "-0.1"}, "mu_wet=-0.1: expected a number > 0"),
        ({"mu_wet": "nan"}, "mu_wet=nan: expected a number > 0"),
        ({"t_ramp": "-1"}, "t_ramp=-1: expected a number >= 0"),
        ({"t_ramp": "5", "t_wet": "4"}, "t_ramp=5: must be shorter than every stretch"),
        ({"clockwise": "maybe"}, "clockwise=maybe: expected true or false"),
        ({"noise": "-1"}, "noise=-1: expected a number >= 0"),
        ({"wear": "half"}, "wear=half: wear must be 'new', 'worn' or a number in [0, 1]"),
    ],
)
def test_a_bad_parameter_names_the_key_and_what_is_valid(
    settings: dict[str, str], message: str
) -> None:
    with pytest.raises(ValueError) as err:
        scenario("dry_wet_icy", settings)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_an_unknown_scenario_lists_the_valid_ones() -> None:
    with pytest.raises(ValueError, match=r"nope: unknown scenario \(valid: skid_pad, sine_steer"):
        scenario("nope", {})


def test_every_parameter_is_described_and_the_defaults_build_the_drive() -> None:
    for cls in (*SCENARIOS.values(), Setup):
        ps = params(cls)
        assert ps and all(p.text and p.kind in (float, bool, str) for p in ps)
        assert cls() == cls(**{p.name: p.default for p in ps})
        for p in ps:  # the listed default parses back to itself
            assert p.parse(str(p.default)) == p.default


def test_setup_scales_the_noise_and_sets_the_tyre() -> None:
    cfg = Setup(pressure=2.0, wear="0.5", noise=2.0).apply(ScenarioConfig())
    assert (cfg.pressure, cfg.wear) == (2.0, "0.5")
    base = {s.name: s.noise for s in ScenarioConfig().sensors}
    for spec in cfg.sensors:
        assert spec.noise == {k: 2.0 * v for k, v in base[spec.name].items()}
    quiet = skid_pad(Setup(noise=0.0).apply(ScenarioConfig()), max_duration=1.0)
    tr = quiet.stream("FR", "transducer")
    np.testing.assert_allclose(tr.channels["fy"], np.interp(tr.t, quiet.t, quiet.truth["FR"]["fy"]))
