"""Each input's part of the tick, over a run of ticks as arrays: deadlines and health from
the receive times, then the (filtered) values the ticks take (docs/can-interface.md
section 3).

A run is the ticks between two events: the service's is one tick, ``tiremu estimate``'s
thousands; the same functions serve both, and what a tick gets does not depend on how the
ticks were cut into runs (tests/test_engine_equivalence.py). First :func:`run_deadlines`
finds, per tick, the samples received by it, whether a valid one arrived (the tick takes
it), whether an invalid one did and whether the input timed out; the wheels' table
(daemon.wheel_table) says at which ticks its filters restart (a required input of its
wheel timed out). Then :meth:`RateGroup.advance` filters every member's samples and runs
the transient test at the ticks that take one, restarting where told, and
:func:`run_values` gives each tick's value: the last one taken, unless a restart or
(optional inputs) a timeout came after it. Filtered inputs belong to the
:class:`RateGroup` of their rate; slow optional inputs (pressure, camber) have none and
take their latest sample, unfiltered. No clock is read here: every time is an argument (ns).
"""

from __future__ import annotations

from bisect import bisect_left
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from tiremu.common.units import NS
from tiremu.daemon.config import InputConfig
from tiremu.daemon.inputs import InputDecoder
from tiremu.daemon.samples import InputSamples
from tiremu.estimator.filters import FilterGroup
from tiremu.estimator.settling import SettlingGroup

# The transient gate (docs/excitation.md) waits for what the estimate is built from, each
# with the residual that always passes (N, Nm, deg): below the noise a good sensor has after
# the filter, so that on real signals their own noise sets the threshold.
SETTLING_FLOORS = {"fy": 1.0, "fz": 1.0, "mz": 0.01, "alpha": 0.005}
FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
NEVER = np.iinfo(np.int64).min // 2  # "no valid sample yet" as a receive time
_SHORT_RUN = 8  # ticks: up to this many, a run's per-input counts are taken in Python


class RunTicks(NamedTuple):
    """Every input at each tick of a run ((inputs, T) arrays; rows: the core's inputs)."""

    ends: IntArray  # its valid samples received by the tick: indexes below this
    new: BoolArray  # a valid sample arrived since the tick before: the tick takes it
    invalid: BoolArray  # an invalid sample arrived since the tick before
    timed_out: BoolArray  # no valid sample for longer than its timeout (section 3)


class Restarts(NamedTuple):
    """Where a run's inputs restart ((inputs, T): their wheel's required input timed out),
    with what follows from it for every input at once."""

    at: BoolArray
    takes: BoolArray  # a valid sample arrived and the input does not restart
    any: list[bool]  # per input: it restarts somewhere in the run

    @classmethod
    def of(cls, ticks: RunTicks, at: BoolArray) -> Restarts:
        restarting: list[bool] = np.asarray(at.any(axis=1)).tolist()
        return cls(at, ticks.new & ~at, restarting)


def _where(row: BoolArray) -> IntArray:
    """``np.flatnonzero(row)``, without a call for a run of one tick (the service's)."""
    if row.size == 1:
        return _FIRST if row[0] else _NONE
    return np.flatnonzero(row)


_FIRST, _NONE, _ALL_SETTLED = np.zeros(1, np.int64), np.zeros(0, np.int64), np.ones(1, np.bool_)
_NOT_SETTLED = np.zeros(1, np.bool_)
for _constant in (_FIRST, _NONE, _ALL_SETTLED, _NOT_SETTLED):
    _constant.flags.writeable = False


class Taken(NamedTuple):
    """What the ticks of a run that take a sample take: their indexes in the run, the
    (filtered) value of each (rows: the input's roles), whether it has settled and the
    receive time of its sample."""

    ticks: IntArray
    values: FloatArray
    settled: BoolArray
    t_ns: IntArray


