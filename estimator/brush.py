"""The analytic brush model, forward (docs/model.md 1.1), in the internal convention.

Internal convention (docs/can-interface.md section 2): ISO 8855 wheel axes, x forward, y left,
z up, Fz > 0 under load, alpha = atan2(v_y, v_x). A positive alpha gives Fy < 0 and
Mz > 0, and the normalised trail x_pa = -Mz / (a Fy) is positive at small slip.

Isotropic brush, rigid carcass, parabolic pressure, one friction coefficient (docs/model.md 1.1):

    theta  = 2 c_p a^2 / (3 mu Fz)
    lambda = max(1 - theta |tan alpha|, 0)
    Fy     = -sgn(alpha) mu Fz (1 - lambda^3)
    Mz     = +sgn(alpha) mu Fz a lambda^3 (1 - lambda)
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


class BrushForces(NamedTuple):
    """Lateral force [N], aligning moment [Nm] and adhesion coefficient [-]."""

    fy: FloatArray
    mz: FloatArray
    lam: FloatArray


def brush_theta(mu: ArrayLike, fz: ArrayLike, a: ArrayLike, c_p: ArrayLike) -> FloatArray:
    """The brush parameter theta = 2 c_p a^2 / (3 mu Fz) (docs/model.md 0, 1.1)."""
    mu, fz, a, c_p = (np.asarray(v, dtype=np.float64) for v in (mu, fz, a, c_p))
    return np.asarray(2.0 * c_p * a * a / (3.0 * mu * fz))


def sliding_limit_angle(mu: ArrayLike, fz: ArrayLike, a: ArrayLike, c_p: ArrayLike) -> FloatArray:
    """Slip angle [rad] at which the whole patch slides: arctan(1/theta) (docs/model.md 1.1)."""
    return np.asarray(np.arctan(1.0 / brush_theta(mu, fz, a, c_p)))


def brush_forces(
    alpha: ArrayLike, mu: ArrayLike, fz: ArrayLike, a: ArrayLike, c_p: ArrayLike
) -> BrushForces:
    """Fy, Mz and lambda of the brush model at slip angle ``alpha`` [rad] (docs/model.md 1.1)."""
    alpha = np.asarray(alpha, dtype=np.float64)
    theta = brush_theta(mu, fz, a, c_p)
    lam = np.clip(1.0 - theta * np.abs(np.tan(alpha)), 0.0, 1.0)
    sign = np.sign(alpha)
    mu_fz = np.asarray(mu, dtype=np.float64) * np.asarray(fz, dtype=np.float64)
    lam3 = lam**3
    fy = -sign * mu_fz * (1.0 - lam3)
    mz = sign * mu_fz * np.asarray(a, dtype=np.float64) * lam3 * (1.0 - lam)
    return BrushForces(np.asarray(fy), np.asarray(mz), np.asarray(lam))
