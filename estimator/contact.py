"""Contact half-length from the paper's Table 1 by inflation pressure and wear (docs/model.md 2.10).

Table 1 (205/55 R16, static, pressure film, at about 4 kN): 2a in cm.

    P [bar]   new 2a   worn 2a
    2.0       12.0     11.0
    2.4       11.1      9.9
    2.8       10.4      9.0

Between table pressures the half-length is interpolated linearly; wear given as a tread
depth in mm is interpolated linearly between worn (2 mm) and new (7 mm) (docs/model.md 2.10). Its
dependence on load belongs to the input chain.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

TABLE1_PRESSURE_BAR = np.array([2.0, 2.4, 2.8])
TABLE1_HALF_LENGTH_M = {
    "new": np.array([0.0600, 0.0555, 0.0520]),
    "worn": np.array([0.0550, 0.0495, 0.0450]),
}
TABLE1_HALF_WIDTH_M = {
    "new": np.array([0.0790, 0.0780, 0.0765]),
    "worn": np.array([0.0825, 0.0805, 0.0780]),
}
TREAD_DEPTH_MM = {"new": 7.0, "worn": 2.0}

Wear = str | float


def _linear(
    x: NDArray[np.float64], xp: NDArray[np.float64], fp: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Piecewise-linear interpolation that continues the end segments outside xp."""
    i = np.clip(np.searchsorted(xp, x) - 1, 0, len(xp) - 2)
    t = (x - xp[i]) / (xp[i + 1] - xp[i])
    return np.asarray(fp[i] + t * (fp[i + 1] - fp[i]))


def _wear_weight(wear: Wear, extrapolate: bool) -> float:
    """0 for new, 1 for worn, linear in tread depth in between."""
    if isinstance(wear, str):
        if wear not in TREAD_DEPTH_MM:
            raise ValueError(f"wear must be 'new', 'worn' or a tread depth in mm, got {wear!r}")
        return 0.0 if wear == "new" else 1.0
    depth = float(wear)
    new, worn = TREAD_DEPTH_MM["new"], TREAD_DEPTH_MM["worn"]
    if not np.isfinite(depth) or (not extrapolate and not worn <= depth <= new):
        raise ValueError(
            f"tread depth {depth} mm is outside Table 1's {worn}-{new} mm (ask for extrapolation)"
        )
    return (new - depth) / (new - worn)


def _table(
    table: dict[str, NDArray[np.float64]], pressure_bar: ArrayLike, wear: Wear, extrapolate: bool
) -> NDArray[np.float64]:
    p = np.asarray(pressure_bar, dtype=np.float64)
    lo, hi = TABLE1_PRESSURE_BAR[0], TABLE1_PRESSURE_BAR[-1]
    if not np.all(np.isfinite(p)) or (not extrapolate and (np.any(p < lo) or np.any(p > hi))):
        raise ValueError(
            f"inflation pressure {p.tolist()} bar is outside Table 1's {lo}-{hi} bar "
            "(ask for extrapolation)"
        )
    w = _wear_weight(wear, extrapolate)
    new = _linear(p, TABLE1_PRESSURE_BAR, table["new"])
    worn = _linear(p, TABLE1_PRESSURE_BAR, table["worn"])
    return np.asarray((1.0 - w) * new + w * worn)


def contact_half_length(
    pressure_bar: ArrayLike, wear: Wear = "new", *, extrapolate: bool = False
) -> NDArray[np.float64]:
    """Half contact length a [m] at about 4 kN (Table 1), by pressure [bar] and wear."""
    return _table(TABLE1_HALF_LENGTH_M, pressure_bar, wear, extrapolate)


def contact_half_width(
    pressure_bar: ArrayLike, wear: Wear = "new", *, extrapolate: bool = False
) -> NDArray[np.float64]:
    """Half contact width b [m] at about 4 kN (Table 1), by pressure [bar] and wear."""
    return _table(TABLE1_HALF_WIDTH_M, pressure_bar, wear, extrapolate)
