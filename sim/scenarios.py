"""Quasi-static driving scenarios (``tiremu feed``): skid pad, sine steer, wet patch, dry-wet-icy.

A scenario is a frozen dataclass whose fields are its parameters (default, unit, meaning,
range: ``_param``); :data:`SCENARIOS` names them and :func:`scenario` builds one from
``KEY=VALUE`` text, so the feeder's options and its listing share one definition.
:class:`Setup` holds what every scenario takes (pressure, wear, sensor noise).

Each base time step is a steady state [O]: the axle's lateral force follows the lateral
acceleration (m a_y l_r / L front, m a_y l_f / L rear), loads shift by
dFz = share m a_y h / track (outer wheel up, inner down), and both wheels of an axle share one
slip angle, found by inverting the precomputed TreadSim table (sim.response). The contact
half-length follows each wheel's load by the simulator's vertical law (sim.vertical).

Outputs use ISO 8855 wheel axes: positive slip angle gives Fy < 0 and Mz > 0. From TreadSim's
frame (docs/model.md 0): alpha_ISO = -alpha_Pacejka with Fy and Mz unchanged, so
Fy_ISO = -sgn(alpha_ISO) Fy_table(|alpha|), Mz_ISO = -sgn(alpha_ISO) Mz_table(|alpha|).
Pure functions of their arguments and the seed: no clock, no files, no bus.

``ScenarioConfig.faults`` gives instrumented wheels an installation (camber, mounting
angles, transducer offsets, spin-axis lever) and tyre residuals (conicity, ply steer):
their transducer stream then carries what the transducer reads, by the inverse input chain
(sim.faults). The camber is geometric only: the tyre model has no camber thrust.
"""

from __future__ import annotations

import itertools
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar, TypeVar, get_type_hints

import numpy as np
from numpy.typing import NDArray

from tiremu.sim.faults import (
    TRANSDUCER,
    SensorFaults,
    check_sensors,
    contact_loads,
    transducer_values,
)
from tiremu.sim.presets import Preset, load_preset, parse_wear
from tiremu.sim.response import ResponseTable, build_table
from tiremu.sim.sensors import SensorSpec, SensorStream, default_sensors, sample

FloatArray = NDArray[np.float64]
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
                "mu": mu0 / (1.0 + table.a_mu * profile.speed * np.sin(mag)),  # docs/model.md 2.11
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


Value = float | bool | str
T = TypeVar("T")


def _param(
    default: T,
    unit: str,
    text: str,
    *,
    minimum: float | None = None,
    above: float | None = None,
    check: Callable[[str], object] | None = None,
) -> T:
    """A settable field: default, unit, meaning, range (``minimum`` inclusive, ``above``
    exclusive) and for text values a ``check`` that raises ValueError on a bad one."""
    meta = {"unit": unit, "text": text, "minimum": minimum, "above": above, "check": check}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Param:
    """One settable parameter, read from a dataclass field: what parsing and listing use."""

    name: str
    kind: type  # float, bool or str
    default: Value
    unit: str
    text: str
    minimum: float | None
    above: float | None
    check: Callable[[str], object] | None

    def accepts(self) -> str:
        """What a valid flag or number looks like, e.g. 'a number > 0'."""
        if self.kind is bool:
            return "true or false"
        if self.above is not None:
            return f"a number > {self.above:g}"
        return f"a number >= {self.minimum:g}" if self.minimum is not None else "a number"

    def parse(self, raw: str) -> Value:
        """The typed value of ``raw``; ValueError naming the parameter and what it accepts."""
        text = raw.strip()
        if self.kind is str:
            if self.check is not None:
                try:
                    self.check(text)
                except ValueError as err:
                    raise ValueError(f"{self.name}={raw}: {err}") from None
            return text
        bad = ValueError(f"{self.name}={raw}: expected {self.accepts()}")
        if self.kind is bool:
            if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise bad
            return text.lower() in ("true", "1", "yes")
        try:
            number = float(text)
        except ValueError:
            raise bad from None
        low_ok = self.minimum is None or number >= self.minimum
        if not (math.isfinite(number) and low_ok and (self.above is None or number > self.above)):
            raise bad
        return number

    def line(self) -> str:
        """``name = default unit  text`` for the listing."""
        default = str(self.default).lower() if self.kind is bool else f"{self.default}"
        value = f"{self.name} = {default}" + (f" {self.unit}" if self.unit else "")
        return f"{value:28s} {self.text}"


