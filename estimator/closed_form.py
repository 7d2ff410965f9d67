"""The closed-form adhesion coefficient of the brush model (paper eqs 2-4; docs/model.md 1.2-1.3).

The normalised pneumatic trail x = x_pa and the adhesion coefficient lambda are linked by
paper eq 3, x = lambda^3 / (lambda^2 + lambda + 1), i.e. by the cubic

    lambda^3 - x (lambda^2 + lambda + 1) = 0                     (docs/model.md 1.2)

whose discriminant is positive for every x != 0 (docs/model.md 1.3), so it has exactly one real
root.
Cardano's formula gives it without iteration (paper eqs 2 and 4):

    rho    = 27x + 9x^2 + 2x^3 + 3*sqrt(3) * x * sqrt(3x^2 + 14x + 27)          (eq 4)
    lambda = x/3 + rho^(1/3) / (3 * 2^(1/3)) + 2^(1/3) x (x + 3) / (3 rho^(1/3))  (eq 2)

The cube root is the *real* one (``np.cbrt``), so negative x (noise, Mz sign reversal) gives
the real negative root instead of a complex principal value (docs/model.md 1.3).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

_CBRT2 = 2.0 ** (1.0 / 3.0)
_3SQRT3 = 3.0 * np.sqrt(3.0)

FloatArray = NDArray[np.float64]
BLOCK = 4096  # samples per block: the temporaries stay in the L2 cache


def trail_from_adhesion(lam: ArrayLike) -> FloatArray:
    """x_pa from lambda (paper eq 3 with the brush trail of docs/model.md 1.1)."""
    lam = np.asarray(lam, dtype=np.float64)
    return np.asarray(lam**3 / (lam * lam + lam + 1.0))


def adhesion_from_trail(x: ArrayLike) -> FloatArray:
    """The real root lambda of lambda^3 - x(lambda^2 + lambda + 1) = 0 (paper eqs 2 and 4).

    Defined for every finite x; lambda(0) = 0. Non-finite x gives NaN.
    """
    x = np.asarray(x, dtype=np.float64)
    flat = np.ascontiguousarray(x).reshape(-1)
    out = np.empty_like(flat)
    for start in range(0, flat.size, BLOCK):  # cache-sized blocks: no large temporaries
        cubic_root_into(flat[start : start + BLOCK], out[start : start + BLOCK])
    return out.reshape(x.shape)


def cubic_root_into(x: FloatArray, out: FloatArray) -> None:
    """Write adhesion_from_trail(x) into ``out`` (same shape), with no temporaries kept.

    This is the hot path of the estimator (docs/model.md 1.3): every term of eq 2 is positive for
    x > 0, so the evaluation is backward stable; x = 0 maps to lambda = 0 exactly.
    """
    # rho, eq 4: 27x + 9x^2 + 2x^3 + 3 sqrt(3) x sqrt(3x^2 + 14x + 27)
    s = (3.0 * x + 14.0) * x + 27.0
    np.sqrt(s, out=s)
    s *= _3SQRT3
    s += (2.0 * x + 9.0) * x + 27.0
    s *= x
    np.cbrt(s, out=s)  # real cube root of rho
    # eq 2: x/3 + c/(3 2^(1/3)) + 2^(1/3) x (x + 3) / (3 c)
    with np.errstate(divide="ignore", invalid="ignore"):
        third = (x + 3.0) * x
        third *= _CBRT2 / 3.0
        third /= s
    np.multiply(s, 1.0 / (3.0 * _CBRT2), out=out)
    out += third
    out += x / 3.0
    # x == 0: rho = 0 and the last term is 0/0; the root is exactly 0 (docs/model.md 1.4).
    out[x == 0.0] = 0.0


def cubic_residual(lam: ArrayLike, x: ArrayLike) -> FloatArray:
    """lambda^3 - x (lambda^2 + lambda + 1): zero at the root (docs/model.md 1.2)."""
    lam = np.asarray(lam, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    return np.asarray(lam**3 - x * (lam * lam + lam + 1.0))
