"""Offline estimation: the service's deterministic core driven from a log.

From a tiremu recording (can-interface.md section 7: it holds the start time, the frames
with their monotonic receive times, the ticks, the events and the frames sent) the core
is fed exactly what the service fed it, in sequence order, so its frames are the service's
byte for byte when the recording dropped nothing. From any other log, the log's timestamps
are the monotonic time base: the buses open at the first frame, the ticks run on the
configured cycle from there, and every send succeeds.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import can

from daemon import mcap_format as fmt
from daemon.config import ServiceConfig, load_databases
from daemon.core import Core, OutFrame
from daemon.service import RECORDER_STATES, estimate_record
from replay.mcap_reader import Record

NS = 1_000_000_000


@dataclass
class EstimateRow:
    """One wheel's estimate at one tick."""

    t_ns: int
    wheel: str
    fields: dict[str, Any]


@dataclass
class OfflineResult:
    rows: list[EstimateRow] = field(default_factory=list)
    # (id, data) the core built for each frame the service reports as sent (tx record)
    sent: list[tuple[int, bytes]] = field(default_factory=list)
    recorded_tx: list[tuple[int, bytes]] = field(default_factory=list)  # what the service sent
    dropped_records: int = 0  # sequence gaps and reported drops in the recording
    unknown_bus_frames: int = 0  # frames of a bus the config does not have
    inputs: list[tuple[int, dict[str, dict[str, float | None]]]] = field(default_factory=list)
    frames: int = 0
    ticks: int = 0

    @property
    def reproduced(self) -> bool | None:
        """Whether the core's frames equal the recorded ones (None: not a recording)."""
        if not self.recorded_tx:
            return None
        return self.sent == self.recorded_tx

    @property
    def complete(self) -> bool:
        """Whether the recording dropped nothing (only then must it be reproduced)."""
        return self.dropped_records == 0 and self.unknown_bus_frames == 0


def _collect(result: OfflineResult, t_ns: int, out: list[OutFrame], core: Core) -> None:
    result.inputs.append((t_ns, core.wheel_inputs()))
    for f in out:
        if f.fields is not None and f.wheel is not None:
            result.rows.append(EstimateRow(t_ns, f.wheel, estimate_record(f.fields)))


def replay_recording(records: Iterable[Record], config: ServiceConfig) -> OfflineResult:
    """Feed a tiremu recording's records to a fresh core, in sequence order."""
    it = iter(records)
    result = OfflineResult()
    core: Core | None = None
    pending: list[OutFrame] = []
    last_seq: int | None = None
    databases = load_databases(config.buses)
    for rec in it:
        if last_seq is not None and rec.sequence != last_seq + 1:
            result.dropped_records += rec.sequence - last_seq - 1
        last_seq = rec.sequence
        data = rec.data
        if rec.topic == fmt.EVENTS_TOPIC and data.get("kind") == "start":
            core = Core(config, databases, int(data["t_mono_ns"]))
            continue
        if core is None:
            continue  # records before the start event (none in a first segment)
        t = int(data.get("t_mono_ns", 0))
        bus_tx = fmt.parse_can_topic(rec.topic)
        if bus_tx is not None:
            bus, tx = bus_tx
            msg, _ = fmt.frame_from_record(data, rec.log_time, tx)
            if tx:
                result.recorded_tx.append((msg.arbitration_id, bytes(msg.data)))
                built = _match_send(core, pending, msg.arbitration_id, t, ok=True)
                result.sent.append((msg.arbitration_id, b"" if built is None else built.data))
            elif bus in config.buses:
                result.frames += 1
                core.frame(t, bus, msg)
            else:
                result.unknown_bus_frames += 1
        elif rec.topic == fmt.TICK_TOPIC:
            pending = core.tick(t, int(data.get("missed", 0)))
            result.ticks += 1
            _collect(result, t, pending, core)
        elif rec.topic == fmt.EVENTS_TOPIC:
            if data.get("kind") == "recording_drops":
                result.dropped_records += int(data.get("count", 0))
            _event(core, pending, data, t)
    return result


def _match_send(core: Core, pending: list[OutFrame], fid: int, t: int, ok: bool) -> OutFrame | None:
    """The service's send result for the frame with ``fid`` the last tick built."""
    core.send_result(t, fid, ok)
    for i, f in enumerate(pending):
        if f.arbitration_id == fid:
            return pending.pop(i)
    return None


def _event(core: Core, pending: list[OutFrame], data: dict[str, Any], t: int) -> None:
    kind = data.get("kind")
    if kind == "bus_opened":
        core.bus_opened(t, str(data["bus"]))
    elif kind == "bus_closed":
        core.bus_closed(t, str(data["bus"]))
    elif kind == "send_failed":
        _match_send(core, pending, int(data["arbitration_id"]), t, ok=False)
    elif kind == "recording_state":
        name = str(data["state"]).lower()
        core.recording_state(t, RECORDER_STATES.get(name, RECORDER_STATES["stopped_error"]))


def replay_log(
    frames: Iterable[tuple[float, str | None, can.Message]], config: ServiceConfig
) -> OfflineResult:
    """Feed (time [s], channel, message) from any log; the log's times are the time base."""
    result = OfflineResult()
    tick_ns = round(config.tick_s * NS)
    buses = list(config.buses)
    core: Core | None = None
    next_tick = 0
    for t_s, channel, msg in frames:
        t = round(t_s * NS)
        if core is None:
            core = Core(config, load_databases(config.buses), t)
            for b in buses:
                core.bus_opened(t, b)
            next_tick = t + tick_ns
        while t > next_tick:
            _tick(core, next_tick, result)
            next_tick += tick_ns
        bus = channel if channel in config.buses else buses[0]
        core.frame(t, bus, msg)
        result.frames += 1
    if core is not None:
        _tick(core, next_tick, result)
    return result


def _tick(core: Core, t: int, result: OfflineResult) -> None:
    out = core.tick(t)
    result.ticks += 1
    for f in out:
        core.send_result(t, f.arbitration_id, True)
        result.sent.append((f.arbitration_id, f.data))
    _collect(result, t, out, core)


def rows_as_columns(rows: list[EstimateRow]) -> Iterator[dict[str, Any]]:
    """Flat dicts (t_s, wheel, mu, quality, ...) for CSV/Parquet writers."""
    for r in rows:
        yield {"t_s": r.t_ns / NS, "wheel": r.wheel, **r.fields}
