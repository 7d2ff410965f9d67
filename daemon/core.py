"""The deterministic core of the service: events in, frames to send out.

No threads, sockets or clock reads: every event carries its monotonic time in ns. Fed the
same events, it returns byte-identical frames; the service loop and the offline tools
(``tiremu estimate``) both drive this object.

Events: :meth:`Core.frame` (a received frame), :meth:`Core.bus_opened`,
:meth:`Core.bus_closed`, :meth:`Core.send_result`, :meth:`Core.recording_state` and
:meth:`Core.tick`, which returns the frames to send: one estimate frame per wheel every
tick (docs/can-interface.md section 3) and the status frame every status cycle (section 4).

Frames are processed in batches, in stages with array interfaces: screening and decoding,
a bus's inputs together (daemon.samples, daemon.inputs); every input's deadlines, filters,
transient tests and values at the ticks, as (inputs, ticks) arrays (daemon.input_state);
every wheel's restarts, validity and role values (daemon.wheel_table), its start-up
(WheelProcessor.begun); the input chain and the noise estimate per wheel; the estimator,
gate 9's findings and the gates but the slip angle's for every wheel and tick in one call
(daemon.verdict); per wheel one loop over its ticks for the rest of the state rule
(hysteresis, gate 9's state, quality, hold); every wheel's estimate frames encoded in one
call, the status pages in another. The service's
frames since the last event are one batch (:meth:`Core.frame` only keeps them); ``tiremu
estimate`` hands a chunk of a log as one batch (:meth:`Core.batch`) and says, before each
event, up to which of its rows the frames have arrived (:meth:`Core.receive`). Ticks run
the same way: :meth:`Core.tick` is :meth:`Core.ticks` of one tick, and ``tiremu estimate``
runs thousands in one call, each stage once over all of them. Both call the same
functions, and the output does not depend on the batch sizes
(tests/test_engine_equivalence.py).
"""

from __future__ import annotations

import copy
import logging
from bisect import bisect_left
from collections import Counter
from collections.abc import Callable, Sequence
from itertools import chain
from typing import TYPE_CHECKING, NamedTuple, ParamSpec, TypeVar

import numpy as np
from numpy.typing import NDArray

from tiremu.common.units import NS
from tiremu.common.version import __version__
from tiremu.daemon.config import ANALYSED_ROLES, ServiceConfig
from tiremu.daemon.frames import (
    EstimateFields,
    StatusFields,
    encode_estimates,
    encode_statuses,
)
from tiremu.daemon.input_state import (
    InputState,
    RateGroup,
    Restarts,
    RunTicks,
    RunValues,
    Taken,
    run_deadlines,
    run_values,
)
from tiremu.daemon.inputs import (
    REJECTS,
    BusDecoder,
    Frame,
    InputDecoder,
    Reject,
    Screen,
    bus_state_from_error_frame,
)
from tiremu.daemon.samples import BusRows, FrameBatch, split
from tiremu.daemon.verdict import EstimatorInputs, Judged, judge_estimates
from tiremu.daemon.wheel import TickState, WheelProcessor, WheelReport
from tiremu.daemon.wheel_table import WheelTable
from tiremu.dbc import WHEELS
from tiremu.dbc.e2e import COUNTER_MAX
from tiremu.dbc.quality import BusState, Gate, Quality, RecordingState, ServiceState
from tiremu.estimator.plausibility import Confirmation, config_table

if TYPE_CHECKING:
    from cantools.database.can import Database

log = logging.getLogger("tiremu.core")

T = TypeVar("T")
P = ParamSpec("P")
SEND_FAULT_S = 1.0  # BUS_FAULT while the service's own send failed less than this ago


class OutFrame(NamedTuple):
    """A frame the core asks the service to send on the output bus."""

    arbitration_id: int
    data: bytes
    kind: str  # "estimate" or "status"
    wheel: str | None = None
    fields: EstimateFields | None = None  # what an estimate frame carries, for recordings
    gate: Gate | None = None  # the wheel's first failing gate at the tick, for recordings


class BatchError(Exception):
    """A step failed in a run of several ticks (:meth:`Core.ticks`): the core is left
    part way; the caller repeats the ticks one by one from its state before the run."""


class TickOutput(NamedTuple):
    """One tick's frames, and what offline analysis keeps of it (:meth:`Core.ticks`)."""

    t_ns: int
    frames: list[OutFrame]
    inputs: dict[str, dict[str, float | None]] | None  # Core.wheel_inputs at the tick
    status: StatusFields | None  # the status fields at the tick


