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
one window and hold) over a run of ticks at once: the windows' means, the residuals, the
robust scales and the count of passed samples are array operations over the run's ticks
and the group's members (the service's run is one tick, ``tiremu estimate``'s thousands);
a member's result depends neither on the other members nor on how its ticks are cut into
runs.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray

from tiremu.estimator.filters import side_by_side
from tiremu.estimator.noise import MAD_TO_SIGMA, median_in_place

FloatArray = NDArray[np.float64]


class SettlingGroup:
    """The transient test of several members (inputs) at one rate and filter delay.

    A member has a fixed number of signals (columns). :meth:`update` takes, per member, a
    run of ticks: the raw samples from its first new one to the last tick's last (rows:
    samples, columns: signals), where each tick's samples end, and the filter's output at
    each tick's last sample; it returns per tick and signal whether the signal has settled
    there. Like the filter (which starts in its steady state for the first sample), the
    test takes the past before a member's first sample to equal it: a steady start is
    settled at once. :meth:`reset` forgets a member's past (its filter restarted).

    The state is kept as the group's columns (a member's: ``_cols[m]``): the last
    ``window`` samples and the last ``history`` residuals as rings, the sample (residual)
    counted n in row n mod the ring's length, so that a tick writes its rows in place.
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
        self._refresh = refresh  # residuals between two computations of the robust scale
        self._rows = np.arange(self.window)[:, None]  # the window ring's rows
        self._cols: list[slice] = []  # per member: its columns
        self._floor: list[FloatArray] = []
        self._floors: dict[tuple[int, ...], FloatArray] = {}  # members' floors, side by side
        self._columns: dict[tuple[int, ...], slice | NDArray[np.intp]] = {}  # members' columns
        # per member: the count of samples since its start (0: not started); its ring's mean
        # adds the rows in ring order
        self._ring = np.zeros((self.window, 0))
        self._n_raw: list[int] = []
        self._residuals = np.zeros((history, 0))  # ring of the last `history` residuals
        self._n_res: list[int] = []  # residuals since its start
        self._passed = np.zeros(0, np.int64)  # per column: samples since the last failure
        self._scale = np.zeros(0)  # per column; 0: no history yet, the relative bound alone

    def add(self, floor: ArrayLike) -> int:
        """A new member, one column per entry of ``floor`` (the residual that always passes,
        in the signal's unit; 0: a noise-free signal must match its window to rounding)."""
        self._floor.append(np.asarray(floor, dtype=np.float64).reshape(-1))
        width = self._floor[-1].size
        start = self._passed.size
        self._cols.append(slice(start, start + width))
        self._ring = np.concatenate([self._ring, np.zeros((self.window, width))], axis=1)
        self._n_raw.append(0)
        self._residuals = np.concatenate(
            [self._residuals, np.zeros((self._history, width))], axis=1
        )
        self._n_res.append(0)
        self._passed = np.concatenate([self._passed, np.zeros(width, np.int64)])
        self._scale = np.concatenate([self._scale, np.zeros(width)])
        self._columns.clear()
        return len(self._floor) - 1

    def reset(self, member: int) -> None:
        """Forget a member's past: its next sample is a new start."""
        self._n_raw[member] = 0
        self._n_res[member] = 0
        self._passed[self._cols[member]] = 0
        self._scale[self._cols[member]] = 0.0

    def update(
        self, blocks: dict[int, tuple[FloatArray, NDArray[np.intp], FloatArray]]
    ) -> dict[int, NDArray[np.bool_]]:
        """Per member (raw samples (S, C), the ends of its T ticks in them (increasing, the
        last S), the filter's output at each tick's last sample (T, C)): per tick and
        signal whether it has settled there, (T, C)."""
        w = self.window
        members = list(blocks)
        one_tick = all(blocks[m][1].size == 1 for m in members)
        windows: list[FloatArray] = []  # per member (w, T * C): each tick's ring, row by row
        for m in members:
            raw, ends, _ = blocks[m]
            cols, n0 = self._cols[m], self._n_raw[m]
            if not n0:  # the filter's start: the past equals the first sample
                self._ring[:, cols] = raw[:1]
                n0 = w
                self._passed[cols] = self.hold
            if ends.size == 1:  # one tick: its ring is the window ring after its samples
                _write(self._ring, n0, raw, cols)
                if not one_tick:
                    windows.append(self._ring[:, cols])
            else:  # x[j]: the sample counted n0 - w + j
                x = np.concatenate([self._ring[(n0 + self._rows[:, 0]) % w, cols], raw])
                # tick t (N_t = n0 + ends[t] samples counted): ring row r holds the sample
                # counted N_t - w + ((r - N_t) mod w), x's row ends[t] + ((r - N_t) mod w)
                windows.append(x[(self._rows - (n0 + ends)) % w + ends].reshape(w, -1))
                _write(self._ring, n0, raw, cols)
            self._n_raw[m] = n0 + raw.shape[0]
        columns = self._columns_of(tuple(members)) if one_tick else None
        window = self._ring[:, columns] if columns is not None else np.concatenate(windows, 1)
        y = (
            np.concatenate([blocks[m][2] for m in members], axis=1)[0]
            if one_tick
            else np.concatenate([blocks[m][2].ravel() for m in members])
        )
        # the ring's rows added in order (a cumulative sum is sequential), as numpy's mean of
        # a ring of several columns does, whatever the number of columns
        r = y - np.cumsum(window, axis=0)[-1] / w  # every member's and tick's residual
        scales: dict[int, FloatArray] = {}  # members with several ticks: per tick
        single: dict[int, list[int]] = {}  # one tick due: by history size
        starts: list[int] = []  # per member: its first residual in r
        start = 0
        for m in members:
            shape = blocks[m][2].shape
            starts.append(start)
            if shape[0] == 1:  # one tick: if due, computed below with the others due
                if self._due(self._n_res[m]):
                    single.setdefault(min(self._n_res[m], self._history), []).append(m)
            else:
                scales[m] = self._scales(m, r[start : start + shape[0] * shape[1]].reshape(shape))
            start += shape[0] * shape[1]
        for size, due in single.items():  # one call per history size (the service's tick)
            due_cols = self._columns_of(tuple(due))
            self._scale[due_cols] = _robust_scale(self._residuals[:size, due_cols], axis=0)
        h = self._history
        for m, a in zip(members, starts, strict=True):  # the tick's residual, after the scale
            if blocks[m][2].shape[0] == 1:
                self._residuals[self._n_res[m] % h, self._cols[m]] = r[a : a + self._floor[m].size]
                self._n_res[m] += 1
        scale = (
            self._scale[columns]
            if columns is not None
            else np.concatenate([scales.get(m, self._scale[self._cols[m]]) for m in members])
        )
        floor = self._floors.get(tuple(members)) if one_tick else None
        if floor is None:  # the members of a one-tick update repeat from tick to tick: cached
            floor = np.concatenate(
                [
                    self._floor[m]
                    if len(blocks[m][1]) == 1
                    else np.tile(self._floor[m], len(blocks[m][1]))
                    for m in members
                ]
            )
            if one_tick:
                self._floors[tuple(members)] = floor
        magnitude = np.abs(y)
        floor = np.maximum(floor, 1e-9 * (1.0 + magnitude))  # and rounding
        bound = np.maximum(self.k * scale, self.rel * magnitude)
        ok = np.abs(r) <= np.maximum(bound, floor)
        out = {}
        one: list[tuple[int, int]] = []  # members with one tick: (member, start in r)
        for m, a in zip(members, starts, strict=True):
            ends, shape = blocks[m][1], blocks[m][2].shape
            if ends.size == 1:
                one.append((m, a))
            else:
                passed = self._passed_run(m, ok[a : a + ends.size * shape[1]].reshape(shape), ends)
                out[m] = passed >= self.hold
        if one:  # a tick's samples add to the count when its residual passes, else 0
            mine = (
                ok
                if one_tick
                else ok[np.concatenate([np.arange(a, a + self._floor[m].size) for m, a in one])]
            )
            one_cols = self._columns_of(tuple(m for m, _ in one))
            added = np.repeat(
                [int(blocks[m][1][0]) for m, _ in one], [self._floor[m].size for m, _ in one]
            )
            passed = np.where(mine, self._passed[one_cols] + added, 0)
            self._passed[one_cols] = passed
            settled = passed >= self.hold
            start = 0
            for m, _ in one:
                out[m] = settled[None, start : start + self._floor[m].size]
                start += self._floor[m].size
        return out

    def _columns_of(self, members: tuple[int, ...]) -> slice | NDArray[np.intp]:
        """The members' columns side by side (cached: a one-tick update's members repeat):
        a slice when they are adjacent in order."""
        got = self._columns.get(members)
        if got is None:
            got = self._columns[members] = side_by_side([self._cols[m] for m in members])
        return got

    def _due(self, count: Any) -> Any:
        """Whether the robust scale is recomputed with ``count`` residuals since the start
        (an int or an array of them): at the 8th to the ``2 refresh``-th, then at every
        ``refresh``-th."""
        refresh = self._refresh
        return (count >= 8) & ((count < 2 * refresh) | (count % refresh == 0))

    def _scales(self, m: int, r: FloatArray) -> FloatArray:
        """Member ``m``'s robust scale at each tick of the run ((T, C)), from the residuals
        before it: 1.4826 MAD of the last ``history``, recomputed at the 8th to the
        ``2 refresh``-th residual since the start and then at every ``refresh``-th; the
        run's residuals ``r`` (T, C) are appended to its history."""
        ticks, history = r.shape[0], self._history
        cols, n0 = self._cols[m], self._n_res[m]
        before = self._scale[cols].copy()
        count = n0 + np.arange(ticks)  # residuals before each tick
        due = np.flatnonzero(self._due(count))
        self._n_res[m] = n0 + ticks
        if not due.size:
            _write(self._residuals, n0, r, cols)
            return np.broadcast_to(before, r.shape).ravel()
        if n0 <= history:  # the past residuals in time order
            past = self._residuals[:n0, cols]
        else:
            p = n0 % history
            past = np.concatenate([self._residuals[p:, cols], self._residuals[:p, cols]])
        res = np.concatenate([past, r])  # res[past rows + t]: tick t's residual
        _write(self._residuals, n0, r, cols)
        ends = past.shape[0] + due  # each due tick's history: res[end - size : end]
        sizes = np.minimum(count[due], history)
        scales = np.empty((due.size, r.shape[1]))
        full = sizes == history
        if full.any():  # one sliding window over the run
            views = sliding_window_view(res, history, axis=0)[ends[full] - history]
            scales[full] = _robust_scale(views, axis=2)
        for j in np.flatnonzero(~full).tolist():
            scales[j] = _robust_scale(res[ends[j] - sizes[j] : ends[j]], axis=0)
        self._scale[cols] = scales[-1]
        # each tick's scale: the last computed at or before it, else the one carried in
        last = np.searchsorted(due, np.arange(ticks), side="right") - 1
        return np.where(last[:, None] >= 0, scales[np.maximum(last, 0)], before).ravel()

    def _passed_run(
        self, m: int, ok: NDArray[np.bool_], ends: NDArray[np.intp]
    ) -> NDArray[np.int64]:
        """Samples since the last failure at each tick (T, C): a tick's samples add to the
        count when its residual passes, else it restarts at 0."""
        n = np.diff(ends, prepend=0)
        total = np.cumsum(n)  # samples up to each tick's end
        ticks = np.arange(ends.size)[:, None]
        failed = np.maximum.accumulate(np.where(ok, -1, ticks), axis=0)  # last failure
        since = np.where(
            failed >= 0,
            total[:, None] - total[np.maximum(failed, 0)],
            self._passed[self._cols[m]] + total[:, None],
        )
        passed = np.where(ok, since, 0)
        self._passed[self._cols[m]] = passed[-1]
        return passed


def _write(ring: FloatArray, n: int, x: FloatArray, cols: slice) -> None:
    """Rows ``x``, counted from ``n``, into the ring's columns ``cols``: the row counted i
    in ring row i mod its length (only the last ring length of them land)."""
    size = ring.shape[0]
    skip = max(x.shape[0] - size, 0)
    x, n = x[skip:], n + skip
    start = n % size
    k = min(size - start, x.shape[0])
    ring[start : start + k, cols] = x[:k]
    if k < x.shape[0]:
        ring[: x.shape[0] - k, cols] = x[k:]


def _robust_scale(x: FloatArray, axis: int) -> FloatArray:
    """1.4826 MAD along ``axis``: the sigma of Gaussian residuals, robust to outliers."""
    values = np.moveaxis(x, axis, -1).copy()  # C order, partitioned below
    centre = median_in_place(values)  # (the order of values does not change a median)
    return np.asarray(MAD_TO_SIGMA * median_in_place(np.abs(values - centre[..., None])))
