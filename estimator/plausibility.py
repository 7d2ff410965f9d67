"""Plausibility of the input signs: gate 9 (docs/plausibility.md).

A wrong axis map or sign makes the brush model's inputs contradict each other. Per tick,
:func:`judge_rows` (many ticks at once; :func:`judge`: one) looks at the filtered inputs
in the internal ISO convention (section "The rule" of docs/plausibility.md) and
:class:`Plausibility` turns the findings into a state with a detection time. Pure: every
time is an argument (ns), the state is explicit.

Invariants: the state leaves CLEAR only on a contradicting tick; it is confirmed after
contradicting ticks worth the detection time with no consistent one in between, and it
clears after consistent ticks worth the detection time with no contradicting one in
between (a suspicion, not yet confirmed, also clears on ticks whose signs agree near
sliding). Each evaluable tick is worth the time since the previous tick, at most one tick
period (a stall is not evidence); ticks that are not evaluable neither advance nor reset
anything, so a stopped car never clears it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum, IntEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from tiremu.common.first_true import first_true
from tiremu.common.units import NS

ALPHA_MIN_DEG = 0.5  # the criterion is judged only above this |slip angle|
FY_MIN = 0.05  # ... and above this |Fy|/Fz
X_CONTRADICTION = -0.1  # x_pa at or below this contradicts the brush model
SLIDING_MARGIN = 1.5  # full sliding needs tan|alpha| >= 3 |Fy|/C: half of it, at C_max
# The reference tyre's largest cornering stiffness in the sim presets (paper, 2.0 bar,
# worn, 8 kN: 133 kN/rad) with a margin; docs/plausibility.md, "C_max".
C_MAX_REFERENCE = 160_000.0  # N/rad


class Finding(Enum):
    """What one tick says about the signs."""

    NOT_EVALUABLE = "not evaluable"
    CONSISTENT = "consistent"
    # 0 < x_pa < 0.1: the signs agree, but a flipped Mz with a slightly negative true trail
    # would too; clears a suspicion, never a confirmation (docs/plausibility.md, step 4)
    AGREES_NEAR_SLIDING = "agrees near sliding"
    FY = "Fy"  # a single flip of Fy explains it
    MZ = "Mz"
    ALPHA = "slip angle"

    @property
    def contradiction(self) -> bool:
        return self is Finding.FY or self is Finding.MZ or self is Finding.ALPHA


class State(IntEnum):
    CLEAR = 0
    SUSPECTED = 1  # gate 9 fails like any gate
    CONFIRMED = 2  # HELD_INPUT_INVALID, gate 9 reported


@dataclass(frozen=True)
class PlausibilityConfig:
    """The configured parts of the rule (daemon config ``[plausibility]`` and the tyre's
    ``c_max_n_per_rad``); the thresholds of the rule itself are the module constants."""

    c_max: float = C_MAX_REFERENCE  # N/rad, the tyre's largest cornering stiffness
    detection_time_s: float = 0.5  # at most 1 s (docs/can-interface.md section 3)
    mz_offset_uncertainty_nm: float = 2.0
    lever_uncertainty_m: float = 0.005  # of the spin-axis lever d: d Fx enters Mz

    def __post_init__(self) -> None:
        if not (math.isfinite(self.c_max) and self.c_max > 0):
            raise ValueError(f"c_max must be finite and > 0, got {self.c_max!r}")
        if not 0 < self.detection_time_s <= 1:
            raise ValueError(f"detection_time_s must lie in (0, 1], got {self.detection_time_s!r}")
        for name in ("mz_offset_uncertainty_nm", "lever_uncertainty_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")


class TickInputs(NamedTuple):
    """One tick's filtered estimator inputs (ISO 8855 wheel axes) and the Mz noise."""

    fx: float  # N
    fy: float  # N
    fz: float  # N
    mz: float  # Nm
    alpha_deg: float
    a: float  # contact half-length [m]
    sigma_mz: float  # 1-sigma noise of the filtered Mz [Nm]


class TickRows(NamedTuple):
    """:class:`TickInputs` of many ticks (or wheels): each field an array of the rows."""

    fx: NDArray[np.float64]
    fy: NDArray[np.float64]
    fz: NDArray[np.float64]
    mz: NDArray[np.float64]
    alpha_deg: NDArray[np.float64]
    a: NDArray[np.float64]
    sigma_mz: NDArray[np.float64]


