"""``tiremu tare`` and estimator.tare: offsets from a synthetic lifted-wheel log."""

from __future__ import annotations

import tomllib
from pathlib import Path

import can
import numpy as np
import pytest

from tiremu.cli import main
from tiremu.dbc import load_reference
from tiremu.estimator.calibration import LoadedRadius, load_calibration, parse_calibration
from tiremu.estimator.tare import (
    TareLimits,
    TareRefusedError,
    calibration_toml,
    tare,
)
from tiremu.replay.io import write_log

TRUE = {"fx": 12.0, "fy": -35.0, "fz": 80.0, "mx": 2.5, "my": -1.5, "mz": 0.8}
NOISE = {"fx": 10.0, "fy": 10.0, "fz": 20.0, "mx": 0.5, "my": 0.5, "mz": 0.5}
DT = 0.002  # 500 Hz
LIFT_END = 6.0  # s: lifted before, 4 kN on the ground after (standstill)


def _write(path: Path, wheel: str = "FR", seed: int = 1) -> Path:
    """A candump log: WFT_F/WFT_M frames of ``wheel`` at 500 Hz with known offsets."""
    db = load_reference()
    fm, mm = db.get_message_by_name(f"WFT_F_{wheel}"), db.get_message_by_name(f"WFT_M_{wheel}")
    rng = np.random.default_rng(seed)
    t0 = 1.7e9
    msgs = []
    for k in range(5000):
        t = t0 + k * DT
        load = 4000.0 if t - t0 > LIFT_END else 0.0
        v = {q: TRUE[q] + rng.normal(0.0, NOISE[q]) for q in TRUE}
        f = fm.encode({"Fx": v["fx"], "Fy": v["fy"], "Fz": v["fz"] + load})
        m = mm.encode({"Mx": v["mx"], "My": v["my"], "Mz": v["mz"]})
        for dt, mid, data in ((0.0, fm.frame_id, f), (0.0005, mm.frame_id, m)):
            msgs.append(
                can.Message(
                    timestamp=t + dt,
                    arbitration_id=mid,
                    is_extended_id=False,
                    data=data,
                    channel="can0",
                )
            )
    write_log(path, msgs)
    return path


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _write(tmp_path_factory.mktemp("tare") / "lift.log")


