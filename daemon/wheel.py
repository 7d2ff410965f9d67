"""One wheel's processing at each tick: deadlines, filters, estimate, gates and quality.

The rule of docs/can-interface.md section 3, evaluated per wheel at every tick; first match wins:
ERROR, BUS_FAULT, INITIALISING, HELD_INPUT_INVALID, HELD_INPUT_TIMEOUT, FULL_SLIDING, VALID,
HELD_LOW_EXCITATION. A held state shows NOT_AVAILABLE when there is no held value or its
age exceeds the hold time. No clock is read here: every time is an argument (ns).
"""

from __future__ import annotations

import functools
import logging
import math
from bisect import bisect_left
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from tiremu.common.units import NS
from tiremu.daemon.config import NOISE_PRIOR, GateConfig, InputConfig, ServiceConfig, WheelConfig
from tiremu.daemon.frames import Code, EstimateFields
from tiremu.daemon.inputs import InputDecoder
from tiremu.daemon.samples import InputSamples
from tiremu.dbc.quality import Gate, Quality
from tiremu.estimator import EstimatorConfig, SensorNoise, Status, estimate
from tiremu.estimator.chain import InputChain
from tiremu.estimator.combined_slip import carcass_lateral_stiffness, pure_slip_moment
from tiremu.estimator.conditioning import NoisePerSample
from tiremu.estimator.contact import Wear, contact_half_length
from tiremu.estimator.contact_load import half_length_at_load
from tiremu.estimator.filters import FilterGroup
from tiremu.estimator.noise import NoiseEstimator, lags_for
from tiremu.estimator.plausibility import Finding, Plausibility, State, TickInputs, judge, message
from tiremu.estimator.settling import SettlingGroup

log = logging.getLogger("tiremu.core")
# The transient gate (docs/excitation.md) waits for what the estimate is built from, each
# with the residual that always passes (N, Nm, deg): below the noise a good sensor has after
# the filter, so that on real signals their own noise sets the threshold.
SETTLING_FLOORS = {"fy": 1.0, "fz": 1.0, "mz": 0.01, "alpha": 0.005}
_CHAIN_ROLES = ("fx", "fy", "fz", "mx", "my", "mz")
_ESTIMATOR_ROLES = (*_CHAIN_ROLES, "speed", "alpha")  # RawInputs' values, in its order
FloatArray = NDArray[np.float64]
# the transient test's ticks computed ahead in a run (Core.ticks): first after a restart,
# doubling while none drops them
AHEAD_TICKS = 16
MAX_AHEAD_TICKS = 4096


@functools.lru_cache(maxsize=256)
def _table1(pressure: float, wear: Wear, extrapolate: bool) -> float:
    """Table 1's half-length (docs/model.md 2.10); the pressure repeats from tick to tick:
    cached."""
    return float(contact_half_length(pressure, wear, extrapolate=extrapolate))


def _latest(
    sources: list[list[tuple[InputState, int]]], healthy: set[int] | None = None
) -> list[float | None]:
    """Per role (its inputs in config order, with the role's column): the value of the
    first input that has one, else None; ``healthy``: the ``id`` of every input that was
    healthy at the last tick (None: all count), None also when that input is not one."""
    out: list[float | None] = []
    for role in sources:
        found = None
        for i, column in role:
            value = i.value
            if value is not None:
                if healthy is None or id(i) in healthy:
                    found = value[column]
                break
        out.append(found)
    return out


class RateGroup:
    """The low-pass filters and transient tests of every filtered input at one rate: a few
    ``sosfilt`` and numpy calls per tick for all of them (estimator.filters,
    estimator.settling), each input's state carried on its own.

    A member's samples are filtered ahead, from its first unfiltered sample to the end of
    its batch (daemon.samples: the frames of one tick in the service, a chunk of a log
    offline), in one call, and each tick takes the output at its last sample. The filter
    is a recurrence over samples, so its output at a sample does not depend on how the
    samples were cut into calls; a restart drops the outputs filtered ahead."""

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

    def flush(self) -> None:
        """Filter every member's samples since the last tick; each keeps its latest output
        and whether it has settled. The transient test runs ahead like the filter, over the
        ticks of the run that the member's samples already reach (InputState.plan), and
        each tick takes its flags."""
        members = self.members
        pending = [m for m, s in enumerate(members) if s.has_pending()]
        if not pending:
            return
        ahead: dict[int, FloatArray] = {}
        for m in pending:
            block = members[m].unfiltered()
            if block is not None:
                ahead[m] = block
        if ahead:
            for m, y in self.filter.process(ahead).items():
                members[m].filtered(y)
        due: dict[int, tuple[FloatArray, NDArray[np.intp], FloatArray]] = {}
        for m in pending:
            run = members[m].settling_run()
            if run is not None:
                due[m] = run
        if due:
            for m, flags in self.settling.update(due).items():
                _, ends, y = due[m]
                members[m].settled_ahead(ends, flags, y)
        for m in pending:
            members[m].take_ahead()

    def restart(self, member: int) -> None:
        self.filter.reset(member)
        self.settling.reset(member)