_FINDINGS = list(Finding)  # judge_rows' codes: the index of each finding


def judge(x: TickInputs, config: PlausibilityConfig) -> Finding:
    """The finding of one tick (:func:`judge_rows` of one row); never raises."""
    rows = TickRows(*(np.array([v], dtype=np.float64) for v in x))
    return judge_rows(rows, config_table([config]), np.zeros(1, dtype=np.intp))[0]


def judge_rows(x: TickRows, table: NDArray[np.float64], which: NDArray[np.intp]) -> list[Finding]:
    """The finding of each row of ``x`` (fields: arrays of the rows), row k judged with
    config ``which[k]`` of ``table`` (:func:`config_table`; docs/plausibility.md, "The
    rule"): each test in the rule's order, the first that applies decides; never raises."""
    fx, fy, fz, mz, alpha_deg, a, sigma_mz = x
    c_max, offset, lever = table[:, which]
    with np.errstate(all="ignore"):  # a row with a NaN or a zero fails its tests below
        finite = np.isfinite(np.array([fx, fy, fz, mz, alpha_deg, a, sigma_mz])).all(axis=0)
        mz_floor = 3 * sigma_mz + offset + lever * np.abs(fx)
        weak = (np.abs(alpha_deg) < ALPHA_MIN_DEG) | (np.abs(fy) < FY_MIN * fz)
        x_pa = -mz / (a * fy)  # paper eq 3, sign-aware whatever the estimator's trail form
        not_evaluable = (
            ~finite | (fz <= 0) | (a <= 0) | weak | (np.abs(mz) < mz_floor) | ~np.isfinite(x_pa)
        )
        # ISO: alpha > 0 gives Fy < 0; Mz agreeing with the slip angle (x_pa > 0 needs
        # sign(Mz) = sign(alpha)) then says that Fy is wrong
        same_sign = (fy > 0) == (alpha_deg > 0)
        code = first_true(
            [
                not_evaluable,
                same_sign & (x_pa < 0),
                same_sign,
                x_pa <= X_CONTRADICTION,
                # -0.1 < x_pa <= 0 (the rows the tests before leave): sliding too early
                _slides_too_early(
                    ~(not_evaluable | same_sign) & (x_pa > X_CONTRADICTION) & (x_pa <= 0),
                    alpha_deg,
                    fy,
                    c_max,
                ),
                x_pa >= -X_CONTRADICTION,
                x_pa > 0,
            ],
            _RULE_CODES,
            # -0.1 < x_pa <= 0: a flipped Mz near sliding looks so
            _FINDINGS.index(Finding.NOT_EVALUABLE),
        )
    return [_FINDINGS[c] for c in code.tolist()]


