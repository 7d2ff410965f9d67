"""Estimation error per slip-angle band, in the paper's convention mu_err = mu_act - mu_est
(positive: under-estimation; docs/model.md 3)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

BANDS_DEG = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 15.0, 90.0)


@dataclass(frozen=True)
class BandStats:
    lo_deg: float
    hi_deg: float
    ticks: int  # ticks whose |slip angle| is in the band
    estimates: int  # of which the estimate was fresh (VALID or FULL_SLIDING)
    mean_error: float
    rms_error: float
    max_abs_error: float

    def line(self) -> str:
        if not self.estimates:
            return f"{self.lo_deg:4.0f}-{self.hi_deg:<4.0f} deg: {self.ticks:6d} ticks, no estimate"
        return (
            f"{self.lo_deg:4.0f}-{self.hi_deg:<4.0f} deg: {self.ticks:6d} ticks, "
            f"{self.estimates:6d} estimates, mean error {self.mean_error:+.3f}, "
            f"rms {self.rms_error:.3f}, max |error| {self.max_abs_error:.3f}"
        )


def band_errors(
    slip_deg: ArrayLike, mu_est: ArrayLike, mu_true: ArrayLike, fresh: ArrayLike
) -> list[BandStats]:
    """Statistics of mu_true - mu_est over the fresh estimates in each |slip angle| band."""
    slip = np.abs(np.asarray(slip_deg, dtype=np.float64))
    est = np.asarray(mu_est, dtype=np.float64)
    true = np.asarray(mu_true, dtype=np.float64)
    ok = np.asarray(fresh, dtype=bool) & np.isfinite(est) & np.isfinite(true)
    out = []
    for lo, hi in itertools.pairwise(BANDS_DEG):
        band = (slip >= lo) & (slip < hi)
        err = (true - est)[band & ok]
        if band.sum() == 0:
            continue
        if err.size:
            out.append(
                BandStats(
                    lo,
                    hi,
                    int(band.sum()),
                    int(err.size),
                    float(err.mean()),
                    float(np.sqrt(np.mean(err**2))),
                    float(np.abs(err).max()),
                )
            )
        else:
            out.append(BandStats(lo, hi, int(band.sum()), 0, np.nan, np.nan, np.nan))
    return out
