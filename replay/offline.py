"""Offline estimation: the service's deterministic core driven from a log.

From a tiremu recording (docs/can-interface.md section 7: it holds the start time, the frames
with their monotonic receive times, the ticks, the events and the frames sent) the core
is fed exactly what the service fed it, in sequence order, so its frames are the service's
byte for byte when the recording dropped nothing. From any other log, the log's timestamps
are the monotonic time base: the buses open at the first frame, the ticks run on the
configured cycle from there, and every send succeeds.

A gap in such a log costs O(1), not a tick per tick period (docs/fuzzing.md, "Gaps"):
once every input has timed out and every held value has expired (:func:`steady_after_ns`
after the last frame) and two ticks in a row gave the same output, every further tick
repeats it, with only the E2E counters and the status page advancing, periodically
(:func:`output_period_ticks`). Whole periods of that repeated output are not run: they
are left out of the rows and sent frames and counted in :attr:`OfflineResult.skipped_ticks`.
The ticks after them carry exactly the counters, status pages and states the service
would have sent, since a whole period leaves them where they were.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from tiremu.common.units import NS
from tiremu.daemon import mcap_format as fmt
from tiremu.daemon.config import ServiceConfig, load_databases
from tiremu.daemon.core import SEND_FAULT_S, BatchError, Core, OutFrame, TickOutput
from tiremu.daemon.frames import EstimateFields
from tiremu.daemon.samples import FrameBatch
from tiremu.dbc.e2e import COUNTER_MAX
from tiremu.dbc.quality import Gate
from tiremu.replay.io.frames import FrameArray, LogFrame, message_arrays
from tiremu.replay.mcap_reader import Record

_GATE_NAMES = {g: g.name for g in Gate}  # (an enum's .name is a property: slower per row)
RUN_TICKS = 4096  # ticks per call of Core.ticks (bounds the memory of a run)
PART_TICKS = 4096  # ticks per part of iter_recording (bounds what a caller keeps at a time)


@dataclass
class EstimateRow:
    """One wheel's estimate at one tick."""

    t_ns: int
    wheel: str
    estimate: EstimateFields  # what the estimate frame carries
    gate: str  # the first failing gate's name (dbc.quality.Gate), NONE when all pass

    @property
    def fields(self) -> dict[str, Any]:
        """The estimate as a record (daemon.mcap_format.estimate_record): codes by name."""
        return fmt.estimate_record(self.estimate)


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
    skipped_ticks: int = 0  # ticks of repeated output in gaps, not run (module docstring)
    gaps: int = 0  # gaps in which ticks were skipped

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

    def add_counts(self, other: OfflineResult) -> None:
        """The counts of a later part of the same run added to these."""
        self.frames += other.frames
        self.ticks += other.ticks
        self.skipped_ticks += other.skipped_ticks
        self.gaps += other.gaps
        self.unknown_bus_frames += other.unknown_bus_frames
        self.dropped_records += other.dropped_records

    def add(self, other: OfflineResult) -> None:
        """A later part of the same run appended: its rows, frames, inputs and counts."""
        self.add_counts(other)
        self.rows.extend(other.rows)
        self.sent.extend(other.sent)
        self.recorded_tx.extend(other.recorded_tx)
        self.inputs.extend(other.inputs)


def _collect(result: OfflineResult, tick: TickOutput) -> None:
    if tick.inputs is not None:
        result.inputs.append((tick.t_ns, tick.inputs))
    for f in tick.frames:
        if f.fields is not None and f.wheel is not None:
            assert f.gate is not None  # an estimate frame carries its wheel's gate
            result.rows.append(EstimateRow(tick.t_ns, f.wheel, f.fields, _GATE_NAMES[f.gate]))


def replay_recording(
    records: Iterable[Record], config: ServiceConfig, *, inputs: bool = False
) -> OfflineResult:
    """Feed a tiremu recording's records to a fresh core, in sequence order (``inputs``:
    the result keeps each tick's filtered inputs): :func:`iter_recording`'s parts joined."""
    total = OfflineResult()
    for part in iter_recording(records, config, inputs=inputs):
        total.add(part)
    return total


