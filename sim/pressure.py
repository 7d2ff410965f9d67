"""Vertical line-load shapes of one tread row (docs/model.md 2.4).

The line load is q(x) = (Fz_j / a_j) phi(xi), xi = x / a_j in [-1, 1] (xi = 1 leading edge),
with the integral of phi over [-1, 1] equal to 1. Every shape is written as
phi = base(xi) + epsilon * skew(xi) so that the skew may vary per operating point:

    parabolic        base = 3/4 (1 - xi^2),  skew = 0                         (docs/model.md 2.4
    [S]) skewed parabola  base = 3/4 (1 - xi^2),  skew = 3/4 (1 - xi^2) xi          (docs/model.md
    2.4 [O])
                     centroid x_c = epsilon a / 5
    de Hoogh         trapezoid with linear rise c1 L and parabolic drop c2 L   (docs/model.md 2.4
    [S])
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiremu.sim.errors import ParameterError

FloatArray = NDArray[np.float64]
ShapeName = Literal["parabolic", "skewed", "dehoogh"]
SHAPES: tuple[str, ...] = ("parabolic", "skewed", "dehoogh")


@dataclass(frozen=True)
class PressureShape:
    """A normalised line-load shape phi(xi) = base(xi) + epsilon skew(xi) (docs/model.md 2.4)."""

    name: ShapeName = "parabolic"
    c1: float = 0.0360  # de Hoogh leading rise, fraction of L = 2a (docs/model.md 2.4)
    c2: float = 0.2546  # de Hoogh trailing parabolic drop, fraction of L

    def __post_init__(self) -> None:
        if self.name not in SHAPES:
            raise ParameterError(
                f"pressure shape must be one of {', '.join(SHAPES)}, got {self.name!r}"
            )
        if not (self.c1 > 0.0 and self.c2 > 0.0 and self.c1 + self.c2 < 1.0):
            raise ParameterError("de Hoogh shape needs c1, c2 > 0 and c1 + c2 < 1")

    def base(self, xi: ArrayLike) -> FloatArray:
        """The symmetric (or de Hoogh) part of phi at xi = x/a."""
        xi = np.asarray(xi, dtype=np.float64)
        inside = np.abs(xi) <= 1.0
        if self.name != "dehoogh":
            return np.where(inside, 0.75 * (1.0 - xi * xi), 0.0)
        # docs/model.md 2.4: u = x1 / L = (a - x)/(2a), q = q_max * shape(u),
        # q_max = Fz / (L (1 - c1/2 - c2/3))  =>  phi = shape / (2 (1 - c1/2 - c2/3))
        c1, c2 = self.c1, self.c2
        u = 0.5 * (1.0 - xi)
        shape = np.where(
            u <= c1, u / c1, np.where(u <= 1.0 - c2, 1.0, 1.0 - ((u - (1.0 - c2)) / c2) ** 2)
        )
        return np.where(inside, shape / (2.0 * (1.0 - c1 / 2.0 - c2 / 3.0)), 0.0)

    def skew(self, xi: ArrayLike) -> FloatArray:
        """The part of phi multiplied by epsilon (zero unless the shape is skewed)."""
        xi = np.asarray(xi, dtype=np.float64)
        if self.name != "skewed":
            return np.zeros_like(xi)
        return np.where(np.abs(xi) <= 1.0, 0.75 * (1.0 - xi * xi) * xi, 0.0)

    def phi(self, xi: ArrayLike, epsilon: ArrayLike = 0.0) -> FloatArray:
        """phi(xi) = base + epsilon * skew, integral 1 over [-1, 1] (docs/model.md 2.4)."""
        return self.base(xi) + np.asarray(epsilon, dtype=np.float64) * self.skew(xi)

    def line_load(self, x: ArrayLike, fz: float, a: float, epsilon: float = 0.0) -> FloatArray:
        """q(x) [N/m] of a row with load fz [N] and half-length a [m] (docs/model.md 2.4)."""
        return (fz / a) * self.phi(np.asarray(x, dtype=np.float64) / a, epsilon)
