"""Per-wheel calibration: the data model and the strict TOML loader."""

import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from tiremu.estimator.calibration import (
    LoadedRadius,
    MountingAngles,
    Offsets,
    load_calibration,
    parse_calibration,
    side_sign,
)

WHEEL = """
[wheels.{w}]
camber_deg = {camber}
outboard_offset_m = 0.055

[wheels.{w}.offsets]
fx_n = 1.5
fy_n = -80
fz_n = 20.0
mx_nm = 0.5
my_nm = 0.0
mz_nm = 2.0

[wheels.{w}.mounting]
roll_deg = {roll}
pitch_deg = 0.0
yaw_deg = -0.02

[wheels.{w}.radius]
{radius}
"""


def _text(wheels=("FR",), roll="0.06", radius="loaded_m = 0.3", camber="-1.0", covers=None):
    covers = list(wheels) if covers is None else covers
    head = f"covers = {covers!r}\n".replace("'", '"')
    body = "".join(WHEEL.format(w=w, roll=roll, radius=radius, camber=camber) for w in wheels)
    return head + body


def _load(tmp_path, monkeypatch, text, required=("FR",)):
    monkeypatch.chdir(tmp_path)
    Path("cal.toml").write_text(text)
    return load_calibration("cal.toml", required=required)


def _error(tmp_path, monkeypatch, text, required=("FR",)):
    with pytest.raises(ValueError) as info:
        _load(tmp_path, monkeypatch, text, required)
    message = str(info.value)
    assert "\n" not in message and message.startswith("cal.toml: ")
    return message


def test_a_valid_file(tmp_path, monkeypatch):
    cal = _load(tmp_path, monkeypatch, _text(("FR", "FL")), required=("FR", "FL"))
    fr = cal.wheel("FR")
    assert fr.offsets == Offsets(1.5, -80.0, 20.0, 0.5, 0.0, 2.0)
    assert isinstance(fr.offsets.fy_n, float)  # TOML integers become floats
    assert fr.mounting == MountingAngles(0.06, 0.0, -0.02)
    assert fr.radius == LoadedRadius(loaded_m=0.3)
    assert (fr.camber_deg, fr.outboard_offset_m) == (-1.0, 0.055)
    assert fr.contact.law == "de-hoogh"
    assert set(cal.wheels) == {"FR", "FL"} and cal.source == "cal.toml"


def test_the_example_in_the_docs_loads():
    doc = (Path(__file__).parents[1] / "docs" / "input-chain.md").read_text()
    block = re.search(r"```toml\n(.*?)```", doc, re.S)
    assert block is not None
    cal = parse_calibration(tomllib.loads(block.group(1)), required=("FR", "FL"))
    assert cal.wheel("FL").radius.free_m is not None
    # a spring radius also sets the contact-length law's r0 and k_z
    assert cal.wheel("FL").contact.free_radius_m == cal.wheel("FL").radius.free_m


def test_the_issue_s_example_message(tmp_path, monkeypatch):
    message = _error(tmp_path, monkeypatch, _text(roll="7.0"))
    assert message == (
        "cal.toml: wheels.FR.mounting.roll_deg = 7.0 is implausible (|angle| <= 5 deg)"
    )


def test_missing_required_wheel(tmp_path, monkeypatch):
    message = _error(tmp_path, monkeypatch, _text(("FR",)), required=("FR", "RR"))
    assert message == ("cal.toml: wheels.RR is missing (required: FR, RR; the file covers FR)")


def test_covers_and_tables_must_agree(tmp_path, monkeypatch):
    message = _error(tmp_path, monkeypatch, _text(("FR",), covers=["FR", "FL"]))
    assert message == "cal.toml: wheels.FL is missing (covers lists it)"
    message = _error(tmp_path, monkeypatch, _text(("FR", "RL"), covers=["FR"]))
    assert message == "cal.toml: wheels.RL is not listed in covers = ['FR']"
    message = _error(tmp_path, monkeypatch, _text(("FR",), covers=["FR", "XX"]))
    assert "covers: 'XX' is not a wheel" in message


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("covers =", 'colour = "red"\ncovers =', "colour is an unknown key"),
        ("camber_deg =", "toe_deg = 0.1\ncamber_deg =", "wheels.FR.toe_deg is an unknown key"),
        ("roll_deg =", "rol_deg = 0.0\nroll_deg =", "wheels.FR.mounting.rol_deg is an unknown"),
        ("fx_n =", "fx = 0.0\nfx_n =", "wheels.FR.offsets.fx is an unknown key"),
    ],
)
def test_unknown_keys(tmp_path, monkeypatch, old, new, expected):
    message = _error(tmp_path, monkeypatch, _text().replace(old, new, 1))
    assert expected in message