def iter_recording(
    records: Iterable[Record],
    config: ServiceConfig,
    *,
    inputs: bool = False,
    part_ticks: int = PART_TICKS,
) -> Iterator[OfflineResult]:
    """:func:`replay_recording` in parts, so that what a caller keeps of a long recording
    is bounded: a result of ``part_ticks`` ticks at a time, each holding every record from
    the end of the one before up to the next part's first tick (its ticks' rows and inputs,
    the frames sent and the events after them, the counts), then the rest's."""
    result = OfflineResult()
    core: Core | None = None
    pending: list[OutFrame] = []
    last_seq: int | None = None
    databases = load_databases(config.buses)
    for rec in records:
        if last_seq is not None and rec.sequence != last_seq + 1:
            result.dropped_records += rec.sequence - last_seq - 1
        last_seq = rec.sequence
        data = rec.data
        if rec.topic == fmt.EVENTS_TOPIC and data.get("kind") == fmt.START:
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
            if result.ticks >= part_ticks:
                yield result
                result = OfflineResult()
            (tick,) = core.ticks([t], missed=[int(data.get("missed", 0))], inputs=inputs)
            pending = list(tick.frames)
            result.ticks += 1
            _collect(result, tick)
        elif rec.topic == fmt.EVENTS_TOPIC:
            if data.get("kind") == fmt.RECORDING_DROPS:
                result.dropped_records += int(data.get("count", 0))
            _event(core, pending, data, t)
    yield result


def _match_send(core: Core, pending: list[OutFrame], fid: int, t: int, ok: bool) -> OutFrame | None:
    """The service's send result for the frame with ``fid`` the last tick built."""
    core.send_result(t, fid, ok)
    for i, f in enumerate(pending):
        if f.arbitration_id == fid:
            return pending.pop(i)
    return None


def _event(core: Core, pending: list[OutFrame], data: dict[str, Any], t: int) -> None:
    kind = data.get("kind")
    if kind in (fmt.BUS_OPENED, fmt.BUS_CLOSED) and str(data.get("bus")) not in core.bus_open:
        return  # a bus the config does not have (its frames count as unknown_bus_frames)
    if kind == fmt.BUS_OPENED:
        core.bus_opened(t, str(data["bus"]))
    elif kind == fmt.BUS_CLOSED:
        core.bus_closed(t, str(data["bus"]))
    elif kind == fmt.SEND_FAILED:
        _match_send(core, pending, int(data["arbitration_id"]), t, ok=False)
    elif kind == fmt.RECORDING_STATE:
        core.recording_state(t, fmt.recording_state(str(data["state"])))


def steady_after_ns(config: ServiceConfig) -> int:
    """Time after the last frame from which no deadline, hold or window is still running:
    the longest input timeout, the hold time, the start-up window, a status cycle and the
    send-fault time (docs/can-interface.md sections 3 and 4, docs/fuzzing.md "Gaps"), plus 1 s."""
    timeout = max((i.timeout_s for w in config.wheels for i in w.inputs), default=0.0)
    spans = (timeout, config.hold_time_s, config.startup_window_s, config.status_cycle_s)
    return round((sum(spans) + SEND_FAULT_S + 1.0) * NS)


def output_period_ticks(config: ServiceConfig) -> int | None:
    """Ticks after which repeated output is where it was: whole status cycles in which
    every E2E counter (estimates: one a tick, status: one a cycle) and the status page
    come round; ``None`` when the status cycle is not a whole number of ticks."""
    tick_ns = round(config.tick_s * NS)
    cycle_ns = round(config.status_cycle_s * NS)
    if cycle_ns % tick_ns:
        return None
    return cycle_ns // tick_ns * math.lcm(COUNTER_MAX + 1, 2)


@dataclass
class _Gap:
    """What the driver knows to skip repeated output (see the module docstring)."""

    steady_ns: int  # from steady_after_ns
    period: int | None  # from output_period_ticks
    cycle_ns: int
    last_frame_ns: int = 0
    last_status_ns: int | None = None
    last_output: tuple[Any, ...] | None = None
    repeated: bool = False  # the last two ticks gave the same output


def replay_log(
    frames: Iterable[tuple[float, str | None, can.Message]],
    config: ServiceConfig,
    *,
    inputs: bool = False,
) -> OfflineResult:
    """Feed (time [s], channel, message) from any log; the log's times are the time base
    (``inputs``: the result keeps each tick's filtered inputs)."""
    result, state = replay_segment(frames, config, None, inputs=inputs)
    finish(result, state, inputs=inputs)
    return result


