"""One wheel's processing at each tick: health, start-up, estimate, gates and quality.

The rule of docs/can-interface.md section 3, evaluated per wheel at every tick (over the
ticks of a run; what needs no state of the wheel, in daemon.verdict); first match wins:
ERROR, BUS_FAULT, INITIALISING, HELD_INPUT_INVALID, HELD_INPUT_TIMEOUT, FULL_SLIDING, VALID,
HELD_LOW_EXCITATION. A held state shows NOT_AVAILABLE when there is no held value or its
age exceeds the hold time. No clock is read here: every time is an argument (ns).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace
from enum import Enum
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from tiremu.common.units import NS
from tiremu.daemon.config import NOISE_PRIOR, ServiceConfig, WheelConfig
from tiremu.daemon.frames import Code, EstimateFields
from tiremu.daemon.input_state import InputState
from tiremu.daemon.verdict import EstimatorInputs, Judged
from tiremu.dbc.quality import Gate, Quality
from tiremu.estimator import EstimatorConfig, SensorNoise, Status
from tiremu.estimator.chain import InputChain
from tiremu.estimator.combined_slip import carcass_lateral_stiffness, pure_slip_moment
from tiremu.estimator.contact import Wear, contact_half_length
from tiremu.estimator.contact_load import half_length_at_load
from tiremu.estimator.noise import NoiseEstimator, lags_for
from tiremu.estimator.plausibility import Confirmation, Finding, Plausibility, State, message

log = logging.getLogger("tiremu.core")
_CHAIN_ROLES = ("fx", "fy", "fz", "mx", "my", "mz")
_ESTIMATOR_ROLES = (*_CHAIN_ROLES, "speed", "alpha")  # RawInputs' values, in its order
BEGIN_ROLES = (*_ESTIMATOR_ROLES, "pressure", "camber")  # the roles a tick begins with
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
_SLIP_CODES = {1: Code.NOT_AVAILABLE, 2: Code.ERROR}  # the slip-angle field without a value
_NA = Code.NOT_AVAILABLE
# the gates a full-sliding estimate may fail and still be reported (section 3)
_SLIDING_GATES = (Gate.NONE, Gate.CONDITIONING, Gate.MU_STD)


def _restarts_hysteresis(tick: TickState) -> bool:
    """Whether the slip-angle gate's hysteresis restarts at ``tick``: a required input
    timed out (section 3)."""
    return tick.req_timeout


class _Kind(Enum):
    """What a tick's estimate gives, before the quality (WheelProcessor.finish)."""

    LOW = "low"  # a gate fails: held
    INVALID = "invalid"  # the estimator's inputs were invalid
    SLIDING = "sliding"  # a full-sliding lower bound
    VALID = "valid"


# the members WheelProcessor.finish compares with at every tick, as module names (an enum
# member looked up on its class costs about ten times a global name)
_LOW, _INVALID, _SLIDING, _VALID = _Kind
_NONE, _SLIP_ANGLE, _PLAUSIBILITY = Gate.NONE, Gate.SLIP_ANGLE, Gate.PLAUSIBILITY
_INVALID_INPUT, _FULL_SLIDING_STATUS, _VALID_STATUS = (
    Status.INVALID_INPUT,
    Status.FULL_SLIDING,
    Status.VALID,
)
_CLEAR, _CONFIRMED = State.CLEAR, State.CONFIRMED


# per role, its first input and column, and (role, input, column) of its other inputs
_RolePlan = tuple[list[int], list[int], list[tuple[int, int, int]]]


@functools.lru_cache(maxsize=256)
def _table1(pressure: float, wear: Wear, extrapolate: bool) -> float:
    """Table 1's half-length (docs/model.md 2.10); the pressure repeats from tick to tick:
    cached."""
    return float(contact_half_length(pressure, wear, extrapolate=extrapolate))


def role_values(
    has: BoolArray,
    values: FloatArray,
    ok: BoolArray,
    first: NDArray[np.intp] | list[int],
    column: NDArray[np.intp] | list[int],
    more: Sequence[tuple[Any, int, int]],
) -> tuple[BoolArray, FloatArray]:
    """Per role and tick: the value of the first of its inputs in config order that has
    one (``has``, ``values``: the inputs' rows, then one of no input, by ticks), and whether
    that one is ``ok``; NaN where not. ``first``, ``column``: each role's first input and
    its column (any shape, e.g. wheels by roles); ``more``: (the role's index in ``first``,
    input, column) of its later inputs (WheelProcessor.plan)."""
    found, out, chosen = ok[first], values[first, :, column], has[first]
    for r, k, c in more:  # a role's later inputs, where the earlier have none
        take = has[k] & ~chosen[r]
        found[r] = np.where(take, ok[k], found[r])
        out[r] = np.where(take, values[k, :, c], out[r])
        chosen[r] |= has[k]
    return found, np.where(found, out, np.nan)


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


