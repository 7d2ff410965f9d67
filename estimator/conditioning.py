"""Conditioning of the estimator and the propagation of sensor noise (docs/model.md 1.5).

With q = lambda^2 + lambda + 1 and u = 1 - lambda^3 (the utilisation):

    d mu / d x_pa = 3 mu q^2 / (u (lambda^2 + 2 lambda + 3))        (docs/model.md 1.5)
    kappa_x       = (x_pa / mu) d mu / d x_pa

Logarithmic sensitivities (docs/model.md 1.5): d ln mu / d ln|Mz| = kappa_x, d ln mu / d ln a =
-kappa_x, d ln mu / d ln Fz = -1, d ln mu / d ln|Fy| at fixed Mz = 1 - kappa_x.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorNoise:
    """One-sigma noise of the estimator's inputs as it receives them (filtered, contact
    frame), with their correlations; propagated into mu_std (docs/mu-std.md).

    ``a_rel`` (the contact half-length's relative uncertainty) is model error, not sensor
    noise: 0 by default and never set by the service, it serves model-error studies.
    """

    fy: float = 10.0  # N
    mz: float = 0.5  # Nm
    fz: float = 20.0  # N
    a_rel: float = 0.0  # relative error of the contact half-length
    rho_fy_mz: float = 0.0  # correlation coefficients of the noise
    rho_fy_fz: float = 0.0
    rho_mz_fz: float = 0.0

    def __post_init__(self) -> None:
        for name in ("fy", "mz", "fz", "a_rel"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"sensor noise {name} must be finite and >= 0, got {value!r}")
        for name in ("rho_fy_mz", "rho_fy_fz", "rho_mz_fz"):
            value = getattr(self, name)
            if not -1.0 <= value <= 1.0:
                raise ValueError(f"sensor noise {name} must lie in [-1, 1], got {value!r}")

    @classmethod
    def from_covariance(cls, cov: ArrayLike, floor: SensorNoise | None = None) -> SensorNoise:
        """From a (3, 3) covariance of (Fy, Mz, Fz); each sigma at least ``floor``'s."""
        c = np.asarray(cov, dtype=np.float64).tolist()  # plain floats: called every tick
        sigma = [math.sqrt(max(c[k][k], 0.0)) for k in range(3)]

        def rho(i: int, j: int) -> float:
            scale = sigma[i] * sigma[j]
            return min(max(c[i][j] / scale, -1.0), 1.0) if scale > 0.0 else 0.0

        low = (0.0, 0.0, 0.0) if floor is None else (floor.fy, floor.mz, floor.fz)
        return cls(
            fy=max(sigma[0], low[0]),
            mz=max(sigma[1], low[1]),
            fz=max(sigma[2], low[2]),
            rho_fy_mz=rho(0, 1),
            rho_fy_fz=rho(0, 2),
            rho_mz_fz=rho(1, 2),
        )


class Noise(Protocol):
    """The noise fields :func:`mu_std_from_derivative` reads: one SensorNoise for every
    sample, or a :class:`NoisePerSample`."""

    @property
    def fy(self) -> float | FloatArray: ...
    @property
    def mz(self) -> float | FloatArray: ...
    @property
    def fz(self) -> float | FloatArray: ...
    @property
    def a_rel(self) -> float | FloatArray: ...
    @property
    def rho_fy_mz(self) -> float | FloatArray: ...
    @property
    def rho_fy_fz(self) -> float | FloatArray: ...
    @property
    def rho_mz_fz(self) -> float | FloatArray: ...


# SensorNoise's fields in NoisePerSample's order
_FIELDS = operator.attrgetter("fy", "mz", "fz", "a_rel", "rho_fy_mz", "rho_fy_fz", "rho_mz_fz")


@dataclass(frozen=True)
class NoisePerSample:
    """A SensorNoise per sample, field by field as arrays (e.g. one wheel per sample, each
    with its own online estimate), for the estimator's vectorised noise propagation."""

    fy: FloatArray
    mz: FloatArray
    fz: FloatArray
    a_rel: FloatArray
    rho_fy_mz: FloatArray
    rho_fy_fz: FloatArray
    rho_mz_fz: FloatArray

    @classmethod
    def stack(cls, noises: Sequence[SensorNoise]) -> NoisePerSample:
        """One sample per entry of ``noises``, in order."""
        table = np.array([_FIELDS(n) for n in noises], dtype=np.float64)
        return cls(*np.ascontiguousarray(table.reshape(-1, 7).T))

    def __getitem__(self, sl: slice) -> NoisePerSample:
        """The samples in ``sl`` (a block of the estimator's work)."""
        return NoisePerSample(
            self.fy[sl],
            self.mz[sl],
            self.fz[sl],
            self.a_rel[sl],
            self.rho_fy_mz[sl],
            self.rho_fy_fz[sl],
            self.rho_mz_fz[sl],
        )


def dmu_dx_over_mu(lam: ArrayLike) -> FloatArray:
    """(1/mu) d mu / d x_pa as a function of lambda (docs/model.md 1.5); 1 at lambda = 0."""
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
    fy: FloatArray,
    fz: FloatArray,
    a: FloatArray,
    noise: Noise,
    mz_sign: FloatArray | None = None,
) -> FloatArray:
    """Standard deviation of mu from correlated input noise (first order, docs/mu-std.md).

    x_pa = -Mz/(a Fy) (sign-aware) or |Mz|/(a |Fy|), mu = (|Fy|/Fz)/(1 - lambda^3); with
    s = sign(Fy) and t = sign(d x_pa/d Mz) (-s sign-aware, sign(Mz) in the magnitude form):
        d mu/d Fy (fixed Mz) = s (mu - (d mu/dx) x) / |Fy|
        d mu/d Mz            = t (d mu/dx) / (a |Fy|)
        d mu/d Fz            = -mu / Fz
        d mu/d ln a          = -(d mu/dx) x
    and Var(mu) = g^T Sigma g + (a_rel d mu/d ln a)^2, Sigma the noise covariance
    (docs/mu-std.md section 4). ``mz_sign`` is t; None means the sign-aware form. ``noise``
    is one SensorNoise for all samples or a :class:`NoisePerSample` (the same arithmetic).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(fy < 0.0, -1.0, 1.0)
        t = -s if mz_sign is None else mz_sign
        abs_fy = np.abs(fy)
        g_fy = s * (mu - dmu_dx * x) / abs_fy * noise.fy
        g_mz = t * dmu_dx / (a * abs_fy) * noise.mz
        g_fz = -mu / fz * noise.fz
        d_a = dmu_dx * x * noise.a_rel
        var = g_fy * g_fy + g_mz * g_mz + g_fz * g_fz + d_a * d_a
        var += 2.0 * noise.rho_fy_mz * g_fy * g_mz
        var += 2.0 * noise.rho_fy_fz * g_fy * g_fz
        var += 2.0 * noise.rho_mz_fz * g_mz * g_fz
        return np.asarray(np.sqrt(np.maximum(var, 0.0)))
