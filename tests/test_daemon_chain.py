"""The service with an input chain: hub-mounted, tilted, offset transducers on a cambered
wheel. Frames are built by the chain's exact inverse from brush-model contact forces; the
service, configured with the same calibration, must recover mu as if measured at the patch."""

from __future__ import annotations

import tomllib

import can
import numpy as np
import pytest

from tests.brush_frames import C_P, decode_estimate, message
from tests.daemon_configs import config_text
from tiremu.daemon.config import load_config, load_databases
from tiremu.daemon.core import Core
from tiremu.estimator import brush_forces
from tiremu.estimator.calibration import parse_calibration
from tiremu.estimator.chain import InputChain
from tiremu.estimator.combined_slip import carcass_lateral_stiffness
from tiremu.estimator.contact_load import contact_half_length_at_load

CALIBRATION = """
covers = ["FR"]
[wheels.FR]
camber_deg = -1.5
outboard_offset_m = 0.055
[wheels.FR.offsets]
fx_n = 30.0
fy_n = -80.0
fz_n = 60.0
mx_nm = 8.0
my_nm = -3.0
mz_nm = 2.0
[wheels.FR.mounting]
roll_deg = 0.4
pitch_deg = -0.3
yaw_deg = 0.2
[wheels.FR.radius]
loaded_m = 0.300
"""


def _sensor_frames(chain: InputChain, alpha_deg: float, mu: float, fz: float) -> list[can.Message]:
    a = float(contact_half_length_at_load(fz, 2.4, "new").a)
    f = brush_forces(np.deg2rad(alpha_deg), mu, fz, a, C_P)
    fx = 0.03 * fz  # within the default fx_max (0.04 Fz)
    # the moment at the contact centre carries Fx at the carcass offset Fy/KCL(2.4 bar)
    # (docs/combined-slip.md), which the service takes out again after the chain
    mz = float(f.mz) - fx * float(f.fy) / float(carcass_lateral_stiffness(2.4))
    contact = {"fx": fx, "fy": float(f.fy), "fz": fz, "mx": 0.0, "my": 0.0, "mz": mz}
    s = {k: float(v) for k, v in chain.to_sensor(contact).items()}
    return [
        message("WFT_F_FR", Fx=s["fx"], Fy=s["fy"], Fz=s["fz"]),
        message("WFT_M_FR", Mx=s["mx"], My=s["my"], Mz=s["mz"]),
        message("SLIP_FR", Speed=20.0, Vx=20.0, Vy=0.0, SlipAngle=alpha_deg),
    ]


def _run(tmp_path, with_calibration: bool, alpha_deg: float, mu: float, fz: float) -> dict:
    cal_path = tmp_path / "cal.toml"
    cal_path.write_text(CALIBRATION)
    head = 'calibration = "cal.toml"\n' if with_calibration else ""
    path = tmp_path / "tiremu.toml"
    path.write_text(head + config_text(wheels=("FR",)))
    cfg = load_config(path)
    core = Core(cfg, load_databases(cfg.buses), 0)
    core.bus_opened(0, "meas")
    calibration = parse_calibration(tomllib.loads(CALIBRATION), required=["FR"])
    chain = InputChain.from_calibration(calibration, "FR")
    frames = _sensor_frames(chain, alpha_deg, mu, fz)
    last = None
    for k in range(1, 251):
        t = k * 2_000_000
        for m in frames[: 2 if k % 2 else 3]:
            core.frame(t, "meas", m)
        if k % 5 == 0:
            out = core.tick(t)
            for f in out:
                core.send_result(t, f.arbitration_id, True)
            last = decode_estimate(out[0].data)
    assert last is not None
    return last


@pytest.mark.parametrize(("alpha", "mu", "fz"), [(3.0, 0.9, 4000.0), (4.0, 1.0, 2500.0)])
def test_chain_configured_recovers_mu(tmp_path, alpha, mu, fz):
    est = _run(tmp_path, True, alpha, mu, fz)
    assert est["Quality"] == "VALID"
    assert est["Mu"] == pytest.approx(mu, abs=0.004)


def test_without_the_chain_the_same_frames_are_wrong(tmp_path):
    est = _run(tmp_path, False, 3.0, 0.9, 4000.0)
    assert not (est["Quality"] == "VALID" and abs(est["Mu"] - 0.9) < 0.02)


def test_bad_calibration_is_one_config_error(tmp_path):
    from tiremu.daemon.schema import ConfigError

    (tmp_path / "cal.toml").write_text(CALIBRATION.replace("roll_deg = 0.4", "roll_deg = 7.0"))
    path = tmp_path / "tiremu.toml"
    path.write_text('calibration = "cal.toml"\n' + config_text())
    with pytest.raises(ConfigError, match=r"cal.toml: wheels.FR.mounting.roll_deg = 7.0"):
        load_config(path)


def test_a_calibration_that_is_not_text_or_not_there_is_one_line_naming_it(tmp_path):
    """A Latin-1 calibration file, or a missing one: one ConfigError naming the file."""
    from tiremu.daemon.schema import ConfigError

    cal = tmp_path / "cal.toml"
    cal.write_bytes(CALIBRATION.replace("roll_deg", "# r\xf6ll\nroll_deg", 1).encode("latin-1"))
    path = tmp_path / "tiremu.toml"
    path.write_text('calibration = "cal.toml"\n' + config_text())
    with pytest.raises(ConfigError) as info:
        load_config(path)
    said = str(info.value)
    assert "cal.toml: not UTF-8 text at byte " in said and "\n" not in said, said
    offset = int(said.rsplit("byte ", 1)[1].split()[0])
    assert cal.read_bytes()[offset] == 0xF6
    cal.unlink()
    with pytest.raises(ConfigError, match=r"cal\.toml"):
        load_config(path)