class RunValues(NamedTuple):
    """Every input's value at each tick of a run (rows: the inputs in the core's order,
    then one of no input, which never has a value; T ticks)."""

    has: BoolArray  # (inputs + 1, T) it has one
    values: FloatArray  # (inputs + 1, T, columns): its roles' values, NaN where none
    settled: BoolArray  # (inputs + 1, T) its filtered roles in SETTLING_FLOORS have settled
    t_ns: IntArray  # (inputs + 1, T) receive time of the sample of its value


class RateGroup:
    """The low-pass filters and transient tests of every filtered input at one rate: a few
    ``sosfilt`` and numpy calls per run for all of them (estimator.filters,
    estimator.settling), each input's state carried on its own.

    A member's samples are filtered from its first unfiltered one to the end of its batch
    (daemon.samples: the frames of one tick in the service, a chunk of a log offline) and
    each tick takes the output at its last sample. The filter is a recurrence over
    samples, so its output at a sample does not depend on how the samples were cut into
    calls; a restart drops the outputs filtered ahead and starts again from the next sample."""

    def __init__(self, cutoff_hz: float, rate_hz: float, order: int) -> None:
        self.filter = FilterGroup(cutoff_hz, rate_hz, order)
        self.group_delay_s = self.filter.group_delay_s
        self.settling = SettlingGroup(rate_hz, self.group_delay_s)
        self.members: list[InputState] = []

    def join(self, state: InputState) -> int:
        """Add an input; returns its member index in the filter and the transient test."""
        member = self.filter.add(len(state.roles))
        floor = [SETTLING_FLOORS.get(r, np.inf) for r in state.roles]
        if self.settling.add(floor) != member:
            raise AssertionError("filter and transient test members out of step")
        self.members.append(state)
        return member

    def restart(self, member: int) -> None:
        self.filter.reset(member)
        self.settling.reset(member)

    def advance(self, ticks: RunTicks, restarts: Restarts, rows: list[int]) -> list[Taken]:
        """Per member (``rows``: its row in ``ticks`` and ``restarts``): what each tick
        that takes a sample takes. The ticks between two restarts are a segment; only a
        restart's last tick in a row starts one (the ticks it restarts at take nothing
        that lasts). Segment by segment, all members' at once: the filter over the
        segment's samples, then the transient test at its taking ticks."""
        plans = {m: self.members[m].segments(ticks, restarts, k) for m, k in enumerate(rows)}
        got: dict[int, list[Taken]] = {m: [] for m in plans}
        for j in range(max((len(p) for p in plans.values()), default=0)):
            now = {m: p[j] for m, p in plans.items() if j < len(p)}
            for m, segment in now.items():
                if segment.restart:
                    self.members[m].restart_filter(segment.first)
            blocks = {m: b for m in now if (b := self.members[m].unfiltered(now[m].to)) is not None}
            if blocks:
                for m, y in self.filter.process(blocks).items():
                    self.members[m].filtered(y)
            due = {m: s.due(self.members[m]) for m, s in now.items() if s.ticks.size}
            flags = self.settling.update(due) if due else {}
            for m, segment in now.items():
                if segment.ticks.size:
                    got[m].append(self.members[m].took(segment, due[m][2], flags[m]))
        return [_joined(parts, len(self.members[m].roles)) for m, parts in got.items()]


class Segment(NamedTuple):
    """Ticks of a run between two restarts, for :meth:`RateGroup.advance`."""

    restart: bool  # the filter restarts at its first sample
    first: int  # the first sample the transient test has not seen
    ticks: IntArray  # the ticks (of the run) that take a sample in it
    ends: IntArray  # their sample ends
    to: int  # the samples are filtered up to here

    def due(self, state: InputState) -> tuple[FloatArray, IntArray, FloatArray]:
        """The transient test's input (estimator.settling): the samples from the first it
        has not seen to the last tick's end, each tick's end among them, and the filter's
        output there."""
        last = int(self.ends[-1])
        return (
            state.samples.values[self.first : last],
            self.ends - self.first,
            state.outputs_at(self.ends - 1, last),
        )


