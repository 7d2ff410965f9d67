"""sim.faults: what the transducer reads for the scenario's contact loads, against hand-built
geometry (axis vectors of a cambered wheel, the hub moment r x F) rather than the chain."""

from __future__ import annotations

import numpy as np
import pytest

from tiremu.estimator.calibration import LoadedRadius, MountingAngles, Offsets
from tiremu.sim.errors import ParameterError
from tiremu.sim.faults import (
    SensorFaults,
    contact_loads,
    sensor_values,
    six_channel_sensors,
    transducer_values,
)
from tiremu.sim.scenarios import ScenarioConfig, skid_pad
from tiremu.sim.sensors import SensorSpec

TRUTH = {
    "fx": np.array([0.0, 300.0, -500.0]),
    "fy": np.array([-2500.0, 1800.0, 400.0]),
    "fz": np.array([4200.0, 3000.0, 5000.0]),
    "mz": np.array([20.0, -15.0, 3.0]),
}


def _wheel_axes_in_road(gamma_deg: float, wheel: str) -> tuple[np.ndarray, np.ndarray]:
    """y and z of a wheel whose top leans *outward* by gamma (ISO 8855), in road axes."""
    g = np.radians(gamma_deg)
    outward = np.array([0.0, -1.0, 0.0]) if wheel in ("FR", "RR") else np.array([0.0, 1.0, 0.0])
    z = np.cos(g) * np.array([0.0, 0.0, 1.0]) + np.sin(g) * outward  # top outward
    y = np.cross(z, np.array([1.0, 0.0, 0.0]))  # x_W = x_R; y = z x x
    return y, z


@pytest.mark.parametrize("wheel", ["FR", "FL"])
def test_camber_tilts_the_measured_forces_as_the_wheel_axes(wheel: str) -> None:
    gamma = 2.0
    f = SensorFaults(camber_deg=gamma)
    s = transducer_values(TRUTH, wheel, f)
    y, z = _wheel_axes_in_road(gamma, wheel)
    force = np.stack([TRUTH["fx"], TRUTH["fy"], TRUTH["fz"]], axis=1)
    np.testing.assert_allclose(s["fy"], force @ y, rtol=1e-12)
    np.testing.assert_allclose(s["fz"], force @ z, rtol=1e-12)
    np.testing.assert_allclose(s["fx"], TRUTH["fx"], atol=1e-9)
    moment = np.stack([np.zeros(3), np.zeros(3), TRUTH["mz"]], axis=1)
    np.testing.assert_allclose(s["mz"], moment @ z, rtol=1e-12)
    # about 70 N per degree at 4 kN: with its top outward the spin axis (y, pointing left)
    # rises on the inboard side, so the load reads as an inboard Fy (left on a right wheel)
    sign = 1.0 if wheel == "FR" else -1.0
    assert np.all(sign * (s["fy"] - TRUTH["fy"]) > 0.9 * np.sin(np.radians(gamma)) * 3000.0)


def test_offsets_add_and_the_hub_reads_the_lever_moments() -> None:
    off = Offsets(fx_n=5.0, fy_n=-40.0, fz_n=60.0, mx_nm=3.0, my_nm=-2.0, mz_nm=1.2)
    d, r_l = 0.055, 0.31
    f = SensorFaults(offsets=off, outboard_offset_m=d, radius=LoadedRadius(loaded_m=r_l))
    s = transducer_values(TRUTH, "FR", f)
    fx, fy, fz = TRUTH["fx"], TRUTH["fy"], TRUTH["fz"]
    # hub moment M_T = M_C + r x F with C at (0, d, -r_l) from the hub: on a right wheel
    # outboard is -y, so the wheel centre plane lies at +d from the outboard transducer
    np.testing.assert_allclose(s["fy"], fy + off.fy_n)
    np.testing.assert_allclose(s["fz"], fz + off.fz_n)
    np.testing.assert_allclose(s["mx"], d * fz + r_l * fy + off.mx_nm)
    np.testing.assert_allclose(s["my"], -r_l * fx + off.my_nm)
    np.testing.assert_allclose(s["mz"], TRUTH["mz"] - d * fx + off.mz_nm)  # the lever: d Fx


def test_pitch_mixes_the_hub_mx_into_mz() -> None:
    p, r_l = 0.1, 0.3
    f = SensorFaults(mounting=MountingAngles(pitch_deg=p))
    s = transducer_values(TRUTH, "FR", f)
    mx_w = r_l * TRUTH["fy"]  # at the hub, d = 0
    pr = np.radians(p)
    np.testing.assert_allclose(s["mz"], np.sin(pr) * mx_w + np.cos(pr) * TRUTH["mz"], rtol=1e-12)
    assert abs(s["mz"][0] - TRUTH["mz"][0]) > 1.0  # 0.1 deg of pitch: more than 1 Nm


def test_residuals_are_contact_forces_and_the_chain_inverts_exactly() -> None:
    f = SensorFaults(
        camber_deg=-1.2,
        mounting=MountingAngles(0.3, -0.05, 0.1),
        offsets=Offsets(1, 2, 3, 4, 5, 6),
        outboard_offset_m=0.05,
        residual_fy_n=60.0,
        residual_mz_nm=-1.5,
    )
    c = contact_loads(TRUTH, f)
    np.testing.assert_allclose(c["fy"], TRUTH["fy"] + 60.0)
    np.testing.assert_allclose(c["mz"], TRUTH["mz"] - 1.5)
    assert np.all(c["mx"] == 0.0) and np.all(c["my"] == 0.0)
    back = f.chain("FL").to_contact(transducer_values(TRUTH, "FL", f))
    for k in c:
        np.testing.assert_allclose(back[k], c[k], atol=1e-9)


def test_scenario_streams_carry_the_readings_and_truth_stays_at_the_contact() -> None:
    faults = {"FR": SensorFaults(camber_deg=-1.0, offsets=Offsets(fy_n=-40.0, mz_nm=1.0))}
    exact = SensorSpec("transducer", 100.0, {k: 0.0 for k in ("fx", "fy", "fz", "mx", "my", "mz")})
    clean = skid_pad(ScenarioConfig(sensors=(exact,)), max_duration=8.0)
    run = skid_pad(ScenarioConfig(sensors=(exact,), faults=faults), max_duration=8.0)
    for w in ("FR", "FL"):
        for k, v in clean.truth[w].items():
            np.testing.assert_array_equal(run.truth[w][k], v)
    fr = run.stream("FR", "transducer")
    expected = sensor_values(run, "FR", faults["FR"])
    for k in expected:
        np.testing.assert_allclose(fr.channels[k], np.interp(fr.t, run.t, expected[k]), atol=1e-9)
    assert abs(np.mean(fr.channels["fy"] - clean.stream("FR", "transducer").channels["fy"])) > 40
    fl_run, fl_clean = run.stream("FL", "transducer"), clean.stream("FL", "transducer")
    np.testing.assert_array_equal(fl_run.channels["fy"], fl_clean.channels["fy"])  # no faults


def test_faulty_wheel_needs_six_channels_and_plausible_faults() -> None:
    with pytest.raises(ParameterError, match="six_channel_sensors"):
        skid_pad(ScenarioConfig(faults={"FR": SensorFaults(camber_deg=1.0)}), max_duration=2.0)
    assert "mx" in next(s for s in six_channel_sensors() if s.name == "transducer").noise
    with pytest.raises(ParameterError, match="camber"):
        SensorFaults(camber_deg=15.0)
    with pytest.raises(ParameterError, match="outboard"):
        SensorFaults(outboard_offset_m=0.5)
