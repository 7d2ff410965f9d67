"""Conditioning of the estimator and the propagation of sensor noise (spec 1.5).

With q = lambda^2 + lambda + 1 and u = 1 - lambda^3 (the utilisation):

    d mu / d x_pa = 3 mu q^2 / (u (lambda^2 + 2 lambda + 3))        (spec 1.5)
    kappa_x       = (x_pa / mu) d mu / d x_pa

Logarithmic sensitivities (spec 1.5): d ln mu / d ln|Mz| = kappa_x, d ln mu / d ln a =
-kappa_x, d ln mu / d ln Fz = -1, d ln mu / d ln|Fy| at fixed Mz = 1 - kappa_x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorNoise:
    """One-sigma noise of the (filtered) estimator inputs, propagated into mu_std."""

    fy: float = 10.0  # N
    mz: float = 0.5  # Nm
    fz: float = 20.0  # N
    a_rel: float = 0.01  # relative error of the contact half-length

    def __post_init__(self) -> None:
        for name in ("fy", "mz", "fz", "a_rel"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"sensor noise {name} must be finite and >= 0, got {value!r}")


def dmu_dx_over_mu(lam: ArrayLike) -> FloatArray:
    """(1/mu) d mu / d x_pa as a function of lambda (spec 1.5); 1 at lambda = 0."""
    lam = np.asarray(lam, dtype=np.float64)
    q = lam * lam + lam + 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(3.0 * q * q / ((1.0 - lam**3) * (lam * lam + 2.0 * lam + 3.0)))


def kappa_x(lam: ArrayLike) -> FloatArray:
    """Relative condition number kappa_x = (x/mu) d mu/d x, a function of lambda only."""
    lam = np.asarray(lam, dtype=np.float64)
    x = lam**3 / (lam * lam + lam + 1.0)
    return np.asarray(x * dmu_dx_over_mu(lam))


def mu_std_from_derivative(
    mu: FloatArray,
    dmu_dx: FloatArray,
    x: FloatArray,
    abs_fy: FloatArray,
    fz: FloatArray,
    a: FloatArray,
    noise: SensorNoise,
) -> FloatArray:
    """Standard deviation of mu from independent input noise (first order, spec 1.5).

    x_pa = -Mz/(a Fy), mu = (|Fy|/Fz)/(1 - lambda^3), so
        d mu/d|Fy| (fixed Mz) = mu/|Fy| - (d mu/dx) x/|Fy|
        d mu/d|Mz|            = (d mu/dx) / (a |Fy|)
        d mu/d Fz             = -mu/Fz
        d mu/d ln a           = -(d mu/dx) x
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        d_fy = (mu - dmu_dx * x) / abs_fy * noise.fy
        d_mz = dmu_dx / (a * abs_fy) * noise.mz
        d_fz = mu / fz * noise.fz
        d_a = dmu_dx * x * noise.a_rel
        return np.asarray(np.sqrt(d_fy * d_fy + d_mz * d_mz + d_fz * d_fz + d_a * d_a))