def _joined(parts: list[Taken], width: int) -> Taken:
    if len(parts) == 1:
        return parts[0]
    if not parts:
        none = np.zeros(0, np.int64)
        return Taken(none, np.zeros((0, width)), np.zeros(0, np.bool_), none)
    return Taken(*(np.concatenate(column) for column in zip(*parts, strict=True)))


class InputState:
    """The samples, deadline, filter and value of one input message.

    The samples come in batches (daemon.samples.InputSamples, :meth:`attach`); a run's
    ticks receive theirs in :func:`run_deadlines`, and attaching the next batch receives
    the rest of the last. Indexes ``[_c, _e)`` of the batch's samples are received and not
    taken by a tick yet; the filter's outputs ``_y`` are those of samples ``[_y_start,
    _y_end)``. Invariants: ``_y_start <= _c <= _e`` and, once a run is over, every
    received sample is taken (``_c == _e``) and its filter outputs run to the batch's end.
    """

    def __init__(self, decoder: InputDecoder, start_ns: int, group: RateGroup | None) -> None:
        self.decoder = decoder
        self.config: InputConfig = decoder.config
        self.roles = decoder.roles
        self.group = group
        self.group_delay_s = 0.0 if group is None else group.group_delay_s
        self.group_delay_ns = round(self.group_delay_s * NS)
        self._s = InputSamples([], np.empty(0, np.int64), np.empty((0, len(self.roles))), [], [])
        self._as_arrays: tuple[IntArray, IntArray, IntArray] | None = None  # arrays()
        self._c = self._e = self._bad = 0
        self._y = np.empty((0, len(self.roles)))
        self._y_start = self._y_end = 0
        self.invalid_since_tick = False
        self.last_ok_ns: int | None = None  # receive time of the last valid sample
        self.deadline_ref_ns = start_ns
        self.timeout_ns = round(self.config.timeout_s * NS)
        self.value: list[float] | None = None  # per role, the value the last tick took
        self.value_t_ns = 0
        # the transient gate (docs/excitation.md): whether each filtered role has settled
        self.settled: bool | None = None  # None: no value
        self._settling = [k for k, r in enumerate(self.roles) if r in SETTLING_FLOORS]
        self._settling_index = np.array(self._settling, np.intp)
        self._settles_all = len(self._settling) == len(self.roles)
        self._member = -1 if group is None else group.join(self)

    @property
    def samples(self) -> InputSamples:
        """The attached batch's samples (never changed once attached)."""
        return self._s

    def unchanging(self) -> list[object]:
        """What is only ever replaced, never changed in place: the batch's samples and their
        arrays. A copy of the state may share them (Core.copy)."""
        return [self._s, self._as_arrays]

    @staticmethod
    def is_slow(roles: tuple[str, ...]) -> bool:
        """Slow optional inputs (pressure, camber only) are not filtered."""
        return set(roles) <= {"pressure", "camber"}

    def attach(self, samples: InputSamples) -> None:
        """The next batch's samples (the last batch was received to its end); samples still
        pending, and their filter outputs, are carried to its front."""
        old = self._s
        self._received(len(old.ok_rows), len(old.bad_rows))  # the last batch arrived
        c = self._c
        carried = len(old.ok_rows) - c
        if carried:
            t = np.concatenate([old.t_ns[c:], samples.t_ns])
            samples = InputSamples(
                [-1] * carried + samples.ok_rows,
                t,
                np.concatenate([old.values[c:], samples.values]),
                np.maximum.accumulate(t).tolist(),
                samples.bad_rows,
            )
        self._y = self._y[c - self._y_start :]
        self._y_start, self._y_end = 0, max(self._y_end - c, 0)
        self._s = samples
        self._as_arrays = None
        self._c, self._e, self._bad = 0, carried, 0

    def arrays(self) -> tuple[IntArray, IntArray, IntArray]:
        """The batch's valid rows, invalid rows and ``[NEVER, *t_max]`` (at e: the latest
        receive time of e valid samples) as arrays, made when a long run needs them."""
        if self._as_arrays is None:
            s = self._s
            self._as_arrays = (
                np.array(s.ok_rows, np.int64),
                np.array(s.bad_rows, np.int64),
                np.array([NEVER, *s.t_max], np.int64),
            )
        return self._as_arrays

    def received_by(self, row: int) -> None:
        """The batch's frames before ``row`` have arrived (a failed tick, whose deadlines
        did not receive them: :meth:`drop_pending` drops them)."""
        self._received(bisect_left(self._s.ok_rows, row), bisect_left(self._s.bad_rows, row))

    def _received(self, e: int, bad: int) -> None:
        if e > self._e:  # a valid sample has arrived
            # receive instants are clamped per frame (docs/can-interface.md section 1), so
            # one may precede the frame before it: the deadline counts from the latest
            t = self._s.t_max[e - 1]
            self.last_ok_ns = t if self.last_ok_ns is None else max(self.last_ok_ns, t)
            self._e = e
        if bad > self._bad:  # an invalid one
            self.invalid_since_tick = True
            self._bad = bad

    def segments(self, ticks: RunTicks, restarts: Restarts, k: int) -> list[Segment]:
        """The run's segments (:meth:`RateGroup.advance`; ``k``: the input's row): before
        the first restart, then after the last of each row of restarts; the last filters
        to the batch's end."""
        ends_at = ticks.ends[k]
        n = ends_at.size
        if not restarts.any[k]:  # one segment, the whole run
            mine = _where(restarts.takes[k])
            return [Segment(False, self._c, mine, ends_at[mine], len(self._s.ok_rows))]
        at = np.flatnonzero(restarts.at[k])
        bounds = [(-1, int(at[0]))]
        rows = np.flatnonzero(np.diff(at) > 1)  # the last restart of each row of them
        for s, later in zip(at[rows].tolist(), at[rows + 1].tolist(), strict=True):
            bounds.append((s, later))
        bounds.append((int(at[-1]), n))
        takes = restarts.takes[k]
        out = []
        for j, (after, before) in enumerate(bounds):
            mine = np.flatnonzero(takes[after + 1 : before]) + after + 1
            ends = ends_at[mine]
            first = self._c if after < 0 else int(ends_at[after])
            last = j == len(bounds) - 1
            to = len(self._s.ok_rows) if last else int(ends[-1]) if ends.size else first
            out.append(Segment(after >= 0, first, mine, ends, to))
        return out

    def unfiltered(self, to: int) -> FloatArray | None:
        """The samples to filter up to ``to``: from the first not filtered (None: none)."""
        if self._y_end >= to:
            return None
        return self._s.values[self._y_end : to]

    def filtered(self, y: FloatArray) -> None:
        """The filter's outputs for :meth:`unfiltered`'s samples."""
        self._y = y if not self._y.shape[0] else np.concatenate([self._y, y])
        self._y_end = self._y_start + self._y.shape[0]

    def outputs_at(self, samples: IntArray, last: int) -> FloatArray:
        """The filter's outputs at these sample indexes (``last``: the last of them + 1)."""
        if samples.size == 1:
            return self._y[last - 1 - self._y_start : last - self._y_start]
        return self._y[samples - self._y_start]

    def took(self, segment: Segment, y: FloatArray, flags: BoolArray) -> Taken:
        """A segment's taking ticks with their outputs ``y`` and the transient test's flags
        (ticks, roles): per tick whether every role in SETTLING_FLOORS has settled."""
        if flags.shape[0] == 1:  # one tick: its few roles in Python
            row = flags[0].tolist()
            settled = _ALL_SETTLED if all([row[k] for k in self._settling]) else _NOT_SETTLED
        else:
            mine = flags if self._settles_all else flags[:, self._settling_index]
            settled = np.asarray(mine.all(axis=1))
        c = self._c = int(segment.ends[-1])
        self._y = self._y[c - self._y_start :]  # outputs of samples not taken yet
        self._y_start = c
        t = self._s.t_ns[c - 1 : c] if y.shape[0] == 1 else self._s.t_ns[segment.ends - 1]
        return Taken(segment.ticks, y, settled, t)

    def latest(self, ticks: RunTicks, restarts: Restarts, k: int) -> Taken:
        """An input without a filter (``k``: its row): each taking tick takes its latest
        sample."""
        mine = _where(restarts.takes[k])
        last = ticks.ends[k, mine] - 1
        settled = _ALL_SETTLED[: mine.size] if mine.size <= 1 else np.ones(mine.size, np.bool_)
        return Taken(mine, self._s.values[last], settled, self._s.t_ns[last])

    def kept(self, value: list[float] | None, settled: bool, t_ns: int) -> None:
        """The run's last tick's value (None: none), as :func:`run_values` found it: every
        received sample is taken."""
        self._c = self._e
        if value is None:
            self.value, self.settled = None, None
            return
        self.value = value
        self.settled = settled if self.group is not None else None
        self.value_t_ns = t_ns

    def drop_pending(self) -> None:
        """Forget the samples received and not taken (a failed tick: received by its
        deadlines, or by :meth:`received_by` when those failed)."""
        self._c = self._e

    def restart_deadline(self, t_ns: int) -> None:
        """The bus was (re)created: the deadline counts from now (section 3)."""
        self.deadline_ref_ns = t_ns

    def has_settled(self) -> bool:
        """Its filtered values of the roles in SETTLING_FLOORS are no mixture of two states."""
        if self.group is None or not self._settling_index.size:
            return True
        return self.settled is True

    def restart(self) -> None:
        """Forget the value and the filter state: a stale input is never held (a failed
        tick; in a run, :func:`run_values` drops the value at a restart)."""
        self.value = None
        self.settled = None
        self.restart_filter(self._c)

    def restart_filter(self, first: int) -> None:
        """The filter and the transient test start again from sample ``first`` (the first
        not taken): the outputs filtered ahead are dropped."""
        self._c = first
        self._y = self._y[:0]
        self._y_start = self._y_end = first
        if self.group is not None:
            self.group.restart(self._member)