class InputState:
    """Samples since the last tick, the deadline and the filtered value of one input message.

    The samples come in batches (daemon.samples.InputSamples, :meth:`attach`), received up
    to a batch row at a time (:meth:`receive`); pending are the received valid samples no
    tick took yet (indexes ``[_c, _e)`` of the batch's arrays), filtered ahead up to
    ``_y_end`` (outputs ``_y`` from index ``_y_start``). Filtered inputs belong to the
    :class:`RateGroup` of their rate; slow optional inputs (pressure, camber) have none and
    use their latest sample, unfiltered.
    """

    def __init__(self, decoder: InputDecoder, start_ns: int, group: RateGroup | None) -> None:
        self.decoder = decoder
        self.config: InputConfig = decoder.config
        self.roles = decoder.roles
        self.group = group
        self.group_delay_s = 0.0 if group is None else group.group_delay_s
        self.group_delay_ns = round(self.group_delay_s * NS)
        self._s = InputSamples([], np.empty(0, np.int64), np.empty((0, len(self.roles))), [], [])
        self._c = self._e = self._bad = 0
        self._y = np.empty((0, len(self.roles)))
        self._y_start = self._y_end = 0
        self.invalid_since_tick = False
        self.last_ok_ns: int | None = None  # receive time of the last valid sample
        self.deadline_ref_ns = start_ns
        self.timeout_ns = round(self.config.timeout_s * NS)
        self.value: list[float] | None = None  # per role, the value the tick takes
        self.value_t_ns = 0
        # the transient gate (docs/excitation.md): whether each filtered role has settled
        self.settled: bool | None = None  # None: no value
        # the run's tick ends (Core.ticks: the pending end at each tick, None: one tick) and
        # the ticks the transient test ran ahead to: their ends (batch indexes), flags and
        # filtered values, and the next
        self._plan: NDArray[np.intp] | None = None
        self._ahead_ends: list[int] = []
        self._ahead_flags: list[bool] = []
        self._ahead_values: list[list[float]] = []
        self._ahead_next = 0
        self._ahead_ticks = AHEAD_TICKS
        self._settling_index = [k for k, r in enumerate(self.roles) if r in SETTLING_FLOORS]
        self._member = -1 if group is None else group.join(self)

    @property
    def samples(self) -> InputSamples:
        """The attached batch's samples (never changed once attached)."""
        return self._s

    def unchanging(self) -> list[object]:
        """What is only ever replaced, never changed in place: the batch's samples and the
        run's flags and values computed ahead (thousands of Python numbers). A copy of the
        state may share them (Core.copy: deep-copying them cost 90 ms per copy)."""
        return [self._s, self._ahead_ends, self._ahead_flags, self._ahead_values]

    @staticmethod
    def is_slow(roles: tuple[str, ...]) -> bool:
        """Slow optional inputs (pressure, camber only) are not filtered."""
        return set(roles) <= {"pressure", "camber"}

    def attach(self, samples: InputSamples) -> None:
        """The next batch's samples (the last batch was received to its end); samples still
        pending, and their outputs filtered ahead, are carried to its front."""
        old, c = self._s, self._c
        if self._e != len(old.ok_rows) or self._bad != len(old.bad_rows):
            raise AssertionError("a batch attached before the last one was received")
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
        self._c, self._e, self._bad = 0, carried, 0
        self._ahead_ends, self._ahead_next = [], 0  # indexes of the last batch

    def receive(self, row: int) -> None:
        """The batch's frames before ``row`` have arrived."""
        s = self._s
        e = self._e
        if e < len(s.ok_rows) and s.ok_rows[e] < row:  # a valid sample has arrived
            e = bisect_left(s.ok_rows, row, lo=e + 1)
            # receive instants are clamped per frame (docs/can-interface.md section 1), so
            # one may precede the frame before it: the deadline counts from the latest
            t = s.t_max[e - 1]
            self.last_ok_ns = t if self.last_ok_ns is None else max(self.last_ok_ns, t)
            self._e = e
        bad = self._bad
        if bad < len(s.bad_rows) and s.bad_rows[bad] < row:  # an invalid one
            self.invalid_since_tick = True
            self._bad = bisect_left(s.bad_rows, row, lo=bad + 1)

    def has_pending(self) -> bool:
        return self._e > self._c

    def plan(self, rows: NDArray[np.int64] | None) -> None:
        """The rows up to which the batch is received at each tick of a run (None: the run
        is over): the transient test may run ahead to those ticks' ends."""
        self._plan = None if rows is None else np.searchsorted(self._s.ok_rows, rows)

    def settling_run(self) -> tuple[FloatArray, NDArray[np.intp], FloatArray] | None:
        """For the transient test (estimator.settling), when this tick's flags are not
        computed yet: the raw samples from the first pending one, the ends of the ticks
        from this one on that the plan and the filtered outputs reach (at most
        ``_ahead_ticks``, doubling while no restart drops them), and the filter's output at
        each end."""
        if self._ahead_next < len(self._ahead_ends):
            if self._ahead_ends[self._ahead_next] != self._e:  # the group moved past _c
                raise AssertionError("flags computed ahead for other tick ends")
            return None
        c, e = self._c, self._e
        if self._plan is None:  # one tick (the service)
            y = self._y[e - 1 - self._y_start : e - self._y_start]
            return self._s.values[c:e], np.array([e - c]), y
        later = self._plan[(self._plan > e) & (self._plan <= self._y_end)]
        ends = np.concatenate([np.array([e]), np.unique(later)[: self._ahead_ticks - 1]])
        self._ahead_ticks = min(2 * self._ahead_ticks, MAX_AHEAD_TICKS)
        return self._s.values[c : ends[-1]], ends - c, self._y[ends - 1 - self._y_start]

    def settled_ahead(
        self, ends: NDArray[np.intp], flags: NDArray[np.bool_], y: FloatArray
    ) -> None:
        """The transient test's flags (T, roles) at the ticks ending at ``ends`` (relative
        to the first pending sample), with the filter's outputs there (T, roles): per tick
        whether every role in SETTLING_FLOORS has settled, and what it takes
        (:meth:`take_ahead`)."""
        # replaced, never changed in place: copies of the state share them (unchanging)
        self._ahead_ends = (ends + self._c).tolist()
        self._ahead_flags = [all([row[k] for k in self._settling_index]) for row in flags.tolist()]
        self._ahead_values = y.tolist()
        self._ahead_next = 0

    def take_ahead(self) -> None:
        """This tick's filtered value and transient flag (computed ahead) taken."""
        k = self._ahead_next
        if k >= len(self._ahead_ends) or self._ahead_ends[k] != self._e:
            raise AssertionError("the transient test did not reach this tick")
        self._ahead_next = k + 1
        e = self._e
        self.take(self._ahead_values[k], self._ahead_flags[k], int(self._s.t_ns[e - 1]))

    def _drop_ahead(self) -> None:
        """The flags computed ahead no longer hold (a restart, a dropped tick, a batch)."""
        self._ahead_ends = []
        self._ahead_next = 0
        self._ahead_ticks = AHEAD_TICKS
        self._ahead_values, self._ahead_flags = [], []

    def unfiltered(self) -> FloatArray | None:
        """The samples to filter ahead: from the first not filtered to the batch's end,
        when a pending one is not filtered yet (else None)."""
        if self._y_end >= self._e:
            return None
        return self._s.values[self._y_end :]

    def filtered(self, y: np.ndarray) -> None:
        """The filter's outputs for :meth:`unfiltered`'s samples."""
        kept = self._y[self._c - self._y_start :]
        self._y = y if not kept.shape[0] else np.concatenate([kept, y])
        self._y_start = self._c
        self._y_end = self._c + self._y.shape[0]

    def drop_pending(self) -> None:
        """Forget the pending samples (a failed tick)."""
        self._c = self._e
        self._drop_ahead()

    def restart_deadline(self, t_ns: int) -> None:
        """The bus was (re)created: the deadline counts from now (section 3)."""
        self.deadline_ref_ns = t_ns

    def timed_out(self, t_ns: int) -> bool:
        # counted from the last *valid* sample: an input that sends only reserved codes
        # times out, so its last value is never held (section 3)
        base = self.deadline_ref_ns
        if self.last_ok_ns is not None and self.last_ok_ns > base:
            base = self.last_ok_ns
        return t_ns - base > self.timeout_ns

    def flush_unfiltered(self) -> None:
        """An input without a filter: its latest sample since the last tick is its value."""
        if self.has_pending():
            e = self._e
            self.take(self._s.values[e - 1].tolist(), None, int(self._s.t_ns[e - 1]))

    def take(self, value: list[float], settled: bool | None, t_ns: int) -> None:
        """The (filtered) value at the last pending sample, its receive time: the pending
        samples are taken."""
        self.value = value
        self.settled = settled
        self.value_t_ns = t_ns
        self._c = self._e

    def has_settled(self) -> bool:
        """Its filtered values of the roles in SETTLING_FLOORS are no mixture of two states."""
        if self.group is None or not self._settling_index:
            return True
        return self.settled is True

    def restart(self) -> None:
        """Forget the value and the filter state: a stale input is never held; the outputs
        filtered ahead are dropped (the next sample starts the filter again)."""
        self.value = None
        self.settled = None
        self._y = self._y[:0]
        self._y_start = self._y_end = self._c
        self._drop_ahead()
        if self.group is not None:
            self.group.restart(self._member)


