"""The estimator under drive and brake force, with and without the combined-slip correction.

TreadSim is solved at a target Fx/Fz per point (secant on kappa), the estimator (paper
eqs 1-3) runs on (Fy, Fz, Mz) and on (Fy, Fz, Mz_pure) with Mz_pure = Mz + Fx Fy / KCL
(estimator.combined_slip, docs/combined-slip.md), with the contact half-length the
simulator used. The error is mu_act - mu_est with mu_act = mu(|V_b|), the friction at the
actual sliding speed (SteadyState.mu_b, as in check I9). A tick counts as VALID when the
estimator says so, |alpha| >= alpha_min and |Fx| <= fx_rel mu_est Fz (the relative gate).
Slip angles are fractions of the brush sliding angle arctan(1/theta) (estimator.brush), so every
friction level is sampled across its whole excitation range. Signs: TreadSim's frame is the
ISO wheel frame with alpha reversed (docs/combined-slip.md), so Fx, Fy, Mz go to the
estimator unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from tiremu.estimator.brush import sliding_limit_angle
from tiremu.estimator.combined_slip import pure_slip_moment
from tiremu.estimator.estimate import EstimatorConfig, estimate
from tiremu.estimator.status import Status
from tiremu.sim.model import SteadyState, solve
from tiremu.sim.options import ModelOptions, TireParams
from tiremu.sim.presets import Preset

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
DEG = np.pi / 180.0


def solve_at_fx_ratio(
    alpha: FloatArray,
    tire: TireParams,
    options: ModelOptions,
    fx_ratio: FloatArray,
    *,
    tol: float = 1e-5,
    max_iter: int = 20,
) -> tuple[SteadyState, FloatArray]:
    """TreadSim at the kappa that gives Fx/Fz = ``fx_ratio`` per point; (state, kappa).

    ``alpha``, ``fx_ratio`` and the tyre fields broadcast together. Secant on kappa from
    kappa = 0 and the rigid-brush slip stiffness 2 c_p a^2; stops when every
    |Fx/Fz - target| <= tol. Raises RuntimeError if that takes more than ``max_iter`` solves.
    """
    shape = np.broadcast_shapes(np.shape(alpha), np.shape(fx_ratio), np.shape(tire.fz))
    target = np.broadcast_to(np.asarray(fx_ratio, dtype=np.float64), shape)
    fz = np.broadcast_to(np.asarray(tire.fz, dtype=np.float64), shape)
    c_kappa = 2.0 * np.asarray(tire.c_p) * np.asarray(tire.a) ** 2
    k_prev, g_prev = np.zeros(shape), -target
    kappa = np.broadcast_to(target * fz / c_kappa, shape).copy()
    for _ in range(max_iter):
        state = solve(alpha, tire, options, kappa=kappa)
        g = state.fx / fz - target
        if np.all(np.abs(g) <= tol):
            return state, kappa
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(g != g_prev, g * (kappa - k_prev) / (g - g_prev), 0.0)
        k_prev, g_prev = kappa, g
        kappa = np.clip(kappa - step, -0.5, 0.5)
    raise RuntimeError(f"Fx/Fz target not reached within {max_iter} solves")


# |Fx|/Fz from 0 to 0.15, in 0.01 steps up to 0.05 (where the default fx_max lies), both signs
_LEVELS = (0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.075, 0.1, 0.125, 0.15)
FX_LEVELS: tuple[float, ...] = tuple(-v for v in _LEVELS[:0:-1]) + _LEVELS


@dataclass(frozen=True)
class CombinedGrid:
    """Friction levels, loads, Fx/Fz levels and slip angles (fractions of the sliding angle)."""

    mu0: tuple[float, ...] = (0.2, 0.3, 0.5, 0.8, 1.0, 1.2)
    fz: tuple[float, ...] = (2500.0, 4000.0, 6000.0)
    fx_ratio: tuple[float, ...] = FX_LEVELS
    slide_fraction: tuple[float, ...] = tuple(round(0.15 + 0.01 * i, 2) for i in range(91))
    pressure: float = 2.4  # bar
    alpha_min_deg: float = 0.5  # sensor-noise floor of the excitation gate
    fx_rel: float = 0.3  # relative gate |Fx| <= fx_rel mu_est Fz


@dataclass(frozen=True)
class CombinedTable:
    """Errors on the grid; arrays of shape (mu0, fz, fx_ratio, slide_fraction).

    ``ok_*``: estimator VALID and |alpha| >= alpha_min; ``valid_*`` adds the relative gate
    |Fx| <= fx_rel mu_est Fz with the grid's fx_rel (:meth:`regated` changes it).
    """

    grid: CombinedGrid
    mu0: FloatArray
    fz: FloatArray
    fx_ratio: FloatArray  # target Fx/Fz (reached to 1e-5)
    alpha: FloatArray  # rad, TreadSim sign (> 0)
    mu_act: FloatArray  # mu(|V_b|)
    mu_raw: FloatArray  # estimate from Mz as measured
    mu_cor: FloatArray  # estimate from Mz_pure
    ok_raw: BoolArray
    ok_cor: BoolArray

    @property
    def err_raw(self) -> FloatArray:
        """mu_act - mu_est, Mz as measured."""
        return np.asarray(self.mu_act - self.mu_raw)

    @property
    def err_cor(self) -> FloatArray:
        """mu_act - mu_est, Mz_pure."""
        return np.asarray(self.mu_act - self.mu_cor)

    def _gate(self, mu_est: FloatArray) -> BoolArray:
        with np.errstate(invalid="ignore"):
            return np.asarray(np.abs(self.fx_ratio) <= self.grid.fx_rel * mu_est)

    @property
    def valid_raw(self) -> BoolArray:
        return np.asarray(self.ok_raw & self._gate(self.mu_raw))

    @property
    def valid_cor(self) -> BoolArray:
        return np.asarray(self.ok_cor & self._gate(self.mu_cor))

    def regated(self, fx_rel: float) -> CombinedTable:
        """The same solutions judged with another relative gate."""
        return replace(self, grid=replace(self.grid, fx_rel=fx_rel))


def combined_table(
    preset: Preset, grid: CombinedGrid | None = None, options: ModelOptions | None = None
) -> CombinedTable:
    """Solve the whole grid at once on ``preset`` (``options`` override its model options)."""
    g = grid or CombinedGrid()
    opt = options or preset.options
    mu0 = np.asarray(g.mu0)[:, None, None, None]
    fz = np.asarray(g.fz)[None, :, None, None]
    fxr = np.asarray(g.fx_ratio)[None, None, :, None]
    frac = np.asarray(g.slide_fraction)[None, None, None, :]
    base = preset.tire(g.pressure)
    tire = base.with_(mu0=mu0, fz=fz)
    shape = np.broadcast_shapes(mu0.shape, fz.shape, fxr.shape, frac.shape)
    alpha = np.broadcast_to(frac * sliding_limit_angle(mu0, fz, base.a, base.c_p), shape)
    state, _ = solve_at_fx_ratio(alpha, tire, opt, fxr)
    cfg = EstimatorConfig(trail_form="sign-aware")
    mz_pure = pure_slip_moment(state.mz, state.fx, state.fy, base.kcl)
    raw = estimate(state.fy, fz, state.mz, base.a, cfg)
    cor = estimate(state.fy, fz, mz_pure, base.a, cfg)
    floor = np.abs(alpha) >= g.alpha_min_deg * DEG
    return CombinedTable(
        grid=g,
        mu0=np.broadcast_to(mu0, shape),
        fz=np.broadcast_to(fz, shape),
        fx_ratio=np.broadcast_to(fxr, shape),
        alpha=alpha,
        mu_act=state.mu_b,
        mu_raw=raw.mu,
        mu_cor=cor.mu,
        ok_raw=(raw.status == Status.VALID) & floor,
        ok_cor=(cor.status == Status.VALID) & floor,
    )


def error_bound(mu: FloatArray, floor: float = 0.02, rel: float = 0.05) -> FloatArray:
    """The accuracy bound max(floor, rel mu) (E2: faithful 0.02 / 0.05, paper 0.03 / 0.10)."""
    return np.asarray(np.maximum(floor, rel * np.asarray(mu)))


def worst_by_level(t: CombinedTable, err: FloatArray, valid: BoolArray) -> FloatArray:
    """max |err| / bound over VALID points, per |Fx|/Fz level (NaN where none is VALID)."""
    levels = np.unique(np.abs(t.grid.fx_ratio))
    ratio = np.where(valid, np.abs(err) / error_bound(t.mu_act), np.nan)
    out = []
    for lv in levels:
        sel = np.isclose(np.abs(t.fx_ratio), lv)
        vals = ratio[sel]
        out.append(np.nanmax(vals) if np.any(np.isfinite(vals)) else np.nan)
    return np.asarray(out)


def fx_max(t: CombinedTable) -> float:
    """Largest |Fx|/Fz level up to which every VALID corrected point meets the bound."""
    levels = np.unique(np.abs(t.grid.fx_ratio))
    worst = worst_by_level(t, t.err_cor, t.valid_cor)
    best = 0.0
    for lv, w in zip(levels, worst, strict=True):
        if np.isfinite(w) and w > 1.0:
            break
        best = float(lv)
    return best


def fx_induced(t: CombinedTable, err: FloatArray) -> FloatArray:
    """err minus the error of the same point at Fx = 0: the part that Fx causes.

    For a carcass whose pure-slip error is not zero (Option B, sim.ring); needs 0 in the grid.
    """
    zero = int(np.flatnonzero(np.isclose(t.grid.fx_ratio, 0.0))[0])
    return np.asarray(err - err[:, :, zero : zero + 1, :])