def run_deadlines(states: list[InputState], rows: IntArray, times: IntArray) -> RunTicks:
    """Per input, at each tick of a run at ``times``, the batch's frames before ``rows``
    received: the received samples, what arrived since the tick before, the deadline
    (counted from the last *valid* sample, or the bus's (re)creation: an input that sends
    only reserved codes times out, so its last value is never held; section 3). Every
    input is computed at once; each is then received to the run's end and its invalid
    flag consumed."""
    count = len(states)
    if rows.size <= _SHORT_RUN:  # the same counts as below, without a numpy call per input
        at = rows.tolist()
        ends_at, bads_at, latest_at = [], [], []
        for s in states:
            ends_k = [bisect_left(s._s.ok_rows, r) for r in at]
            ends_at.append(ends_k)
            bads_at.append([bisect_left(s._s.bad_rows, r) for r in at])
            latest_at.append([s._s.t_max[e - 1] if e else NEVER for e in ends_k])
        counts = np.array([ends_at, bads_at], np.int64).reshape(2, count, -1)
        latest = np.array(latest_at, np.int64).reshape(count, -1)
    else:  # the valid and invalid samples received by each tick; their latest receive time
        arrays = [s.arrays() for s in states]
        counts = np.array(
            [[np.searchsorted(a[j], rows) for a in arrays] for j in (0, 1)], np.int64
        ).reshape(2, count, -1)
        latest = np.array([a[2][e] for a, e in zip(arrays, counts[0], strict=True)])
    # per input: the samples counted before the run (valid, invalid), the deadline's start
    # and the timeout
    fixed = np.array(
        [
            [
                s._c,
                s._bad,
                max(NEVER if s.last_ok_ns is None else s.last_ok_ns, s.deadline_ref_ns),
                s.timeout_ns,
            ]
            for s in states
        ],
        np.int64,
    ).reshape(count, 4)
    before = np.concatenate([fixed[:, :2].T[:, :, None], counts[:, :, :-1]], axis=2)
    new, invalid = counts > before  # (inputs, T) each: a sample arrived since the tick before
    invalid[:, 0] |= [s.invalid_since_tick for s in states]
    base = np.maximum(latest, fixed[:, 2:3])
    timed_out = times[None, :] - base > fixed[:, 3:]
    last_ends, last_bads = counts[:, :, -1].tolist()
    for s, e, bad in zip(states, last_ends, last_bads, strict=True):
        s._received(e, bad)
        s.invalid_since_tick = False
    return RunTicks(counts[0], new, invalid, timed_out)


