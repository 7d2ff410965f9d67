"""Sensor sampling of quasi-static truth: own rate, Gaussian noise and dropouts, seeded."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorSpec:
    """A sensor: its channels with one-sigma noise, its rate and its dropout probability."""

    name: str
    rate_hz: float
    noise: dict[str, float]  # channel -> std in the channel's unit (0: noise-free)
    dropout: float = 0.0  # probability that a sample is lost

    def __post_init__(self) -> None:
        if not (self.rate_hz > 0 and 0.0 <= self.dropout < 1.0):
            raise ValueError(f"sensor {self.name}: need rate_hz > 0 and 0 <= dropout < 1")
        if any(not (s >= 0.0) for s in self.noise.values()):
            raise ValueError(f"sensor {self.name}: noise must be >= 0")


def default_sensors() -> tuple[SensorSpec, ...]:
    """Wheel-force transducer 500 Hz, optical slip sensor 250 Hz, TPMS 10 Hz, truth 500 Hz."""
    return (
        SensorSpec("transducer", 500.0, {"fx": 10.0, "fy": 10.0, "fz": 20.0, "mz": 0.5}, 0.001),
        SensorSpec("slip", 250.0, {"speed": 0.05, "slip_angle": np.radians(0.1)}, 0.001),
        SensorSpec("pressure", 10.0, {"pressure": 0.005}, 0.0),
        SensorSpec("truth", 500.0, {k: 0.0 for k in ("mu", "mu0", "slip_angle", "lam", "fz", "a")}),
    )


@dataclass(frozen=True)
class SensorStream:
    """Samples of one sensor on one wheel; ``valid`` is False where a sample dropped out."""

    sensor: str
    wheel: str
    t: FloatArray  # s
    channels: dict[str, FloatArray] = field(default_factory=dict)
    valid: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))


def sample(
    spec: SensorSpec,
    wheel: str,
    t_base: FloatArray,
    truth: dict[str, FloatArray],
    rng: np.random.Generator,
) -> SensorStream:
    """Base-rate truth interpolated at the sensor's clock, plus noise and dropouts."""
    t = np.arange(t_base[0], t_base[-1] + 1e-12, 1.0 / spec.rate_hz)
    channels = {}
    for name, std in spec.noise.items():
        clean = np.interp(t, t_base, truth[name])
        channels[name] = clean + (rng.normal(0.0, std, t.size) if std > 0 else 0.0)
    valid = rng.random(t.size) >= spec.dropout
    return SensorStream(spec.name, wheel, t, channels, valid)