class WheelRun(NamedTuple):
    """One wheel's part of a run's first stage (daemon.wheel_table), per tick (T ticks), as
    Python values: what the per-tick rule reads."""

    # the rows of its inputs (then no input) in the run's healthy, has, values (all inputs)
    inputs: tuple[NDArray[np.intp], BoolArray, BoolArray, FloatArray]
    all_healthy: list[bool]  # every required input healthy
    roles: list[list[float]]  # per tick, per role (BEGIN_ROLES): its value, NaN where none
    pressure_found: list[bool]
    camber_found: list[bool]
    has_raw: list[bool]  # every required input healthy and every estimator role found
    settled: list[bool]  # has_raw and every required input settled (the transient gate)
    req_timeout: list[bool]
    req_invalid: list[bool]
    healthy_wft: list[bool]
    healthy_slip: list[bool]
    t_info: list[int]  # the oldest required sample time minus the filter's group delay
    slip_angle: list[float]  # the slip-angle field's value where slip_code is 0
    slip_code: list[int]  # 0: a value, 1: NOT_AVAILABLE, 2: ERROR (an invalid sample)


class TickState(NamedTuple):
    """What :meth:`WheelProcessor.begun` found, for :meth:`WheelProcessor.finish`: what the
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
        # the last run's inputs (WheelRun.inputs, for used(); None: failed)
        self._last_run: tuple[NDArray[np.intp], BoolArray, BoolArray, FloatArray] | None = None
        self.alpha_passed = False
        self.held: Held | None = None
        # gate 9 (docs/plausibility.md): its state, and the finding of the last tick
        self.plausibility = Plausibility(
            replace(service.plausibility, c_max=config.c_max), round(service.tick_s * NS)
        )
        self.finding = Finding.NOT_EVALUABLE
        self.report = WheelReport(Quality.INITIALISING, Gate.NONE, False, False, True, True)
        # the inputs by their index in ``inputs``, for the wheel's flags (daemon.wheel_table)
        self.wft_at = [k for k, i in enumerate(inputs) if set(i.roles) & set(_CHAIN_ROLES)]
        self.slip_at = [k for k, i in enumerate(inputs) if set(i.roles) & {"alpha", "speed"}]
        # role -> the inputs that carry it (their index), in config order, with its column
        self._sources: dict[str, list[tuple[int, int]]] = {}
        for k, i in enumerate(inputs):
            for column, role in enumerate(i.roles):
                self._sources.setdefault(role, []).append((k, column))
        self._plans: dict[tuple[str, ...], _RolePlan] = {}

    def plan(self, roles: tuple[str, ...]) -> _RolePlan:
        """For :func:`role_values`: each role's first input and column (none: the row
        after the inputs), and (role, input, column) of the others, in config order."""
        plan = self._plans.get(roles)
        if plan is None:
            none = (len(self.inputs), 0)
            first = [self._sources.get(r, [none])[0] for r in roles]
            more = [(j, k, c) for j, r in enumerate(roles) for k, c in self._sources.get(r, [])[1:]]
            plan = self._plans[roles] = ([k for k, _ in first], [c for _, c in first], more)
        return plan

    def used(self, roles: tuple[str, ...]) -> list[list[float | None]]:
        """Per tick of the last run, each role's filtered value, None when its input has
        none or was not healthy at that tick (timed out, or an invalid sample since the
        tick before): what the tick could use, for offline analysis."""
        if self._last_run is None:
            return [[None] * len(roles)]
        rows, healthy, has, values = self._last_run
        has = has[rows]
        first, column, more = self.plan(roles)
        found, got = role_values(has, values[rows], has & healthy[rows], first, column, more)
        return [
            [v if ok else None for v, ok in zip(row, oks, strict=True)]
            for row, oks in zip(got.T.tolist(), found.T.tolist(), strict=True)
        ]

    def unchanging(self) -> list[object]:
        """What is only ever replaced, never changed in place: the last run's inputs. A
        copy of the wheel may share them (Core.copy)."""
        return [self._last_run]

    def fail(self) -> None:
        """This tick's processing failed (section 3): ERROR, the held value dropped and the
        filters restarted."""
        for i in self.inputs:
            i.drop_pending()
            i.restart()
            i.invalid_since_tick = False
        self._last_run = None
        self.noise.gap()  # the filters restart: no difference spans the restart
        self.held = None
        self.report = WheelReport(Quality.ERROR, Gate.NONE, False, False, False, False)

    def error_fields(self) -> EstimateFields:
        return EstimateFields(Code.ERROR, Quality.ERROR, Code.ERROR, Code.ERROR, Code.ERROR, False)

    def begun(self, times: list[int], bus_fault: list[bool], run: WheelRun) -> list[TickState]:
        """The state rule up to the estimator at each tick of a run (WheelTable.runs, in
        daemon.wheel_table, computed this wheel's part of it): start-up, then each tick's
        TickState."""
        self._last_run = run.inputs
        initialised = self._initialised(times, run.all_healthy)
        rows, pressure_found, camber_found = run.roles, run.pressure_found, run.camber_found
        has_raw, settled, req_timeout, req_invalid = (
            run.has_raw,
            run.settled,
            run.req_timeout,
            run.req_invalid,
        )
        wft, slip_ok, t_info = run.healthy_wft, run.healthy_slip, run.t_info
        angle, codes = run.slip_angle, run.slip_code
        out = []
        for k, t_ns in enumerate(times):
            row = rows[k]
            pressure = row[-2] if pressure_found[k] else None
            camber = row[-1] if camber_found[k] else None
            raw = None
            if has_raw[k]:
                fx, fy, fz, mx, my, mz, speed, alpha = row[:-2]
                raw = RawInputs(fx, fy, fz, mx, my, mz, speed, alpha, pressure, camber)
            slip = angle[k] if codes[k] == 0 else _SLIP_CODES[codes[k]]
            out.append(
                TickState(
                    t_ns,
                    bus_fault[k],
                    req_timeout[k],
                    req_invalid[k],
                    initialised[k],
                    pressure,
                    camber,
                    raw,
                    t_info[k],
                    settled[k],
                    slip,
                    wft[k],
                    slip_ok[k],
                )
            )
        return out

    def _initialised(self, times: list[int], all_healthy: list[bool]) -> list[bool]:
        """Start-up at each tick: initialised once every required input was healthy for the
        start-up window (section 3); a tick with one unhealthy starts the window again."""
        out = []
        window = self.service.startup_window_s * NS
        for t_ns, ok in zip(times, all_healthy, strict=True):
            if not self.initialised:
                if ok:
                    if self.healthy_since_ns is None:
                        self.healthy_since_ns = t_ns
                    if t_ns - self.healthy_since_ns >= window:
                        self.initialised = True
                else:
                    self.healthy_since_ns = None
            out.append(self.initialised)
        return out

    def abandon(self, tick: TickState) -> None:
        """A begun tick that is not finished (a later step failed): what :meth:`finish`
        would have taken of it, the slip-angle hysteresis reset on a timeout."""
        if _restarts_hysteresis(tick):
            self.alpha_passed = False

    def finish(
        self, ticks: list[TickState], judged: list[Judged | None]
    ) -> tuple[list[tuple[EstimateFields, WheelReport]], list[tuple[int, Confirmation]]]:
        """The rest of the rule at each begun tick of a run, given its estimate and what
        the rule reads of it (daemon.verdict; None when it has none): the slip-angle
        gate's hysteresis, gate 9's state, the quality, the held value; each tick's
        estimate frame fields and report, in one loop over the ticks, and gate 9's
        confirmations (tick time, confirmation) for the caller to log once the whole
        run has succeeded (:meth:`log_confirmations`: a run that fails is repeated)."""
        findings = [Finding.NOT_EVALUABLE if j is None else j.finding for j in judged]
        states, confirmations = self.plausibility.advance([t.t_ns for t in ticks], findings)
        passed = self.alpha_passed
        out = []
        for k, (tick, j) in enumerate(zip(ticks, judged, strict=True)):
            if _restarts_hysteresis(tick):
                passed = False
            kind: _Kind | None = _LOW  # what this tick's estimate gives
            gate = _NONE
            if j is None:
                kind = None
            elif j.status is _INVALID_INPUT:
                kind = _INVALID
            else:
                passed = j.alpha_low if passed else j.alpha_high
                if j.before_slip is not _NONE:
                    gate = j.before_slip
                elif not passed:
                    gate = _SLIP_ANGLE
                else:
                    gate = j.after_slip
                    # FULL_SLIDING: every gate but conditioning and mu_std passes (section 3)
                    if j.status is _FULL_SLIDING_STATUS:
                        if gate in _SLIDING_GATES and j.mu_reportable:
                            kind = _SLIDING
                    elif j.status is _VALID_STATUS and gate is _NONE:
                        kind = _VALID
            # gate 9 (docs/plausibility.md): a suspicion fails like any gate (last in the
            # order); a confirmation is reported whatever else fails and is logged once. No
            # estimate is held while suspected, so a held value always predates the
            # suspicion and keeps its age and hold time like any other.
            state = states[k]
            if state is not _CLEAR:
                if kind is _SLIDING or kind is _VALID:
                    kind = _LOW
                if state is _CONFIRMED or gate is _NONE:
                    gate = _PLAUSIBILITY
            if tick.bus_fault:
                quality = Quality.BUS_FAULT
            elif not tick.initialised:
                quality = Quality.INITIALISING
            elif tick.req_invalid or state is _CONFIRMED or kind is _INVALID:
                quality = Quality.HELD_INPUT_INVALID
            elif tick.req_timeout:
                quality = Quality.HELD_INPUT_TIMEOUT
            elif kind is _SLIDING:
                quality = Quality.FULL_SLIDING
            elif kind is _VALID:
                quality = Quality.VALID
            else:
                quality = Quality.HELD_LOW_EXCITATION
            report = WheelReport(
                quality,
                gate,
                tick.healthy_wft,
                tick.healthy_slip,
                tick.pressure is None,
                tick.camber is None,
            )
            out.append((self._fields(tick, quality, j), report))
        self.alpha_passed = passed
        if out:
            self.report, self.finding = out[-1][1], findings[-1]
        return out, [(ticks[k].t_ns, c) for k, c in confirmations]

    def _fields(self, tick: TickState, quality: Quality, j: Judged | None) -> EstimateFields:
        """A tick's estimate frame fields at its quality: a fresh estimate is held, a held
        state shows the held value until the hold time is over, else NOT_AVAILABLE."""
        t_ns, slip = tick.t_ns, tick.slip
        if quality is Quality.VALID or quality is Quality.FULL_SLIDING:
            assert j is not None
            lower = quality is Quality.FULL_SLIDING
            self.held = Held(j.mu, j.mu_std, lower, tick.t_info_ns)
            age = (t_ns - tick.t_info_ns) / NS
            return EstimateFields(j.mu, quality, j.mu_std, age, slip, lower)
        if quality is Quality.INITIALISING:
            return EstimateFields(_NA, quality, _NA, _NA, slip, False)
        # held states (4-7)
        held = self.held
        if held is not None and (t_ns - held.t_info_ns) / NS > self.service.hold_time_s:
            self.held = held = None
        if held is None:
            return EstimateFields(_NA, Quality.NOT_AVAILABLE, _NA, _NA, slip, False)
        age = (t_ns - held.t_info_ns) / NS
        return EstimateFields(held.mu, quality, held.mu_std, age, slip, held.lower_bound)

    def log_confirmations(self, confirmations: list[tuple[int, Confirmation]]) -> None:
        """Gate 9's confirmations of a run (:meth:`finish`), each logged once."""
        position = self.config.position
        for t_ns, confirmation in confirmations:
            event = (position, confirmation.culprit, t_ns)  # for tiremu check-axes
            log.warning("%s", message(position, confirmation), extra={"plausibility": event})

    def estimator_inputs(self, ticks: list[TickState]) -> list[EstimatorInputs | None]:
        """The contact-frame estimator inputs of each begun tick (None: no estimate), in
        tick order: the input chain, the combined-slip correction and the contact length
        in one array call over the ticks, then the noise estimate tick by tick."""
        out: list[EstimatorInputs | None] = [None] * len(ticks)
        which = [k for k, tick in enumerate(ticks) if tick.raw is not None]
        if not which:
            return out
        raw = [r for r in (ticks[k].raw for k in which) if r is not None]
        values = np.array([x[: len(_ESTIMATOR_ROLES)] for x in raw], np.float64)
        col = dict(zip(_ESTIMATOR_ROLES, np.ascontiguousarray(values.T), strict=True))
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