def _running_max(x: IntArray) -> IntArray:
    """``np.maximum.accumulate(x, axis=1)``; a run of one tick is its own (no call)."""
    return x if x.shape[1] == 1 else np.maximum.accumulate(x, axis=1)


def run_values(states: list[InputState], taken: list[Taken], clear: BoolArray) -> RunValues:
    """Each input's value at each tick of a run, every input at once: the last one taken
    at or before the tick, none when a restart or (``clear``, (inputs, T)) a timeout came
    at or after it; the value the run started with while none was taken. Each input keeps
    its last tick's value (:meth:`InputState.kept`)."""
    count, n = clear.shape
    width = max([len(s.roles) for s in states], default=1)
    at = np.full((count + 1, n), -1)  # the tick of the take each tick has, -1: none
    got = np.full((count + 1, n + 1, width), np.nan)  # per take tick its value; n: carried
    settled = np.ones((count + 1, n + 1), np.bool_)
    t_ns = np.zeros((count + 1, n + 1), np.int64)
    takes = [k for k, took in enumerate(taken) if took.ticks.size]  # inputs that take one
    if takes:  # every input's takes at once, but the values (of their own widths)
        mine = [taken[k] for k in takes]
        # one tick: each of them takes one, at tick 0 (a row each, no index arrays)
        row = takes if n == 1 else np.repeat(takes, [took.ticks.size for took in mine])
        tick = 0 if n == 1 else np.concatenate([took.ticks for took in mine])
        at[row, tick] = tick
        settled[row, tick] = np.concatenate([took.settled for took in mine])
        t_ns[row, tick] = np.concatenate([took.t_ns for took in mine])
        for k, took in zip(takes, mine, strict=True):
            ticks = slice(0, 1) if n == 1 else took.ticks
            got[k, ticks, : took.values.shape[1]] = took.values
    carried = np.zeros(count + 1, np.bool_)
    held = [  # the values the inputs start the run with, where a tick has none taken yet
        (k, s, s.value)
        for k, (s, took) in enumerate(zip(states, taken, strict=True))
        if s.value is not None and (not took.ticks.size or took.ticks[0] > 0)
    ]
    if held:
        start = [k for k, _, _ in held]
        carried[start] = True
        got[start, n] = [v + [np.nan] * (width - len(v)) for _, _, v in held]
        settled[start, n] = [s.has_settled() for _, s, _ in held]
        t_ns[start, n] = [s.value_t_ns for _, s, _ in held]
    at = _running_max(at)
    cleared = np.full((count + 1, n), -1)  # the last clearing tick at or before, -1: none
    np.copyto(cleared[:count], np.arange(n), where=clear)
    cleared = _running_max(cleared)
    took_at = at >= 0
    has = np.where(took_at, at > cleared, (cleared < 0) & carried[:, None])
    pick = np.where(took_at, at, n)  # the take, else the carried value
    pick += np.arange(0, (count + 1) * (n + 1), n + 1)[:, None]  # in the flattened rows
    values = np.where(has[:, :, None], got.reshape(-1, width).take(pick, axis=0), np.nan)
    out = RunValues(has, values, settled.take(pick), t_ns.take(pick))
    last = zip(  # the last tick's, the row of no input left out
        states,
        has[:-1, -1].tolist(),
        values[:-1, -1].tolist(),
        out.settled[:-1, -1].tolist(),
        out.t_ns[:-1, -1].tolist(),
        strict=True,
    )
    for s, last_has, value, last_settled, last_t in last:
        s.kept(value[: len(s.roles)] if last_has else None, last_settled, last_t)
    return out