@dataclass
class Checkpoint:
    """The replay's whole state between two frames (the core with its filters,
    hysteresis, holds and noise estimators, the next tick time and the gap-skipping
    state); ``frames`` were fed before it. It pickles, so a log cut into segments can be
    continued in another process (``tiremu batch``): the rows of consecutive segments,
    concatenated, are :func:`replay_log`'s rows of the whole log, wherever the cuts fall."""

    core: Core
    next_tick_ns: int
    gap: _Gap
    frames: int = 0


def replay_segment(
    frames: Iterable[tuple[float, str | None, can.Message]],
    config: ServiceConfig,
    start: Checkpoint | None,
    *,
    inputs: bool = False,
) -> tuple[OfflineResult, Checkpoint | None]:
    """Feed one segment of (time [s], channel, message) from ``start`` (None: the log's
    beginning), as arrays of ``message_arrays`` (replay/io/frames.py) to :func:`replay_arrays`.

    Returns the segment's result and the checkpoint after its last frame (None: no frame
    yet); ``start`` is not changed (a copy goes on), so a retried segment gives the same
    output. After a log's last segment, :func:`finish` runs the final tick. :func:`replay_log`
    is one segment from the beginning, then :func:`finish`.
    """
    messages = (LogFrame(t_s, channel, msg) for t_s, channel, msg in frames)
    return replay_arrays(message_arrays(messages), config, copy.deepcopy(start), inputs=inputs)


def replay_arrays(
    parts: Iterable[FrameArray],
    config: ServiceConfig,
    state: Checkpoint | None,
    *,
    inputs: bool = False,
) -> tuple[OfflineResult, Checkpoint | None]:
    """:func:`replay_segment` for frames as columns (a log read by replay.io.iter_log_arrays),
    going on from ``state`` in place (None: the log's beginning; the checkpoint returned
    is that object then): each part is one batch of the core (daemon.samples), screened,
    decoded and filtered in a few array calls, and its ticks run in runs of up to
    :data:`RUN_TICKS` (Core.ticks), each output with its wheels' filtered inputs when
    ``inputs``. The ticks and the frames each tick sees are those of feeding the frames
    one by one: a tick runs before a frame whose time is later than it, so a tick sees the
    frames whose times (running maximum) are not later than it. Ticks that may be skipped
    as repeated output in a gap (module docstring) run one at a time."""
    result = OfflineResult()
    tick_ns = round(config.tick_s * NS)
    buses = list(config.buses)
    for part in parts:
        n = len(part)
        if not n:
            continue
        t = np.rint(part.t * NS).astype(np.int64)  # round(t_s * NS), frame by frame
        if state is None:
            t0 = int(t[0])
            core = Core(config, load_databases(config.buses), t0)
            for b in buses:
                core.bus_opened(t0, b)
            cycle_ns = round(config.status_cycle_s * NS)
            gap = _Gap(steady_after_ns(config), output_period_ticks(config), cycle_ns)
            state = Checkpoint(core, t0 + tick_ns, gap)
        state.core.batch(_batch(part, t, buses))
        latest = np.maximum.accumulate(t)
        _run_part(state, latest, tick_ns, result, inputs)
        result.frames += n
        state.frames += n
    return result, state


