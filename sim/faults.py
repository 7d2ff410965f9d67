"""Faults of the measurement chain in the driving scenarios: what a wheel-force transducer reads.

The scenarios (:mod:`sim.scenarios`) give the tyre's forces at the contact centre in road
axes (ISO 8855). A real transducer sits on the hub, in its own axes, on a cambered wheel,
with offsets. :class:`SensorFaults` describes one instrumented wheel's installation and
tyre residuals, and :func:`transducer_values` turns the scenario truth into what the
transducer reports, by the exact inverse of the input chain (docs/input-chain.md, steps
5 -> 1: ``estimator.chain.InputChain.to_sensor``).

Contact-centre loads fed to the inverse chain [O where marked]:

    Fx_C = Fx (the scenario's, zero in pure side slip)
    Fy_C = Fy + Fy_0,  Mz_C = Mz + Mz_0        residual at zero slip: conicity and ply steer
    Fz_C = Fz
    Mx_C = My_C = 0                            [O] TreadSim has no overturning or rolling-
                                               resistance moment (docs/model.md 2.9 outputs)

The residuals Fy_0, Mz_0 are tyre forces, but the quasi-static scenario does not re-balance
the axle for them (the slip angle stays the one the model needs for its own Fy): they
are seen by the transducer and not by ``ScenarioResult.truth``, which keeps the tyre
model's Fy and Mz. The estimator's brush model has no residual, so Fy_0 acts like an Fy
offset in road axes (docs/model.md 3.3, "lateral force offset +80 N (conicity-like)");
``estimator.residual`` estimates and removes it.

**Camber is geometric only.** The tyre model (docs/model.md 2.3) is solved at camber 0: there is no
camber thrust and no camber effect on the footprint. The scenario's camber only tilts the
wheel (and the transducer with it) relative to the road, so the transducer reads the
road-axis forces rotated by phi = side_sign * gamma (chain step 5): Fy_W = cos(phi) Fy_R +
sin(phi) Fz_R, about 70 N per degree at 4 kN.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from tiremu.estimator.calibration import LoadedRadius, MountingAngles, Offsets, WheelCalibration
from tiremu.estimator.chain import CHANNELS, InputChain
from tiremu.estimator.contact_load import ContactLoadModel
from tiremu.sim.errors import ParameterError
from tiremu.sim.sensors import SensorSpec, default_sensors

if TYPE_CHECKING:
    from tiremu.sim.scenarios import ScenarioResult

FloatArray = NDArray[np.float64]
TRANSDUCER = "transducer"  # the SensorSpec name whose stream carries the faulty readings
MOMENT_NOISE_NM = 0.5  # [O] one-sigma noise of Mx and My, as the default Mz noise


@dataclass(frozen=True)
class SensorFaults:
    """Installation of one wheel's transducer and its tyre's residuals at zero slip.

    camber_deg: static camber, ISO 8855 (top outward > 0 on both sides), geometric only.
    mounting: the transducer's axes relative to the wheel axes (roll, pitch, yaw) [deg].
    offsets: what the transducer reads at zero load, in its axes [N, Nm].
    outboard_offset_m: the transducer centre outboard of the wheel centre plane (the
        spin-axis lever: it puts d Fx into Mz, chain step 4).
    radius: the loaded radius (the vertical lever from the transducer to the contact).
    residual_fy_n, residual_mz_nm: Fy_0 and Mz_0 at zero slip (conicity and ply steer),
        road axes at the contact centre, ISO signs.
    """

    camber_deg: float = 0.0
    mounting: MountingAngles = field(default_factory=MountingAngles)
    offsets: Offsets = field(default_factory=Offsets)
    outboard_offset_m: float = 0.0
    radius: LoadedRadius = field(default_factory=lambda: LoadedRadius(loaded_m=0.30))
    residual_fy_n: float = 0.0
    residual_mz_nm: float = 0.0

    def __post_init__(self) -> None:
        for name in ("residual_fy_n", "residual_mz_nm"):
            if not np.isfinite(getattr(self, name)):
                raise ParameterError(f"sensor faults: {name} must be finite")
        try:
            self.calibration()  # the calibration's plausibility limits apply to the faults
        except ValueError as err:
            raise ParameterError(f"sensor faults: {err}") from None

    def calibration(self, contact: ContactLoadModel | None = None) -> WheelCalibration:
        """The calibration that describes this installation exactly (the chain's truth).

        ``contact`` is the estimator's contact-length law; it does not affect the readings.
        """
        return WheelCalibration(
            offsets=self.offsets,
            mounting=self.mounting,
            outboard_offset_m=self.outboard_offset_m,
            radius=self.radius,
            camber_deg=self.camber_deg,
            contact=contact or ContactLoadModel(),
        )

    def chain(self, wheel: str) -> InputChain:
        """The input chain of this installation on ``wheel`` (ISO sensor axes)."""
        return InputChain.from_calibration(self.calibration(), wheel)

    def without(self, *names: str) -> SensorFaults:
        """The same faults with some parameters back at their neutral values."""
        neutral = SensorFaults(radius=self.radius)
        return replace(self, **{n: getattr(neutral, n) for n in names})


def contact_loads(truth: Mapping[str, FloatArray], faults: SensorFaults) -> dict[str, FloatArray]:
    """The six contact-centre channels in road axes (module docstring) from a wheel's truth."""
    fz = np.asarray(truth["fz"], dtype=np.float64)
    zero = np.zeros_like(fz)
    fx = np.asarray(truth.get("fx", zero), dtype=np.float64)
    return {
        "fx": fx + zero,
        "fy": np.asarray(truth["fy"], dtype=np.float64) + faults.residual_fy_n,
        "fz": fz,
        "mx": zero,
        "my": zero.copy(),
        "mz": np.asarray(truth["mz"], dtype=np.float64) + faults.residual_mz_nm,
    }


def transducer_values(
    truth: Mapping[str, FloatArray], wheel: str, faults: SensorFaults
) -> dict[str, FloatArray]:
    """What the transducer of ``wheel`` reads (fx ... mz, its axes): the inverse chain."""
    return faults.chain(wheel).to_sensor(contact_loads(truth, faults))


def sensor_values(
    result: ScenarioResult, wheel: str, faults: SensorFaults
) -> dict[str, FloatArray]:
    """:func:`transducer_values` for one wheel of a scenario run, at the base rate."""
    return transducer_values(result.truth[wheel], wheel, faults)


def six_channel_sensors(moment_noise_nm: float = MOMENT_NOISE_NM) -> tuple[SensorSpec, ...]:
    """The default sensors with a transducer that also reports Mx and My.

    The input chain needs all six channels (the mounting and camber rotations mix Mx and
    My into Mz); the default transducer spec samples only Fx, Fy, Fz and Mz.
    """
    out = []
    for spec in default_sensors():
        if spec.name == TRANSDUCER:
            noise = {**spec.noise, "mx": moment_noise_nm, "my": moment_noise_nm}
            spec = replace(spec, noise={k: noise[k] for k in CHANNELS})
        out.append(spec)
    return tuple(out)


def check_sensors(sensors: tuple[SensorSpec, ...], faulty_wheels: list[str]) -> None:
    """A faulty wheel needs a transducer stream with all six channels (ParameterError)."""
    if not faulty_wheels:
        return
    for spec in sensors:
        if spec.name == TRANSDUCER:
            missing = [c for c in CHANNELS if c not in spec.noise]
            if missing:
                raise ParameterError(
                    f"faults on {', '.join(faulty_wheels)} need a transducer with all six "
                    f"channels (missing {', '.join(missing)}; use sim.faults.six_channel_sensors())"
                )
