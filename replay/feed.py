"""The virtual vehicle: a driving scenario turned into the frames its sensors would send.

Pure apart from taking the scenario's seed: no bus, file or clock. ``replay.feed_cli``
schedules these frames on a bus or writes them to a log.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import can
import numpy as np
from numpy.typing import NDArray

from tiremu.replay import truth as truth_io
from tiremu.sim.vehicle_frames import merge, scenario_blocks, truth_rows

if TYPE_CHECKING:
    from tiremu.sim.scenarios import Scenario, Setup


@dataclass(frozen=True)
class FeedOptions:
    """What to simulate and how the sensors misbehave."""

    scenario: str = "skid_pad"  # a name in sim.scenarios.SCENARIOS
    # KEY -> VALUE text over the defaults of the scenario's parameters and of
    # sim.scenarios.Setup (pressure, wear, noise); ValueError names a bad one
    settings: dict[str, str] = field(default_factory=dict)
    wheels: tuple[str, ...] = ("FR",)
    preset: str = "faithful"
    seed: int = 0
    dropout: float | None = None  # override every sensor's dropout probability
    bias: dict[str, float] = field(default_factory=dict)  # transducer channel -> offset
    duration: float | None = None  # cut the drive after this many seconds


@dataclass(frozen=True)
class Drive:
    """The frames in time order and the ground truth."""

    t: NDArray[np.float64]
    ids: NDArray[np.uint32]
    payloads: list[bytes]
    truth: truth_io.Truth
    scenario: Scenario  # the parameters the drive was simulated with
    setup: Setup  # and its tyre and sensor noise
    at_limit_s: float  # time the front axle spent at its lateral limit (more a_y than mu carries)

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
    """Run the scenario (sim/) and encode its sensor streams (reference DBC).

    ValueError (also sim's ParameterError) for an unknown scenario or a bad setting."""
    from tiremu.dbc import load_reference
    from tiremu.sim import scenarios
    from tiremu.sim.sensors import default_sensors

    drive, setup = scenarios.scenario(options.scenario, options.settings)
    sensors = tuple(
        spec
        if options.dropout is None or spec.name == "truth"
        else replace(spec, dropout=options.dropout)
        for spec in default_sensors()
    )
    base = scenarios.ScenarioConfig(
        preset=options.preset, instrumented=options.wheels, sensors=sensors, seed=options.seed
    )
    result = scenarios.run(drive, setup.apply(base))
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
    at_limit = (
        result.at_limit
        if options.duration is None
        else result.at_limit[result.t <= options.duration]
    )
    at_limit_s = float(at_limit.sum()) / base.base_rate_hz
    return Drive(t, ids, payloads, truth, drive, setup, at_limit_s)
