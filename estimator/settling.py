"""Whether a low-pass filtered signal has settled: the transient test (docs/excitation.md).

The estimator reads mu from the ratio of the filtered Mz and Fy (paper eq 3). Right after a
change of surface or excitation the filter's output mixes the old and the new state, and the
ratio of two mixtures belongs to neither: mu comes out between the old and the new value.
This test says when a filtered value is still such a mixture.

    r = y_f - mean(raw over the last W samples),   W = 2 tau_g / dt + 1

y_f is the filter's latest output and tau_g its group delay at low frequency. The window's
mean is centred tau_g in the past, where the filter's output stands on a ramp, so a ramp
(a slowly changing drive) gives r = 0 and only a change faster than the filter settles
gives r != 0. The value is settled while

    |r| <= max(k * s, rel * |y_f|, floor)

where s is a robust scale (1.4826 MAD) of the recent residuals (recomputed every
``refresh`` updates once the history has a few entries): noise, quantisation and a
drive's own curvature set it, so the test adapts to the sensor and the manoeuvre. ``rel``
bounds what a settled value may still differ by (a 1 % change in Mz moves mu by at most
1.5 %, docs/model.md 1.5).

Two linear filters with the same gain and the same delay have step responses that cross
(their difference has zero area), so r passes through 0 once during a step. A signal is
therefore settled only when every residual of the last 4 tau_g (the filter's settling
time) passed. No clock is read here: the caller feeds samples in order.

:class:`SettlingGroup` runs the test for every input at one rate (one filter design, so
one window and hold) in a few numpy calls per tick for the whole group, like
estimator.filters.FilterGroup; a member's result does not depend on the other members.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiremu.estimator.noise import MAD_TO_SIGMA

FloatArray = NDArray[np.float64]


class SettlingGroup:
    """The transient test of several members (inputs) at one rate and filter delay.

    A member has a fixed number of signals (columns). :meth:`update` takes, per member, the
    raw samples of one tick (rows: samples, columns: signals) and the filter's output at
    the last of them, and returns per signal whether it has settled. Like the filter
    (which starts in its steady state for the first sample), the test takes the past
    before a member's first sample to equal it: a steady start is settled at once.
    :meth:`reset` forgets a member's past (its filter restarted). The buffers are
    preallocated rings shared by the members.
    """

    def __init__(
        self,
        rate_hz: float,
        group_delay_s: float,
        *,
        k: float = 4.0,
        rel: float = 0.01,
        history: int = 200,
        refresh: int = 20,
    ) -> None:
        if not (rate_hz > 0 and group_delay_s >= 0 and k > 0 and rel >= 0 and history >= 8):
            raise ValueError("SettlingGroup: need rate_hz > 0, group_delay_s >= 0, k > 0")
        self.window = max(1, round(2.0 * group_delay_s * rate_hz) + 1)
        self.hold = max(1, round(4.0 * group_delay_s * rate_hz))  # samples that must pass
        self.k, self.rel = k, rel
        self._history = history
        self._refresh = refresh  # updates between two computations of the robust scale
        self._raw = np.zeros((self.window, 0))  # each member's last `window` samples, rings
        self._residuals = np.zeros((history, 0))  # each member's last residuals, rings
        self._passed = np.zeros(0, dtype=np.int64)  # samples since the last failure
        self._floor = np.zeros(0)
        self._scale = np.zeros(0)  # no history yet: the relative bound alone
        self._columns: list[NDArray[np.intp]] = []
        self._n_raw: list[int] = []  # samples seen since the member's start (0: not started)
        self._n_res: list[int] = []  # residuals seen since then
        self._layouts: dict[tuple[int, ...], tuple[NDArray[np.intp], list[int]]] = {}

    def add(self, floor: ArrayLike) -> int:
        """A new member, one column per entry of ``floor`` (the residual that always passes,
        in the signal's unit; 0: a noise-free signal must match its window to rounding)."""
        f = np.asarray(floor, dtype=np.float64).reshape(-1)
        start, n = self._floor.size, f.size
        self._raw = np.concatenate([self._raw, np.zeros((self.window, n))], axis=1)
        self._residuals = np.concatenate([self._residuals, np.zeros((self._history, n))], axis=1)
        self._passed = np.concatenate([self._passed, np.zeros(n, dtype=np.int64)])
        self._floor = np.concatenate([self._floor, f])
        self._scale = np.concatenate([self._scale, np.zeros(n)])
        self._columns.append(np.arange(start, start + n))
        self._n_raw.append(0)
        self._n_res.append(0)
        return len(self._columns) - 1

    def reset(self, member: int) -> None:
        """Forget a member's past: its next sample is a new start."""
        cols = self._columns[member]
        self._n_raw[member] = 0
        self._n_res[member] = 0
        self._passed[cols] = 0
        self._scale[cols] = 0.0

    def update(
        self, blocks: dict[int, tuple[FloatArray, FloatArray]]
    ) -> dict[int, NDArray[np.bool_]]:
        """Per member (raw samples of this tick, filter output at the last of them): whether
        each of its signals has settled at that sample."""
        w, history = self.window, self._history
        members = list(blocks)
        by_tail: dict[int, list[int]] = {}  # the raw windows, one write per tail length
        for m in members:
            raw = blocks[m][0]
            if self._n_raw[m] == 0:  # the filter's start: the past equals the first sample
                cols = self._columns[m]
                self._raw[:, cols] = raw[0]
                self._n_raw[m] = w
                self._passed[cols] = self.hold
            by_tail.setdefault(min(raw.shape[0], w), []).append(m)
        for length, group in by_tail.items():
            firsts = [self._n_raw[m] + blocks[m][0].shape[0] - length for m in group]
            ring_rows = (np.array(firsts)[:, None] + np.arange(length)) % w  # (members, tail)
            widths = [self._columns[m].size for m in group]
            cols = np.concatenate([self._columns[m] for m in group])
            tails = np.concatenate([blocks[m][0][-w:] for m in group], axis=1)
            self._raw[np.repeat(ring_rows, widths, axis=0).T, cols] = tails
            for m in group:
                self._n_raw[m] += blocks[m][0].shape[0]
        # the robust scale from each member's past residuals, one call per residual count
        due: dict[int, list[int]] = {}
        for m in members:
            n_res = self._n_res[m]
            if n_res >= 8 and (n_res < 2 * self._refresh or n_res % self._refresh == 0):
                due.setdefault(n_res, []).append(m)
        for n_res, group in due.items():
            cols = np.concatenate([self._columns[m] for m in group])
            past = self._residuals[: min(n_res, history), cols]
            self._scale[cols] = MAD_TO_SIGMA * np.median(
                np.abs(past - np.median(past, axis=0)), axis=0
            )
        key = tuple(members)
        layout = self._layouts.get(key)
        if layout is None:  # the members of a tick repeat from tick to tick: cached
            widths = [self._columns[m].size for m in members]
            layout = (np.concatenate([self._columns[m] for m in members]), widths)
            self._layouts[key] = layout
        cols, widths = layout
        y = np.concatenate([blocks[m][1] for m in members])
        n = np.repeat([blocks[m][0].shape[0] for m in members], widths)
        r = y - self._raw[:, cols].mean(axis=0)
        rows = np.repeat([self._n_res[m] % history for m in members], widths)
        self._residuals[rows, cols] = r
        for m in members:
            self._n_res[m] += 1
        floor = np.maximum(self._floor[cols], 1e-9 * (1.0 + np.abs(y)))  # and rounding
        limit = np.maximum(np.maximum(self.k * self._scale[cols], self.rel * np.abs(y)), floor)
        passed = np.where(np.abs(r) <= limit, self._passed[cols] + n, 0)
        self._passed[cols] = passed
        settled = passed >= self.hold
        out, start = {}, 0
        for m, width in zip(members, widths, strict=True):
            out[m] = settled[start : start + width]
            start += width
        return out
