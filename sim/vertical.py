"""The simulator's own contact-length law: half-length from the vertical deflection.

de Hoogh's relation (docs/model.md 2.4 sources, ftreadsim.m / edyn tire.cpp), with rho the vertical
deflection of the tyre and r0 its unloaded radius:

    a = 0.4 r0 (rho/r0 + 2.25 sqrt(rho/r0))

The deflection is rho = Fz / c_z with a linear vertical stiffness c_z [O] calibrated so
that a(Fz_ref) equals the Table 1 value a_ref at that pressure and wear. This law is the
simulator's truth; the estimator keeps using Table 1 (its own knowledge).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiremu.sim.errors import ParameterError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class VerticalLaw:
    """a(Fz) through the vertical deflection (docs/model.md 2.4 sources)."""

    r0: float  # m, unloaded radius
    fz_ref: float  # N, load at which a equals Table 1

    def __post_init__(self) -> None:
        if not (self.r0 > 0.0 and self.fz_ref > 0.0):
            raise ParameterError("vertical law needs r0 > 0 and fz_ref > 0")

    def half_length_from_deflection(self, rho: ArrayLike) -> FloatArray:
        """a = 0.4 r0 (rho/r0 + 2.25 sqrt(rho/r0)) [m] for deflection rho [m] (de Hoogh)."""
        s = np.maximum(np.asarray(rho, dtype=np.float64), 0.0) / self.r0
        return np.asarray(0.4 * self.r0 * (s + 2.25 * np.sqrt(s)))

    def deflection_for(self, a: float) -> float:
        """The deflection [m] at which the law gives half-length a (a quadratic in sqrt(rho))."""
        c = a / (0.4 * self.r0)
        u = 0.5 * (-2.25 + np.sqrt(2.25**2 + 4.0 * c))
        return float(self.r0 * u * u)

    def vertical_stiffness(self, a_ref: float) -> float:
        """c_z [N/m] such that a(fz_ref) = a_ref [O]."""
        return self.fz_ref / self.deflection_for(a_ref)

    def half_length(self, fz: ArrayLike, a_ref: float) -> FloatArray:
        """Contact half-length [m] at load fz [N], calibrated to a_ref at fz_ref."""
        rho = np.asarray(fz, dtype=np.float64) / self.vertical_stiffness(a_ref)
        return self.half_length_from_deflection(rho)
