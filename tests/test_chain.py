"""The input chain sensor -> contact centre in road axes, against hand calculations and an
independent construction of the geometry from vectors (docs/input-chain.md)."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tiremu.estimator.axes import AxisMap
from tiremu.estimator.calibration import (
    WHEELS,
    Calibration,
    LoadedRadius,
    MountingAngles,
    Offsets,
    WheelCalibration,
)
from tiremu.estimator.chain import (
    CHANNELS,
    ChainSteps,
    InputChain,
    inclination,
    mounting_matrix,
    rot_x,
    rot_y,
    rot_z,
)

CONTACT = {"fx": -800.0, "fy": -2000.0, "fz": 4000.0, "mx": 15.0, "my": 30.0, "mz": 20.0}


def _cal(**kw):
    base = {
        "offsets": Offsets(),
        "mounting": MountingAngles(),
        "outboard_offset_m": 0.0,
        "radius": LoadedRadius(loaded_m=0.3),
        "camber_deg": 0.0,
    }
    base.update(kw)
    return WheelCalibration(**base)


def _chain(wheel="FR", **kw):
    return InputChain.from_calibration(_cal(**kw), wheel)


def _rodrigues(v, k, angle):
    """v turned by angle about the unit vector k (Rodrigues' formula)."""
    k = k / np.linalg.norm(k)
    return v * np.cos(angle) + np.cross(k, v) * np.sin(angle) + k * (k @ v) * (1 - np.cos(angle))


def _intrinsic(axes, roll, pitch, yaw):
    """Turn a triad (rows x, y, z) about its own x, then its new y, then its newest z."""
    x, y, z = axes
    y, z = _rodrigues(y, x, roll), _rodrigues(z, x, roll)
    x, z = _rodrigues(x, y, pitch), _rodrigues(z, y, pitch)
    x, y = _rodrigues(x, z, yaw), _rodrigues(y, z, yaw)
    return np.array([x, y, z])


def _reference_sensor(wheel, wc, contact, axes):
    """What the sensor reads, built from vectors in road axes (no code of estimator.chain).

    The wheel's z leans outward by the camber (outward is -y on the right, +y on the
    left); the wheel centre is r_l up the wheel's z from C; the transducer sits
    outboard_offset_m outboard along the spin axis; its axes are the wheel's turned
    intrinsically by roll, pitch, yaw.
    """
    right = wheel in ("FR", "RR")
    outward = np.array([0.0, -1.0, 0.0]) if right else np.array([0.0, 1.0, 0.0])
    g = np.deg2rad(wc.camber_deg)
    xw = np.array([1.0, 0.0, 0.0])
    zw = np.cos(g) * np.array([0.0, 0.0, 1.0]) + np.sin(g) * outward
    yw = np.cross(zw, xw)
    f = np.array([contact["fx"], contact["fy"], contact["fz"]])
    m_c = np.array([contact["mx"], contact["my"], contact["mz"]])
    fz_radial = f @ zw
    r_l = float(wc.radius.at_load(fz_radial))
    centre = r_l * zw
    spin_outboard = -yw if right else yw
    t = centre + wc.outboard_offset_m * spin_outboard
    m_t = m_c + np.cross(-t, f)  # moment about T = M_C + (C - T) x F, C at the origin
    m = wc.mounting
    tx, ty, tz = _intrinsic(
        np.array([xw, yw, zw]),
        np.deg2rad(m.roll_deg),
        np.deg2rad(m.pitch_deg),
        np.deg2rad(m.yaw_deg),
    )
    o = wc.offsets.as_array()
    internal = {
        "fx": f @ tx + o[0],
        "fy": f @ ty + o[1],
        "fz": f @ tz + o[2],
        "mx": m_t @ tx + o[3],
        "my": m_t @ ty + o[4],
        "mz": m_t @ tz + o[5],
    }
    return axes.inverse().apply(internal)


FULL = _cal(
    offsets=Offsets(12.0, -80.0, 35.0, 3.0, -1.5, 2.0),
    mounting=MountingAngles(0.8, -1.2, 2.5),
    outboard_offset_m=0.055,
    radius=LoadedRadius(free_m=0.316, vertical_stiffness_n_per_m=2.2e5),
    camber_deg=-1.7,
)


@pytest.mark.parametrize("wheel", WHEELS)
@pytest.mark.parametrize("convention", ["iso", "sae", "iso-mirrored"])
def test_whole_chain_against_independent_geometry(wheel, convention):
    axes = AxisMap.named(convention)  # applied at decode time, before the chain
    chain = InputChain.from_calibration(FULL, wheel)
    expected = _reference_sensor(wheel, FULL, CONTACT, axes)
    sensor = axes.inverse().apply(chain.to_sensor(CONTACT))
    for q in CHANNELS:
        assert float(sensor[q]) == pytest.approx(float(expected[q]), abs=1e-9)
    back = chain.to_contact(axes.apply(expected))
    for q in CHANNELS:
        assert float(back[q]) == pytest.approx(CONTACT[q], abs=1e-9)


angles = st.floats(-5.0, 5.0)
loads = st.floats(-5000.0, 5000.0)


@settings(max_examples=150, deadline=None)
@given(
    wheel=st.sampled_from(WHEELS),
    roll=angles,
    pitch=angles,
    yaw=angles,
    camber=st.floats(-10.0, 10.0),
    outboard=st.floats(-0.2, 0.2),
    fz=st.floats(0.0, 12000.0),
    others=st.lists(loads, min_size=5, max_size=5),
    spring=st.booleans(),
)
def test_round_trip_is_exact(wheel, roll, pitch, yaw, camber, outboard, fz, others, spring):
    radius = (
        LoadedRadius(free_m=0.32, vertical_stiffness_n_per_m=2.0e5)
        if spring
        else LoadedRadius(loaded_m=0.29)
    )
    wc = _cal(
        offsets=Offsets(5.0, -80.0, 20.0, 1.0, -2.0, 2.0),
        mounting=MountingAngles(roll, pitch, yaw),
        outboard_offset_m=outboard,
        radius=radius,
        camber_deg=camber,
    )
    chain = InputChain.from_calibration(wc, wheel)
    fx, fy, mx, my, mz = others
    contact = {"fx": fx, "fy": fy, "fz": fz, "mx": mx, "my": my, "mz": mz}
    back = chain.to_contact(chain.to_sensor(contact))
    for q in CHANNELS:
        assert abs(float(back[q]) - contact[q]) <= 1e-9
    sensor = {"fx": fx, "fy": fy, "fz": fz, "mx": mx, "my": my, "mz": mz}
    again = chain.to_sensor(chain.to_contact(sensor))
    for q in CHANNELS:
        assert abs(float(again[q]) - sensor[q]) <= 1e-9


def test_vectorised_over_samples_with_a_camber_signal():
    rng = np.random.default_rng(3)
    n = 500
    sensor = {q: rng.normal(0.0, 1000.0, n) for q in CHANNELS}
    camber = rng.uniform(-3.0, 3.0, n)
    chain = InputChain.from_calibration(FULL, "FL")
    out = chain.to_contact(sensor, camber_deg=camber)
    for i in (0, 17, n - 1):
        one = InputChain.from_calibration(replace(FULL, camber_deg=camber[i]), "FL")
        single = one.to_contact({q: sensor[q][i] for q in CHANNELS})
        for q in CHANNELS:
            assert out[q][i] == pytest.approx(float(single[q]), abs=1e-9)
    assert all(out[q].shape == (n,) for q in CHANNELS)
    back = chain.to_sensor(out, camber_deg=camber)
    for q in CHANNELS:
        np.testing.assert_allclose(back[q], sensor[q], atol=1e-9)


# --- each step against a hand calculation --------------------------------------------


def test_offsets_step():
    chain = _chain(offsets=Offsets(fy_n=80.0, mz_nm=-2.0))
    sensor = {**CONTACT, "fy": -2000.0 + 80.0, "mz": 20.0 - 2.0}
    out = chain.with_steps(transfer=False).to_contact(sensor)
    assert float(out["fy"]) == pytest.approx(-2000.0)
    assert float(out["mz"]) == pytest.approx(20.0)


def test_mounting_roll_mixes_fz_into_fy():
    """Rx(roll): Fy_W = cos(r) Fy_T - sin(r) Fz_T, Mz_W = sin(r) My_T + cos(r) Mz_T."""
    r = np.deg2rad(0.5)
    chain = _chain(mounting=MountingAngles(roll_deg=0.5)).with_steps(transfer=False)
    out = chain.to_contact({**CONTACT, "fy": 0.0})
    assert float(out["fy"]) == pytest.approx(-np.sin(r) * 4000.0)  # -34.9 N
    assert float(out["mz"]) == pytest.approx(np.sin(r) * 30.0 + np.cos(r) * 20.0)


def test_mounting_pitch_tilt_puts_mx_into_mz():
    """Issue: a 0.06 deg tilt puts about 1 Nm of a large Mx into Mz: Mz_W = -sin(p) Mx_T + ..."""
    p = np.deg2rad(0.06)
    chain = _chain(mounting=MountingAngles(pitch_deg=0.06)).with_steps(transfer=False)
    out = chain.to_contact({**CONTACT, "mx": 955.0, "mz": 0.0})
    assert float(out["mz"]) == pytest.approx(-np.sin(p) * 955.0)
    assert float(out["mz"]) == pytest.approx(-1.0, abs=0.01)
    assert float(out["fy"]) == pytest.approx(-2000.0)  # pitch leaves Fy alone


def test_mounting_yaw_mixes_fx_into_fy():
    y = np.deg2rad(1.0)
    chain = _chain(mounting=MountingAngles(yaw_deg=1.0)).with_steps(transfer=False)
    out = chain.to_contact(CONTACT)
    assert float(out["fy"]) == pytest.approx(np.sin(y) * -800.0 + np.cos(y) * -2000.0)
    assert float(out["mz"]) == pytest.approx(20.0)  # yaw leaves Mz alone


def test_mounting_order_is_roll_then_pitch_then_yaw():
    roll, pitch, yaw = np.deg2rad([30.0, -20.0, 40.0])
    r = mounting_matrix(roll, pitch, yaw)
    triad = _intrinsic(np.eye(3), roll, pitch, yaw)  # rows: the turned axes
    np.testing.assert_allclose(r, triad.T, atol=1e-14)  # columns: T's axes in W
    np.testing.assert_allclose(r, rot_x(roll) @ rot_y(pitch) @ rot_z(yaw), atol=1e-15)
    # the order matters at finite angles: the reverse order is a different rotation
    assert np.abs(r - rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)).max() > 0.05
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)