def params(cls: type) -> tuple[Param, ...]:
    """The parameters of a scenario or of :class:`Setup`: its dataclass fields."""
    hints = get_type_hints(cls)
    out = []
    for f in fields(cls):
        if not isinstance(f.default, float | bool | str):
            raise TypeError(f"{cls.__name__}.{f.name}: a parameter needs a default")
        m = f.metadata
        out.append(
            Param(
                f.name,
                hints[f.name],
                f.default,
                m["unit"],
                m["text"],
                m["minimum"],
                m["above"],
                m["check"],
            )
        )
    return tuple(out)


@dataclass(frozen=True)
class Setup:
    """Tyre and sensor settings that every scenario takes."""

    pressure: float = _param(2.4, "bar", "inflation pressure", above=0.0)
    wear: str = _param("new", "", "tread wear: new, worn or a fraction in [0, 1]", check=parse_wear)
    noise: float = _param(1.0, "x", "scale of every sensor's default noise (0: none)", minimum=0.0)

    def check(self, preset: Preset) -> None:
        """ValueError unless the preset's contact table covers ``pressure``."""
        lo, hi = preset.contact.pressure[0], preset.contact.pressure[-1]
        if not lo <= self.pressure <= hi:
            raise ValueError(
                f"pressure={self.pressure:g}: outside the {preset.name} preset's contact "
                f"table [{lo:g}, {hi:g}] bar"
            )

    def apply(self, config: ScenarioConfig) -> ScenarioConfig:
        """``config`` at this pressure and wear, every sensor's noise scaled by ``noise``."""
        sensors = tuple(
            replace(s, noise={k: v * self.noise for k, v in s.noise.items()})
            for s in config.sensors
        )
        return replace(config, pressure=self.pressure, wear=self.wear, sensors=sensors)


@dataclass(frozen=True)
class Scenario(ABC):
    """A drive's parameters (dataclass fields made with ``_param``)."""

    name: ClassVar[str]

    @abstractmethod
    def profile(self, vehicle: Vehicle, rate_hz: float) -> DriveProfile:
        """The time histories of the drive at the base rate."""


def _time(duration: float, rate: float) -> FloatArray:
    return np.arange(0.0, duration + 1e-9, 1.0 / rate)


def _sign(clockwise: bool) -> float:
    """ISO a_y sign: turning right (clockwise) is a_y < 0, so the right wheels are inner."""
    return -1.0 if clockwise else 1.0


@dataclass(frozen=True)
class SkidPad(Scenario):
    """Circular track, speed rising slowly until the front axle reaches its lateral limit.

    Clockwise (as in the paper's test) the right wheels are inner: the right front unloads.
    """

    name: ClassVar[str] = "skid_pad"
    radius: float = _param(40.0, "m", "track radius", above=0.0)
    v0: float = _param(5.0, "m/s", "speed at the start", above=0.0)
    accel: float = _param(0.5, "m/s^2", "speed gain per second", minimum=0.0)
    clockwise: bool = _param(True, "", "turn right (the right wheels inner)")
    mu_road: float = _param(1.0, "", "road friction level", above=0.0)
    max_duration: float = _param(60.0, "s", "longest drive (it stops at the limit)", above=0.0)

    def profile(self, vehicle: Vehicle, rate_hz: float) -> DriveProfile:
        t = _time(self.max_duration, rate_hz)
        v = self.v0 + self.accel * t
        a_y = _sign(self.clockwise) * v * v / self.radius
        mu = np.full(t.size, self.mu_road)
        return DriveProfile(self.name, t, v, a_y, mu, mu, stop_at_limit=True)


@dataclass(frozen=True)
class SineSteer(Scenario):
    """Constant speed, lateral acceleration a_y = A sin(2 pi f t) (quasi-static steering)."""

    name: ClassVar[str] = "sine_steer"
    speed: float = _param(20.0, "m/s", "vehicle speed", above=0.0)
    ay_amplitude: float = _param(5.0, "m/s^2", "lateral acceleration amplitude", minimum=0.0)
    frequency: float = _param(0.5, "Hz", "steering frequency", minimum=0.0)
    duration: float = _param(10.0, "s", "length of the drive", above=0.0)
    mu_road: float = _param(1.0, "", "road friction level", above=0.0)

    def profile(self, vehicle: Vehicle, rate_hz: float) -> DriveProfile:
        t = _time(self.duration, rate_hz)
        a_y = self.ay_amplitude * np.sin(2 * np.pi * self.frequency * t)
        mu = np.full(t.size, self.mu_road)
        return DriveProfile(self.name, t, np.full(t.size, self.speed), a_y, mu, mu)


