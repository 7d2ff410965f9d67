"""The pressure-corrected estimator for a skewed-parabola pressure distribution (docs/model.md 1.7).

Line load q_z(x) = (Fz/a) phi(xi), xi = x/a, with phi = (3/4)(1 - xi^2)(1 + eps xi),
|eps| < 1/3. With the normalised slip zeta = c_p a^2 |tan alpha| / (mu Fz) (docs/model.md 1.7):

    xi_s solves  eps xi^2 + (1 + eps) xi + 1 - 4 zeta/3 = 0      (rear end of adhesion)
    f(zeta) = Fy/(mu Fz)    = zeta (1 - xi_s)^2 / 2 + int_{-1}^{xi_s} phi dxi
    m(zeta) = -Mz/(mu Fz a) = -[zeta (1/6 - xi_s^2/2 + xi_s^3/3) + int_{-1}^{xi_s} xi phi dxi]
    g(zeta) = m/f = x_pa, falling from 1/3 at zeta = 0 to -eps/5 at full sliding
              (zeta_sl = 1.5 (1 + eps))

Estimator: invert g(zeta) = x_pa, then mu = (|Fy|/Fz) / f(zeta). At eps = 0 this is eqs 1-4.
(m and f here are taken in the TreadSim sign convention of docs/model.md 0; with ISO signs
Fy = -sgn(alpha) mu Fz f and Mz = sgn(alpha) mu Fz a m, so x_pa = -Mz/(a Fy) = m/f.)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiremu.estimator.brush import BrushForces
from tiremu.estimator.closed_form import adhesion_from_trail
from tiremu.estimator.conditioning import kappa_x, mu_std_from_derivative
from tiremu.estimator.estimate import Estimate, EstimatorConfig, _as_flat
from tiremu.estimator.status import Status

FloatArray = NDArray[np.float64]

_TABLE_POINTS = 4001  # docs/model.md 1.7: enough for the table inversion before Newton polishing
_NEWTON_STEPS = 3
_SLIDING_TOLERANCE = 1e-12  # in x_pa: far below any measurable trail


def _check_epsilon(epsilon: float) -> None:
    if not (np.isfinite(epsilon) and abs(epsilon) < 1.0 / 3.0):
        raise ValueError(f"epsilon must satisfy |epsilon| < 1/3, got {epsilon!r}")


def _rear_adhesion_end(zeta: FloatArray, eps: float) -> FloatArray:
    """xi_s(zeta): the stable root of eps xi^2 + (1 + eps) xi + c = 0, c = 1 - 4 zeta/3."""
    c = 1.0 - 4.0 * zeta / 3.0
    disc = (1.0 + eps) ** 2 - 4.0 * eps * c
    return np.asarray(-2.0 * c / ((1.0 + eps) + np.sqrt(disc)))


def _load_integrals(s: FloatArray, eps: float) -> tuple[FloatArray, FloatArray]:
    """int_{-1}^{s} phi dxi and int_{-1}^{s} xi phi dxi for the skewed parabola."""

    def prim0(v: FloatArray | float) -> FloatArray:
        return np.asarray(0.75 * (v + eps * v**2 / 2 - v**3 / 3 - eps * v**4 / 4))

    def prim1(v: FloatArray | float) -> FloatArray:
        return np.asarray(0.75 * (v**2 / 2 + eps * v**3 / 3 - v**4 / 4 - eps * v**5 / 5))

    return prim0(s) - prim0(-1.0), prim1(s) - prim1(-1.0)


def force_and_trail(zeta: ArrayLike, epsilon: float) -> tuple[FloatArray, FloatArray]:
    """f(zeta) = Fy/(mu Fz) and g(zeta) = x_pa of the skewed-parabola brush (docs/model.md 1.7)."""
    _check_epsilon(epsilon)
    zeta_sl = 1.5 * (1.0 + epsilon)
    z = np.clip(np.asarray(zeta, dtype=np.float64), 0.0, zeta_sl)
    s = np.minimum(_rear_adhesion_end(z, epsilon), 1.0)
    i0, i1 = _load_integrals(s, epsilon)
    f = z * (1.0 - s) ** 2 / 2.0 + i0
    m = -(z * (1.0 / 6.0 - s**2 / 2.0 + s**3 / 3.0) + i1)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.where(z > 0.0, m / f, 1.0 / 3.0)
    return np.asarray(f), np.asarray(g)


def skewed_brush_forces(
    alpha: ArrayLike, mu: ArrayLike, fz: ArrayLike, a: ArrayLike, c_p: ArrayLike, epsilon: float
) -> BrushForces:
    """Forward model of the skewed-parabola brush in ISO axes (docs/model.md 1.7); lam = (1 -
    xi_s)/2."""
    alpha = np.asarray(alpha, dtype=np.float64)
    mu_fz = np.asarray(mu, dtype=np.float64) * np.asarray(fz, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    zeta = np.asarray(c_p, dtype=np.float64) * a * a * np.abs(np.tan(alpha)) / mu_fz
    f, g = force_and_trail(zeta, epsilon)
    s = np.minimum(_rear_adhesion_end(np.minimum(zeta, 1.5 * (1 + epsilon)), epsilon), 1.0)
    sign = np.sign(alpha)
    fy = -sign * mu_fz * f
    mz = sign * mu_fz * a * g * f
    return BrushForces(np.asarray(fy), np.asarray(mz), np.asarray((1.0 - s) / 2.0))


def _invert_trail(x: FloatArray, epsilon: float) -> FloatArray:
    """zeta with g(zeta) = x for -eps/5 < x < 1/3: table, then Newton (g is monotone)."""
    zeta_sl = 1.5 * (1.0 + epsilon)
    grid = np.linspace(0.0, zeta_sl, _TABLE_POINTS)
    _, g_grid = force_and_trail(grid, epsilon)
    # g falls with zeta: interpolate on the reversed (rising) table
    zeta = np.interp(x, g_grid[::-1], grid[::-1])
    h = 1e-7 * zeta_sl
    for _ in range(_NEWTON_STEPS):
        _, g0 = force_and_trail(zeta, epsilon)
        _, g1 = force_and_trail(zeta + h, epsilon)
        _, gm = force_and_trail(zeta - h, epsilon)
        slope = (g1 - gm) / (2.0 * h)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(slope < 0.0, (g0 - x) / slope, 0.0)
        zeta = np.clip(zeta - step, 0.0, zeta_sl)
    return np.asarray(zeta)


def estimate_skewed(
    fy: ArrayLike,
    fz: ArrayLike,
    mz: ArrayLike,
    a: ArrayLike,
    epsilon: float,
    config: EstimatorConfig | None = None,
) -> Estimate:
    """The corrected estimator of docs/model.md 1.7 for the skewed parabola with skew ``epsilon``.

    Same statuses as :func:`estimator.estimate`: full sliding where x_pa <= -eps/5, no root
    where x_pa >= 1/3. The conditioning gate is kappa_x <= kappa_x of the parabola at x_max.
    """
    _check_epsilon(epsilon)
    cfg = config or EstimatorConfig()
    shape, (fy_f, fz_f, mz_f, a_f) = _as_flat(fy, fz, mz, a)
    n = int(np.prod(shape))
    fy_f, fz_f, mz_f, a_f = (np.broadcast_to(v, (n,)) for v in (fy_f, fz_f, mz_f, a_f))
    with np.errstate(all="ignore"):
        abs_fy = np.abs(fy_f)
        magnitude = cfg.trail_form == "magnitude"
        x = np.abs(mz_f) / (a_f * abs_fy) if magnitude else -mz_f / (a_f * fy_f)
        x_lo = -epsilon / 5.0
        xc = np.clip(np.nan_to_num(x, nan=1.0 / 3.0), x_lo, 1.0 / 3.0)
        zeta = _invert_trail(xc, epsilon)
        f, _ = force_and_trail(zeta, epsilon)
        ratio = abs_fy / fz_f
        mu = ratio / f
        # d mu/dx = -mu f'(zeta) / (f g'(zeta)) [D]: mu = (|Fy|/Fz)/f(zeta(x)) differentiated
        # through g(zeta) = x; central differences on the closed forms of docs/model.md 1.7
        h = 1e-6 * 1.5 * (1.0 + epsilon)
        zp, zm = np.minimum(zeta + h, 1.5 * (1 + epsilon)), np.maximum(zeta - h, 0.0)
        (fp, gp), (fm, gm) = force_and_trail(zp, epsilon), force_and_trail(zm, epsilon)
        dmu_dx = np.where(np.abs(gp - gm) > 0, -mu * (fp - fm) / (f * (gp - gm)), mu)
        kap = x * dmu_dx / mu
        mu_std = mu_std_from_derivative(mu, dmu_dx, x, abs_fy, fz_f, a_f, cfg.noise)
        # [O] the conditioning gate at the same kappa_x as the parabola's x_max (docs/model.md 1.5)
        kappa_max = float(kappa_x(adhesion_from_trail(cfg.x_max)))
        invalid = ~(
            np.isfinite(fy_f) & np.isfinite(mz_f) & np.isfinite(fz_f) & np.isfinite(a_f)
        ) | ~((fz_f > 0) & (a_f > 0))
        # non-physical magnitudes: mu or mu_std overflow (as in estimator.estimate)
        invalid |= (x < 1.0 / 3.0) & (abs_fy > 0) & (~np.isfinite(mu) | np.isnan(mu_std))
        no_root = (x >= 1.0 / 3.0) | (abs_fy == 0.0) | invalid
        # full sliding gives x = -eps/5 up to round-off in Mz
        sliding = (x <= x_lo + _SLIDING_TOLERANCE) & ~no_root
        low = ((kap > kappa_max) | (mu_std > cfg.std_max)) & ~sliding
    status = np.full(n, Status.VALID, dtype=np.uint8)
    status[low | no_root] = Status.LOW_EXCITATION
    status[sliding] = Status.FULL_SLIDING
    status[invalid] = Status.INVALID_INPUT
    mu = np.where(sliding, ratio, mu)
    lam = np.where(invalid, np.nan, (1.0 - np.minimum(_rear_adhesion_end(zeta, epsilon), 1.0)) / 2)
    for arr in (mu, mu_std, kap):
        arr[no_root] = np.nan
    x = np.where(invalid, np.nan, x)
    return Estimate(
        mu.reshape(shape),
        lam.reshape(shape),
        x.reshape(shape),
        status.reshape(shape),
        mu_std.reshape(shape),
        kap.reshape(shape),
    )
