"""Derived characteristics of a sweep (docs/model.md 2.9): stiffnesses, trail, peaks, centroid."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import integrate

from tiremu.sim.pressure import PressureShape

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Characteristics:
    """Per-case values of docs/model.md 2.9, each of shape (cases,)."""

    c_f_alpha: FloatArray  # N/rad, Fy / alpha at the smallest positive alpha
    c_m_alpha: FloatArray  # Nm/rad, -Mz / alpha there
    t0: FloatArray  # m, trail there
    peak_fy_fz: FloatArray
    alpha_peak_fy: FloatArray  # rad
    peak_mz: FloatArray  # Nm, max |Mz|
    alpha_peak_mz: FloatArray  # rad


def characteristics(
    alpha: FloatArray, fy: FloatArray, mz: FloatArray, fz: FloatArray
) -> Characteristics:
    """From a sweep (cases x alpha, alpha ascending) (docs/model.md 2.9: C at the smallest
    alpha > 0)."""
    i0 = int(np.argmax(alpha > 0.0))
    ratio = fy / fz[:, None]
    ipk = np.argmax(ratio, axis=1)
    imz = np.argmax(np.abs(mz), axis=1)
    rows = np.arange(fy.shape[0])
    return Characteristics(
        c_f_alpha=fy[:, i0] / alpha[i0],
        c_m_alpha=-mz[:, i0] / alpha[i0],
        t0=-mz[:, i0] / fy[:, i0],
        peak_fy_fz=ratio[rows, ipk],
        alpha_peak_fy=alpha[ipk],
        peak_mz=np.abs(mz[rows, imz]),
        alpha_peak_mz=alpha[imz],
    )


def load_moments(shape: PressureShape, epsilon: float, a: float = 1.0) -> tuple[float, float]:
    """(integral of q / Fz, centroid x_c [m]) of a row's line load by adaptive quadrature.

    For the skewed parabola x_c = epsilon a / 5 (docs/model.md 2.4); Fz r_l f_r = Fz x_c gives the
    rolling-resistance arm.
    """
    kinks = [a * (1.0 - 2.0 * shape.c1), a * (1.0 - 2.0 * (1.0 - shape.c2))]
    kw: dict[str, Any] = {"epsabs": 0.0, "epsrel": 1e-11, "limit": 200}
    if shape.name == "dehoogh":
        kw["points"] = kinks
    f0, _ = integrate.quad(lambda x: float(shape.line_load(x, 1.0, a, epsilon)), -a, a, **kw)
    f1, _ = integrate.quad(lambda x: x * float(shape.line_load(x, 1.0, a, epsilon)), -a, a, **kw)
    return f0, f1 / f0