def _rear(vehicle: Vehicle, speed: float) -> float:
    """Delay [s] after which the rear axle reaches what the front axle met: L / v."""
    return vehicle.wheelbase / speed


@dataclass(frozen=True)
class FrictionChange(Scenario):
    """Steady cornering that runs from dry onto a wet patch; the rear axle follows L / v later."""

    name: ClassVar[str] = "friction_change"
    radius: float = _param(40.0, "m", "track radius", above=0.0)
    a_y: float = _param(4.0, "m/s^2", "lateral acceleration", above=0.0)
    mu_dry: float = _param(1.0, "", "friction before the change", above=0.0)
    mu_wet: float = _param(0.6, "", "friction after the change", above=0.0)
    t_change: float = _param(5.0, "s", "time of the change at the front axle", minimum=0.0)
    duration: float = _param(10.0, "s", "length of the drive", above=0.0)
    clockwise: bool = _param(True, "", "turn right (the right wheels inner)")

    def profile(self, vehicle: Vehicle, rate_hz: float) -> DriveProfile:
        t = _time(self.duration, rate_hz)
        speed = np.sqrt(self.a_y * self.radius)
        mu_f = np.where(t < self.t_change, self.mu_dry, self.mu_wet)
        mu_r = np.where(t < self.t_change + _rear(vehicle, speed), self.mu_dry, self.mu_wet)
        ay = np.full(t.size, _sign(self.clockwise) * self.a_y)
        return DriveProfile(self.name, t, np.full(t.size, speed), ay, mu_f, mu_r)


@dataclass(frozen=True)
class Surface:
    """One stretch of :class:`DryWetIcy` as one axle meets it."""

    name: str
    mu: float  # road friction level
    a_y: float  # m/s^2, lateral acceleration held on it (magnitude)
    start: float  # s, 0 for the first stretch
    end: float  # s, past the drive's end for the last stretch of the rear axle


@dataclass(frozen=True)
class DryWetIcy(Scenario):
    """Steady cornering over dry, then wet, then icy stretches, each at an a_y it can carry.

    The defaults hold a_y at about 0.8 mu g: the inner front wheel's adhesion fraction
    lambda is then about 0.57, well away from full sliding (lambda = 0) and from the
    ill-conditioned small slip (lambda near 1), with slip angles of about 3.6, 2.1 and
    1.1 deg, above the 0.5 deg sensor-noise floor. Before a slipperier surface the driver
    eases off: a_y ramps to the next stretch's value over ``t_ramp`` at the end of the old
    one (onto a grippier one, at the start of the new one). The road changes under the
    front axle at the stretch boundary and under the rear axle L / v later.
    """

    name: ClassVar[str] = "dry_wet_icy"
    speed: float = _param(15.0, "m/s", "vehicle speed", above=0.0)
    mu_dry: float = _param(1.0, "", "friction of the dry stretch", above=0.0)
    mu_wet: float = _param(0.6, "", "friction of the wet stretch", above=0.0)
    mu_icy: float = _param(0.3, "", "friction of the icy stretch", above=0.0)
    ay_dry: float = _param(7.8, "m/s^2", "lateral acceleration on the dry stretch", above=0.0)
    ay_wet: float = _param(4.7, "m/s^2", "lateral acceleration on the wet stretch", above=0.0)
    ay_icy: float = _param(2.35, "m/s^2", "lateral acceleration on the icy stretch", above=0.0)
    t_dry: float = _param(8.0, "s", "duration of the dry stretch", above=0.0)
    t_wet: float = _param(8.0, "s", "duration of the wet stretch", above=0.0)
    t_icy: float = _param(8.0, "s", "duration of the icy stretch", above=0.0)
    t_ramp: float = _param(1.0, "s", "duration of the a_y change at a transition", minimum=0.0)
    clockwise: bool = _param(True, "", "turn right (the right wheels inner)")

    def __post_init__(self) -> None:
        if not self.t_ramp < min(self.t_dry, self.t_wet, self.t_icy):
            raise ValueError(
                f"t_ramp={self.t_ramp:g}: must be shorter than every stretch (t_dry, t_wet, t_icy)"
            )

    def surfaces(self, wheel: str = "FR", vehicle: Vehicle | None = None) -> tuple[Surface, ...]:
        """The stretches in driving order, with the times at which ``wheel``'s axle is on
        them: the rear axle reaches each boundary L / v after the front one."""
        delay = _rear(vehicle or Vehicle(), self.speed) if wheel.startswith("R") else 0.0
        rows = (
            ("dry", self.mu_dry, self.ay_dry, self.t_dry),
            ("wet", self.mu_wet, self.ay_wet, self.t_wet),
            ("icy", self.mu_icy, self.ay_icy, self.t_icy),
        )
        out: list[Surface] = []
        start = 0.0
        for name, mu, a_y, duration in rows:
            end = start + duration
            out.append(Surface(name, mu, a_y, start + delay if out else 0.0, end + delay))
            start = end
        return tuple(out)

    def profile(self, vehicle: Vehicle, rate_hz: float) -> DriveProfile:
        front = self.surfaces("FL", vehicle)
        t = _time(front[-1].end, rate_hz)
        a_y = np.full(t.size, front[0].a_y)
        for old, new in itertools.pairwise(front):
            # the ramp lies on the grippier of the two surfaces
            t0 = old.end - self.t_ramp if new.a_y < old.a_y else old.end
            if self.t_ramp > 0:
                ramp = np.clip((t - t0) / self.t_ramp, 0.0, 1.0)
            else:
                ramp = (t >= t0).astype(np.float64)
            a_y = np.where(t >= t0, old.a_y + (new.a_y - old.a_y) * ramp, a_y)
        mu = {}
        for axle in ("FL", "RL"):
            *before, last = self.surfaces(axle, vehicle)
            mu[axle] = np.select([t < s.end for s in before], [s.mu for s in before], last.mu)
        speed = np.full(t.size, self.speed)
        a_y = _sign(self.clockwise) * a_y
        return DriveProfile(self.name, t, speed, a_y, mu["FL"], mu["RL"])