def test_lifted_stretch_gives_the_offsets_within_noise_over_sqrt_n(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cal.toml"
    rc = main(["tare", str(log), "--wheel", "FR", "--from", "1", "--to", "5", "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    cal = load_calibration(out, required=("FR",))  # the loader reads what tare wrote
    off = cal.wheel("FR").offsets
    n = 2000  # 4 s at 500 Hz
    for q, key in zip(TRUE, ("fx_n", "fy_n", "fz_n", "mx_nm", "my_nm", "mz_nm"), strict=True):
        assert abs(getattr(off, key) - TRUE[q]) <= 4.0 * NOISE[q] / np.sqrt(n), q
    text = out.read_text()
    assert "spread" in text and "n = 2001" in text  # the spread travels with the offsets


def test_loaded_stretch_is_refused_with_one_line(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cal.toml"
    rc = main(["tare", str(log), "--wheel", "FR", "--from", "7", "--to", "9", "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and not out.exists()
    assert err.count("\n") == 1 and "mean Fz = 4080 N" in err and "not lifted" in err


def test_named_channels_may_be_tared_on_the_ground_keeping_the_base(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = tmp_path / "base.toml"
    base.write_text(
        'covers = ["FR", "FL"]\n'
        "[wheels.FR]\ncamber_deg = -1.0\noutboard_offset_m = 0.055\n"
        "[wheels.FR.offsets]\nfx_n = 0.0\nfy_n = -12.0\nfz_n = 25.0\n"
        "mx_nm = 0.0\nmy_nm = 0.0\nmz_nm = 0.0\n"
        "[wheels.FR.mounting]\nroll_deg = 0.05\npitch_deg = -0.03\nyaw_deg = 0.0\n"
        "[wheels.FR.radius]\nfree_m = 0.316\nvertical_stiffness_n_per_m = 2.2e5\n"
        "[wheels.FL]\ncamber_deg = -1.1\noutboard_offset_m = 0.055\n"
        "[wheels.FL.offsets]\nfx_n = 1.0\nfy_n = 8.0\nfz_n = 18.0\n"
        "mx_nm = -0.5\nmy_nm = 0.0\nmz_nm = 0.2\n"
        "[wheels.FL.mounting]\nroll_deg = 0.0\npitch_deg = 0.02\nyaw_deg = -0.04\n"
        "[wheels.FL.radius]\nloaded_m = 0.3\n"
        '[wheels.FL.contact]\nlaw = "chord"\n'
    )
    out = tmp_path / "cal.toml"
    args = ["tare", str(log), "--wheel", "FR", "--from", "7", "--to", "9.5", "-o", str(out)]
    assert main([*args, "--channels", "fx,mx,my,mz", "--base", str(base)]) == 0
    new, old = load_calibration(out, required=("FR", "FL")), load_calibration(base, required=())
    fr = new.wheel("FR")
    n = 1250
    assert abs(fr.offsets.fx_n - TRUE["fx"]) <= 4 * NOISE["fx"] / np.sqrt(n)
    assert abs(fr.offsets.mz_nm - TRUE["mz"]) <= 4 * NOISE["mz"] / np.sqrt(n)
    assert (fr.offsets.fy_n, fr.offsets.fz_n) == (-12.0, 25.0)  # the load channels kept
    assert fr.mounting == old.wheel("FR").mounting and fr.radius == old.wheel("FR").radius
    assert new.wheel("FL") == old.wheel("FL")  # the other wheel unchanged, contact law too
    assert "note: on the ground Mx" in capsys.readouterr().err
    # fz named on the ground: refused, it would zero the load
    assert main([*args, "--channels", "fx,fz", "--force"]) == 2
    assert "would zero its load" in capsys.readouterr().err


def test_bad_input_gives_one_clear_line(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "c.toml")
    cases = [
        (["--wheel", "XX", "--from", "1", "--to", "2"], "--wheel"),
        (["--wheel", "FR", "--from", "3", "--to", "2"], "--from < --to"),
        (["--wheel", "FR", "--from", "1", "--to", "2", "--channels", "fq"], "--channels"),
        (["--wheel", "FL", "--from", "1", "--to", "2"], "no valid"),  # no FL frames
        (["--wheel", "FR", "--from", "20", "--to", "30"], "no valid"),  # past the end
    ]
    for extra, words in cases:
        assert main(["tare", str(log), *extra, "-o", out]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err, err
    assert main(["tare", str(tmp_path / "none.log"), "--wheel", "FR", "--from", "0",
                 "--to", "1", "-o", out]) == 2  # fmt: skip
    assert "no such file" in capsys.readouterr().err


def test_config_role_mapping_applies_the_axis_map(log: Path, tmp_path: Path) -> None:
    """With an SAE-mapped config the offsets come out in internal axes: fy, fz, my, mz flip."""
    src = (Path(__file__).parents[1] / "daemon" / "configs" / "tiremu.toml").read_text()
    cfg = tmp_path / "sae.toml"
    cfg.write_text(
        src.replace('axes = "iso"', 'axes = "sae"').replace(
            'signals = { mx = "Mx", my = "My", mz = "Mz" }',
            'axes = "sae"\nsignals = { mx = "Mx", my = "My", mz = "Mz" }',
        )
    )
    out = tmp_path / "cal.toml"
    args = ["tare", str(log), "--wheel", "FR", "--from", "1", "--to", "5", "-o", str(out)]
    assert main([*args, "--config", str(cfg)]) == 0
    off = load_calibration(out, required=("FR",)).wheel("FR").offsets
    assert abs(off.fx_n - TRUE["fx"]) < 1.0 and abs(off.mx_nm - TRUE["mx"]) < 0.05
    assert abs(off.fy_n + TRUE["fy"]) < 1.0 and abs(off.fz_n + TRUE["fz"]) < 2.0
    assert abs(off.my_nm + TRUE["my"]) < 0.05 and abs(off.mz_nm + TRUE["mz"]) < 0.05


def test_tare_math_refuses_spread_and_reports_standard_error() -> None:
    rng = np.random.default_rng(3)
    quiet = {q: rng.normal(1.0, 2.0, 400) for q in ("fx", "fy", "fz", "mx", "my", "mz")}
    t = tare(quiet)
    assert t.channels["fx"].samples == 400
    np.testing.assert_allclose(t.channels["fy"].stderr, np.std(quiet["fy"], ddof=1) / 20.0)
    moving = {**quiet, "mz": rng.normal(0.0, 8.0, 400)}
    with pytest.raises(TareRefusedError, match="spread of mz"):
        tare(moving)
    with pytest.raises(TareRefusedError, match=r"spread of fx is 2.* \(> 1 N\)"):
        tare(quiet, ("fx",), TareLimits(force_spread_max_n=1.0))
    assert tare(moving, ("fx",)).channels.keys() == {"fx"}


def test_calibration_toml_round_trips_through_the_loader() -> None:
    from tiremu.estimator.calibration import Calibration, MountingAngles, Offsets, WheelCalibration
    from tiremu.estimator.contact_load import ContactLoadModel

    wc = WheelCalibration(
        offsets=Offsets(1.25, -3.0, 40.0, 0.1, -0.2, 0.3),
        mounting=MountingAngles(0.05, -0.03, 0.01),
        outboard_offset_m=0.055,
        radius=LoadedRadius(free_m=0.316, vertical_stiffness_n_per_m=2.5e5),
        camber_deg=-1.0,
        contact=ContactLoadModel(
            law="power", exponent=0.6, free_radius_m=0.316, vertical_stiffness_n_per_m=2.5e5
        ),
    )
    cal = Calibration({"FR": wc}, description='a "quoted" one')
    text = calibration_toml(cal, notes={"FR": {"fx_n": "tared"}})
    back = parse_calibration(tomllib.loads(text), required=("FR",))
    assert back.wheel("FR") == wc and back.description == cal.description