class _StatusInputs(NamedTuple):
    all_open: bool
    bus_states: tuple[BusState, ...]
    rejected: int
    missed: int
    recording: RecordingState


class Core:
    """The service's processing, driven by events (see the module docstring)."""

    def __init__(
        self, config: ServiceConfig, databases: dict[str, Database], start_ns: int
    ) -> None:
        self.config = config
        self.start_ns = start_ns
        self.bus_open = {name: False for name in config.buses}
        self.bus_state = {name: BusState.NOT_OPEN for name in config.buses}
        self.last_send_failure_ns: int | None = None
        self.recording = RecordingState.OFF
        self.missed_ticks = 0
        self.error_frames = 0
        self.counters: dict[int, int] = {}
        self._status_page = 0
        self._next_status_ns = start_ns
        self._by_bus: dict[str, dict[tuple[int, bool], InputState]] = {b: {} for b in config.buses}
        self.wheels: list[WheelProcessor] = []
        # the filtered inputs by rate, each rate filtered in one call per run; the others
        self._groups: dict[float, RateGroup] = {}
        self._unfiltered: list[InputState] = []
        for wheel in config.wheels:
            states = []
            for inp in wheel.inputs:
                message = databases[inp.bus].get_message_by_frame_id(inp.frame_id)
                decoder = InputDecoder(inp, message)
                group = None
                if not InputState.is_slow(decoder.roles):
                    group = self._groups.get(inp.rate_hz)
                    if group is None:
                        group = RateGroup(config.filter_cutoff_hz, inp.rate_hz, config.filter_order)
                        self._groups[inp.rate_hz] = group
                state = InputState(decoder, start_ns, group)
                if group is None:
                    self._unfiltered.append(state)
                self._by_bus[inp.bus][(inp.frame_id, inp.extended)] = state
                states.append(state)
            self.wheels.append(WheelProcessor(wheel, config, states, start_ns))
        self.screens = {
            b: Screen({k: s.config for k, s in states.items()}, config.buses[b].fd)
            for b, states in self._by_bus.items()
        }
        self._bus_names = list(config.buses)
        self._bus_index = {b: k for k, b in enumerate(self._bus_names)}
        self._inputs = [i for w in self.wheels for i in w.inputs]  # the wheels' order
        row = {id(state): k for k, state in enumerate(self._inputs)}  # in the run's arrays
        self._group_rows = [(g, [row[id(s)] for s in g.members]) for g in self._groups.values()]
        self._unfiltered_rows = [(s, row[id(s)]) for s in self._unfiltered]
        self._table = WheelTable(self.wheels)
        self._plausibility = config_table([w.plausibility.config for w in self.wheels])
        self._screens = [self.screens[b] for b in self._bus_names]
        self._states = [[self._by_bus[b][k] for k in self.screens[b].keys] for b in self._bus_names]
        self._decoders = [BusDecoder([s.decoder for s in states]) for states in self._states]
        self._buffer: list[tuple[int, int, Frame]] = []  # frames since the last tick (service)
        self._batch: FrameBatch | None = None  # the batch being received
        self._received = 0  # its rows received so far
        self._rows: list[BusRows] = []
        self._cursor: list[tuple[int, int]] = []  # per bus: error and rejected rows reached
        self._strict = False  # a run of several ticks: a failing step raises (Core.ticks)
        # per wheel: the buses it needs (its inputs' and the output bus)
        self._needed = [
            sorted({i.config.bus for i in w.inputs} | {config.output_bus}) for w in self.wheels
        ]

    # -- events ---------------------------------------------------------------------------
    def frame(self, t_ns: int, bus: str, frame: Frame) -> None:
        """A frame received on ``bus`` at monotonic time ``t_ns`` (the service): kept until
        the next event, then screened, decoded and counted with the others (:meth:`batch`)."""
        k = self._bus_index.get(bus)
        if k is not None:  # a bus the config does not have: nothing of it is used
            self._buffer.append((t_ns, k, frame))

    def batch(self, frames: FrameBatch) -> None:
        """A batch of received frames (daemon.samples), for :meth:`receive`: the frames of
        one tick or a chunk of a log. The last batch must have been received to its end."""
        self._flush_buffer()
        self._attach(frames)

    def receive(self, row: int) -> None:
        """The batch's frames before ``row`` have arrived (all, up to the next event, which
        sees them as if they had come one by one: error frames in order, counts). The
        inputs' samples are received by the ticks' deadlines (daemon.input_state.
        run_deadlines: what a tick gets does not depend on when they were received)."""
        batch = self._batch
        if row == self._received:
            return
        if batch is None or not self._received <= row <= len(batch):
            raise ValueError(f"receive({row}): outside the batch")
        for b, rows in enumerate(self._rows):
            err, rej = self._cursor[b]
            err_end = bisect_left(rows.error_rows, row, lo=err)
            rej_end = bisect_left(rows.rejected_rows, row, lo=rej)
            if err_end == err and rej_end == rej:
                continue
            name = self._bus_names[b]
            for r in rows.error_rows[err:err_end]:
                self.error_frames += 1
                n = int(batch.length[r])
                data = batch.data[r, :n].tobytes()
                self.bus_state[name] = bus_state_from_error_frame(
                    int(batch.id[r]), data, self.bus_state[name]
                )
            if rej_end > rej:
                codes = np.bincount(rows.rejected_codes[rej:rej_end], minlength=len(REJECTS))
                rejected = self.screens[name].rejected
                for code, count in enumerate(codes.tolist()):
                    if count:
                        rejected[REJECTS[code]] += count
            self._cursor[b] = (err_end, rej_end)
        self._received = row

    def _attach(self, frames: FrameBatch) -> None:
        if self._batch is not None and self._received != len(self._batch):
            raise ValueError("a batch before the last one was received to its end")
        samples, self._rows = split(frames, self._screens, self._decoders)
        for states, per_input in zip(self._states, samples, strict=True):
            for state, got in zip(states, per_input, strict=True):
                state.attach(got)
        self._batch = frames
        self._received = 0
        self._cursor = [(0, 0)] * len(self._rows)

    def _flush_buffer(self) -> None:
        """The service's frames since the last event, as one batch, received."""
        if not self._buffer:
            return
        frames = FrameBatch.of_frames(self._buffer)
        self._buffer.clear()
        self._attach(frames)
        self.receive(len(frames))

    def copy(self) -> Core:
        """A deep copy, to repeat ticks from (:class:`BatchError`); what no event changes
        is shared: the config, the decoders, the received batch with its samples, and what
        each input and wheel only ever replaces (InputState.unchanging,
        WheelProcessor.unchanging)."""
        shared: list[object] = [self.config, self._batch, *self._rows, *self._decoders]
        shared += [x for states in self._states for s in states for x in s.unchanging()]
        shared += [x for wheel in self.wheels for x in wheel.unchanging()]
        memo: dict[int, object] = {id(x): x for x in shared}
        return copy.deepcopy(self, memo)

    def bus_opened(self, t_ns: int, bus: str) -> None:
        """The bus was (re)created: its inputs' deadlines count from now."""
        self._flush_buffer()
        self.bus_open[bus] = True
        self.bus_state[bus] = BusState.ERROR_ACTIVE
        for state in self._by_bus[bus].values():
            state.restart_deadline(t_ns)

    def bus_closed(self, t_ns: int, bus: str) -> None:
        del t_ns
        self._flush_buffer()
        self.bus_open[bus] = False
        self.bus_state[bus] = BusState.NOT_OPEN

    def send_result(self, t_ns: int, arbitration_id: int, ok: bool) -> None:
        """Outcome of sending a frame returned by :meth:`tick`: the counter advances on success."""
        if ok:
            self.counters[arbitration_id] = (self.counters.get(arbitration_id, 0) + 1) % (
                COUNTER_MAX + 1
            )
        else:
            self.last_send_failure_ns = t_ns

    def recording_state(self, t_ns: int, state: RecordingState) -> None:
        del t_ns
        self.recording = state

    @property
    def rejected(self) -> Counter[Reject]:
        """Frames dropped before decoding, by reason (counted at the events)."""
        total: Counter[Reject] = Counter()
        for screen in self.screens.values():
            total.update(screen.rejected)
        return total

    # -- the tick -------------------------------------------------------------------------
    def tick(self, t_ns: int, missed: int = 0) -> list[OutFrame]:
        """Process a tick at ``t_ns`` (``missed`` ticks were skipped before it)."""
        return self.ticks([t_ns], missed=[missed])[0].frames

    def ticks(
        self,
        times: Sequence[int],
        rows: Sequence[int] | None = None,
        missed: Sequence[int] | None = None,
        *,
        all_sent: bool = False,
        inputs: bool = False,
        status: bool = False,
    ) -> list[TickOutput]:
        """Process consecutive ticks at ``times``, before each the batch's frames up to
        ``rows[k]`` received (:meth:`receive`), ``missed[k]`` ticks skipped before it.

        The stages run once over all the ticks: every input's deadlines, filters and values
        at the ticks (daemon.input_state), every wheel's validity and role values
        (daemon.wheel_table), its start-up (:meth:`WheelProcessor.begun`); per wheel over
        all its ticks the input chain and the noise estimate
        (:meth:`WheelProcessor.estimator_inputs`); the estimator, gate 9's findings and the
        gates but the slip angle's for every wheel and tick in one call (daemon.verdict);
        per wheel one loop over its ticks for the rest of the rule (the slip-angle
        hysteresis, gate 9's state, quality, hold: :meth:`WheelProcessor.finish`); the
        estimate frames encoded in one call, the status pages in another; gate 9's
        confirmations logged once the run succeeded. One tick is the service's tick (a
        failing step puts its wheel in ERROR; the input stage and the estimator with the
        gates, each computed for every wheel at once, put every wheel (with inputs) in
        ERROR when they fail); with several, a failing step raises :class:`BatchError`
        (the caller repeats them one by one from its state before). ``all_sent``: every
        frame is sent (the counters advance after each tick; offline). ``inputs``: each
        output also holds the wheels' inputs; ``status``: the last two the status (offline
        analysis).
        """
        self._strict = len(times) > 1
        try:
            return self._ticks(times, rows, missed, all_sent, inputs, status)
        except Exception as err:
            if self._strict:
                raise BatchError(str(err)) from err
            raise
        finally:
            self._strict = False

    def _ticks(
        self,
        times: Sequence[int],
        rows: Sequence[int] | None,
        missed: Sequence[int] | None,
        all_sent: bool,
        keep_inputs: bool,
        keep_status: bool,
    ) -> list[TickOutput]:
        n = len(times)
        if not n:
            return []
        self._flush_buffer()
        received = list(rows) if rows is not None else [self._received] * n
        status_in: list[_StatusInputs] = []
        bus_faults: list[list[bool]] = []  # per tick, per wheel
        for k, t_ns in enumerate(times):
            self.receive(received[k])
            self.missed_ticks += 0 if missed is None else missed[k]
            bus_faults.append(self._bus_faults(t_ns))
            status_in.append(self._status_inputs())
        begun = self._begin(list(times), received, bus_faults)
        inputs_at: list[dict[str, dict[str, float | None]] | None] = [None] * n
        if keep_inputs and n > 1:  # one tick: after its steps (a failed wheel has none)
            inputs_at = list(self._wheel_inputs(n))
        # per wheel over its ticks: the input chain, the noise estimate (vectorised)
        xs: list[list[EstimatorInputs | None]] = [[None] * len(self.wheels) for _ in times]
        for w, wheel in enumerate(self.wheels):
            mine = [(k, b[w]) for k, b in enumerate(begun) if b[w] is not None]
            states = [tick for _, tick in mine if tick is not None]
            if not states:
                continue
            got = self._guarded(wheel, states[0].t_ns, wheel.estimator_inputs, states)
            if got is None:  # one tick (the service): the wheel failed
                wheel.abandon(states[0])
                begun[mine[0][0]][w] = None
                continue
            for (k, _), x in zip(mine, got, strict=True):
                xs[k][w] = x
        # the estimator and the gates for every wheel and tick with inputs, in one call
        judged = self._judged(times[0], begun, xs)
        # per wheel over its ticks: the rest of the rule (daemon.wheel.WheelProcessor.finish)
        fields: list[list[EstimateFields]] = [[] for _ in times]  # per tick, per wheel
        reports: list[list[WheelReport]] = [[] for _ in times]
        confirmed: list[tuple[WheelProcessor, list[tuple[int, Confirmation]]]] = []
        for w, wheel in enumerate(self.wheels):
            ticks_of = [k for k in range(n) if begun[k][w] is not None]
            ticks = [tick for tick in (begun[k][w] for k in ticks_of) if tick is not None]
            finished = self._guarded(
                wheel, times[0], wheel.finish, ticks, [judged[k][w] for k in ticks_of]
            )
            by_tick: dict[int, tuple[EstimateFields, WheelReport]] = {}
            if finished is None:  # one tick (the service): the wheel failed
                for tick in ticks:
                    wheel.abandon(tick)
            else:
                by_tick = dict(zip(ticks_of, finished[0], strict=True))
                confirmed.append((wheel, finished[1]))
            for k in range(n):  # a tick without its fields (its wheel failed): ERROR
                f, r = by_tick.get(k) or (wheel.error_fields(), wheel.report)
                fields[k].append(f)
                reports[k].append(r)
        statuses: list[tuple[int, StatusFields, int, int]] = []  # (tick, fields, page, counter)
        kept_status: list[StatusFields | None] = []
        for k, t_ns in enumerate(times):
            due = self._status_due(t_ns, all_sent)
            if due is not None:
                statuses.append((k, self._status_from(status_in[k], reports[k]), *due))
            kept = keep_status and k >= n - 2
            kept_status.append(self._status_from(status_in[k], reports[k]) if kept else None)
        gates = [[r.gate for r in per_tick] for per_tick in reports]
        t0 = times[0]
        frames = self._estimate_frames(t0, fields, gates, all_sent)
        fid = self.config.status_id
        status_data = encode_statuses(
            [(f, page, counter) for _, f, page, counter in statuses], self.config.status_data_id
        )
        status_at = {
            k: OutFrame(fid, d, "status") for (k, *_), d in zip(statuses, status_data, strict=True)
        }
        if keep_inputs and n == 1:
            inputs_at = [self.wheel_inputs()]
        out = []
        for k, t_ns in enumerate(times):
            tick_frames = [per_wheel[k] for per_wheel in frames]
            status_frame = status_at.get(k)
            if status_frame is not None:
                tick_frames.append(status_frame)
            out.append(TickOutput(t_ns, tick_frames, inputs_at[k], kept_status[k]))
        for wheel, confirmations in confirmed:  # once the run succeeded (a failed one repeats)
            wheel.log_confirmations(confirmations)
        return out

    def _begin(
        self, times: list[int], rows: list[int], bus_faults: list[list[bool]]
    ) -> list[list[TickState | None]]:
        """A run's first stage, per tick and wheel (None: the wheel failed): every input's
        deadlines and values (daemon.input_state), every wheel's restarts, validity and
        role values (daemon.wheel_table), then each wheel's start-up and tick states."""
        n = len(times)
        try:
            at, upto = np.asarray(times, dtype=np.int64), np.asarray(rows, dtype=np.int64)
            ticks = run_deadlines(self._inputs, upto, at)
            restart = self._table.restarts(ticks.timed_out)
            dropped = self._table.dropped(ticks.timed_out, restart)
            values = self._values(ticks, Restarts.of(ticks, restart), dropped)
            runs = self._table.runs(ticks, values)
        except Exception:
            if self._strict:
                raise
            log.exception("input filters failed at t=%d ns", times[0])
            for state in self._inputs:  # what arrived by the tick is dropped with it
                state.received_by(rows[-1])
            for wheel in self.wheels:
                wheel.fail()
            return [[None] * len(self.wheels) for _ in range(n)]
        per_wheel: list[list[TickState | None]] = []
        for w, wheel in enumerate(self.wheels):
            faults = [per_tick[w] for per_tick in bus_faults]
            got = self._guarded(wheel, times[0], wheel.begun, times, faults, runs[w])
            per_wheel.append(list(got) if got is not None else [None] * n)
        return [list(tick) for tick in zip(*per_wheel, strict=True)]

    def _values(self, ticks: RunTicks, restarts: Restarts, dropped: NDArray[np.bool_]) -> RunValues:
        """Every input's value at each tick: each rate group's filters and transient tests
        in one call, restarted where its wheel says."""
        taken: dict[int, Taken] = {}  # by the input's row
        for group, rows in self._group_rows:
            taken.update(zip(rows, group.advance(ticks, restarts, rows), strict=True))
        for state, k in self._unfiltered_rows:
            taken[k] = state.latest(ticks, restarts, k)
        return run_values(self._inputs, [taken[k] for k in range(len(self._inputs))], dropped)

    def _bus_faults(self, t_ns: int) -> list[bool]:
        """Per wheel, BUS_FAULT at ``t_ns``: a bus it needs is closed, bus-off or error
        passive, or the service's own send failed less than SEND_FAULT_S ago."""
        send_fault = (
            self.last_send_failure_ns is not None
            and t_ns - self.last_send_failure_ns < SEND_FAULT_S * NS
        )
        faulty = {
            b: not self.bus_open[b]
            or self.bus_state[b] in (BusState.BUS_OFF, BusState.ERROR_PASSIVE)
            for b in self._bus_names
        }
        return [send_fault or any([faulty[b] for b in needed]) for needed in self._needed]

    def _judged(
        self,
        t_ns: int,
        begun: list[list[TickState | None]],
        xs: list[list[EstimatorInputs | None]],
    ) -> list[list[Judged | None]]:
        """The estimator and the gates (daemon.verdict) of every wheel and tick with
        inputs, per tick and wheel (None: no estimate). If it fails in a one-tick run, the
        wheels with inputs fail (``begun`` set to None for them)."""
        out: list[list[Judged | None]] = [[None] * len(self.wheels) for _ in xs]
        ready = [(k, w, x) for k, row in enumerate(xs) for w, x in enumerate(row) if x is not None]
        try:
            settled = []
            for k, w, _ in ready:
                tick = begun[k][w]
                assert tick is not None
                settled.append(tick.settled)
            rows = judge_estimates(
                [x for _, _, x in ready],
                settled,
                self.wheels[0].estimator,
                self.config.gates,
                self._plausibility,
                [w for _, w, _ in ready],
            )
        except Exception:
            if self._strict:
                raise
            log.exception("the estimator or the gates failed at t=%d ns", t_ns)
            for k, w, _ in ready:
                tick = begun[k][w]
                assert tick is not None
                self.wheels[w].fail()
                self.wheels[w].abandon(tick)
                begun[k][w] = None
            return out
        for (k, w, _), j in zip(ready, rows, strict=True):
            out[k][w] = j
        return out

    def _estimate_frames(
        self,
        t_ns: int,
        fields: list[list[EstimateFields]],
        gates: list[list[Gate]],
        all_sent: bool,
    ) -> list[list[OutFrame]]:
        """Each wheel's estimate frame at each tick of a run from ``t_ns`` (``fields``,
        ``gates``: per tick, per wheel), encoded in one call; with ``all_sent`` each is sent
        (its counter advances frame by frame), else each carries the counter as it is."""
        n, cycle = len(fields), COUNTER_MAX + 1
        mine = [[per_tick[w] for per_tick in fields] for w in range(len(self.wheels))]
        counters, ids = [], []
        for wheel in self.wheels:
            first = self.counters.get(wheel.config.estimate_id, 0)
            counters.append([(first + k) % cycle for k in range(n)] if all_sent else [first] * n)
            ids.append([wheel.config.data_id] * n)
        try:
            flat = encode_estimates(list(chain(*mine)), list(chain(*counters)), list(chain(*ids)))
            data = [flat[w * n : (w + 1) * n] for w in range(len(self.wheels))]
        except Exception:
            if self._strict:
                raise
            data = [self._encoded(w, t_ns, mine, counters) for w in range(len(self.wheels))]
        out = []
        for w, wheel in enumerate(self.wheels):
            config = wheel.config
            if all_sent:
                self.counters[config.estimate_id] = (counters[w][-1] + 1) % cycle
            out.append(
                [
                    OutFrame(config.estimate_id, d, "estimate", config.position, f, per_tick[w])
                    for d, f, per_tick in zip(data[w], mine[w], gates, strict=True)
                ]
            )
        return out

    def _encoded(
        self, w: int, t_ns: int, mine: list[list[EstimateFields]], counters: list[list[int]]
    ) -> list[bytes]:
        """Wheel ``w``'s frame of a one-tick run (Core.ticks) encoded alone, after encoding
        every wheel's failed: ERROR if its own fails (``mine`` set to what it sends)."""
        config = self.wheels[w].config
        try:
            return encode_estimates(mine[w], counters[w], [config.data_id])
        except Exception:
            log.exception("wheel %s: encoding failed at t=%d ns", config.position, t_ns)
            mine[w] = [self.wheels[w].error_fields()]
            return encode_estimates(mine[w], counters[w], [config.data_id])

    def _status_due(self, t_ns: int, sent: bool) -> tuple[int, int] | None:
        """The page and counter of the status frame when one is due at ``t_ns`` (``sent``:
        its counter advances), else None."""
        if t_ns < self._next_status_ns:
            return None
        cycle = round(self.config.status_cycle_s * NS)
        self._next_status_ns += cycle
        if self._next_status_ns <= t_ns:  # after a stall: no burst, the next cycle from now
            self._next_status_ns = t_ns + cycle
        fid = self.config.status_id
        due = self._status_page, self.counters.get(fid, 0)
        self._status_page ^= 1
        if sent:
            self.send_result(t_ns, fid, True)
        return due

    def _guarded(
        self,
        wheel: WheelProcessor,
        t_ns: int,
        step: Callable[P, T],
        *args: P.args,
        **kwargs: P.kwargs,
    ) -> T | None:
        """One step of a wheel's tick, ``step(*args, **kwargs)``; an exception is logged and
        puts the wheel in ERROR (section 3: the held value dropped, the filters restarted):
        None. In a run of several ticks it propagates (:meth:`ticks`)."""
        try:
            return step(*args, **kwargs)
        except Exception:
            if self._strict:
                raise
            log.exception("wheel %s: processing failed at t=%d ns", wheel.config.position, t_ns)
            wheel.fail()
            return None

    def wheel_inputs(self) -> dict[str, dict[str, float | None]]:
        """Each wheel's filtered inputs at the last tick (internal convention), None where
        an input had none or was not healthy (:meth:`WheelProcessor.used`), for offline
        analysis."""
        return self._wheel_inputs(None)[-1]

    def _wheel_inputs(self, n: int | None) -> list[dict[str, dict[str, float | None]]]:
        """:meth:`wheel_inputs` at each of the last run's ``n`` ticks (None: all it has)."""
        roles = ANALYSED_ROLES
        used = {w.config.position: w.used(roles) for w in self.wheels}
        count = n if n is not None else max(len(rows) for rows in used.values())
        none = [None] * len(roles)
        return [
            {
                wheel: dict(zip(roles, rows[k] if len(rows) == count else none, strict=True))
                for wheel, rows in used.items()
            }
            for k in range(count)
        ]

    def _status_inputs(self) -> _StatusInputs:
        """What the status takes of the buses and counters (the wheels: their reports)."""
        rejected = sum(sum(screen.rejected.values()) for screen in self.screens.values())
        return _StatusInputs(
            all(self.bus_open.values()),
            tuple(self.bus_state.values()),
            rejected,
            self.missed_ticks,
            self.recording,
        )

    def _status_from(self, s: _StatusInputs, reports: Sequence[WheelReport]) -> StatusFields:
        """The status frame's fields from ``s`` and the wheels' reports at the tick."""
        by_pos = {w.config.position: r for w, r in zip(self.wheels, reports, strict=True)}

        def per_wheel(attr: str, default: bool) -> tuple[bool, bool, bool, bool]:
            vals = [getattr(by_pos[w], attr) if w in by_pos else default for w in WHEELS]
            return (vals[0], vals[1], vals[2], vals[3])

        gates = [by_pos[w].gate if w in by_pos else Gate.NONE for w in WHEELS]
        if not s.all_open:
            service = ServiceState.WAITING_FOR_BUS
        elif any(
            r.quality
            in (
                Quality.ERROR,
                Quality.BUS_FAULT,
                Quality.HELD_INPUT_TIMEOUT,
                Quality.HELD_INPUT_INVALID,
                Quality.NOT_AVAILABLE,
            )
            for r in by_pos.values()
        ) or s.recording in (RecordingState.STOPPED_DISK_FULL, RecordingState.STOPPED_ERROR):
            service = ServiceState.DEGRADED
        else:
            service = ServiceState.RUNNING
        version = _version_numbers(__version__)
        return StatusFields(
            service=service,
            recording=s.recording,
            bus_states=s.bus_states,
            healthy_wft=per_wheel("healthy_wft", False),
            healthy_slip=per_wheel("healthy_slip", False),
            nominal_pressure=per_wheel("nominal_pressure", False),
            nominal_camber=per_wheel("nominal_camber", False),
            version=version,
            first_failing_gate=(gates[0], gates[1], gates[2], gates[3]),
            rejected_frames=s.rejected,
            missed_ticks=s.missed,
        )


def _version_numbers(version: str) -> tuple[int, int, int]:
    """major.minor.patch of a PEP 440 version (digits only; '0.2.0.dev1' -> (0, 2, 0))."""
    parts = [int("".join(c for c in p if c.isdigit()) or 0) for p in version.split(".")[:3]]
    parts += [0] * (3 - len(parts))
    return parts[0], parts[1], parts[2]
