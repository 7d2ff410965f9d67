"""Carcass Option B: the belt as a closed ring beam, scaled to KCL (docs/combined-slip.md).

The belt is a closed ring of Euler-Bernoulli beam elements, 2 DOF per node (lateral w,
rotation theta), on a lumped lateral foundation C_lat L/2 (on w) and yaw foundation
C_yaw L/2 (on theta) per element end (de Hoogh's ftreadsim.m). The n + 1 contact nodes of the
row are ring nodes, spaced 2a/n; the rest of the circumference 2 pi R - 2a is shared by
``free_elements`` equal elements. Element stiffness, length L:

    EI/L^3 [[12, 6L, -12, 6L], [6L, 4L^2, -6L, 2L^2], [-12, -6L, 12, -6L], [6L, 2L^2, -6L, 4L^2]]

Node loads are the road's lateral forces on the tyre, F_k = p_y,k w_k (trapezoidal weights),
and the belt line at the contact nodes is y_b(x_k) = w_k. EI, C_lat and C_yaw are scaled
together so that the patch-load stiffness (a uniform lateral line load over the patch,
divided by the mean deflection over the patch) equals KCL (paper eq 5); their ratios
set the shape of the deflection. The tread pass takes the belt line as a quadratic, so the
ring's w over the patch is projected on y_m + c_s x + c_c x^2 / 2 (trapezoidal least
squares); :func:`quadratic_residual` measures what that drops.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from tiremu.sim.errors import ParameterError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RingCarcass:
    """Shape of the ring beam; its scale comes from KCL (docs/combined-slip.md, Option B)."""

    radius: float = 0.316  # m, ring radius (faithful preset r0 [D])
    bending: float = 1278.0  # Nm^2, EI (de Hoogh's identified set, gettyrepar.m)
    foundation: float = 82666.0  # N/m^2, C_lat (gettyrepar.m)
    yaw_foundation: float = 2452.0  # Nm/rad/m, C_yaw (gettyrepar.m)
    free_elements: int = 80  # elements on the free circumference

    def __post_init__(self) -> None:
        values = (self.radius, self.bending, self.foundation, self.yaw_foundation)
        if not all(np.isfinite(v) and v > 0.0 for v in values):
            raise ParameterError("ring carcass: radius, EI, C_lat and C_yaw must be finite, > 0")
        if not (isinstance(self.free_elements, int) and self.free_elements >= 4):
            raise ParameterError("ring carcass: free_elements must be an integer >= 4")


def _element(ei: float, length: float, c_lat: float, c_yaw: float) -> FloatArray:
    """Beam element stiffness plus its lumped foundation, DOF (w_i, th_i, w_j, th_j)."""
    L = length
    k = (ei / L**3) * np.array(
        [
            [12.0, 6.0 * L, -12.0, 6.0 * L],
            [6.0 * L, 4.0 * L * L, -6.0 * L, 2.0 * L * L],
            [-12.0, -6.0 * L, 12.0, -6.0 * L],
            [6.0 * L, 2.0 * L * L, -6.0 * L, 4.0 * L * L],
        ]
    )
    k += np.diag([c_lat * L / 2.0, c_yaw * L / 2.0, c_lat * L / 2.0, c_yaw * L / 2.0])
    return np.asarray(k)


def ring_stiffness(ring: RingCarcass, a: float, n: int, scale: float = 1.0) -> FloatArray:
    """Global stiffness (2N, 2N) of the closed ring, N = n + free_elements nodes.

    Nodes 0..n are the contact nodes x_k = a - k 2a/n; EI, C_lat, C_yaw are multiplied by
    ``scale``. DOF 2i is w_i [m], 2i + 1 is theta_i [rad].
    """
    free = 2.0 * np.pi * ring.radius - 2.0 * a
    if not (a > 0.0 and free > 0.0):
        raise ParameterError(f"ring carcass: contact half-length {a!r} m does not fit the ring")
    nodes = n + ring.free_elements
    lengths = [2.0 * a / n] * n + [free / ring.free_elements] * ring.free_elements
    k = np.zeros((2 * nodes, 2 * nodes))
    for i, length in enumerate(lengths):
        ke = _element(
            scale * ring.bending, length, scale * ring.foundation, scale * ring.yaw_foundation
        )
        j = (i + 1) % nodes
        dof = [2 * i, 2 * i + 1, 2 * j, 2 * j + 1]
        k[np.ix_(dof, dof)] += ke
    return k


@lru_cache(maxsize=32)
def unit_patch_compliance(ring: RingCarcass, a: float, n: int) -> FloatArray:
    """(n + 1, n + 1) [m/N]: w at the contact nodes per unit node load, unscaled ring.

    Cached per (ring, a, n) and read-only.
    """
    k = ring_stiffness(ring, a, n)
    w = 2 * np.arange(n + 1)
    loads = np.zeros((k.shape[0], n + 1))
    loads[w, np.arange(n + 1)] = 1.0
    # cond(K) ~ 6e12 (contact elements 2a/n against the free ones): ~1e-7 relative accuracy
    out = np.ascontiguousarray(np.linalg.solve(k, loads)[w])
    out.flags.writeable = False
    return out


def trapezoid_weights(n: int, a: float) -> FloatArray:
    """Trapezoidal node weights [m] over the patch, summing to 2a (as sim.tread)."""
    w = np.full(n + 1, 2.0 * a / n)
    w[0] = w[-1] = a / n
    return w


def patch_load_stiffness(compliance: FloatArray, weights: FloatArray) -> float:
    """Uniform line load over the patch, total / mean deflection over the patch [N/m]."""
    w = compliance @ weights  # unit line load: node loads = weights
    total = float(weights.sum())
    mean = float(weights @ w) / total
    return total / mean


def patch_compliance(ring: RingCarcass, a: float, n: int, kcl: float) -> FloatArray:
    """w at the contact nodes per node load [m/N] for the ring scaled to patch stiffness KCL."""
    unit = unit_patch_compliance(ring, a, n)
    k_unit = patch_load_stiffness(unit, trapezoid_weights(n, a))
    return np.asarray(unit * (k_unit / kcl))


def quadratic_projector(n: int) -> FloatArray:
    """(3, n + 1): node values over xi_k = 1 - 2k/n -> (c0, c1, c2) of c0 + c1 xi + c2 xi^2 / 2.

    Weighted least squares with the trapezoidal weights; y_m = c0, c_s = c1 / a,
    c_c = c2 / a^2.
    """
    xi = 1.0 - 2.0 * np.arange(n + 1) / n
    basis = np.stack([np.ones_like(xi), xi, 0.5 * xi * xi], axis=1)
    wt = trapezoid_weights(n, 1.0)
    normal = basis.T @ (wt[:, None] * basis)
    return np.asarray(np.linalg.solve(normal, basis.T * wt))


def quadratic_residual(w: FloatArray, n: int) -> FloatArray:
    """Largest |w - quadratic fit| over the patch per row of ``w`` (..., n + 1) [m]."""
    xi = 1.0 - 2.0 * np.arange(n + 1) / n
    basis = np.stack([np.ones_like(xi), xi, 0.5 * xi * xi], axis=1)
    fit = (w @ quadratic_projector(n).T) @ basis.T
    return np.asarray(np.max(np.abs(w - fit), axis=-1))


class RingBelt:
    """The ring's patch compliance per operating point, grouped by (a, KCL)."""

    def __init__(self, ring: RingCarcass, a: FloatArray, kcl: FloatArray, n: int) -> None:
        self.n = n
        self.a = a
        self.projector = quadratic_projector(n)
        keys = np.stack([a, kcl], axis=1)
        uniq, self.group = np.unique(keys, axis=0, return_inverse=True)
        self.group = self.group.reshape(-1)
        self.compliance = [
            np.zeros((n + 1, n + 1)) if np.isinf(k) else patch_compliance(ring, float(aa), n, k)
            for aa, k in uniq
        ]
        self.belt_maps = [self.projector @ g for g in self.compliance]  # loads -> (c0, c1, c2)

    def node_loads(self, e_y: FloatArray, cp: FloatArray, idx: NDArray[np.intp]) -> FloatArray:
        """F_k = c_p e_y,k w_k [N] per point (M, n + 1) from a recorded pass (n + 1, M, 1)."""
        wt = trapezoid_weights(self.n, 1.0)[:, None] * self.a[idx][None, :]
        return np.asarray((cp[:, 0][None, :] * e_y[:, :, 0] * wt).T)

    def _apply(
        self, maps: list[FloatArray], loads: FloatArray, idx: NDArray[np.intp]
    ) -> FloatArray:
        g = self.group[idx]
        out = np.empty((loads.shape[0], maps[0].shape[0]))
        for j in np.unique(g):
            sel = g == j
            out[sel] = loads[sel] @ maps[j].T
        return out

    def deflection(self, loads: FloatArray, idx: NDArray[np.intp]) -> FloatArray:
        """w at the contact nodes (M, n + 1) [m] for node loads (M, n + 1) of points ``idx``."""
        return self._apply(self.compliance, loads, idx)

    def belt_line(
        self, loads: FloatArray, idx: NDArray[np.intp]
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(y_m, c_s, c_c) per point: the quadratic projection of the ring's w over the patch."""
        c = self._apply(self.belt_maps, loads, idx)
        a = self.a[idx]
        return c[:, 0], c[:, 1] / a, c[:, 2] / (a * a)