@pytest.mark.parametrize(
    ("radius", "expected"),
    [
        ("loaded_m = 0.6", "wheels.FR.radius.loaded_m = 0.6 is implausible (0.15 <= r_l <= 0.5 m)"),
        ("loaded_m = 0.1", "wheels.FR.radius.loaded_m = 0.1 is implausible"),
        ("loaded_m = nan", "wheels.FR.radius.loaded_m = nan is implausible"),
        ("free_m = 0.3", "wheels.FR.radius: radius needs loaded_m, or free_m and"),
        ("loaded_m = 0.3\nfree_m = 0.3\nvertical_stiffness_n_per_m = 2e5", "(not both)"),
        ("", "radius needs loaded_m"),
        ("free_m = 0.3\nvertical_stiffness_n_per_m = 10.0", "vertical_stiffness_n_per_m = 10.0"),
        ('loaded_m = "0.3"', "wheels.FR.radius.loaded_m = '0.3' must be a number"),
        ("loaded_m = true", "wheels.FR.radius.loaded_m = True must be a number"),
    ],
)
def test_radius_validation(tmp_path, monkeypatch, radius, expected):
    assert expected in _error(tmp_path, monkeypatch, _text(radius=radius))


def test_other_implausible_values(tmp_path, monkeypatch):
    assert "camber_deg = 12.0 is implausible" in _error(tmp_path, monkeypatch, _text(camber="12.0"))
    text = _text().replace("fy_n = -80", "fy_n = -8000")
    assert "wheels.FR.offsets.fy_n = -8000.0 is implausible (|offset| <= 2000 N)" in _error(
        tmp_path, monkeypatch, text
    )
    text = _text().replace("yaw_deg = -0.02\n", "")
    assert _error(tmp_path, monkeypatch, text) == "cal.toml: wheels.FR.mounting.yaw_deg is missing"


def test_contact_table(tmp_path, monkeypatch):
    base = _text()
    text = base + '\n[wheels.FR.contact]\nlaw = "power"\nexponent = 0.7\n'
    cal = _load(tmp_path, monkeypatch, text)
    assert (cal.wheel("FR").contact.law, cal.wheel("FR").contact.exponent) == ("power", 0.7)
    text = base + '\n[wheels.FR.contact]\nlaw = "power"\n'
    assert "wheels.FR.contact.exponent is missing" in _error(tmp_path, monkeypatch, text)
    text = base + '\n[wheels.FR.contact]\nlaw = "magic"\n'
    assert "wheels.FR.contact.law = 'magic' is unknown" in _error(tmp_path, monkeypatch, text)
    text = base + "\n[wheels.FR.contact]\nreference_load_n = 40.0\n"
    assert "wheels.FR.contact.reference_load_n = 40.0 is implausible" in _error(
        tmp_path, monkeypatch, text
    )


def test_invalid_toml(tmp_path, monkeypatch):
    assert "not valid TOML" in _error(tmp_path, monkeypatch, "covers = [")


def test_required_names_are_checked():
    with pytest.raises(ValueError, match="unknown wheel 'front'"):
        parse_calibration({"covers": [], "wheels": {}}, required=("front",))


def test_side_sign():
    assert [side_sign(w) for w in ("FL", "FR", "RL", "RR")] == [-1, 1, -1, 1]
    with pytest.raises(ValueError, match="unknown wheel"):
        side_sign("fr")


def test_loaded_radius():
    np.testing.assert_allclose(LoadedRadius(loaded_m=0.3).at_load([0.0, 5000.0]), [0.3, 0.3])
    spring = LoadedRadius(free_m=0.316, vertical_stiffness_n_per_m=2.0e5)
    np.testing.assert_allclose(spring.at_load([4000.0, -100.0]), [0.296, 0.316])


def test_data_model_validates_too():
    with pytest.raises(ValueError, match=r"mounting.pitch_deg = 6.0 is implausible"):
        MountingAngles(pitch_deg=6.0)
    with pytest.raises(ValueError, match="radius needs"):
        LoadedRadius()
