"""Online estimate of the noise the estimator receives: a robust covariance (docs/mu-std.md).

The input is the series of filtered, contact-frame values (Fy, Mz, Fz) that the estimator
gets at each tick, i.e. after the low-pass filters and the input chain: what the filter
passes of each sensor's noise, the chain's mixing of channels and the correlation between
channels are all in it, whatever the noise's spectrum (docs/mu-std.md section 2 says why
the raw samples that the filter removes cannot tell the passed noise of coloured noise).

At tick n the k-th difference at a lag of L ticks (k = 4 by default)

    D_n(L) = sum_j (-1)^j C(k, j) y[n - j L]

cancels the signal's polynomial part up to degree k - 1: a swing of frequency f keeps a
fraction (2 pi f L dt)^k of its amplitude. Where L exceeds the correlation time of the
filtered noise the terms are independent, so Var(D) = C(2k, k) Var(y) (70 for k = 4) and
likewise for covariances. Two lags are used (docs/mu-std.md section 3): a long one (150 ms,
the noise decorrelated: the estimate of the noise itself) and a short one (80 ms, a swing of
a sweep almost cancelled, but coloured noise still correlated there, which lowers its
variance). A signal can only add to a difference's variance. Per channel the long lag is
taken while its variance stays within 1.5 times the short lag's (what the noise's own
correlation can give, down to AR(1) noise with a 3 Hz corner); beyond that a signal leaked
into it, and the short lag's variance x1.1 is taken. Correlations come from the short lag.

The variance of D over a window of ticks is robust: a mean of squares winsorised at 2.5
sigma, sigma from the median absolute value, so that a transient moves it by a bounded
amount; correlations come from the variances of sums and differences of the standardised
D: rho = (V+ - V-) / (V+ + V-).

State is explicit and the result deterministic: it depends only on the rows fed and the
gaps, not on how the ticks were split into calls of :meth:`NoiseEstimator.run` (the
service's one tick, ``tiremu estimate``'s thousands).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

MAD_TO_SIGMA = 1.482602218505602  # 1 / Phi^-1(3/4): sigma of a Gaussian from its MAD
CLIP = 2.5  # winsorising threshold in sigmas
_PHI = 0.5 * (1.0 + math.erf(CLIP / math.sqrt(2.0)))  # standard normal CDF at CLIP
_PDF = math.exp(-0.5 * CLIP * CLIP) / math.sqrt(2.0 * math.pi)
# E[min(Z^2, c^2)] for a standard normal Z: (2 Phi(c) - 1) - 2 c phi(c) + 2 c^2 (1 - Phi(c))
CLIP_FACTOR = (2.0 * _PHI - 1.0) - 2.0 * CLIP * _PDF + 2.0 * CLIP * CLIP * (1.0 - _PHI)
# Behind the 10 Hz filter the noise's own correlation makes the fourth difference's
# variance at 80 ms 1.06 (white), 0.83 (AR(1) at 5 Hz) and 0.67 (AR(1) at 3.5 Hz) of
# 70 Var(y), at 150 ms 1.00, 0.98 and 0.93 (docs/mu-std.md section 3): the long lag's
# variance is 0.94, 1.19 and 1.38 times the short lag's (1.47 at a 3 Hz corner); more than
# LEAK times means a signal leaked into it. The short lag, where it is taken, x1.1
# (SHORT_LAG): between white noise and AR(1).
LEAK = 1.5
SHORT_LAG = 1.1
STACK = 64  # recomputations of the covariance evaluated together (NoiseEstimator.run)


def lags_for(cutoff_hz: float, tick_s: float) -> tuple[int, int]:
    """(short, long) lags in ticks: 0.8 / cutoff and 1.5 / cutoff (80 and 150 ms at 10 Hz)."""
    return (max(1, round(0.8 / cutoff_hz / tick_s)), max(2, round(1.5 / cutoff_hz / tick_s)))


class NoiseEstimator:
    """Robust covariance of the noise of ``n`` signals sampled once per tick.

    Invariants: the covariance (:meth:`run`) is None until ``min_count`` differences were
    seen at every lag, and afterwards symmetric, positive semi-definite and finite; it is
    recomputed after at most ``refresh`` new rows. A gap in the series (:meth:`gap`) never
    enters a difference.
    """

    def __init__(
        self,
        n: int,
        lags: tuple[int, ...] = (8, 15),
        order: int = 4,
        window: int = 1000,
        min_count: int = 5,
        refresh: int = 20,
    ) -> None:
        ok = n >= 1 and order >= 1 and window >= min_count >= 2 and refresh >= 1
        if not (ok and lags and min(lags) >= 1):
            raise ValueError(
                "noise estimator needs n, order, refresh, lags >= 1 and window >= min_count >= 2;"
                f" got n {n}, lags {lags}, order {order}, window {window}, "
                f"min_count {min_count}, refresh {refresh}"
            )
        self.n, self.lags, self.window = n, lags, window
        self.min_count, self.refresh = min_count, refresh
        j = np.arange(order + 1)
        # each term's weight (column: broadcast over the signals)
        self._weights = ((-1.0) ** j * np.array([math.comb(order, int(i)) for i in j]))[:, None]
        self._gain = float(math.comb(2 * order, order))  # Var(D) / Var(y), independent terms
        self._span = order * max(lags)
        self._offsets = np.array([[j * lag for j in range(order + 1)] for lag in lags])
        self._last = -1 - self._offsets[None]  # the last row's terms (negative indexes)
        self._history = np.empty((0, n))  # the last order * max(lags) rows since the last gap
        self._ring = np.zeros((window, len(lags), n))  # differences, oldest overwritten
        self._count = 0  # difference rows seen (the ring holds min(count, window))
        self._new = 0  # rows since the covariance was computed
        self._cov: FloatArray | None = None

    @property
    def count(self) -> int:
        """Difference rows (every lag) seen so far."""
        return self._count

    def gap(self) -> None:
        """The series was interrupted (a missed tick, a filter restart): start a new run."""
        self._history = np.empty((0, self.n))

    def _differences(self, run: FloatArray, first: int) -> FloatArray:
        """D_n(L) for the rows n >= ``first`` of ``run`` (a series with no gap) and each lag:
        the terms gathered, weighted and summed in the order j = 0..k (one ``take`` for
        every lag and term); (rows, lags, n)."""
        first = max(first, self._span)
        if run.shape[0] <= first:
            return np.zeros((0, len(self.lags), self.n))
        at = (
            self._last  # the last row alone (first >= span: every term in the run)
            if run.shape[0] - first == 1
            else np.arange(first, run.shape[0])[:, None, None] - self._offsets
        )
        return np.asarray(np.add.reduce(run.take(at, axis=0) * self._weights, axis=2))

    def _covariance_of(self, d: FloatArray) -> FloatArray:
        """The noise covariance from the differences ``d`` (..., rows, lags, n) of a ring
        (or a stack of rings, ring by ring); every lag's robust covariance in one call."""
        covs = robust_covariance(np.moveaxis(d, -2, 0)) / self._gain  # (lags, ..., n, n)
        return least_contaminated([covs[li] for li in np.argsort(self.lags)])

    def run(
        self, rows: FloatArray, fed: NDArray[np.bool_], gaps: NDArray[np.bool_]
    ) -> list[FloatArray | None]:
        """Ticks in order: at each a :meth:`gap` where ``gaps``, the tick's row (rows (T, n))
        fed where ``fed``, then the covariance of one tick's value: None before
        ``min_count`` differences, else the same array object until it is recomputed (at
        the first tick that may have one, then once ``refresh`` differences are new). The
        differences of each gap-free stretch come from one gather; the ring each
        recomputation sees is rebuilt from them, and the recomputations of equal ring
        sizes are evaluated together."""
        ticks, window, span = rows.shape[0], self.window, self._span
        if ticks == 1:  # one tick (the service): the same steps without the run's machinery
            return [self._one(rows, bool(fed[0]), bool(gaps[0]))]
        fresh, added = [], np.zeros(ticks, dtype=np.int64)  # the run's differences, in order
        history = self._history
        cuts = [0, *np.flatnonzero(gaps).tolist(), ticks]
        for a, b in itertools.pairwise(cuts):
            if a == b:
                continue
            if gaps[a]:
                history = history[:0]
            fed_rows = np.flatnonzero(fed[a:b])
            if not fed_rows.size:
                continue
            run = np.concatenate([history, rows[a:b][fed_rows]])
            first = max(span, history.shape[0])
            fresh.append(self._differences(run, first))
            positions = history.shape[0] + np.arange(fed_rows.size)  # each fed row's in run
            added[a + fed_rows] = positions >= span
            history = run[-span:]
        new_d = (
            fresh[0]
            if len(fresh) == 1
            else np.concatenate(fresh)
            if fresh
            else np.zeros((0, len(self.lags), self.n))
        )
        # when the covariance is recomputed, and which one each tick gets
        count, new, have = self._count, self._new, self._cov is not None
        which: list[int] = []  # per tick: -2 None, -1 the covariance carried in, k the k-th
        points: list[int] = []  # the count at each recomputation
        for n_added in added.tolist():
            count, new = count + n_added, new + n_added
            state = self._state(count, new, have)
            if state == 1:
                points.append(count)
                have, new = True, 0
            which.append(-2 if state == -1 else len(points) - 1)
        covs: list[FloatArray] = []
        if points:
            # the differences in the order they entered the ring: those it held, the run's
            filled0 = min(self._count, window)
            kept = self._ring[(self._count - filled0 + np.arange(filled0)) % window]
            diffs = np.concatenate([kept, new_d])
            base = self._count - filled0  # diffs[g - base] is the difference counted g
            # the ring at each recomputation: the difference counted g in row g % window,
            # computed together for the recomputations with as many rows
            at = np.array(points)
            filled = np.minimum(at, window)
            stack = np.empty((at.size, self.n, self.n))
            for size in np.unique(filled).tolist():
                same = np.flatnonzero(filled == size)
                for group in np.array_split(same, -(-same.size // STACK)):  # bounded memory
                    first = at[group, None] - size
                    g = first + (np.arange(size) - first) % size
                    stack[group] = self._covariance_of(diffs[g - base])
            covs = list(stack)
        carried = self._cov
        out = [None if k == -2 else carried if k == -1 else covs[k] for k in which]
        cov = covs[-1] if covs else carried
        last = min(new_d.shape[0], window)  # the run's differences the ring keeps
        if last == 1:
            self._ring[(count - 1) % window] = new_d[-1]
        elif last:
            self._ring[(count - last + np.arange(last)) % window] = new_d[new_d.shape[0] - last :]
        self._count, self._new, self._cov = count, new, cov
        self._history = history
        return out

    def _state(self, count: int, new: int, have: bool) -> int:
        """With ``count`` differences seen, ``new`` since the last recomputation and
        ``have`` a covariance: -1 none yet (fewer than ``min_count`` in the ring), 1 the
        covariance is recomputed, 0 the last one holds."""
        if min(count, self.window) < self.min_count:
            return -1
        return 1 if not have or new >= self.refresh else 0

    def _one(self, row: FloatArray, fed: bool, gap: bool) -> FloatArray | None:
        """:meth:`run` for one tick (row (1, n)): its difference written to the ring, the
        covariance recomputed from the ring as it then is."""
        history = self._history[:0] if gap else self._history
        count, new = self._count, self._new
        if fed:
            run = np.concatenate([history, row])
            if run.shape[0] > self._span:  # a full history: one difference
                self._ring[count % self.window] = self._differences(run, run.shape[0] - 1)[0]
                count, new = count + 1, new + 1
            history = run[-self._span :]
        self._history, self._count = history, count
        state = self._state(count, new, self._cov is not None)
        if state == 1:
            filled = min(count, self.window)  # the ring in the order of the stacked rings
            self._cov = self._covariance_of(self._ring[None, :filled])[0]
            new = 0
        self._new = new
        return None if state == -1 else self._cov


def least_contaminated(covs: list[FloatArray]) -> FloatArray:
    """The noise covariance from the lags' covariances, ``covs`` from the shortest lag to
    the longest (docs/mu-std.md section 3): per channel the longest lag whose variance is
    at most LEAK times the shortest lag's (no signal leaked into it), else the shortest
    lag's x SHORT_LAG. Each pair's correlation from the shortest lag: the least contaminated
    by a signal, and unbiased for noise of one spectrum in both channels (its own
    correlation scales their covariance as it scales their variances). Each of ``covs``
    is (n, n) or a stack (..., n, n), computed matrix by matrix."""
    stack = np.stack(covs)  # (lags, ..., n, n)
    var = np.diagonal(stack, axis1=-2, axis2=-1)  # (lags, ..., n)
    clean = var <= LEAK * var[0]
    clean[0] = True
    pick = clean.shape[0] - 1 - np.argmax(clean[::-1], axis=0)  # (..., n) longest clean lag
    scale = np.where((pick == 0) & (len(covs) > 1), SHORT_LAG, 1.0)
    sigma = np.sqrt(np.take_along_axis(var, pick[None], axis=0)[0] * scale)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.sqrt(var[0])
        rho = np.nan_to_num(stack[0] / (s[..., :, None] * s[..., None, :]))
    cov = np.clip(rho, -1.0, 1.0) * (sigma[..., :, None] * sigma[..., None, :])
    diagonal = np.arange(cov.shape[-1])
    cov[..., diagonal, diagonal] = sigma * sigma
    return _psd(cov)


def _psd(cov: FloatArray) -> FloatArray:
    """The symmetric matrix (or stack) with its negative eigenvalues set to 0."""
    values, vectors = np.linalg.eigh(cov)
    return np.asarray(
        (vectors * np.maximum(values, 0.0)[..., None, :]) @ np.swapaxes(vectors, -1, -2)
    )


def _winsorised_variance(cols: FloatArray, in_order: bool) -> FloatArray:
    """Per column (of each matrix of a stack; ``cols`` (..., n, rows), each column's rows
    contiguous): the mean of x^2 with |x| clipped at CLIP times the median-based sigma,
    divided by that clipping's factor for Gaussian x (docs/mu-std.md section 3).

    The median sets the clip (robust: a burst of a fraction e of the rows moves the result
    by at most about CLIP^2 e), the clipped mean of squares is the estimate (near the
    efficiency of the plain variance, where the median alone has 37 %). The mean's sum
    adds the rows in order (``in_order``: a cumulative sum is sequential) or pairwise
    (numpy's sum along contiguous values): :func:`robust_covariance` says which."""
    clip = CLIP * MAD_TO_SIGMA * median_in_place(np.abs(cols))
    squares = np.minimum(cols * cols, (clip * clip)[..., None])
    total = np.cumsum(squares, axis=-1)[..., -1] if in_order else np.add.reduce(squares, axis=-1)
    return np.asarray(total / cols.shape[-1] / CLIP_FACTOR)


def median_in_place(a: FloatArray) -> FloatArray:
    """``np.median(a, axis=-1)``, ``a`` partitioned in place: the middle order statistic
    by one partition, the one below it (even counts) as the largest of the lower part,
    their mean as numpy takes it ((a + b) / 2), NaN where a row has one (it sorts last):
    the same numbers (but maybe a zero's sign), faster."""
    m = a.shape[-1]
    h = m // 2
    a.partition(h, axis=-1)
    mid = a[..., h]
    median = mid if m % 2 else (a[..., :h].max(axis=-1) + mid) / 2
    nan = np.isnan(a[..., h:].max(axis=-1))
    if nan.any():
        median = np.where(nan, np.nan, median)
    return np.asarray(median)


def robust_covariance(d: FloatArray) -> FloatArray:
    """Covariance of the columns of ``d`` (zero-mean rows), robust, made PSD; ``d`` (rows,
    n) or a stack (..., rows, n), matrix by matrix.

    sigma_i^2 is the winsorised variance of d_i; for z_i = d_i / sigma_i the correlation is
    rho_ij = (V(z_i + z_j) - V(z_i - z_j)) / (V(z_i + z_j) + V(z_i - z_j)), V the same
    variance (docs/mu-std.md section 3): consistent for Gaussian rows, in [-1, 1].
    Negative eigenvalues of the assembled matrix (pairwise estimates) are set to 0.
    """
    n = d.shape[-1]
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    # each column's rows contiguous; sigma's sums add the rows in order and the pairs'
    # sums pairwise: the orders the golden recording's estimates hold (tests/data/golden)
    cols = np.ascontiguousarray(np.swapaxes(d, -1, -2))  # (..., n, rows)
    sigma = np.sqrt(_winsorised_variance(cols, in_order=True))  # (..., n)
    z = cols / np.where(sigma > 0.0, sigma, 1.0)[..., None]
    diagonal = np.arange(n)
    cov = np.zeros((*sigma.shape, n))
    cov[..., diagonal, diagonal] = sigma * sigma
    if pairs:
        i, j = (np.array(k) for k in zip(*pairs, strict=True))
        zi, zj = z[..., i, :], z[..., j, :]
        v = _winsorised_variance(np.concatenate([zi + zj, zi - zj], axis=-2), in_order=False)
        plus, minus = v[..., : len(pairs)], v[..., len(pairs) :]
        total = plus + minus
        rho = np.divide(plus - minus, total, out=np.zeros_like(total), where=total > 0.0)
        rho *= (sigma[..., i] > 0.0) & (sigma[..., j] > 0.0)
        cov[..., i, j] = cov[..., j, i] = rho * sigma[..., i] * sigma[..., j]
    return _psd(cov)