def _run_part(
    state: Checkpoint, latest: NDArray[np.int64], tick_ns: int, r: OfflineResult, inputs: bool
) -> None:
    """The ticks before the part's last frame (``latest``: the running maximum of its
    frame times), then the rest of its frames received."""
    gap, last = state.gap, int(latest[-1])
    received = 0
    while state.next_tick_ns < last:
        count = min(RUN_TICKS, -(-(last - state.next_tick_ns) // tick_ns))
        times = state.next_tick_ns + tick_ns * np.arange(count, dtype=np.int64)
        rows = np.searchsorted(latest, times, side="right")
        seen = np.where(rows > 0, latest[np.maximum(rows - 1, 0)], gap.last_frame_ns)
        in_gap = times - np.maximum(seen, gap.last_frame_ns) > gap.steady_ns
        run = int(np.argmax(in_gap)) if in_gap.any() else count
        if run:  # no tick of the run can be skipped (_skip needs a gap of steady_ns)
            _run(state, times[:run].tolist(), rows[:run].tolist(), received, latest, r, inputs)
            received = int(rows[run - 1])
            state.next_tick_ns = int(times[run - 1]) + tick_ns
            continue
        # a tick in a gap: received up to it, then maybe skipped (the frame after it exists)
        received = _receive(state, int(rows[0]), received, latest)
        t_next = int(latest[received])
        state.next_tick_ns += _skip(gap, state.next_tick_ns, t_next, tick_ns, r)
        if t_next > state.next_tick_ns:
            _run(state, [state.next_tick_ns], [received], received, latest, r, inputs)
            state.next_tick_ns += tick_ns
    _receive(state, len(latest), received, latest)


def _receive(state: Checkpoint, row: int, received: int, latest: NDArray[np.int64]) -> int:
    """The part's frames before ``row`` arrive (a new frame ends repeated output)."""
    if row > received:
        state.core.receive(row)
        state.gap.last_frame_ns = max(state.gap.last_frame_ns, int(latest[row - 1]))
        state.gap.repeated = False
        state.gap.last_output = None
    return row


def _run(
    state: Checkpoint,
    times: list[int],
    rows: list[int] | None,
    received: int,
    latest: NDArray[np.int64],
    result: OfflineResult,
    inputs: bool,
) -> None:
    """Ticks at ``times``, each after the part's frames before ``rows[k]`` (None: no more
    frames); every frame sent (``inputs``: with the wheels' filtered inputs). A run that
    fails part way (Core.BatchError) is repeated tick by tick from a copy."""
    saved = state.core.copy() if len(times) > 1 else None
    try:
        outs = state.core.ticks(times, rows, all_sent=True, inputs=inputs, status=True)
    except BatchError:
        assert saved is not None and rows is not None
        state.core = saved
        for t, row in zip(times, rows, strict=True):
            received = _receive(state, row, received, latest)
            _run(state, [t], [row], received, latest, result, inputs)
        return
    gap = state.gap
    rows = rows or [received] * len(times)
    if rows[0] > received:
        gap.last_output = None
    if rows[-1]:
        gap.last_frame_ns = max(gap.last_frame_ns, int(latest[rows[-1] - 1]))
    for out in outs:
        result.ticks += 1
        for f in out.frames:
            result.sent.append((f.arbitration_id, f.data))
            if f.kind == "status":
                gap.last_status_ns = out.t_ns
        _collect(result, out)
    # repeated output: the last two ticks' outputs, with no frame between them
    keys = [(tuple(f.fields for f in o.frames if f.kind == "estimate"), o.status) for o in outs]
    before = gap.last_output if len(outs) == 1 else keys[-2] if rows[-2] == rows[-1] else None
    gap.repeated = keys[-1] == before
    gap.last_output = keys[-1]


def _batch(part: FrameArray, t_ns: NDArray[np.int64], buses: list[str]) -> FrameBatch:
    """A part of a log as a batch of the core: a channel that names a configured bus goes
    there, any other (or none) to the first bus."""
    table = np.array([buses.index(c) if c in buses else 0 for c in part.channels] or [0])
    return FrameBatch(
        t_ns=t_ns,
        bus=table[part.channel].astype(np.intp),
        id=part.id.astype(np.int64),
        extended=part.extended,
        error=part.error,
        remote=part.remote,
        fd=part.fd,
        length=part.dlc.astype(np.int64),
        data=part.data,
    )


def finish(result: OfflineResult, state: Checkpoint | None, *, inputs: bool = False) -> None:
    """The end of the log after its last segment: the final tick, into ``result``
    (``inputs``: with the wheels' filtered inputs)."""
    if state is not None:
        _run(state, [state.next_tick_ns], None, 0, np.zeros(0, np.int64), result, inputs)


def _skip(gap: _Gap, next_tick: int, t: int, tick_ns: int, result: OfflineResult) -> int:
    """Nanoseconds of whole output periods to skip before the tick at ``next_tick`` (0: none).

    Only in the steady state, only from a tick at which a status frame is due (so the
    status phase is kept), and never up to the next frame at ``t``.
    """
    if (
        gap.period is None
        or not gap.repeated
        or gap.last_status_ns is None
        or next_tick - gap.last_frame_ns <= gap.steady_ns
        or next_tick != gap.last_status_ns + gap.cycle_ns
    ):
        return 0
    span = gap.period * tick_ns
    periods = (t - next_tick - 1) // span
    if periods <= 0:
        return 0
    result.skipped_ticks += periods * gap.period
    result.gaps += 1
    return int(periods * span)
