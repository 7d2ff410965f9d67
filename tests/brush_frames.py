"""Sensor frames for tests: what a wheel's transducer and slip sensor send for a brush-model
operating point, encoded through the reference DBC (ISO 8855 wheel axes)."""

from __future__ import annotations

from dataclasses import dataclass

import can
import numpy as np

from tiremu.dbc import load_reference
from tiremu.estimator import brush_forces

DB = load_reference()
C_P = 1.2174e7  # N/m^2 (C_Falpha = 75 kN/rad at a = 55.5 mm)
A_NEW_24 = 0.0555  # Table 1: new tyre, 2.4 bar


@dataclass(frozen=True)
class Point:
    """A steady operating point of one wheel."""

    alpha_deg: float
    mu: float
    fz: float = 4000.0
    speed: float = 20.0
    fx: float = 0.0
    pressure: float = 2.4

    def forces(self) -> tuple[float, float]:
        f = brush_forces(np.deg2rad(self.alpha_deg), self.mu, self.fz, A_NEW_24, C_P)
        return float(f.fy), float(f.mz)


def message(name: str, **signals: float) -> can.Message:
    m = DB.get_message_by_name(name)
    return can.Message(arbitration_id=m.frame_id, data=m.encode(signals), is_extended_id=False)


def wheel_frames(wheel: str, p: Point, t_s: float) -> list[can.Message]:
    """The frames due at time ``t_s`` on the reference schedule (WFT 500 Hz, slip 250 Hz,
    pressure 10 Hz), for a time grid of 2 ms."""
    fy, mz = p.forces()
    k = round(t_s / 0.002)
    out = [
        message(f"WFT_F_{wheel}", Fx=p.fx, Fy=fy, Fz=p.fz),
        message(f"WFT_M_{wheel}", Mx=0.0, My=0.0, Mz=mz),
    ]
    if k % 2 == 0:
        vy = p.speed * np.sin(np.deg2rad(p.alpha_deg))
        vx = p.speed * np.cos(np.deg2rad(p.alpha_deg))
        out.append(message(f"SLIP_{wheel}", Speed=p.speed, Vx=vx, Vy=vy, SlipAngle=p.alpha_deg))
    if k % 50 == 0:
        out.append(message(f"PRES_{wheel}", Pressure=p.pressure))
    return out


def decode_estimate(data: bytes, wheel: str = "FR") -> dict[str, object]:
    return dict(DB.get_message_by_name(f"EST_{wheel}").decode(data))
