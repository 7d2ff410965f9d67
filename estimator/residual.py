"""Residual offsets at zero slip angle: conicity and ply steer (beyond the paper).

A tyre gives a lateral force Fy_0 and an aligning moment Mz_0 at zero slip angle
(conicity, ply steer). The estimator's brush model has none, and docs/model.md 3.3 shows what an
80 N Fy offset does at small slip. Near zero slip the tyre is linear [D, docs/model.md 1.1 small-
slip expansion: Fy = -C_Fa alpha, trail a/3, so Mz = C_Fa (a/3) alpha in ISO axes]:

    Fy = Fy_0 - C_Fa alpha,      Mz = Mz_0 + C_Ma alpha                          (1)

so each sample of straight driving gives an observation of the offsets:

    y_Fy = Fy + C_Fa alpha,      y_Mz = Mz - C_Ma alpha                          (2)

:class:`ResidualOffsetEstimator` averages (2) over the accepted samples with a first-order
(exponential) filter of time constant tau counted in accepted-sample time:

    y_n = y_{n-1} + g (clip(x_n, +-bound) - y_{n-1}),   g = 1 - exp(-1 / (tau f_s))   (3)

Clipping each observation to the bound keeps the state a convex combination of values
inside the bound, so the offsets are bounded by construction, and one bad sample moves them
by at most g * 2 * bound.

A sample is accepted (straight driving at constant speed) when it is finite and

    |alpha| <= alpha_max,  |Fy| <= fy_ratio_max Fz,  |Fx| <= fx_ratio_max Fz,
    vx >= speed_min,  Fz >= fz_min,  and the caller's ``allowed`` mask is true.

The gates cannot see everything that also makes a lateral force in straight driving. The
caller must keep it off (``allowed = False``, or not call update) on a banked or crowned
road (gravity along the road plane, Fz sin(bank): 2 % crown is 80 N at 4 kN), with a
steady crosswind, while cornering, on split friction or in ruts, while towing, with an
active ABS/ESC/TCS intervention, and when reversing (ply steer reverses with rolling
direction; the speed gate excludes reversing). Reset it after a tyre change, a pressure
change or a change of wheel position. A slip-angle bias of delta feeds C_Fa delta into
Fy_0 (130 N per 0.1 deg at 75 kN/rad): the slip sensor must be aligned to the wheel first.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

FloatArray = NDArray[np.float64]

SAMPLE_KEYS: tuple[str, ...] = ("fx", "fy", "fz", "mz", "alpha", "vx")


@dataclass(frozen=True)
class ResidualConfig:
    """Gates, adaptation and bounds of the residual-offset estimator [O].

    The stiffnesses default to the docs/model.md 1.5 reference tyre: C_Fa = 75 kN/rad and, from the
    brush model's trail a/3, C_Ma = C_Fa a / 3 with a = 55.5 mm.
    """

    sample_rate_hz: float
    time_constant_s: float = 60.0
    alpha_max_deg: float = 0.3
    fy_ratio_max: float = 0.05
    fx_ratio_max: float = 0.05
    speed_min_mps: float = 8.0
    fz_min_n: float = 1000.0
    cornering_stiffness_n_per_rad: float = 75.0e3
    aligning_stiffness_nm_per_rad: float = 75.0e3 * 0.0555 / 3.0
    fy_bound_n: float = 200.0
    mz_bound_nm: float = 10.0

    def __post_init__(self) -> None:
        for name in (
            "sample_rate_hz",
            "time_constant_s",
            "alpha_max_deg",
            "fy_ratio_max",
            "fx_ratio_max",
            "fy_bound_n",
            "mz_bound_nm",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"residual config: {name} must be finite and > 0, got {value!r}")
        for name in (
            "speed_min_mps",
            "fz_min_n",
            "cornering_stiffness_n_per_rad",
            "aligning_stiffness_nm_per_rad",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"residual config: {name} must be finite and >= 0, got {value!r}")

    @property
    def gain(self) -> float:
        """g of eq (3), per accepted sample."""
        return float(-np.expm1(-1.0 / (self.time_constant_s * self.sample_rate_hz)))


@dataclass(frozen=True)
class ResidualOffsets:
    """The current offsets at zero slip, and how many samples have been accepted so far."""

    fy: float
    mz: float
    samples: int

    def subtract(self, fy: ArrayLike, mz: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(Fy - Fy_0, Mz - Mz_0): the estimator's inputs without the residual offsets."""
        return (
            np.asarray(np.asarray(fy, dtype=np.float64) - self.fy),
            np.asarray(np.asarray(mz, dtype=np.float64) - self.mz),
        )