SCENARIOS: dict[str, type[Scenario]] = {
    c.name: c for c in (SkidPad, SineSteer, FrictionChange, DryWetIcy)
}


def scenario(name: str, settings: Mapping[str, str]) -> tuple[Scenario, Setup]:
    """Scenario ``name`` and the common :class:`Setup`, ``settings`` (key -> text) over their
    defaults; ValueError naming the bad name or key with the valid ones."""
    if name not in SCENARIOS:
        raise ValueError(f"{name}: unknown scenario (valid: {', '.join(SCENARIOS)})")
    cls = SCENARIOS[name]
    own = {p.name: p for p in params(cls)}
    common = {p.name: p for p in params(Setup)}
    for key in settings:
        if key not in own and key not in common:
            valid = ", ".join([*own, *common])
            raise ValueError(f"{key}: not a parameter of {name} (valid: {valid})")
    own_values: dict[str, Any] = {k: p.parse(settings[k]) for k, p in own.items() if k in settings}
    common_values: dict[str, Any] = {
        k: p.parse(settings[k]) for k, p in common.items() if k in settings
    }
    return cls(**own_values), Setup(**common_values)


def run(drive: Scenario, config: ScenarioConfig | None = None) -> ScenarioResult:
    """Evaluate a scenario with ``config`` (default :class:`ScenarioConfig`)."""
    cfg = config or ScenarioConfig()
    return run_scenario(drive.profile(cfg.vehicle, cfg.base_rate_hz), cfg)


def skid_pad(config: ScenarioConfig | None = None, **values: Any) -> ScenarioResult:
    """:class:`SkidPad` with ``values`` over its defaults."""
    return run(SkidPad(**values), config)


def sine_steer(config: ScenarioConfig | None = None, **values: Any) -> ScenarioResult:
    """:class:`SineSteer` with ``values`` over its defaults."""
    return run(SineSteer(**values), config)


def friction_change(config: ScenarioConfig | None = None, **values: Any) -> ScenarioResult:
    """:class:`FrictionChange` with ``values`` over its defaults."""
    return run(FrictionChange(**values), config)


def dry_wet_icy(config: ScenarioConfig | None = None, **values: Any) -> ScenarioResult:
    """:class:`DryWetIcy` with ``values`` over its defaults."""
    return run(DryWetIcy(**values), config)