class EstimatorInputs(NamedTuple):
    """One wheel's estimator inputs at a tick: contact frame, road axes, internal convention."""

    fx: float
    fy: float
    fz: float
    mz: float  # pure-slip Mz when the wheel's combined-slip correction is on
    speed: float
    alpha: float
    a: float  # contact half-length [m]
    noise: SensorNoise  # of (Fy, Mz, Fz) as the estimator gets them


class EstimateAt(NamedTuple):
    """The estimator's result for one wheel at one tick."""

    mu: float
    mu_std: float
    x_pa: float
    status: Status


class RawInputs(NamedTuple):
    """One wheel's filtered role values at a tick, before the input chain (transducer axes
    after the axis map); pressure and camber None when their input has no value."""

    fx: float
    fy: float
    fz: float
    mx: float
    my: float
    mz: float
    speed: float
    alpha: float
    pressure: float | None
    camber: float | None


class TickState(NamedTuple):
    """What :meth:`WheelProcessor.begin` found, for :meth:`WheelProcessor.finish`: what the
    rest of the rule reads of the inputs is taken here, so that the inputs may move on to
    later ticks before this one is finished (Core.ticks)."""

    t_ns: int
    bus_fault: bool
    req_timeout: bool
    req_invalid: bool
    initialised: bool
    pressure: float | None
    camber: float | None
    raw: RawInputs | None  # None: no estimate this tick
    t_info_ns: int  # the oldest required sample time minus the filter's group delay
    settled: bool  # the transient gate's inputs
    slip: float | Code  # the slip-angle field
    healthy_wft: bool
    healthy_slip: bool


