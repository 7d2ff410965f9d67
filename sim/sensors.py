"""Sensor sampling of quasi-static truth: own rate, noise and dropouts, seeded.

The noise of a sensor (docs/mu-std.md section 5) has a per-sample one-sigma level per
channel (``SensorSpec.noise``) and a :class:`NoiseModel`: white or first-order coloured
(AR(1) with a corner frequency), correlated between channel pairs, and quantised to the
DBC's resolution. :func:`noisy_sensors` gives the named noise types at a scale factor.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# One bit of each transducer signal in the reference DBC (dbc/README.md: the WFT messages)
DBC_QUANTA: Mapping[str, float] = {
    "fx": 0.5, "fy": 0.125, "fz": 0.25, "mx": 0.1, "my": 0.1, "mz": 0.005,
}  # fmt: skip
NOISE_TYPES: tuple[str, ...] = ("white", "ar1", "correlated", "quantised")
TRANSDUCER = "transducer"


@dataclass(frozen=True)
class NoiseModel:
    """How a sensor's noise is drawn; the per-sample sigma stays ``SensorSpec.noise``.

    ``ar1_corner_hz`` None is white noise, else x[n] = p x[n-1] + sqrt(1 - p^2) w[n] with
    p = exp(-2 pi f_c / rate) (unit variance, stationary from the first sample).
    ``correlation`` lists (channel, channel, rho): the second channel's noise is
    rho z_1 + sqrt(1 - rho^2) z_2. ``quanta`` rounds a channel to multiples of its bit.
    """

    ar1_corner_hz: float | None = None
    correlation: tuple[tuple[str, str, float], ...] = ()
    quanta: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.ar1_corner_hz is not None and not self.ar1_corner_hz > 0.0:
            raise ValueError(f"AR(1) corner must be > 0 Hz, got {self.ar1_corner_hz!r}")
        for a, b, rho in self.correlation:
            if a == b or not -1.0 <= rho <= 1.0:
                raise ValueError(f"noise correlation {a}-{b}: need two channels, |rho| <= 1")
        if any(not q > 0.0 for q in self.quanta.values()):
            raise ValueError("noise quanta must be > 0")

    @classmethod
    def named(cls, kind: str) -> NoiseModel:
        """white; ar1 (5 Hz corner); correlated (Fy-Mz 0.5); quantised (the DBC's bits)."""
        models = {
            "white": cls(),
            "ar1": cls(ar1_corner_hz=5.0),
            "correlated": cls(correlation=(("fy", "mz", 0.5),)),
            "quantised": cls(quanta=DBC_QUANTA),
        }
        if kind not in models:
            raise ValueError(f"unknown noise type {kind!r} (expected {', '.join(NOISE_TYPES)})")
        return models[kind]


@dataclass(frozen=True)
class SensorSpec:
    """A sensor: its channels with one-sigma noise, its rate and its dropout probability."""

    name: str
    rate_hz: float
    noise: dict[str, float]  # channel -> per-sample std in the channel's unit (0: noise-free)
    dropout: float = 0.0  # probability that a sample is lost
    model: NoiseModel = field(default_factory=NoiseModel)

    def __post_init__(self) -> None:
        if not (self.rate_hz > 0 and 0.0 <= self.dropout < 1.0):
            raise ValueError(f"sensor {self.name}: need rate_hz > 0 and 0 <= dropout < 1")
        if any(not (s >= 0.0) for s in self.noise.values()):
            raise ValueError(f"sensor {self.name}: noise must be >= 0")


def default_sensors() -> tuple[SensorSpec, ...]:
    """Wheel-force transducer 500 Hz, optical slip sensor 250 Hz, TPMS 10 Hz, truth 500 Hz."""
    return (
        SensorSpec(TRANSDUCER, 500.0, {"fx": 10.0, "fy": 10.0, "fz": 20.0, "mz": 0.5}, 0.001),
        SensorSpec("slip", 250.0, {"speed": 0.05, "slip_angle": np.radians(0.1)}, 0.001),
        SensorSpec("pressure", 10.0, {"pressure": 0.005}, 0.0),
        SensorSpec("truth", 500.0, {k: 0.0 for k in ("mu", "mu0", "slip_angle", "lam", "fz", "a")}),
    )


def noisy_sensors(
    kind: str, scale: float = 1.0, sensors: tuple[SensorSpec, ...] | None = None
) -> tuple[SensorSpec, ...]:
    """``sensors`` (default: :func:`default_sensors`) with the transducer's noise of type
    ``kind`` (:data:`NOISE_TYPES`) and every sensor's noise level times ``scale``."""
    if not scale >= 0.0:
        raise ValueError(f"noise scale must be >= 0, got {scale!r}")
    model = NoiseModel.named(kind)
    out = []
    for spec in default_sensors() if sensors is None else sensors:
        level = {k: v * scale for k, v in spec.noise.items()}
        out.append(
            replace(spec, noise=level, model=model if spec.name == TRANSDUCER else spec.model)
        )
    return tuple(out)


@dataclass(frozen=True)
class SensorStream:
    """Samples of one sensor on one wheel; ``valid`` is False where a sample dropped out."""

    sensor: str
    wheel: str
    t: FloatArray  # s
    channels: dict[str, FloatArray] = field(default_factory=dict)
    valid: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))


def _unit_noise(
    model: NoiseModel, names: list[str], n: int, rate_hz: float, rng: np.random.Generator
) -> dict[str, FloatArray]:
    """Unit-variance noise per channel: drawn, correlated, then coloured (linear, so the
    colouring keeps the correlation)."""
    z = {k: rng.standard_normal(n) for k in names}
    for a, b, rho in model.correlation:
        if a in z and b in z:
            z[b] = rho * z[a] + np.sqrt(1.0 - rho * rho) * z[b]
    if model.ar1_corner_hz is not None:
        from scipy import signal  # here: --help and white noise do not pay for scipy.signal

        p = float(np.exp(-2.0 * np.pi * model.ar1_corner_hz / rate_hz))
        gain = np.sqrt(1.0 - p * p)
        for k, v in z.items():
            # stationary start: the state before the first sample is a unit-variance draw
            zi = np.array([p * rng.standard_normal()])
            z[k] = signal.lfilter([gain], [1.0, -p], v, zi=zi)[0]
    return z


def sample(
    spec: SensorSpec,
    wheel: str,
    t_base: FloatArray,
    truth: dict[str, FloatArray],
    rng: np.random.Generator,
) -> SensorStream:
    """Base-rate truth interpolated at the sensor's clock, plus noise and dropouts."""
    t = np.arange(t_base[0], t_base[-1] + 1e-12, 1.0 / spec.rate_hz)
    noisy = [name for name, std in spec.noise.items() if std > 0]
    unit = _unit_noise(spec.model, noisy, t.size, spec.rate_hz, rng)
    channels = {}
    for name, std in spec.noise.items():
        value = np.interp(t, t_base, truth[name])
        if name in unit:
            value = value + std * unit[name]
        q = spec.model.quanta.get(name)
        channels[name] = value if q is None else np.round(value / q) * q
    valid = rng.random(t.size) >= spec.dropout
    return SensorStream(spec.name, wheel, t, channels, valid)
