"""What the TreadSim model is made of: the numerical structure and the tyre state (docs/model.md
2.2-2.8).

``ModelOptions`` is shared by all operating points of a solve (rows, nodes, pressure shape,
friction law, iteration settings). ``TireParams`` holds the physical state of the tyre at each
operating point; every field may be a float or an array broadcastable against the slip angles.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiremu.sim.errors import ParameterError
from tiremu.sim.pressure import PressureShape
from tiremu.sim.ring import RingCarcass

FloatArray = NDArray[np.float64]
LoadShare = Literal["length", "equal"]


@dataclass(frozen=True)
class ModelOptions:
    """Numerical structure of TreadSim (docs/model.md 2.2, 2.6, 2.8).

    With ``ring`` set, the carcass is the ring beam scaled to KCL (docs/combined-slip.md), and
    KCT and c_bend are not used; otherwise it is Option A (KCL, KCT, c_bend).
    """

    n: int = 200  # steps per row, nodes k = 0..n (docs/model.md 2.2)
    row_length_ratios: tuple[float, ...] = (1.0,)  # a_j / a
    row_offsets: tuple[float, ...] = (0.0,)  # y_j / b
    load_share: LoadShare = "length"  # Fz_j proportional to row length, or equal
    shape: PressureShape = field(default_factory=PressureShape)
    a_mu: float = 0.03  # s/m, mu = mu0 / (1 + a_mu |V_b|) (docs/model.md 2.6)
    # mu_s / mu_k for the adhesion test (docs/model.md 2.6); 1 = TreadSim
    mu_static_ratio: float = 1.0
    omega: float = 0.8  # under-relaxation of the carcass iteration (docs/model.md 2.8)
    rtol: float = 1e-9  # relative tolerance on |dFy| + |dMz|/a + |dFx| (docs/model.md 2.8)
    atol: float = 1e-9  # N, absolute tolerance (Fy = 0 at zero slip)
    max_iter: int = 30
    ring: RingCarcass | None = None  # Option B carcass (sim.ring); None: Option A, lumped

    def __post_init__(self) -> None:
        if not (isinstance(self.n, int) and self.n >= 2):
            raise ParameterError(f"n must be an integer >= 2, got {self.n!r}")
        ratios, offsets = self.row_length_ratios, self.row_offsets
        if not ratios or len(ratios) != len(offsets):
            raise ParameterError("row_length_ratios and row_offsets need the same, non-zero length")
        if any(not 0.0 < r <= 1.5 for r in ratios):
            raise ParameterError("row length ratios must lie in (0, 1.5]")
        if self.load_share not in ("length", "equal"):
            raise ParameterError(f"load_share must be 'length' or 'equal', got {self.load_share!r}")
        if not self.a_mu >= 0.0:
            raise ParameterError(f"a_mu must be >= 0, got {self.a_mu!r}")
        if not self.mu_static_ratio >= 1.0:
            raise ParameterError(f"mu_static_ratio must be >= 1, got {self.mu_static_ratio!r}")
        if not 0.0 < self.omega <= 1.0:
            raise ParameterError(f"omega must lie in (0, 1], got {self.omega!r}")
        if not (self.rtol > 0.0 and self.atol >= 0.0 and self.max_iter >= 1):
            raise ParameterError("need rtol > 0, atol >= 0 and max_iter >= 1")
        if self.ring is not None and len(ratios) != 1:
            raise ParameterError("the ring carcass (Option B) supports one tread row only")

    @property
    def n_rows(self) -> int:
        return len(self.row_length_ratios)

    def load_shares(self) -> FloatArray:
        """Fraction of Fz carried by each row (docs/model.md 2.2, 2.11)."""
        r = np.asarray(self.row_length_ratios, dtype=np.float64)
        w = r if self.load_share == "length" else np.ones_like(r)
        return np.asarray(w / w.sum())

    def with_(self, **changes: object) -> ModelOptions:
        """A copy with some fields changed."""
        return replace(self, **changes)  # type: ignore[arg-type]


@dataclass(frozen=True)
class TireParams:
    """Physical tyre state per operating point (docs/model.md 2.5, 2.8, 2.10); floats or arrays."""

    fz: ArrayLike  # N, vertical load
    a: ArrayLike  # m, half contact length (centre row; Table 1)
    b: ArrayLike  # m, half contact width (row positions only)
    c_p: ArrayLike  # N/m^2, tread stiffness per unit length, summed over the width
    mu0: ArrayLike  # friction level at zero base speed
    v_c: ArrayLike = 16.7  # m/s, speed of the contact centre
    kcl: ArrayLike = np.inf  # N/m, carcass lateral stiffness (paper eq 5)
    kct: ArrayLike = np.inf  # Nm/rad, carcass torsional stiffness (paper eq 6)
    c_bend: ArrayLike = np.inf  # Nm, belt bending stiffness
    epsilon: ArrayLike = 0.0  # skew of the pressure parabola (docs/model.md 2.4)

    def with_(self, **changes: ArrayLike) -> TireParams:
        """A copy with some fields changed."""
        return replace(self, **changes)

    def arrays(self, shape: tuple[int, ...]) -> dict[str, FloatArray]:
        """Every field as a flat float array of ``prod(shape)`` values, validated."""
        out = {}
        for f in fields(self):
            v = np.asarray(getattr(self, f.name), dtype=np.float64)
            try:
                out[f.name] = np.broadcast_to(v, shape).reshape(-1)
            except ValueError as err:
                raise ParameterError(
                    f"{f.name} does not broadcast to the slip-angle shape"
                ) from err
        _validate(out)
        return out


def _validate(v: dict[str, FloatArray]) -> None:
    positive = ("fz", "a", "b", "c_p", "mu0", "v_c")
    for name in positive:
        if not np.all(np.isfinite(v[name]) & (v[name] > 0.0)):
            raise ParameterError(f"{name} must be finite and > 0")
    for name in ("kcl", "kct", "c_bend"):
        if not np.all(v[name] > 0.0):
            raise ParameterError(f"{name} must be > 0 (inf for a rigid carcass)")
    if not np.all(np.abs(v["epsilon"]) < 1.0):
        raise ParameterError("pressure skew epsilon must satisfy |epsilon| < 1")
