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

State is explicit and the result deterministic: it depends only on the rows fed, not on how
they were split into blocks.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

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


def lags_for(cutoff_hz: float, tick_s: float) -> tuple[int, int]:
    """(short, long) lags in ticks: 0.8 / cutoff and 1.5 / cutoff (80 and 150 ms at 10 Hz)."""
    return (max(1, round(0.8 / cutoff_hz / tick_s)), max(2, round(1.5 / cutoff_hz / tick_s)))


class NoiseEstimator:
    """Robust covariance of the noise of ``n`` signals sampled once per tick.

    Invariants: ``covariance()`` is None until ``min_count`` differences were seen at every
    lag, and afterwards symmetric, positive semi-definite and finite; it is recomputed after
    at most ``refresh`` new rows. A gap in the series (:meth:`gap`) never enters a
    difference.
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
        self._weights = (-1.0) ** j * np.array([math.comb(order, int(i)) for i in j])
        self._gain = float(math.comb(2 * order, order))  # Var(D) / Var(y), independent terms
        self._span = order * max(lags)
        self._offsets = np.array([[j * lag for j in range(order + 1)] for lag in lags])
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

    def update(self, rows: ArrayLike) -> None:
        """Feed one row (n,) or a block of rows (k, n), one per tick, in time order."""
        y = np.asarray(rows, dtype=np.float64).reshape(-1, self.n)
        if y.shape[0] == 0:
            return
        run = np.concatenate([self._history, y]) if self._history.shape[0] else y
        span, m = self._span, run.shape[0]
        if m > span:
            # D_n(L) for each new row n and lag L: its terms gathered, weighted and summed
            # in the order j = 0..k (one gather for every lag and term)
            first = max(span, m - self.window)
            terms = run[np.arange(first, m)[:, None, None] - self._offsets]  # (rows, lags, k+1, n)
            d = np.sum(terms * self._weights[:, None], axis=2)
            idx = (self._count + np.arange(d.shape[0])) % self.window
            self._ring[idx] = d
            self._count += d.shape[0]
            self._new += d.shape[0]
        self._history = run[-span:]

    def covariance(self) -> FloatArray | None:
        """The (n, n) noise covariance of one tick's value, or None before ``min_count``."""
        filled = min(self._count, self.window)
        if filled < self.min_count:
            return None
        if self._cov is None or self._new >= self.refresh:
            d = self._ring[:filled]
            order = np.argsort(self.lags)  # from the shortest lag to the longest
            per_lag = [robust_covariance(d[:, li]) / self._gain for li in order]
            self._cov = least_contaminated(per_lag)
            self._new = 0
        return self._cov


def least_contaminated(covs: list[FloatArray]) -> FloatArray:
    """The noise covariance from the lags' covariances, ``covs`` from the shortest lag to
    the longest (docs/mu-std.md section 3): per channel the longest lag whose variance is
    at most LEAK times the shortest lag's (no signal leaked into it), else the shortest
    lag's x SHORT_LAG. Each pair's correlation from the shortest lag: the least contaminated
    by a signal, and unbiased for noise of one spectrum in both channels (its own
    correlation scales their covariance as it scales their variances)."""
    stack = np.stack(covs)  # (lags, n, n)
    var = np.diagonal(stack, axis1=1, axis2=2)  # (lags, n)
    clean = var <= LEAK * var[0]
    clean[0] = True
    pick = clean.shape[0] - 1 - np.argmax(clean[::-1], axis=0)  # (n,) longest clean lag
    cols = np.arange(var.shape[1])
    scale = np.where((pick == 0) & (len(covs) > 1), SHORT_LAG, 1.0)
    sigma = np.sqrt(var[pick, cols] * scale)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.sqrt(var[0])
        rho = np.nan_to_num(stack[0] / np.outer(s, s))
    cov = np.clip(rho, -1.0, 1.0) * np.outer(sigma, sigma)
    np.fill_diagonal(cov, sigma * sigma)
    values, vectors = np.linalg.eigh(cov)
    return np.asarray((vectors * np.maximum(values, 0.0)) @ vectors.T)


def _winsorised_variance(x: FloatArray) -> FloatArray:
    """Per column: the mean of x^2 with |x| clipped at CLIP times the median-based sigma,
    divided by that clipping's factor for Gaussian x (docs/mu-std.md section 3).

    The median sets the clip (robust: a burst of a fraction e of the rows moves the result
    by at most about CLIP^2 e), the clipped mean of squares is the estimate (near the
    efficiency of the plain variance, where the median alone has 37 %)."""
    clip = CLIP * MAD_TO_SIGMA * np.median(np.abs(x), axis=0)
    return np.asarray(np.mean(np.minimum(x * x, clip * clip), axis=0) / CLIP_FACTOR)


def robust_covariance(d: FloatArray) -> FloatArray:
    """Covariance of the columns of ``d`` (zero-mean rows), robust, made PSD.

    sigma_i^2 is the winsorised variance of d_i; for z_i = d_i / sigma_i the correlation is
    rho_ij = (V(z_i + z_j) - V(z_i - z_j)) / (V(z_i + z_j) + V(z_i - z_j)), V the same
    variance (docs/mu-std.md section 3): consistent for Gaussian rows, in [-1, 1].
    Negative eigenvalues of the assembled matrix (pairwise estimates) are set to 0.
    """
    n = d.shape[1]
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    sigma = np.sqrt(_winsorised_variance(d))
    z = d / np.where(sigma > 0.0, sigma, 1.0)
    cov = np.diag(sigma * sigma)
    if pairs:
        i, j = (np.array(k) for k in zip(*pairs, strict=True))
        v = _winsorised_variance(np.concatenate([z[:, i] + z[:, j], z[:, i] - z[:, j]], axis=1))
        plus, minus = v[: len(pairs)], v[len(pairs) :]
        total = plus + minus
        rho = np.divide(plus - minus, total, out=np.zeros_like(total), where=total > 0.0)
        rho *= (sigma[i] > 0.0) & (sigma[j] > 0.0)
        cov[i, j] = cov[j, i] = rho * sigma[i] * sigma[j]
    values, vectors = np.linalg.eigh(cov)
    return np.asarray((vectors * np.maximum(values, 0.0)) @ vectors.T)
