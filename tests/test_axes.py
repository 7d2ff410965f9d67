"""Axis maps into the internal ISO 8855 convention (docs/can-interface.md section 2)."""

import numpy as np
import pytest

from tiremu.estimator.axes import CONVENTIONS, QUANTITIES, AxisMap


def _state():
    """A physical state in ISO axes: right-turning load, alpha > 0 -> Fy < 0, Mz > 0."""
    return {
        "fx": 50.0,
        "fy": -2000.0,
        "fz": 4000.0,
        "mx": 600.0,
        "my": -30.0,
        "mz": 20.0,
        "vx": 20.0,
        "vy": 0.7,
        "alpha": np.arctan2(0.7, 20.0),
    }


def test_sae_is_a_rotation_about_x():
    sae = AxisMap.named("sae").inverse().apply(_state())
    assert sae["fz"] < 0  # z down: the road pushes the tyre up
    assert sae["fy"] > 0 and sae["mz"] < 0
    assert sae["fx"] == 50.0 and sae["mx"] == 600.0
    # x_pa = -Mz/(a Fy) is the same in every right-handed frame (docs/model.md 0)
    assert -sae["mz"] / sae["fy"] == pytest.approx(-20.0 / -2000.0)


def test_pacejka_flips_only_the_slip_angle():
    p = AxisMap.named("pacejka").inverse().apply(_state())
    assert p["alpha"] < 0 and p["fy"] == -2000.0 and p["mz"] == 20.0


def test_mirrored_left_wheel_is_a_reflection():
    m = AxisMap.named("iso-mirrored").inverse().apply(_state())
    assert (m["fy"], m["mx"], m["my"], m["mz"]) == (2000.0, -600.0, -30.0, -20.0)


@pytest.mark.parametrize("name", CONVENTIONS)
def test_round_trip(name):
    axes = AxisMap.named(name)
    back = axes.apply(axes.inverse().apply(_state()))
    for q in QUANTITIES:
        assert back[q] == pytest.approx(_state()[q])


def test_slip_angle_is_consistent_with_velocities_in_every_convention():
    for name in ("iso", "sae", "iso-mirrored"):
        s = AxisMap.named(name).inverse().apply(_state())
        assert float(np.arctan2(s["vy"], s["vx"])) == pytest.approx(float(s["alpha"]))


def test_overrides_and_errors():
    axes = AxisMap.from_spec("iso", {"fy": "-fy", "mz": "+mz"})
    assert axes.apply({"fy": 1.0})["fy"] == -1.0
    with pytest.raises(ValueError, match="unknown axis convention"):
        AxisMap.named("nasa")
    with pytest.raises(ValueError, match="used twice"):
        AxisMap.from_spec("iso", {"fy": "fx"})
    with pytest.raises(ValueError, match="unknown quantity"):
        AxisMap.from_spec("iso", {"fw": "fx"})
