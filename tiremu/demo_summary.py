"""The demo's error per surface: how well the estimate holds each stretch and follows each change.

The error is true mu - estimate (the paper's convention, positive: under-estimation), over
the VALID ticks, with the truth at the tick's drive time. The first ``SETTLE_S`` of a
stretch belong to its transition: there the 10 Hz input filter still mixes the two
surfaces, which the transition line reports on its own. The last base step before a change
is left out too: the simulator's truth stream is interpolated between base steps, so its mu
ramps across that step.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tiremu.sim.scenarios import ScenarioConfig, Surface

TRUTH_STEP_S = 1.0 / ScenarioConfig().base_rate_hz
SETTLE_S = 0.1  # s: the second-order 10 Hz Butterworth's step response has settled by then
CLOSE = 0.05  # |error| that counts as having followed a change


@dataclass(frozen=True)
class SurfaceStats:
    """One stretch after its transition: ticks, VALID share and the error of the VALID ones."""

    surface: Surface
    mu_true: float  # mean true mu over the stretch's ticks (speed-dependent, docs/model.md 2.11)
    ticks: int
    valid: int
    rms: float  # NaN without a VALID tick
    max_abs: float

    def line(self) -> str:
        share = 100.0 * self.valid / self.ticks if self.ticks else 0.0
        head = f"  {self.surface.name:7s} {self.mu_true:5.2f}  {self.ticks:6d}  {share:5.1f} %"
        if not self.valid:
            return f"{head}   no VALID estimate"
        return f"{head}  {self.rms:6.3f}  {self.max_abs:6.3f}"


@dataclass(frozen=True)
class TransitionStats:
    """A change of surface: when the estimate got within ``CLOSE`` of the new mu."""

    old: Surface
    new: Surface
    follow_s: float | None  # change to the first VALID tick within CLOSE of the new mu
    valid: int  # VALID ticks in the first SETTLE_S after the change
    max_abs: float  # their largest |error| (NaN without one)

    def line(self) -> str:
        head = f"  {self.old.name} -> {self.new.name} at {self.new.start:.1f} s:"
        if self.follow_s is None:
            return f"{head} no VALID estimate within {CLOSE} of the new mu"
        text = f"{head} within {CLOSE} of the new mu {self.follow_s:.2f} s after the change"
        if not self.valid:
            return text
        why = " (the input filter still mixes both surfaces)" if self.max_abs > CLOSE else ""
        return (
            f"{text}; {self.valid} VALID ticks in its first {SETTLE_S:g} s, largest |error| "
            f"{self.max_abs:.3f}{why}"
        )


HEADER = "  surface  true mu  ticks   VALID     rms  max |error|"


def surface_stats(
    t: NDArray[np.float64],
    mu: NDArray[np.float64],
    valid: NDArray[np.bool_],
    mu_true: NDArray[np.float64],
    surfaces: Sequence[Surface],
) -> tuple[list[SurfaceStats], list[TransitionStats]]:
    """Per-stretch and per-change statistics of the ticks at drive times ``t``.

    ``mu`` is the estimate (NaN where none), ``valid`` marks VALID ticks, ``mu_true`` the
    truth at ``t``; ``surfaces`` in driving order, as the wheel meets them.
    """
    err = mu_true - mu
    ok = valid & np.isfinite(err)
    rows = []
    for s in surfaces:
        start = s.start + (SETTLE_S if s is not surfaces[0] else 0.0)
        end = s.end - (TRUTH_STEP_S if s is not surfaces[-1] else 0.0)
        settled = (t >= start) & (t < end)
        e = err[settled & ok]
        rows.append(
            SurfaceStats(
                s,
                float(np.mean(mu_true[settled])) if settled.any() else float("nan"),
                int(settled.sum()),
                int(e.size),
                float(np.sqrt(np.mean(e**2))) if e.size else float("nan"),
                float(np.max(np.abs(e))) if e.size else float("nan"),
            )
        )
    changes = []
    for old, new in itertools.pairwise(surfaces):
        after = t >= new.start
        close = np.flatnonzero(after & ok & (np.abs(err) <= CLOSE))
        first = float(t[close[0]] - new.start) if close.size else None
        e = err[after & (t < new.start + SETTLE_S) & ok]
        peak = float(np.max(np.abs(e))) if e.size else float("nan")
        changes.append(TransitionStats(old, new, first, int(e.size), peak))
    return rows, changes