def straight_driving(samples: Mapping[str, ArrayLike], cfg: ResidualConfig) -> NDArray[np.bool_]:
    """The acceptance mask of the module docstring (without the caller's mask)."""
    fx, fy, fz, mz, alpha, vx = np.broadcast_arrays(
        *(np.asarray(samples[k], dtype=np.float64) for k in SAMPLE_KEYS)
    )
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(fx) & np.isfinite(fy) & np.isfinite(fz) & np.isfinite(mz)
        ok &= np.isfinite(alpha) & np.isfinite(vx)
        ok &= np.abs(alpha) <= np.deg2rad(cfg.alpha_max_deg)
        ok &= np.abs(fy) <= cfg.fy_ratio_max * fz
        ok &= np.abs(fx) <= cfg.fx_ratio_max * fz
        ok &= vx >= cfg.speed_min_mps
        ok &= fz >= cfg.fz_min_n
    return np.asarray(ok)


class ResidualOffsetEstimator:
    """Streaming estimate of (Fy_0, Mz_0) from straight driving, eqs (2)-(3).

    Feed it the block of samples of each tick, in road axes at the contact centre (the
    input chain's output) with the slip angle alpha [rad] and vx [m/s]; :meth:`update`
    returns the current offsets. The result does not depend on how samples are split.
    """

    def __init__(self, config: ResidualConfig, initial: ResidualOffsets | None = None) -> None:
        self.config = config
        start = initial or ResidualOffsets(0.0, 0.0, 0)
        if abs(start.fy) > config.fy_bound_n or abs(start.mz) > config.mz_bound_nm:
            raise ValueError(f"residual offsets: initial {start} outside the bounds")
        self._initial = start
        self._state = start

    @property
    def offsets(self) -> ResidualOffsets:
        return self._state

    def reset(self) -> None:
        """Back to the initial offsets (after a tyre, pressure or position change)."""
        self._state = self._initial

    def update(
        self, samples: Mapping[str, ArrayLike], allowed: ArrayLike = True
    ) -> ResidualOffsets:
        """Adapt with the accepted samples of this block; returns the current offsets."""
        cfg = self.config
        ok = straight_driving(samples, cfg) & np.asarray(allowed, dtype=bool)
        ok = np.atleast_1d(ok)
        n = int(np.count_nonzero(ok))
        if n == 0:
            return self._state
        shape = ok.shape

        def take(key: str) -> FloatArray:
            values = np.broadcast_to(np.asarray(samples[key], dtype=np.float64), shape)
            return np.asarray(values[ok], dtype=np.float64)

        alpha = take("alpha")
        y_fy = take("fy") + cfg.cornering_stiffness_n_per_rad * alpha  # eq (2)
        y_mz = take("mz") - cfg.aligning_stiffness_nm_per_rad * alpha
        y_fy = np.clip(y_fy, -cfg.fy_bound_n, cfg.fy_bound_n)  # eq (3), the clip
        y_mz = np.clip(y_mz, -cfg.mz_bound_nm, cfg.mz_bound_nm)
        g = cfg.gain
        b, a = [g], [1.0, g - 1.0]  # y_n = (1 - g) y_{n-1} + g x_n
        s = self._state
        fy_out, _ = signal.lfilter(b, a, y_fy, zi=[(1.0 - g) * s.fy])
        mz_out, _ = signal.lfilter(b, a, y_mz, zi=[(1.0 - g) * s.mz])
        # a convex combination of clipped values; the clip only removes rounding
        fy_new = float(np.clip(fy_out[-1], -cfg.fy_bound_n, cfg.fy_bound_n))
        mz_new = float(np.clip(mz_out[-1], -cfg.mz_bound_nm, cfg.mz_bound_nm))
        self._state = ResidualOffsets(fy_new, mz_new, s.samples + n)
        return self._state
