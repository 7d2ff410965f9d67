"""The brush-model friction estimator with status and confidence (paper eqs 1-4; docs/model.md
1.2-1.5).

    (3)  x_pa = -Mz / (a Fy)            sign-aware (internal ISO convention), or
         x_pa = |Mz| / (a |Fy|)         the paper's "magnitude" form (docs/model.md 3.4)
    (2)  lambda = real root of lambda^3 - x_pa (lambda^2 + lambda + 1) = 0
    (1)  mu = (|Fy| / Fz) / (1 - lambda^3)

Every sample gets a :class:`~estimator.status.Status`; mu is NaN only where the status says
why (low excitation without a root, invalid input). The work is done in cache-sized blocks
so that 10^7 samples need no 10^7-sized temporaries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiremu.estimator.closed_form import BLOCK, cubic_root_into
from tiremu.estimator.conditioning import Noise, NoisePerSample, SensorNoise, mu_std_from_derivative

FloatArray = NDArray[np.float64]
TrailForm = Literal["sign-aware", "magnitude"]


@dataclass(frozen=True)
class EstimatorConfig:
    """Estimator options: the trail form, the gates (docs/model.md 1.5) and the sensor noise."""

    trail_form: TrailForm = "sign-aware"
    x_max: float = 0.21  # conditioning gate on x_pa (kappa_x <= 1.5, docs/model.md 1.5)
    std_max: float = 0.05  # gate on mu_std
    noise: SensorNoise = field(default_factory=SensorNoise)

    def __post_init__(self) -> None:
        if self.trail_form not in ("sign-aware", "magnitude"):
            raise ValueError(
                f"trail_form must be 'sign-aware' or 'magnitude', got {self.trail_form!r}"
            )
        if not 0.0 < self.x_max < 1.0 / 3.0:
            raise ValueError(f"x_max must lie in (0, 1/3), got {self.x_max!r}")
        if not self.std_max > 0.0:
            raise ValueError(f"std_max must be > 0, got {self.std_max!r}")


@dataclass(frozen=True)
class Estimate:
    """Per-sample estimator output; all arrays share the broadcast shape of the inputs."""

    mu: FloatArray
    lam: FloatArray
    x_pa: FloatArray
    status: NDArray[np.uint8]
    mu_std: FloatArray
    kappa_x: FloatArray


def _as_flat(*arrays: ArrayLike) -> tuple[tuple[int, ...], list[FloatArray]]:
    """Flatten to the common shape; single values stay single (broadcast inside a block)."""
    values = [np.asarray(v, dtype=np.float64) for v in arrays]
    shapes = [v.shape for v in values]
    same = all(s == shapes[0] for s in shapes)
    shape = shapes[0] if same else np.broadcast_shapes(*shapes)
    flat = []
    for v in values:
        if v.size == 1:
            flat.append(v.reshape(1))
        else:
            full = v if v.shape == shape else np.broadcast_to(v, shape)
            flat.append(np.ascontiguousarray(full).reshape(-1))
    return shape, flat


def _block(v: FloatArray, sl: slice) -> FloatArray:
    return v if v.size == 1 else v[sl]


def estimate(
    fy: ArrayLike,
    fz: ArrayLike,
    mz: ArrayLike,
    a: ArrayLike,
    config: EstimatorConfig | None = None,
    noise: NoisePerSample | None = None,
) -> Estimate:
    """Estimate mu from Fy [N], Fz [N], Mz [Nm] and the contact half-length a [m].

    Inputs are in the internal convention (ISO 8855 wheel axes) and broadcast together.
    ``noise``, one entry per sample of the flattened inputs, replaces ``config.noise``
    (e.g. several wheels, each with its own noise estimate, in one call).
    Never raises for float input: bad samples get ``Status.INVALID_INPUT``.
    """
    cfg = config or EstimatorConfig()
    shape, (fy_f, fz_f, mz_f, a_f) = _as_flat(fy, fz, mz, a)
    n = math.prod(shape)
    if noise is not None and noise.fy.shape != (n,):
        raise ValueError(f"noise per sample: {noise.fy.shape[0]} entries for {n} samples")
    outs = [np.empty(n) for _ in range(5)]
    status = np.empty(n, dtype=np.uint8)
    if n <= BLOCK:  # one block: the arrays themselves
        _estimate_block(
            fy_f, fz_f, mz_f, a_f, cfg, cfg.noise if noise is None else noise, outs, status
        )
    else:
        for start in range(0, n, BLOCK):
            sl = slice(start, min(start + BLOCK, n))
            _estimate_block(
                _block(fy_f, sl),
                _block(fz_f, sl),
                _block(mz_f, sl),
                _block(a_f, sl),
                cfg,
                cfg.noise if noise is None else noise[sl],
                [o[sl] for o in outs],
                status[sl],
            )
    if shape != (n,):
        outs = [o.reshape(shape) for o in outs]
        status = status.reshape(shape)
    mu, lam, x_pa, mu_std, kap = outs
    return Estimate(mu, lam, x_pa, status, mu_std, kap)


def _estimate_block(
    fy: FloatArray,
    fz: FloatArray,
    mz: FloatArray,
    a: FloatArray,
    cfg: EstimatorConfig,
    noise: Noise,
    outs: list[FloatArray],
    status: NDArray[np.uint8],
) -> None:
    mu, lam, x_out, mu_std, kap = outs
    with np.errstate(all="ignore"):
        abs_fy = np.abs(fy)
        a_fy = a * abs_fy
        # eq 3: sign-aware -Mz/(a Fy), or the paper's magnitude form |Mz|/(a |Fy|) (docs/model.md
        # 3.4)
        if cfg.trail_form == "magnitude":
            np.divide(np.abs(mz), a_fy, out=x_out)
        else:
            np.divide(-mz, a * fy, out=x_out)
        # Domain (docs/model.md 1.4): x <= 0 is full sliding (lambda = 0), x >= 1/3 has no root < 1.
        x = np.clip(x_out, 0.0, 1.0 / 3.0)
        cubic_root_into(x, lam)  # eq 2, 4
        l2 = lam * lam
        util = 1.0 - l2 * lam
        np.divide(abs_fy / fz, util, out=mu)  # eq 1
        # d mu/dx (docs/model.md 1.5)
        q = l2 + lam
        q += 1.0
        q *= q
        q *= 3.0
        q *= mu
        l2 += 2.0 * lam
        l2 += 3.0
        l2 *= util
        dmu_dx = np.divide(q, l2, out=q)
        np.multiply(x, dmu_dx, out=kap)
        kap /= mu
        # mu_std: the sensor noise (correlated) through the derivatives (docs/mu-std.md 4)
        mz_sign = np.sign(mz) if cfg.trail_form == "magnitude" else None
        np.copyto(mu_std, mu_std_from_derivative(mu, dmu_dx, x, fy, fz, a, noise, mz_sign))

        invalid = ~(np.isfinite(fy) & np.isfinite(mz) & (fz > 0.0) & (fz < np.inf))
        invalid |= ~((a > 0.0) & (a < np.inf))
        # The result is checked, not only the inputs: a trail that underflows to 0/0
        # (subnormal a and Fy), or |Fy|/Fz or the propagated noise overflowing double
        # precision, is invalid input, never a NaN with status valid. A NaN x_pa fails
        # the comparison below and so stays in.
        overflow = ~np.isfinite(mu)
        overflow |= np.isnan(mu_std)
        overflow |= np.isnan(x_out)
        overflow &= ~(x_out >= 1.0 / 3.0)
        overflow &= abs_fy > 0.0
        invalid |= overflow
        no_root = x_out >= 1.0 / 3.0
        no_root |= abs_fy == 0.0
        no_root |= invalid
        sliding = x_out <= 0.0
        sliding &= ~no_root
        low = x_out > cfg.x_max
        low |= mu_std > cfg.std_max
        low &= ~sliding
        low |= no_root

    # Precedence INVALID_INPUT > LOW_EXCITATION (no root) > FULL_SLIDING > LOW_EXCITATION > VALID
    np.add(low.view(np.uint8), 2 * (sliding | invalid).view(np.uint8), out=status)
    np.copyto(mu, np.nan, where=no_root)
    np.copyto(mu_std, np.nan, where=no_root)
    np.copyto(kap, np.nan, where=no_root)
    np.copyto(lam, np.nan, where=invalid)
    np.copyto(x_out, np.nan, where=invalid)
