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
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from estimator.noise import MAD_TO_SIGMA

FloatArray = NDArray[np.float64]


class SettlingTest:
    """Per signal of one input message: the raw window and the residual history.

    ``update`` takes the raw samples of one tick (rows: samples, columns: signals) and the
    filter's output at the last of them, and returns per signal whether it has settled.
    Like the filter (which starts in its steady state for the first sample), the test takes
    the past before the first sample to equal it: a steady start is settled at once.
    ``reset`` forgets everything (the filter restarted). Both buffers are preallocated
    rings: a tick costs a few numpy calls.
    """

    def __init__(
        self,
        n_signals: int,
        rate_hz: float,
        group_delay_s: float,
        *,
        floor: FloatArray | None = None,
        k: float = 4.0,
        rel: float = 0.01,
        history: int = 200,
        refresh: int = 20,
    ) -> None:
        """``floor``: per signal, the residual that always passes, in the signal's unit
        (default 0: a noise-free signal must match its window to rounding)."""
        if not (rate_hz > 0 and group_delay_s >= 0 and k > 0 and rel >= 0 and history >= 8):
            raise ValueError("SettlingTest: need rate_hz > 0, group_delay_s >= 0, k > 0")
        self.window = max(1, round(2.0 * group_delay_s * rate_hz) + 1)
        self.hold = max(1, round(4.0 * group_delay_s * rate_hz))  # samples that must pass
        self.k, self.rel = k, rel
        self._raw = np.zeros((self.window, n_signals))
        self._residuals = np.zeros((history, n_signals))
        self._passed = np.zeros(n_signals, dtype=np.int64)  # samples since the last failure
        self._floor = np.zeros(n_signals) if floor is None else np.asarray(floor, dtype=float)
        self._refresh = refresh  # updates between two computations of the robust scale
        self.reset()

    def reset(self) -> None:
        self._n_raw = 0  # samples seen since the start (0: not started)
        self._n_res = 0
        self._passed[:] = 0
        self._scale = np.zeros(self._passed.shape)  # no history yet: the relative bound alone

    def update(self, raw: FloatArray, filtered_last: FloatArray) -> NDArray[np.bool_]:
        """Whether each signal has settled at the last sample of ``raw``."""
        raw = np.asarray(raw, dtype=np.float64)
        n = raw.shape[0]
        if self._n_raw == 0:  # the filter's start: the past equals the first sample
            self._raw[:] = raw[0]
            self._n_raw = self.window
            self._passed[:] = self.hold
        tail = raw[-self.window :]
        idx = (self._n_raw + n - tail.shape[0] + np.arange(tail.shape[0])) % self.window
        self._raw[idx] = tail
        self._n_raw += n
        y = np.asarray(filtered_last, dtype=np.float64)
        r = y - self._raw.mean(axis=0)
        if self._n_res >= 8 and (
            self._n_res < 2 * self._refresh or self._n_res % self._refresh == 0
        ):
            past = self._residuals[: min(self._n_res, self._residuals.shape[0])]
            self._scale = MAD_TO_SIGMA * np.median(np.abs(past - np.median(past, axis=0)), axis=0)
        s = self._scale
        self._residuals[self._n_res % self._residuals.shape[0]] = r
        self._n_res += 1
        floor = np.maximum(self._floor, 1e-9 * (1.0 + np.abs(y)))  # and rounding
        limit = np.maximum(np.maximum(self.k * s, self.rel * np.abs(y)), floor)
        self._passed = np.where(np.abs(r) <= limit, self._passed + n, 0)
        return np.asarray(self._passed >= self.hold)