def test_transfer_spin_axis_offset_puts_d_fx_into_mz():
    """Mz_C = Mz_T + d Fx with d = +outboard on the right, -outboard on the left."""
    for wheel, d in (("FR", 0.05), ("FL", -0.05)):
        out = _chain(wheel, outboard_offset_m=0.05).to_contact({**CONTACT, "fx": -2000.0})
        assert float(out["mz"]) == pytest.approx(20.0 + d * -2000.0)  # -80 / +120 Nm
        assert float(out["fy"]) == -2000.0


def test_transfer_vertical_lever():
    """Mx_C = Mx_T - d Fz - r_l Fy, My_C = My_T + r_l Fx, Mz unchanged by r_l."""
    out = _chain(outboard_offset_m=0.05).to_contact(CONTACT)
    assert float(out["mx"]) == pytest.approx(15.0 - 0.05 * 4000.0 - 0.3 * -2000.0)
    assert float(out["my"]) == pytest.approx(30.0 + 0.3 * -800.0)
    out0 = _chain(outboard_offset_m=0.0).to_contact(CONTACT)
    assert float(out0["mz"]) == 20.0


def test_loaded_radius_from_the_radial_load():
    chain = _chain(radius=LoadedRadius(free_m=0.316, vertical_stiffness_n_per_m=2.0e5))
    out = chain.to_contact(CONTACT)
    r_l = 0.316 - 4000.0 / 2.0e5
    assert float(out["my"]) == pytest.approx(30.0 + r_l * -800.0)


