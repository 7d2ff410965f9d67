"""Simulated drives through the service's core for the plausibility tests (gate 9).

A drive is a sim.scenarios profile, sampled by the simulator's sensors and encoded through
the reference DBC; the core is fed its frames and ticked every 10 ms, and every tick's
estimate and status frame is kept. A sign error is made in the config (an axis override
on a correct-sign drive), or in the log itself (``flip_stream``).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import can
import numpy as np

from tests.daemon_configs import config_text
from tiremu.daemon.config import load_config, load_databases
from tiremu.daemon.core import Core
from tiremu.daemon.wheel import WheelProcessor
from tiremu.dbc import load_reference
from tiremu.estimator.plausibility import Finding, State
from tiremu.sim.scenarios import DriveProfile, ScenarioConfig, ScenarioResult, run_scenario
from tiremu.sim.vehicle_frames import merge, scenario_blocks

DB = load_reference()
TICK_NS = 10_000_000
# role -> (input of tests.daemon_configs, sensor quantity)
FLIPS = {"fy": "forces", "mz": "moments", "alpha": "slip"}


def ramp(mu: float, ay_max: float, duration: float = 5.0, speed: float = 15.0) -> DriveProfile:
    """Steady speed, lateral acceleration rising linearly from 0 (left turn: FR outer)."""
    t = np.arange(0.0, duration, 0.01)
    a_y = ay_max * t / duration
    mus = np.full(t.size, mu)
    return DriveProfile("ramp", t, np.full(t.size, speed), a_y, mus, mus)


def sine(frequency: float, ay: float, mu: float = 1.0, duration: float = 5.0) -> DriveProfile:
    t = np.arange(0.0, duration, 0.01)
    a_y = ay * np.sin(2 * np.pi * frequency * t)
    mus = np.full(t.size, mu)
    return DriveProfile("sine", t, np.full(t.size, 12.0), a_y, mus, mus)


def skid_pad(mu: float) -> DriveProfile:
    """The paper's test: radius 40 m, clockwise (FR inner), speed rising to the limit."""
    t = np.arange(0.0, 60.0, 0.01)
    v = 5.0 + 0.5 * t
    mus = np.full(t.size, mu)
    return DriveProfile("skid_pad", t, v, -v * v / 40.0, mus, mus, stop_at_limit=True)


def simulate(profile: DriveProfile, seed: int = 1, **config: object) -> ScenarioResult:
    return run_scenario(profile, ScenarioConfig(instrumented=("FR",), seed=seed, **config))  # type: ignore[arg-type]


def flip_stream(result: ScenarioResult, channel: str) -> ScenarioResult:
    """The drive with one sensor channel's sign flipped (``fy``, ``mz`` or ``slip_angle``)."""
    streams = []
    for s in result.streams:
        if channel in s.channels and s.sensor != "truth":
            s = replace(s, channels={**s.channels, channel: -s.channels[channel]})
        streams.append(s)
    return replace(result, streams=tuple(streams))


def messages(result: ScenarioResult) -> list[can.Message]:
    t, ids, payloads = merge(scenario_blocks(result, DB))
    return [
        can.Message(timestamp=float(ti), arbitration_id=int(i), data=p, is_extended_id=False)
        for ti, i, p in zip(t, ids, payloads, strict=True)
    ]


def write_config(tmp_path: Path, flip: str | None = None, head: str = "", extra: str = "") -> Path:
    """The test config for FR; ``flip``: a role whose sign the config gets wrong."""
    text = head + config_text(wheels=("FR",), extra=extra)
    if flip is not None:
        section = f"[wheels.FR.inputs.{FLIPS[flip]}]\n"
        text = text.replace(section, f'{section}axis_overrides = {{ {flip} = "-{flip}" }}\n')
    path = tmp_path / "tiremu.toml"
    path.write_text(text)
    path.chmod(0o644)
    return path


@dataclass
class Run:
    """Per tick: time, quality, the status frame's gate (when one went out), finding, state."""

    t_ns: list[int] = field(default_factory=list)
    quality: list[str] = field(default_factory=list)
    finding: list[Finding] = field(default_factory=list)
    state: list[State] = field(default_factory=list)
    status_gates: list[tuple[float, str]] = field(default_factory=list)  # (t [s], FR's gate)

    def times(self, **where: Collection[object]) -> list[float]:
        """Tick times [s] whose quality/finding/state is one of the given values."""
        cols: Mapping[str, list[Any]] = {
            "quality": self.quality,
            "finding": self.finding,
            "state": self.state,
        }
        return [
            t / 1e9
            for i, t in enumerate(self.t_ns)
            if all(cols[k][i] in v for k, v in where.items())
        ]


def drive(config: Path, frames: list[can.Message]) -> Run:
    """Feed the frames to a fresh core, ticking every 10 ms; the buses open at t = 0."""
    cfg = load_config(config)
    core = Core(cfg, load_databases(cfg.buses), 0)
    core.bus_opened(0, "meas")
    wheel = core.wheels[0]
    status = DB.get_message_by_name("STATUS")
    run = Run()
    next_tick = TICK_NS
    for m in frames:
        t = round(m.timestamp * 1e9)
        while t > next_tick:
            _tick(core, next_tick, run, wheel, status)
            next_tick += TICK_NS
        core.frame(t, "meas", m)
    _tick(core, next_tick, run, wheel, status)
    return run


def _tick(core: Core, t: int, run: Run, wheel: WheelProcessor, status: Any) -> None:
    out = core.tick(t)
    for f in out:
        core.send_result(t, f.arbitration_id, True)
        if f.kind == "estimate":
            assert f.fields is not None
            run.t_ns.append(t)
            run.quality.append(f.fields.quality.name)
            run.finding.append(wheel.finding)
            run.state.append(wheel.plausibility.state)
        else:
            d = status.decode(f.data)
            if d["Page"] == 1:
                run.status_gates.append((t / 1e9, str(d["FirstFailingGate_FR"])))
