"""The combined-slip correction of the aligning moment (paper eq 5; docs/combined-slip.md).

Under drive or brake force the carcass, pushed sideways by Fy, carries the contact patch a
lateral distance y = Fy / KCL off the wheel centre plane, and Fx acting there adds -y Fx to
the moment about the contact centre. The brush estimator (paper eqs 1-3) needs the moment
without it, so in the internal ISO 8855 wheel axes (x forward, y left, z up; forces of the
road on the tyre):

    KCL(P)   = slope P + offset              [N/m], P in bar              (paper eq 5)
    Mz_pure  = Mz + Fx Fy / KCL              (docs/combined-slip.md, "Derivation")

Apply it to Mz at the contact centre in road axes, i.e. after the input chain's d Fx
transfer (estimator.chain, step 4). KCL = inf leaves Mz unchanged. Pure numpy, broadcasts.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

KCL_SLOPE = 28500.0  # N/m per bar (paper eq 5)
KCL_OFFSET = 71850.0  # N/m (paper eq 5)
_FEW = 8  # up to this many values (the service's tick) a check is a Python loop


def _all_finite(x: FloatArray) -> bool:
    """Every value finite."""
    if x.size <= _FEW:
        return all(map(math.isfinite, x.ravel().tolist()))
    return bool(np.isfinite(x).all())


def _all_positive(x: FloatArray) -> bool:
    """Every value > 0 (NaN is not)."""
    if x.size <= _FEW:
        return all(v > 0.0 for v in x.ravel().tolist())
    return bool((x > 0.0).all())


def carcass_lateral_stiffness(
    pressure_bar: ArrayLike, slope: float = KCL_SLOPE, offset: float = KCL_OFFSET
) -> FloatArray:
    """KCL(P) = slope P + offset [N/m] at inflation pressure P [bar] (paper eq 5).

    Raises ValueError unless the pressure is finite and the stiffness comes out > 0.
    """
    p = np.asarray(pressure_bar, dtype=np.float64)
    if not _all_finite(p):
        raise ValueError(f"carcass stiffness: pressure must be finite, got {pressure_bar!r} bar")
    kcl = np.asarray(slope * p + offset, dtype=np.float64)
    if not _all_positive(kcl):
        raise ValueError(
            f"carcass stiffness KCL = {slope:g} P + {offset:g} N/m is not > 0 "
            f"at P = {pressure_bar!r} bar"
        )
    return kcl


def pure_slip_moment(mz: ArrayLike, fx: ArrayLike, fy: ArrayLike, kcl: ArrayLike) -> FloatArray:
    """Mz_pure = Mz + Fx Fy / KCL [Nm]: Mz without the moment of Fx at the offset Fy / KCL.

    ISO 8855 wheel axes at the contact centre (docs/combined-slip.md); KCL [N/m] in (0, inf],
    inf gives Mz unchanged. Non-finite forces propagate (the estimator flags them).
    Raises ValueError for KCL <= 0 or NaN.
    """
    k = np.asarray(kcl, dtype=np.float64)
    if not _all_positive(k):
        raise ValueError(f"pure_slip_moment: KCL must be > 0 N/m (inf: rigid), got {kcl!r}")
    m, x, y = (np.asarray(v, dtype=np.float64) for v in (mz, fx, fy))
    return np.asarray(m + x * y / k)