@pytest.mark.parametrize(("wheel", "sign"), [("FR", 1), ("RR", 1), ("FL", -1), ("RL", -1)])
def test_camber_mixes_fz_into_fy_mirrored_between_sides(wheel, sign):
    """Top outward by 1 deg: Fy_R = cos(phi) Fy_W - sin(phi) Fz_W with phi = sign * gamma."""
    g = np.deg2rad(1.0)
    chain = _chain(wheel, camber_deg=1.0).with_steps(transfer=False)
    out = chain.to_contact({**CONTACT, "fy": 0.0, "mz": 0.0})
    assert float(out["fy"]) == pytest.approx(-sign * np.sin(g) * 4000.0)  # 70 N per degree
    assert abs(float(out["fy"])) == pytest.approx(69.8, abs=0.05)
    assert float(out["mz"]) == pytest.approx(sign * np.sin(g) * 30.0)  # My into Mz
    assert float(out["fz"]) == pytest.approx(np.cos(g) * 4000.0)
    assert float(inclination(1.0, wheel)) == pytest.approx(sign * g)


def test_camber_a_vertical_road_force_reads_as_lateral_in_wheel_axes():
    """Both sides, top outward: a purely vertical road force has Fy_W pointing inboard-up."""
    for wheel, inboard in (("FR", 1.0), ("FL", -1.0)):
        chain = _chain(wheel, camber_deg=2.0)
        s = chain.to_sensor({"fx": 0, "fy": 0, "fz": 4000, "mx": 0, "my": 0, "mz": 0})
        assert float(s["fy"]) == pytest.approx(inboard * 4000.0 * np.sin(np.deg2rad(2.0)))