def estimate_wheels(config: EstimatorConfig, inputs: list[EstimatorInputs]) -> list[EstimateAt]:
    """The estimator for several wheels in one vectorised call, each with its own noise."""
    if not inputs:
        return []
    e = estimate(
        np.array([x.fy for x in inputs]),
        np.array([x.fz for x in inputs]),
        np.array([x.mz for x in inputs]),
        np.array([x.a for x in inputs]),
        config,
        noise=NoisePerSample.stack([x.noise for x in inputs]),
    )
    return [
        EstimateAt(mu, std, x, Status(s))
        for mu, std, x, s in zip(
            e.mu.tolist(), e.mu_std.tolist(), e.x_pa.tolist(), e.status.tolist(), strict=True
        )
    ]


@dataclass
class Held:
    mu: float
    mu_std: float
    lower_bound: bool
    t_info_ns: int  # the oldest required sample time minus the filter's group delay


class WheelReport(NamedTuple):
    """What the status frame needs of a wheel after a tick."""

    quality: Quality
    gate: Gate
    healthy_wft: bool
    healthy_slip: bool
    nominal_pressure: bool
    nominal_camber: bool


class WheelProcessor:
    """The per-wheel part of the deterministic core."""

    def __init__(
        self, config: WheelConfig, service: ServiceConfig, inputs: list[InputState], start_ns: int
    ) -> None:
        self.config = config
        self.service = service
        self.inputs = inputs
        self.gates: GateConfig = service.gates
        self.estimator = EstimatorConfig(
            trail_form=service.trail_form,  # type: ignore[arg-type]
            x_max=service.gates.x_max,
            std_max=service.gates.std_max,
            noise=service.noise,
        )
        # the noise of (Fy, Mz, Fz) as the estimator gets them, from their tick series
        self.noise = NoiseEstimator(
            3,
            lags=lags_for(service.filter_cutoff_hz, service.tick_s),
            window=max(100, round(service.noise_estimation.window_s / service.tick_s)),
            min_count=max(5, round(1.0 / service.tick_s)),  # about a second of ticks
        )
        self._noise_t_ns = start_ns
        self._noise_of: tuple[np.ndarray, SensorNoise] | None = None  # (covariance, noise)
        self.chain = (
            None
            if service.calibration is None
            else InputChain.from_calibration(service.calibration, config.position)
        )
        self.required = [i for i in inputs if i.config.required]
        self.group_delay_ns = max(i.group_delay_ns for i in self.required)
        self.initialised = False
        self.healthy_since_ns: int | None = None
        self._healthy = [False] * len(self.inputs)  # per input, at the last tick (begin)
        self.alpha_passed = False
        self.held: Held | None = None
        # gate 9 (docs/plausibility.md): this tick's finding, set by _estimate, and the state
        self.plausibility = Plausibility(
            replace(service.plausibility, c_max=config.c_max), round(service.tick_s * NS)
        )
        self.finding = Finding.NOT_EVALUABLE
        self.report = WheelReport(Quality.INITIALISING, Gate.NONE, False, False, True, True)
        # the inputs by their index in ``inputs``, for the rule's per-tick flags (begin)
        self._required_at = [k for k, i in enumerate(inputs) if i.config.required]
        self._optional_at = [k for k, i in enumerate(inputs) if not i.config.required]
        self._wft_at = [k for k, i in enumerate(inputs) if set(i.roles) & set(_CHAIN_ROLES)]
        self._slip_at = [k for k, i in enumerate(inputs) if set(i.roles) & {"alpha", "speed"}]
        alpha = [
            (k, inputs[k].roles.index("alpha")) for k in self._slip_at if "alpha" in inputs[k].roles
        ]
        self._slip_angle_at = alpha[0] if alpha else None  # (input, column) of the slip angle
        # role -> the inputs that carry it, in config order, with its column
        self._sources: dict[str, list[tuple[InputState, int]]] = {}
        for i in inputs:
            for column, role in enumerate(i.roles):
                self._sources.setdefault(role, []).append((i, column))
        self._begin_sources = self._sources_of((*_ESTIMATOR_ROLES, "pressure", "camber"))

    def _sources_of(self, roles: tuple[str, ...]) -> list[list[tuple[InputState, int]]]:
        return [self._sources.get(r, []) for r in roles]

    def used(self, roles: tuple[str, ...]) -> list[float | None]:
        """Each role's filtered value as the last tick had it (:func:`_latest`), None when
        its input has none or was not healthy at that tick (timed out, or an invalid
        sample since the tick before): what the tick could use, for offline analysis."""
        healthy = {id(i) for i, ok in zip(self.inputs, self._healthy, strict=True) if ok}
        return _latest(self._sources_of(roles), healthy)

    def fail(self) -> None:
        """This tick's processing failed (section 3): ERROR, the held value dropped and the
        filters restarted."""
        for i in self.inputs:
            i.drop_pending()
            i.restart()
            i.invalid_since_tick = False
        self.noise.gap()  # the filters restart: no difference spans the restart
        self.held = None
        self.report = WheelReport(Quality.ERROR, Gate.NONE, False, False, False, False)

    def error_fields(self) -> EstimateFields:
        return EstimateFields(Code.ERROR, Quality.ERROR, Code.ERROR, Code.ERROR, Code.ERROR, False)

    def begin(self, t_ns: int, bus_fault: bool) -> TickState:
        """The state rule at ``t_ns`` up to the estimator: deadlines, validity, start-up and
        the filtered role values; the inputs' samples are already filtered (Core.ticks)."""
        inputs = self.inputs
        timed_out = [i.timed_out(t_ns) for i in inputs]
        invalid = [i.invalid_since_tick for i in inputs]
        for i in inputs:
            i.invalid_since_tick = False
        required = self._required_at
        req_timeout = any([timed_out[k] for k in required])
        req_invalid = any([invalid[k] for k in required])
        if req_timeout:
            # section 3: filters restart (the slip-angle hysteresis resets in finish)
            for i in inputs:
                i.restart()
        for k in self._optional_at:
            if timed_out[k]:
                inputs[k].value = None  # optional inputs fall back to their nominal value
        healthy = [not (late or bad) for late, bad in zip(timed_out, invalid, strict=True)]
        self._healthy = healthy  # for used(): offline analysis
        all_healthy = all([healthy[k] for k in required])
        if not self.initialised:
            if all_healthy:
                if self.healthy_since_ns is None:
                    self.healthy_since_ns = t_ns
                if t_ns - self.healthy_since_ns >= self.service.startup_window_s * NS:
                    self.initialised = True
            else:
                self.healthy_since_ns = None
        # this tick's filtered role values (RawInputs' order), None while a role has none
        *found, pressure, camber = _latest(self._begin_sources)
        values = [v for v in found if v is not None]
        raw = None
        if all_healthy and len(values) == len(found):
            fx, fy, fz, mx, my, mz, speed, alpha = values
            raw = RawInputs(fx, fy, fz, mx, my, mz, speed, alpha, pressure, camber)
        slip: float | Code = Code.NOT_AVAILABLE
        if self._slip_angle_at is not None:
            k, column = self._slip_angle_at
            value = inputs[k].value
            if invalid[k]:
                slip = Code.ERROR
            elif healthy[k] and value is not None:
                slip = value[column]
        return TickState(
            t_ns,
            bus_fault,
            req_timeout,
            req_invalid,
            self.initialised,
            pressure,
            camber,
            raw,
            min([inputs[k].value_t_ns for k in required]) - self.group_delay_ns,
            raw is not None and self._settled(),
            slip,
            all([healthy[k] for k in self._wft_at]),
            all([healthy[k] for k in self._slip_at]),
        )

    def abandon(self, tick: TickState) -> None:
        """A begun tick that is not finished (a later step failed): what :meth:`finish`
        would have taken of it, the slip-angle hysteresis reset on a timeout."""
        if tick.req_timeout:
            self.alpha_passed = False

    def finish(
        self, tick: TickState, x: EstimatorInputs | None, e: EstimateAt | None
    ) -> EstimateFields:
        """The rest of the rule, given this wheel's estimator inputs and estimate (None when
        it has none)."""
        t_ns = tick.t_ns
        self.abandon(tick)
        self.finding = Finding.NOT_EVALUABLE
        fresh, gate = (None, Gate.NONE) if x is None or e is None else self._judged(tick, x, e)
        fresh, gate = self._plausible(t_ns, fresh, gate)
        confirmed = self.plausibility.state is State.CONFIRMED

        if tick.bus_fault:
            quality = Quality.BUS_FAULT
        elif not tick.initialised:
            quality = Quality.INITIALISING
        elif tick.req_invalid or confirmed or (fresh is not None and fresh[0] == "invalid"):
            quality = Quality.HELD_INPUT_INVALID
        elif tick.req_timeout:
            quality = Quality.HELD_INPUT_TIMEOUT
        elif fresh is not None and fresh[0] in ("sliding", "valid"):
            quality = Quality.FULL_SLIDING if fresh[0] == "sliding" else Quality.VALID
        else:
            quality = Quality.HELD_LOW_EXCITATION

        slip = tick.slip
        self.report = WheelReport(
            quality,
            gate,
            tick.healthy_wft,
            tick.healthy_slip,
            tick.pressure is None,
            tick.camber is None,
        )
        if quality in (Quality.VALID, Quality.FULL_SLIDING):
            assert fresh is not None
            _, mu, mu_std, t_info = fresh
            lower = quality is Quality.FULL_SLIDING
            self.held = Held(mu, mu_std, lower, t_info)
            age = (t_ns - t_info) / NS
            return EstimateFields(mu, quality, mu_std, age, slip, lower)
        if quality is Quality.INITIALISING:
            return EstimateFields(
                Code.NOT_AVAILABLE, quality, Code.NOT_AVAILABLE, Code.NOT_AVAILABLE, slip, False
            )
        # held states (4-7)
        held = self.held
        if held is not None and (t_ns - held.t_info_ns) / NS > self.service.hold_time_s:
            self.held = held = None
        if held is None:
            return EstimateFields(
                Code.NOT_AVAILABLE,
                Quality.NOT_AVAILABLE,
                Code.NOT_AVAILABLE,
                Code.NOT_AVAILABLE,
                slip,
                False,
            )
        age = (t_ns - held.t_info_ns) / NS
        return EstimateFields(held.mu, quality, held.mu_std, age, slip, held.lower_bound)

    def estimator_inputs(self, ticks: list[TickState]) -> list[EstimatorInputs | None]:
        """The contact-frame estimator inputs of each begun tick (None: no estimate), in
        tick order: the input chain, the combined-slip correction and the contact length
        in one array call over the ticks, then the noise estimate tick by tick."""
        out: list[EstimatorInputs | None] = [None] * len(ticks)
        which = [k for k, tick in enumerate(ticks) if tick.raw is not None]
        if not which:
            return out
        raw = [r for r in (ticks[k].raw for k in which) if r is not None]
        col = {r: np.array([getattr(x, r) for x in raw]) for r in _ESTIMATOR_ROLES}
        fx, fy, fz, mz = col["fx"], col["fy"], col["fz"], col["mz"]
        if self.chain is not None:
            # the input chain (docs/input-chain.md): hub, transducer axes -> contact, road axes
            cambers = [x.camber for x in raw]
            camber = None
            if any(c is not None for c in cambers):
                static = self.chain.camber_deg
                camber = np.array([static if c is None else c for c in cambers])
            c = self.chain.to_contact({r: col[r] for r in _CHAIN_ROLES}, camber_deg=camber)
            fx, fy, fz, mz = (np.asarray(c[k], dtype=np.float64) for k in ("fx", "fy", "fz", "mz"))
        pressures = [x.pressure for x in raw]
        if self.config.combined_slip:
            mz = self._pure_slip_moment(mz, fx, fy, pressures)
        a = self._contact_half_length(pressures, fz).tolist()
        noises = self._input_noise([ticks[k].t_ns for k in which], fy, mz, fz)
        fxs, fys, fzs, mzs = fx.tolist(), fy.tolist(), fz.tolist(), mz.tolist()
        for j, k in enumerate(which):
            x = raw[j]
            noise = noises[j]
            out[k] = EstimatorInputs(
                fxs[j],
                fys[j],
                fzs[j],
                mzs[j],
                x.speed,
                x.alpha,
                a[j],
                self.estimator.noise if noise is None else noise,
            )
        return out

    def _judged(
        self, tick: TickState, x: EstimatorInputs, e: EstimateAt
    ) -> tuple[tuple[str, float, float, int], Gate]:
        """(kind, mu, mu_std, t_info) of this tick's estimate, and the first failing gate."""
        self.finding = judge(
            TickInputs(x.fx, x.fy, x.fz, x.mz, x.alpha, x.a, x.noise.mz), self.plausibility.config
        )
        mu, mu_std = e.mu, e.mu_std
        t_info = tick.t_info_ns
        if e.status is Status.INVALID_INPUT:
            return ("invalid", mu, mu_std, t_info), Gate.NONE
        gate = self._first_failing_gate(
            x.fx, x.fy, x.fz, x.speed, x.alpha, e.x_pa, mu, mu_std, tick.settled
        )
        # FULL_SLIDING: every gate but conditioning and mu_std passes (section 3)
        sliding_gates_pass = gate in (Gate.NONE, Gate.CONDITIONING, Gate.MU_STD)
        if e.status is Status.FULL_SLIDING and sliding_gates_pass and mu <= self.gates.mu_max:
            return ("sliding", mu, mu_std, t_info), gate
        if e.status is Status.VALID and gate is Gate.NONE:
            return ("valid", mu, mu_std, t_info), gate
        return ("low", mu, mu_std, t_info), gate

    def _plausible(
        self, t_ns: int, fresh: tuple[str, float, float, int] | None, gate: Gate
    ) -> tuple[tuple[str, float, float, int] | None, Gate]:
        """Gate 9 (docs/plausibility.md): a suspicion fails like any gate (last in the
        order); a confirmation is reported whatever else fails and is logged once. No
        estimate is held while suspected, so a held value always predates the suspicion
        and keeps its age and hold time like any other."""
        p = self.plausibility
        confirmation = p.update(t_ns, self.finding)
        if p.state is State.CLEAR:
            return fresh, gate
        if confirmation is not None:
            position = self.config.position
            event = (position, confirmation.culprit, t_ns)  # for tiremu check-axes
            log.warning("%s", message(position, confirmation), extra={"plausibility": event})
        if fresh is not None and fresh[0] in ("sliding", "valid"):
            fresh = ("low", *fresh[1:])
        if p.state is State.CONFIRMED or gate is Gate.NONE:
            gate = Gate.PLAUSIBILITY
        return fresh, gate

    def _input_noise(
        self, times: list[int], fy: FloatArray, mz: FloatArray, fz: FloatArray
    ) -> list[SensorNoise | None]:
        """The noise of each tick's contact-frame (Fy, Mz, Fz), estimated online from their
        tick series (estimator.noise; docs/mu-std.md), each sigma at least the configured
        floor; the conservative prior (daemon.config.NOISE_PRIOR) while fewer than about a
        second of ticks were seen; None (the configured values) when the noise is fixed.
        A tick more than 1.5 ticks after the last row fed is a gap (a skipped tick or a
        restart never enters a difference); a row with a non-finite value is not fed."""
        if self.service.noise_estimation.mode == "fixed":
            return [None] * len(times)
        rows = np.array([fy, mz, fz]).T
        fed: NDArray[np.bool_] = np.isfinite(rows).all(axis=1)
        gap: list[bool] = []
        limit, last = 1.5 * self.service.tick_s * NS, self._noise_t_ns
        for t_ns, ok in zip(times, fed.tolist(), strict=True):
            gap.append(t_ns - last > limit)
            if ok:
                last = t_ns
        self._noise_t_ns = last
        gaps = np.array(gap, dtype=np.bool_)
        out: list[SensorNoise | None] = []
        for cov in self.noise.run(rows, fed, gaps):  # the same array until recomputed
            if cov is None:
                out.append(NOISE_PRIOR)
                continue
            if self._noise_of is None or self._noise_of[0] is not cov:
                self._noise_of = (cov, SensorNoise.from_covariance(cov, self.service.noise))
            out.append(self._noise_of[1])
        return out

    def _pure_slip_moment(
        self, mz: FloatArray, fx: FloatArray, fy: FloatArray, pressure: list[float | None]
    ) -> FloatArray:
        """Mz without the moment of Fx at the carcass offset Fy/KCL(P), at the contact centre
        in road axes, after the input chain's d*Fx step (docs/combined-slip.md; eq 5)."""
        c = self.config
        p = [c.nominal_pressure_bar if x is None else min(max(x, 0.5), 6.0) for x in pressure]
        kcl = carcass_lateral_stiffness(np.array(p), c.kcl_slope, c.kcl_offset)  # > 0 on 0.5..6
        return pure_slip_moment(mz, fx, fy, kcl)

    def _contact_half_length(self, pressure: list[float | None], fz: FloatArray) -> FloatArray:
        """a [m] at the load: Table 1 (docs/model.md 2.10) at the pressure and wear, moved to
        the load by estimator.contact_load (its uncertainty is model error, not in mu_std)."""
        c = self.config.contact
        if c.source == "fixed":
            assert c.fixed_m is not None
            a_ref = np.full(fz.shape, c.fixed_m)
        else:
            p = [self.config.nominal_pressure_bar if x is None else x for x in pressure]
            if not c.extrapolate:
                p = [min(max(x, 2.0), 2.8) for x in p]  # outside Table 1 the nearest row
            a_ref = np.array([_table1(x, c.wear, c.extrapolate) for x in p])
        if c.load_model.law == "fixed":
            return a_ref
        return half_length_at_load(a_ref, np.maximum(fz, 1.0), c.load_model)

    def _settled(self) -> bool:
        """Every role the estimate is built from has settled (the transient gate)."""
        return all([i.has_settled() for i in self.required])

    def _first_failing_gate(
        self,
        fx: float,
        fy: float,
        fz: float,
        speed: float,
        alpha: float,
        x_pa: float,
        mu: float,
        mu_std: float,
        settled: bool,
    ) -> Gate:
        """The gates of section 3 in their order; the slip-angle gate has hysteresis."""
        g = self.gates
        hysteresis = g.alpha_hysteresis_deg if self.alpha_passed else 0.0
        self.alpha_passed = passed = abs(alpha) >= max(g.alpha_min_deg - hysteresis, 0.0)
        # each check as "not ok", so that a NaN fails it
        if not speed >= g.v_min:
            return Gate.SPEED
        if not fz >= g.fz_min:
            return Gate.FZ
        # the relative Fx gate: mu_hat is this tick's estimate, or |Fy|/Fz while it has none
        mu_hat = mu if math.isfinite(mu) else abs(fy) / fz if fz > 0.0 else math.inf
        if not (abs(fx) <= g.fx_max * fz and abs(fx) <= g.fx_rel * mu_hat * fz):
            return Gate.FX
        if not abs(fy) >= g.fy_min * fz:
            return Gate.FY
        if not passed:
            return Gate.SLIP_ANGLE
        if not settled:
            return Gate.TRANSIENT
        if not x_pa <= g.x_max:
            return Gate.CONDITIONING
        if not (math.isfinite(mu_std) and mu_std <= g.std_max):
            return Gate.MU_STD
        if not (math.isfinite(mu) and mu <= g.mu_max):
            return Gate.MU_MAX
        return Gate.NONE
