"""The virtual vehicle: a driving scenario turned into the frames its sensors would send.

Pure apart from taking the scenario's seed: no bus, file or clock. ``replay.feed_cli``
schedules these frames on a bus or writes them to a log.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import can
import numpy as np
from numpy.typing import NDArray

from replay import truth as truth_io
from replay.vehicle_frames import merge, scenario_blocks, truth_rows

SCENARIOS = ("skid_pad", "sine_steer", "friction_change")


@dataclass(frozen=True)
class FeedOptions:
    """What to simulate and how the sensors misbehave."""

    scenario: str = "skid_pad"
    wheels: tuple[str, ...] = ("FR",)
    preset: str = "faithful"
    pressure: float = 2.4
    wear: str | float = "new"
    seed: int = 0
    noise_scale: float = 1.0  # multiplies every sensor's default noise (0: noise-free)
    dropout: float | None = None  # override every sensor's dropout probability
    bias: dict[str, float] = field(default_factory=dict)  # transducer channel -> offset
    duration: float | None = None  # cut the drive after this many seconds
    scenario_args: dict[str, float] = field(default_factory=dict)  # e.g. skid_pad accel


@dataclass(frozen=True)
class Drive:
    """The frames in time order and the ground truth."""

    t: NDArray[np.float64]
    ids: NDArray[np.uint32]
    payloads: list[bytes]
    truth: truth_io.Truth

    def messages(self, channel: str | None = None) -> list[can.Message]:
        return [
            can.Message(
                timestamp=float(t),
                arbitration_id=int(i),
                data=p,
                is_extended_id=False,
                channel=channel,
            )
            for t, i, p in zip(self.t, self.ids, self.payloads, strict=True)
        ]


def simulate(options: FeedOptions) -> Drive:
    """Run the scenario (sim/) and encode its sensor streams (reference DBC)."""
    from dbc import load_reference
    from sim import scenarios
    from sim.sensors import SensorSpec, default_sensors

    sensors: list[SensorSpec] = []
    for spec in default_sensors():
        noise = {k: v * options.noise_scale for k, v in spec.noise.items()}
        dropout = (
            spec.dropout if options.dropout is None or spec.name == "truth" else options.dropout
        )
        sensors.append(replace(spec, noise=noise, dropout=dropout))
    config = scenarios.ScenarioConfig(
        preset=options.preset,
        pressure=options.pressure,
        wear=options.wear,
        instrumented=options.wheels,
        sensors=tuple(sensors),
        seed=options.seed,
    )
    run = getattr(scenarios, options.scenario)
    result = run(config, **options.scenario_args)
    if options.bias:
        streams = []
        for s in result.streams:
            if s.sensor == "transducer":
                ch = {k: v + options.bias.get(k, 0.0) for k, v in s.channels.items()}
                s = replace(s, channels=ch)
            streams.append(s)
        result = replace(result, streams=tuple(streams))
    t, ids, payloads = merge(scenario_blocks(result, load_reference()))
    truth = truth_io.from_streams(truth_rows(result))
    if options.duration is not None:
        keep = t <= options.duration
        t, ids = t[keep], ids[keep]
        payloads = [p for p, k in zip(payloads, keep, strict=True) if k]
        truth = {
            w: {c: v[ch["t_s"] <= options.duration] for c, v in ch.items()}
            for w, ch in truth.items()
        }
    return Drive(t, ids, payloads, truth)
