"""The estimator and what the rule after it reads of each estimate, for many rows at once.

A row is one wheel at one tick with estimator inputs (:class:`EstimatorInputs`). In one
array call over every row of a run (the service: every wheel of its tick), this module
runs the estimator (estimator.estimate, each row with its own noise), judges the signs
(gate 9's finding, estimator.plausibility.judge_rows) and evaluates every gate of
docs/can-interface.md section 3 but the one with state: the slip-angle gate's hysteresis,
which :meth:`daemon.wheel.WheelProcessor.finish` applies tick by tick. Pure: no state, no
clock.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from tiremu.common.first_true import first_true
from tiremu.daemon.config import GateConfig
from tiremu.dbc.quality import Gate
from tiremu.estimator import EstimatorConfig, Status, estimate
from tiremu.estimator.conditioning import NoisePerSample, SensorNoise
from tiremu.estimator.plausibility import Finding, TickRows, judge_rows

# the gates before the slip-angle gate and after it, each in the order of section 3
BEFORE_SLIP = (Gate.SPEED, Gate.FZ, Gate.FX, Gate.FY)
AFTER_SLIP = (Gate.TRANSIENT, Gate.CONDITIONING, Gate.MU_STD, Gate.MU_MAX)
_GATES = list(Gate)
_STATUSES = {int(s): s for s in Status}  # by the estimator's status codes
_BEFORE, _AFTER = ([_GATES.index(x) for x in g] for g in (BEFORE_SLIP, AFTER_SLIP))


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


class Judged(NamedTuple):
    """A row's estimate and what the rule reads of it."""

    status: Status
    mu: float
    mu_std: float
    finding: Finding  # gate 9's (docs/plausibility.md)
    before_slip: Gate  # the first failing of BEFORE_SLIP, NONE when they pass
    after_slip: Gate  # the first failing of AFTER_SLIP, NONE when they pass
    alpha_high: bool  # |alpha| >= alpha_min: the slip-angle gate passes
    alpha_low: bool  # |alpha| >= alpha_min - hysteresis: it passes if it passed at the last
    mu_reportable: bool  # mu <= mu_max: a full-sliding lower bound may be reported


def judge_estimates(
    rows: Sequence[EstimatorInputs],
    settled: Sequence[bool],
    estimator: EstimatorConfig,
    gates: GateConfig,
    plausibility: NDArray[np.float64],
    which: Sequence[int],
) -> list[Judged]:
    """Each row's estimate and verdicts (``settled``: each row's inputs settled, the
    transient gate's input), row k's gate 9 judged by config ``which[k]`` of
    ``plausibility`` (its wheel's; estimator.plausibility.config_table)."""
    if not rows:
        return []
    values = np.array([r[:7] for r in rows], dtype=np.float64).T
    fx, fy, fz, mz, speed, alpha, a = values
    noise = NoisePerSample.stack([r.noise for r in rows])
    e = estimate(fy, fz, mz, a, estimator, noise=noise)
    findings = judge_rows(
        TickRows(fx, fy, fz, mz, alpha, a, noise.mz), plausibility, np.asarray(which)
    )
    steady = np.array(settled, dtype=np.bool_)
    before, after = _gates(gates, fx, fy, fz, speed, e.x_pa, e.mu, e.mu_std, steady)
    high, low = _slip_angle(gates, alpha)
    with np.errstate(invalid="ignore"):
        reportable = e.mu <= gates.mu_max
    return list(
        map(
            Judged._make,
            zip(
                [_STATUSES[s] for s in e.status.tolist()],
                e.mu.tolist(),
                e.mu_std.tolist(),
                findings,
                [_GATES[g] for g in before.tolist()],
                [_GATES[g] for g in after.tolist()],
                high.tolist(),
                low.tolist(),
                reportable.tolist(),
                strict=True,
            ),
        )
    )


def _gates(
    g: GateConfig,
    fx: NDArray[np.float64],
    fy: NDArray[np.float64],
    fz: NDArray[np.float64],
    speed: NDArray[np.float64],
    x_pa: NDArray[np.float64],
    mu: NDArray[np.float64],
    mu_std: NDArray[np.float64],
    settled: NDArray[np.bool_],
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The first failing gate before the slip-angle gate and after it (indices of Gate).
    Each check is written as "not ok", so that a NaN fails it."""
    with np.errstate(all="ignore"):
        # the relative Fx gate: mu_hat is the row's estimate, or |Fy|/Fz while it has none
        mu_hat = np.where(np.isfinite(mu), mu, np.where(fz > 0.0, np.abs(fy) / fz, np.inf))
        fx_ok = (np.abs(fx) <= g.fx_max * fz) & (np.abs(fx) <= g.fx_rel * mu_hat * fz)
        before = [~(speed >= g.v_min), ~(fz >= g.fz_min), ~fx_ok, ~(np.abs(fy) >= g.fy_min * fz)]
        after = [
            ~settled,
            ~(x_pa <= g.x_max),
            ~(np.isfinite(mu_std) & (mu_std <= g.std_max)),
            ~(np.isfinite(mu) & (mu <= g.mu_max)),
        ]
    none = _GATES.index(Gate.NONE)
    return first_true(before, _BEFORE, none), first_true(after, _AFTER, none)


def _slip_angle(
    g: GateConfig, alpha: NDArray[np.float64]
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Whether |alpha| passes the slip-angle gate's threshold, and its threshold lowered by
    the hysteresis (it applies while the gate passed at the wheel's last estimate)."""
    magnitude = np.abs(alpha)
    return (
        magnitude >= max(g.alpha_min_deg, 0.0),
        magnitude >= max(g.alpha_min_deg - g.alpha_hysteresis_deg, 0.0),
    )
