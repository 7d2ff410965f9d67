"""One passage of the tread elements through the contact patch (docs/model.md 2.3, 2.6, 2.7).

Vectorised over operating points and rows (arrays of shape (M, R)); the loop runs over the
n steps from the leading edge (k = 0, xi = 1) to the trailing edge (k = n, xi = -1).

Kinematics (docs/model.md 2.3), with the belt line y_b(x) = y_m + c_s x + c_c x^2 / 2:

    V_cx = V_c cos(alpha), V_sx = -V_cx kappa, V_sy = -V_c sin(alpha), V_r = V_cx - V_sx
    dt = dx / V_r,  ds_k = (V_sx, V_sy - V_r (c_s + c_c xbar_k)) dt,  xbar_k = mid-step point
    mu_k = mu0 / (1 + a_mu |V_b|),  |V_b| = |ds_k| / dt                       (docs/model.md 2.6)

Element update by radial return (docs/model.md 2.7): e* = e_{k-1} - ds_k; adhesion if c_p |e*| <=
mu_s q(x_k), otherwise e_k = e* (mu_k q / c_p) / |e*|. A sliding element re-sticks only when
c_p |e*| <= mu_k q (hysteresis, used only when mu_s > mu_k).

Row sums with trapezoidal weights w_0 = w_n = dx/2, else dx (docs/model.md 2.2, 2.7):

    Fx = sum w c_p e_x,  Fy = sum w c_p e_y,  Mz = sum w (x c_p e_y - y_b c_p e_x)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tiremu.sim.options import ModelOptions

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class Patch:
    """Per-point (M, 1) and per-row (M, R) inputs of a tread pass."""

    alpha: FloatArray  # (M, 1) rad, Pacejka sign convention (docs/model.md 0)
    kappa: FloatArray  # (M, 1)
    v_c: FloatArray  # (M, 1) m/s
    mu0: FloatArray  # (M, 1)
    epsilon: FloatArray  # (M, 1)
    a_j: FloatArray  # (M, R) m
    fz_j: FloatArray  # (M, R) N
    cp_j: FloatArray  # (M, R) N/m^2
    y_j: FloatArray  # (M, R) m, lateral row offset

    def take(self, idx: NDArray[np.intp]) -> Patch:
        """The operating points ``idx``."""
        return Patch(*(getattr(self, f)[idx] for f in self.__dataclass_fields__))


@dataclass(frozen=True)
class Belt:
    """Belt line in the contact, y_b = y_m + c_s x + c_c x^2 / 2, per point (M, 1) (docs/model.md
    2.8)."""

    y_m: FloatArray
    c_s: FloatArray
    c_c: FloatArray


@dataclass
class Record:
    """Per-node arrays of a recorded pass, shape (n + 1, M, R) (docs/model.md 2.7, 2.9)."""

    e_x: FloatArray
    e_y: FloatArray
    q: FloatArray  # N/m, line load
    mu: FloatArray  # mu_k(|V_b|) at the node
    margin: FloatArray  # |e*| - mu_s q / c_p: > 0 where the trial state breaks adhesion
    sliding: BoolArray
    v_g: FloatArray  # m/s, tip sliding speed (|e*| - |e|) / dt


def node_coordinates(n: int) -> tuple[FloatArray, FloatArray]:
    """xi_k = 1 - 2k/n (leading to trailing edge) and trapezoidal weights / dx (docs/model.md
    2.2)."""
    xi = 1.0 - 2.0 * np.arange(n + 1) / n
    w = np.ones(n + 1)
    w[0] = w[-1] = 0.5
    return xi, w


def tread_pass(
    p: Patch, belt: Belt, opt: ModelOptions, record: Record | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Follow the elements once through the patch; return (Fx, Fy, Mz) per point, shape (M,)."""
    n = opt.n
    xi, wt = node_coordinates(n)
    base, skew = opt.shape.base(xi), opt.shape.skew(xi)
    skewed = bool(np.any(skew != 0.0) and np.any(p.epsilon != 0.0))

    vcx = p.v_c * np.cos(p.alpha)
    vsx = -vcx * p.kappa
    vsy = -p.v_c * np.sin(p.alpha)
    vr = vcx - vsx
    dx = 2.0 * p.a_j / n
    dt = dx / vr
    # ds_y,k = V_sy dt - dx (c_s + c_c a_j xibar_k) = d0 - d1 xibar_k  (docs/model.md 2.3)
    d0 = vsy * dt - dx * belt.c_s
    d1 = dx * belt.c_c * p.a_j
    bending = bool(np.any(d1 != 0.0))
    dsx = np.broadcast_to(vsx * dt, dx.shape)
    lateral_only = not np.any(dsx != 0.0)
    qc0 = p.fz_j / (p.a_j * p.cp_j)  # q / (c_p phi)
    amu_dt = opt.a_mu / dt
    hyst = opt.mu_static_ratio > 1.0

    def mu_at(dsy: FloatArray) -> FloatArray:
        # docs/model.md 2.6: mu = mu0 / (1 + a_mu |V_b|), |V_b| = |ds| / dt
        speed = np.abs(dsy) if lateral_only else np.hypot(dsx, dsy)
        return np.asarray(p.mu0 / (1.0 + amu_dt * speed))

    shape = dx.shape
    ex = np.zeros(shape)
    ey = np.zeros(shape)
    work_x = np.empty(shape)  # trial state e*, kept apart from the stored e_{k-1}
    work_y = np.empty(shape)
    Ex = np.zeros((n + 1, *shape)) if not lateral_only else None
    Ey = np.zeros((n + 1, *shape))
    sliding = np.zeros(shape, dtype=bool)
    dsy = np.broadcast_to(d0, shape)
    mu_qc = mu_at(dsy) * qc0
    for k in range(1, n + 1):
        if bending:
            dsy = d0 - d1 * (xi[k] + 1.0 / n)
            mu_qc = mu_at(dsy) * qc0
        phi = base[k] + skew[k] * p.epsilon if skewed else base[k]
        r_k = mu_qc * phi  # |e| at the kinetic friction limit
        ey = np.subtract(ey, dsy, out=work_y)  # e* = e_{k-1} - ds_k (docs/model.md 2.7)
        if lateral_only and not hyst and record is None:
            ey = np.clip(ey, -r_k, r_k, out=Ey[k])  # radial return in one dimension
            continue
        if not lateral_only:
            ex = np.subtract(ex, dsx, out=work_x)
        mag = np.abs(ey) if lateral_only else np.hypot(ex, ey)
        r_s = opt.mu_static_ratio * r_k if hyst else r_k
        limit = np.where(sliding, r_k, r_s) if hyst else r_k
        sliding = mag > limit
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(sliding, r_k / mag, 1.0)
        if record is not None:
            record.margin[k] = mag - r_s
            record.sliding[k] = sliding
            record.mu[k] = mu_qc / qc0
            record.q[k] = qc0 * p.cp_j * phi
            record.v_g[k] = mag * (1.0 - scale) / dt
        ey = np.multiply(ey, scale, out=Ey[k])
        if Ex is not None:
            ex = np.multiply(ex, scale, out=Ex[k])
    if record is not None:
        record.e_y[...] = Ey
        record.q[0] = qc0 * p.cp_j * (base[0] + skew[0] * p.epsilon)
        record.mu[0] = record.mu[1]  # mu lives on the steps; the leading node takes the first
        if Ex is not None:
            record.e_x[...] = Ex
    return _row_sums(Ey, Ex, wt, xi, p, belt, dx)


def _row_sums(
    Ey: FloatArray,
    Ex: FloatArray | None,
    wt: FloatArray,
    xi: FloatArray,
    p: Patch,
    belt: Belt,
    dx: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    # trapezoidal sums over the nodes, then over the rows (docs/model.md 2.7)
    scale = p.cp_j * dx
    fy = np.sum(scale * np.tensordot(wt, Ey, axes=1), axis=1)
    mz = np.sum(scale * p.a_j * np.tensordot(wt * xi, Ey, axes=1), axis=1)
    if Ex is None:
        return np.zeros_like(fy), fy, mz
    sx0 = np.tensordot(wt, Ex, axes=1)
    sx1 = np.tensordot(wt * xi, Ex, axes=1)
    sx2 = np.tensordot(wt * xi * xi, Ex, axes=1)
    fx = np.sum(scale * sx0, axis=1)
    # y_b,k = y_j + y_m + c_s a_j xi_k + c_c (a_j xi_k)^2 / 2
    yb_ex = (p.y_j + belt.y_m) * sx0 + belt.c_s * p.a_j * sx1 + 0.5 * belt.c_c * p.a_j**2 * sx2
    mz = mz - np.sum(scale * yb_ex, axis=1)
    return fx, fy, mz
