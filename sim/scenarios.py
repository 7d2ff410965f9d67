"""Quasi-static driving scenarios for a future virtual CAN feeder: skid pad, sine steer, wet patch.

Each base time step is a steady state [O]: the axle's lateral force follows the lateral
acceleration (m a_y l_r / L front, m a_y l_f / L rear), loads shift by
dFz = share m a_y h / track (outer wheel up, inner down), and both wheels of an axle share one
slip angle, found by inverting the precomputed TreadSim table (sim.response). The contact
half-length follows each wheel's load by the simulator's vertical law (sim.vertical).

Outputs use ISO 8855 wheel axes: positive slip angle gives Fy < 0 and Mz > 0. From TreadSim's
frame (spec 0): alpha_ISO = -alpha_Pacejka with Fy and Mz unchanged, so
Fy_ISO = -sgn(alpha_ISO) Fy_table(|alpha|), Mz_ISO = -sgn(alpha_ISO) Mz_table(|alpha|).
Pure functions of their arguments and the seed: no clock, no files, no bus.

``ScenarioConfig.faults`` gives instrumented wheels an installation (camber, mounting
angles, transducer offsets, spin-axis lever) and tyre residuals (conicity, ply steer):
their transducer stream then carries what the transducer reads, by the inverse input chain
(sim.faults). The camber is geometric only: the tyre model has no camber thrust.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from sim.faults import (
    TRANSDUCER,
    SensorFaults,
    check_sensors,
    contact_loads,
    transducer_values,
)
from sim.presets import load_preset
from sim.response import ResponseTable, build_table
from sim.sensors import SensorSpec, SensorStream, default_sensors, sample

FloatArray = NDArray[np.float64]
WHEELS = ("FL", "FR", "RL", "RR")
G = 9.81


@dataclass(frozen=True)
class Vehicle:
    """Quasi-static vehicle data (a VW Golf V Variant-like car) [O]."""

    mass: float = 1500.0  # kg
    wheelbase: float = 2.578  # m
    cg_to_front: float = 1.0  # m, l_f
    track: float = 1.54  # m
    cg_height: float = 0.55  # m
    front_roll_share: float = 0.6  # share of the lateral load transfer on the front axle

    def loads(self, a_y: FloatArray) -> dict[str, FloatArray]:
        """Wheel loads [N] at lateral acceleration a_y [m/s^2] (ISO: > 0 turning left)."""
        l_r = self.wheelbase - self.cg_to_front
        static = {
            "F": self.mass * G * l_r / self.wheelbase / 2,
            "R": self.mass * G * self.cg_to_front / self.wheelbase / 2,
        }
        share = {"F": self.front_roll_share, "R": 1.0 - self.front_roll_share}
        out = {}
        for axle in ("F", "R"):
            d = share[axle] * self.mass * a_y * self.cg_height / self.track
            out[axle + "L"] = static[axle] - d  # turning left: the left wheels are inner
            out[axle + "R"] = static[axle] + d
        return out

    def axle_forces(self, a_y: FloatArray) -> dict[str, FloatArray]:
        """Lateral force demand per axle [N] (ISO, > 0 to the left)."""
        l_r = self.wheelbase - self.cg_to_front
        return {
            "F": self.mass * a_y * l_r / self.wheelbase,
            "R": self.mass * a_y * self.cg_to_front / self.wheelbase,
        }


@dataclass(frozen=True)
class DriveProfile:
    """Time histories at the base rate: speed, lateral acceleration and road friction per axle."""

    name: str
    t: FloatArray  # s
    speed: FloatArray  # m/s
    a_y: FloatArray  # m/s^2, ISO (> 0 turning left)
    mu_front: FloatArray  # road friction level under the front wheels
    mu_rear: FloatArray
    stop_at_limit: bool = False  # cut the run where the front axle saturates


@dataclass(frozen=True)
class ScenarioConfig:
    """Tyre, instrumentation and randomness of a scenario run."""

    preset: str = "faithful"
    pressure: float = 2.4  # bar
    wear: str | float = "new"
    instrumented: tuple[str, ...] = ("FL", "FR")
    sensors: tuple[SensorSpec, ...] = field(default_factory=default_sensors)
    vehicle: Vehicle = field(default_factory=Vehicle)
    base_rate_hz: float = 100.0
    seed: int = 0
    # wheel -> installation faults; the transducer stream of such a wheel carries what the
    # transducer reads (sim.faults), the truth stays at the contact centre in road axes
    faults: Mapping[str, SensorFaults] = field(default_factory=dict)


@dataclass(frozen=True)
class ScenarioResult:
    """Base-rate truth for all four wheels and sampled streams for the instrumented ones."""

    name: str
    t: FloatArray
    truth: dict[str, dict[str, FloatArray]]  # wheel -> channel -> values at the base rate
    streams: tuple[SensorStream, ...]
    at_limit: NDArray[np.bool_]  # front axle demand above its capacity

    def stream(self, wheel: str, sensor: str) -> SensorStream:
        """The stream of one sensor on one wheel."""
        for s in self.streams:
            if s.wheel == wheel and s.sensor == sensor:
                return s
        raise KeyError(f"no {sensor} stream on {wheel}")


def _invert_axle(
    table: ResponseTable, cl: dict[str, FloatArray], cr: dict[str, FloatArray], demand: FloatArray
) -> tuple[NDArray[np.intp], FloatArray, NDArray[np.bool_]]:
    """Grid index and weight of the |alpha| at which both wheels together give |demand|."""
    total = cl["fy"] + cr["fy"]
    n = table.alpha.size
    peak = np.argmax(total, axis=1)
    rising = np.arange(n)[None, :] <= peak[:, None]
    reach = rising & (total >= np.abs(demand)[:, None])
    hit = reach.any(axis=1)
    k = np.where(hit, np.argmax(reach, axis=1), peak)
    k0 = np.clip(k - 1, 0, n - 2)
    rows = np.arange(total.shape[0])
    lo, hi = total[rows, k0], total[rows, k0 + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(hi > lo, (np.abs(demand) - lo) / (hi - lo), 0.0)
    w = np.where(hit, np.clip(w, 0.0, 1.0), 0.0)
    k0 = np.where(hit, k0, np.minimum(peak, n - 2))
    w = np.where(~hit & (peak == n - 1), 1.0, w)
    return k0, w, ~hit


def _at(curve: FloatArray, k0: NDArray[np.intp], w: FloatArray) -> FloatArray:
    rows = np.arange(curve.shape[0])
    return np.asarray((1.0 - w) * curve[rows, k0] + w * curve[rows, k0 + 1])


def run_scenario(profile: DriveProfile, config: ScenarioConfig | None = None) -> ScenarioResult:
    """Evaluate a drive profile quasi-statically and sample the instrumented wheels."""
    cfg = config or ScenarioConfig()
    preset = load_preset(cfg.preset)
    veh = cfg.vehicle
    loads = veh.loads(profile.a_y)
    levels = np.unique(np.concatenate([profile.mu_front, profile.mu_rear]))
    v_lo, v_hi = float(profile.speed.min()), float(profile.speed.max())
    speeds = np.array([v_lo]) if v_hi - v_lo < 1e-9 else np.linspace(v_lo, v_hi, 3)
    fz_grid = np.linspace(200.0, 8000.0, 14)
    table = build_table(preset, cfg.pressure, cfg.wear, levels, speeds, fz_grid)
    truth: dict[str, dict[str, FloatArray]] = {}
    at_limit = np.zeros(profile.t.size, dtype=bool)
    for axle, demand in veh.axle_forces(profile.a_y).items():
        mu_road = profile.mu_front if axle == "F" else profile.mu_rear
        level = np.searchsorted(levels, mu_road)
        curves = {
            side: table.curves(level, profile.speed, np.maximum(loads[axle + side], 0.0))
            for side in "LR"
        }
        k0, w, limit = _invert_axle(table, curves["L"], curves["R"], demand)
        if axle == "F":
            at_limit = limit
        mag = _at(np.broadcast_to(table.alpha, curves["L"]["fy"].shape), k0, w)
        alpha_iso = -np.sign(demand) * mag  # Fy > 0 (left) needs alpha_ISO < 0
        sgn = np.sign(alpha_iso)
        mu0 = table.mu0_tyre[level]
        for side in "LR":
            c = curves[side]
            fz = loads[axle + side]
            truth[axle + side] = {
                "slip_angle": alpha_iso,
                "fx": np.zeros_like(fz),
                "fy": -sgn * _at(c["fy"], k0, w),
                "mz": -sgn * _at(c["mz"], k0, w),
                "fz": fz,
                "a": np.interp(fz, table.fz, table.a),
                "lam": _at(c["lam"], k0, w),
                "mu0": mu0,
                "mu": mu0 / (1.0 + table.a_mu * profile.speed * np.sin(mag)),  # spec 2.11
                "speed": profile.speed,
                "pressure": np.full(fz.shape, cfg.pressure),
            }
    t = profile.t
    if profile.stop_at_limit and at_limit.any():
        end = max(int(np.argmax(at_limit)), 2)
        t, at_limit = t[:end], at_limit[:end]
        truth = {wh: {k: v[:end] for k, v in ch.items()} for wh, ch in truth.items()}
    rng = np.random.default_rng(cfg.seed)
    faulty = [wh for wh in cfg.instrumented if wh in cfg.faults]
    check_sensors(cfg.sensors, faulty)
    # without faults the transducer is ideal: the contact-centre loads in road axes
    readings = {
        wh: transducer_values(truth[wh], wh, cfg.faults[wh])
        if wh in cfg.faults
        else contact_loads(truth[wh], SensorFaults())
        for wh in cfg.instrumented
    }
    streams = tuple(
        sample(spec, wh, t, readings[wh] if spec.name == TRANSDUCER else truth[wh], rng)
        for wh in cfg.instrumented
        for spec in cfg.sensors
    )
    return ScenarioResult(profile.name, t, truth, streams, at_limit)


def _time(duration: float, rate: float) -> FloatArray:
    return np.arange(0.0, duration + 1e-9, 1.0 / rate)


def skid_pad(
    config: ScenarioConfig | None = None,
    *,
    radius: float = 40.0,
    v0: float = 5.0,
    accel: float = 0.5,
    clockwise: bool = True,
    mu_road: float = 1.0,
    max_duration: float = 60.0,
) -> ScenarioResult:
    """Circular track, speed rising slowly until the front axle reaches its lateral limit.

    Clockwise (as in the paper's test) the right wheels are inner: the right front unloads.
    """
    cfg = config or ScenarioConfig()
    t = _time(max_duration, cfg.base_rate_hz)
    v = v0 + accel * t
    a_y = (-1.0 if clockwise else 1.0) * v * v / radius
    mu = np.full(t.size, mu_road)
    return run_scenario(DriveProfile("skid_pad", t, v, a_y, mu, mu, stop_at_limit=True), cfg)


def sine_steer(
    config: ScenarioConfig | None = None,
    *,
    speed: float = 20.0,
    ay_amplitude: float = 5.0,
    frequency: float = 0.5,
    duration: float = 10.0,
    mu_road: float = 1.0,
) -> ScenarioResult:
    """Constant speed, lateral acceleration a_y = A sin(2 pi f t) (quasi-static steering)."""
    cfg = config or ScenarioConfig()
    t = _time(duration, cfg.base_rate_hz)
    a_y = ay_amplitude * np.sin(2 * np.pi * frequency * t)
    mu = np.full(t.size, mu_road)
    return run_scenario(DriveProfile("sine_steer", t, np.full(t.size, speed), a_y, mu, mu), cfg)


def friction_change(
    config: ScenarioConfig | None = None,
    *,
    radius: float = 40.0,
    a_y: float = 4.0,
    mu_dry: float = 1.0,
    mu_wet: float = 0.6,
    t_change: float = 5.0,
    duration: float = 10.0,
    clockwise: bool = True,
) -> ScenarioResult:
    """Steady cornering that runs from dry onto a wet patch; the rear axle follows L / v later."""
    cfg = config or ScenarioConfig()
    t = _time(duration, cfg.base_rate_hz)
    speed = np.sqrt(a_y * radius)
    delay = cfg.vehicle.wheelbase / speed
    mu_f = np.where(t < t_change, mu_dry, mu_wet)
    mu_r = np.where(t < t_change + delay, mu_dry, mu_wet)
    ay = np.full(t.size, (-1.0 if clockwise else 1.0) * a_y)
    return run_scenario(
        DriveProfile("friction_change", t, np.full(t.size, speed), ay, mu_f, mu_r), cfg
    )


def scenario_names() -> Sequence[str]:
    return ("skid_pad", "sine_steer", "friction_change")