def _slides_too_early(
    rows: NDArray[np.bool_],
    alpha_deg: NDArray[np.float64],
    fy: NDArray[np.float64],
    c_max: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Where ``rows``: full sliding at a slip angle no tyre slides at, tan|alpha| < 1.5
    |Fy| / C_max. tan by math.tan, row by row (few rows get here): numpy's may differ in
    the last bit from one CPU to another, and the test sits on a boundary."""
    out = np.zeros(rows.shape, dtype=np.bool_)
    at = np.flatnonzero(rows)
    if at.size:
        alphas, forces, stiff = alpha_deg[at].tolist(), fy[at].tolist(), c_max[at].tolist()
        out[at] = [
            math.tan(math.radians(abs(al))) < SLIDING_MARGIN * abs(f) / c
            for al, f, c in zip(alphas, forces, stiff, strict=True)
        ]
    return out


def config_table(configs: Sequence[PlausibilityConfig]) -> NDArray[np.float64]:
    """What :func:`judge_rows` reads of each config: c_max, the Mz offset's and the
    lever's uncertainty, (3, configs)."""
    names = ("c_max", "mz_offset_uncertainty_nm", "lever_uncertainty_m")
    return np.array([[getattr(c, name) for c in configs] for name in names], dtype=np.float64)


# judge_rows' outcomes in the order of its tests
_RULE = (
    Finding.NOT_EVALUABLE,
    Finding.FY,
    Finding.ALPHA,
    Finding.MZ,
    Finding.MZ,
    Finding.CONSISTENT,
    Finding.AGREES_NEAR_SLIDING,
)
_RULE_CODES = [_FINDINGS.index(f) for f in _RULE]


class Confirmation(NamedTuple):
    """A contradiction that has just been confirmed: what the log line says."""

    culprit: Finding
    duration_s: float  # since the suspicion began


@dataclass
class Plausibility:
    """Gate 9's state for one wheel, fed one finding per tick with the tick's time."""

    config: PlausibilityConfig
    tick_ns: int  # the tick period: the most one tick is worth
    state: State = State.CLEAR
    suspected_since_ns: int | None = None  # where the first contradicting tick's time began
    _last_ns: int | None = None  # the previous tick
    _against_ns: int = 0  # evaluable time of contradicting ticks since the last consistent
    _for_ns: int = 0  # evaluable time of consistent ticks since the last contradiction
    _culprits: dict[Finding, int] = field(default_factory=dict)
    _detection_ns: int = field(init=False)

    def __post_init__(self) -> None:
        self._detection_ns = round(self.config.detection_time_s * NS)

    def advance(
        self, times: Sequence[int], findings: Sequence[Finding]
    ) -> tuple[list[State], list[tuple[int, Confirmation]]]:
        """:meth:`update` at each tick of a run: the state after each, and (tick index,
        confirmation) of those that confirm. A tick that is not evaluable (or agrees near
        sliding while confirmed) changes nothing but the time of the previous tick: only
        the others are updated, the state carried between them."""
        states: list[State] = []
        confirmed: list[tuple[int, Confirmation]] = []
        state = self.state
        for k, (t_ns, finding) in enumerate(zip(times, findings, strict=True)):
            if self._inert(finding):
                self._last_ns = t_ns
            else:
                confirmation = self.update(t_ns, finding)
                if confirmation is not None:
                    confirmed.append((k, confirmation))
                state = self.state
            states.append(state)
        return states, confirmed

    def _inert(self, finding: Finding) -> bool:
        """Whether a tick with ``finding`` changes nothing but the previous tick's time: not
        evaluable, or agreeing near sliding while confirmed (the invariants: the state
        moves only on the ticks whose finding counts for or against)."""
        return finding is Finding.NOT_EVALUABLE or (
            finding is Finding.AGREES_NEAR_SLIDING and self.state is State.CONFIRMED
        )

    def update(self, t_ns: int, finding: Finding) -> Confirmation | None:
        """Advance to this tick; the confirmation, once, at the tick that confirms."""
        dt = self.tick_ns if self._last_ns is None else min(t_ns - self._last_ns, self.tick_ns)
        self._last_ns = t_ns
        if self._inert(finding):
            return None
        if finding.contradiction:
            self._for_ns = 0
            self._against_ns += dt
            self._culprits[finding] = self._culprits.get(finding, 0) + 1
            if self.state is State.CLEAR:
                self.state = State.SUSPECTED
                self.suspected_since_ns = t_ns - dt
        elif finding is Finding.CONSISTENT or (
            finding is Finding.AGREES_NEAR_SLIDING and self.state is not State.CONFIRMED
        ):
            self._against_ns = 0
            self._for_ns += dt
        detection_ns = self._detection_ns
        if self.state is not State.CLEAR and self._for_ns >= detection_ns:
            self.state = State.CLEAR
            self.suspected_since_ns = None
            self._culprits.clear()
        if self.state is State.SUSPECTED and self._against_ns >= detection_ns:
            self.state = State.CONFIRMED
            assert self.suspected_since_ns is not None
            culprit = max(self._culprits, key=lambda c: self._culprits[c])
            return Confirmation(culprit, (t_ns - self.suspected_since_ns) / NS)
        return None


def message(position: str, confirmation: Confirmation) -> str:
    """The one log line of a confirmation, naming the likely culprit."""
    against = {
        Finding.FY: "Fy sign contradicts the slip angle and Mz",
        Finding.MZ: "Mz sign contradicts the slip angle",
        Finding.ALPHA: "slip angle sign contradicts Fy and Mz",
    }[confirmation.culprit]
    return f"{position}: {against} for {confirmation.duration_s:.1f} s: check axes/axis_overrides"