def test_camber_signal_overrides_the_static_value():
    chain = _chain("FR", camber_deg=-2.0)
    with_signal = chain.to_contact(CONTACT, camber_deg=1.0)
    static_1 = _chain("FR", camber_deg=1.0).to_contact(CONTACT)
    for q in CHANNELS:
        assert float(with_signal[q]) == pytest.approx(float(static_1[q]))


# --- switching steps off -------------------------------------------------------------


def test_all_steps_off_is_the_identity():
    chain = InputChain.from_calibration(FULL, "FR")
    off = replace(chain, steps=ChainSteps.none())
    out = off.to_contact(CONTACT)
    assert {q: float(out[q]) for q in CHANNELS} == CONTACT
    assert {q: float(v) for q, v in off.to_sensor(CONTACT).items()} == CONTACT


@pytest.mark.parametrize(
    ("step", "neutral"),
    [
        ("offsets", {"offsets": Offsets()}),
        ("mounting", {"mounting": MountingAngles()}),
        ("camber", {"camber_deg": 0.0}),
    ],
)
def test_a_step_off_equals_its_neutral_calibration(step, neutral):
    sensor = _reference_sensor("FR", FULL, CONTACT, AxisMap.named("iso"))
    off = InputChain.from_calibration(FULL, "FR").with_steps(**{step: False})
    neutral_chain = InputChain.from_calibration(replace(FULL, **neutral), "FR")
    a, b = off.to_contact(sensor), neutral_chain.to_contact(sensor)
    for q in CHANNELS:
        assert float(a[q]) == pytest.approx(float(b[q]), abs=1e-12)
    # and the inverse with that step off is still its exact inverse
    back = off.to_sensor(a)
    for q in CHANNELS:
        assert float(back[q]) == pytest.approx(float(sensor[q]), abs=1e-9)


def test_transfer_off_leaves_the_moments_at_the_transducer():
    chain = _chain(outboard_offset_m=0.05).with_steps(transfer=False)
    out = chain.to_contact(CONTACT)
    assert (float(out["mx"]), float(out["my"]), float(out["mz"])) == (15.0, 30.0, 20.0)


def test_errors():
    with pytest.raises(KeyError, match="missing"):
        _chain().to_contact({"fx": 1.0})
    cal = Calibration({"FR": _cal()}, source="cal.toml")
    with pytest.raises(ValueError, match=r"cal.toml: wheels.FL is missing"):
        InputChain.from_calibration(cal, "FL")
    with pytest.raises(ValueError, match="unknown wheel"):
        InputChain.from_calibration(_cal(), "XX")
