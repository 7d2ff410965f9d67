"""The paper's extensions of TreadSim for inflation pressure and tread wear (docs/model.md 2.5,
2.10).

    KCL(P) = 28500 P + 71850      [N/m]    (paper eq 5; P in bar)
    KCT(P) = -1038.5 P + 9618.8   [Nm/rad] (paper eq 6)
    1/c_p(h) = h/(G w) + 1/c_0    [N/m^2]  tread depth h (docs/model.md 2.5, our series model [O])
    epsilon(P) = eps_ref (P_ref/P)^k       front-heavy pressure skew (docs/model.md 2.11, config R
    [O])

Table 1 (contact patch 2a x 2b by pressure and wear) is data of the preset; it is
interpolated linearly in pressure, and in the wear fraction w (0 new, 1 worn) [O].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tiremu.sim.errors import ParameterError


@dataclass(frozen=True)
class CarcassLaw:
    """Carcass stiffness linear in pressure (paper eqs 5 and 6) plus belt bending."""

    kcl_slope: float  # N/m per bar
    kcl_offset: float  # N/m
    kct_slope: float  # Nm/rad per bar
    kct_offset: float  # Nm/rad
    c_bend: float  # Nm (inf: no belt bending)

    def kcl(self, pressure: float) -> float:
        """Carcass lateral stiffness KCL(P) [N/m] (paper eq 5)."""
        return self.kcl_slope * pressure + self.kcl_offset

    def kct(self, pressure: float) -> float:
        """Carcass torsional stiffness KCT(P) [Nm/rad] (paper eq 6)."""
        return self.kct_slope * pressure + self.kct_offset


@dataclass(frozen=True)
class TreadLaw:
    """Tread stiffness from tread depth and the wear-dependent friction (docs/model.md 2.5,
    2.10)."""

    shear_gw: float  # G w [N/m], rubber shear term
    base_c0: float  # c_0 [N/m^2], depth-independent base/belt/sipe stiffness
    depth_new: float  # m
    depth_worn: float  # m
    worn_friction_factor: float  # mu0_worn / mu0_new

    def depth(self, wear: float) -> float:
        """Tread depth [m] at wear fraction w (0 new, 1 worn) [O]."""
        return self.depth_new + wear * (self.depth_worn - self.depth_new)

    def stiffness(self, wear: float) -> float:
        """c_p [N/m^2] by the series model 1/c_p = h/(G w) + 1/c_0 (docs/model.md 2.5)."""
        return 1.0 / (self.depth(wear) / self.shear_gw + 1.0 / self.base_c0)

    def friction_factor(self, wear: float) -> float:
        """mu0(w)/mu0(new): only the friction level drops with wear (docs/model.md 2.10)."""
        return 1.0 + wear * (self.worn_friction_factor - 1.0)


@dataclass(frozen=True)
class ContactTable:
    """Table 1 of the paper: full contact length 2a and width 2b [m] by pressure [bar]."""

    pressure: tuple[float, ...]
    length_new: tuple[float, ...]
    width_new: tuple[float, ...]
    length_worn: tuple[float, ...]
    width_worn: tuple[float, ...]

    def __post_init__(self) -> None:
        n = len(self.pressure)
        cols = (self.length_new, self.width_new, self.length_worn, self.width_worn)
        if n < 2 or any(len(c) != n for c in cols) or np.any(np.diff(self.pressure) <= 0):
            raise ParameterError("contact table needs >= 2 increasing pressures and equal columns")

    def half_sizes(
        self, pressure: float, wear: float, extrapolate: bool = False
    ) -> tuple[float, float]:
        """(a, b) [m] at pressure [bar] and wear fraction, linear in both [O]."""
        lo, hi = self.pressure[0], self.pressure[-1]
        if not extrapolate and not lo <= pressure <= hi:
            raise ParameterError(
                f"pressure {pressure:g} bar outside the contact table [{lo:g}, {hi:g}] bar "
                "(use extrapolation to allow it)"
            )
        p = np.asarray(self.pressure)

        def at(col: tuple[float, ...]) -> float:
            # linear through the two nearest rows, also beyond the ends
            i = int(np.clip(np.searchsorted(p, pressure) - 1, 0, len(p) - 2))
            c = np.asarray(col)
            return float(c[i] + (pressure - p[i]) * (c[i + 1] - c[i]) / (p[i + 1] - p[i]))

        length = at(self.length_new) + wear * (at(self.length_worn) - at(self.length_new))
        width = at(self.width_new) + wear * (at(self.width_worn) - at(self.width_new))
        if not (length > 0.0 and width > 0.0):
            raise ParameterError(f"contact patch vanishes at {pressure:g} bar")
        return 0.5 * length, 0.5 * width


@dataclass(frozen=True)
class SkewLaw:
    """Pressure skew epsilon(P) = eps_ref (P_ref/P)^k (docs/model.md 2.11, config R [O])."""

    epsilon_ref: float
    p_ref: float
    exponent: float

    def epsilon(self, pressure: float) -> float:
        """Front-heavy skew of the parabola at pressure [bar] (docs/model.md 2.4)."""
        return float(self.epsilon_ref * (self.p_ref / pressure) ** self.exponent)
