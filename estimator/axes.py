"""Axis maps: from a sensor's axes into the internal convention (docs/can-interface.md section 2).

The internal convention is ISO 8855 wheel axes: x forward in the wheel plane, y left, z up,
Fz > 0 under load, alpha = atan2(v_y, v_x). An :class:`AxisMap` gives, for every internal
quantity, the sensor quantity it comes from and a sign:

    internal[q] = sign[q] * sensor[source[q]]

Named conventions (docs/model.md 0):

- ``iso``      ISO 8855: the identity.
- ``sae``      SAE J670, x forward, y right, z down: a rotation by 180 deg about x, so
               Fy, Fz, My, Mz, v_y and alpha change sign.
- ``pacejka``  Pacejka / TreadSim: ISO axes, but alpha > 0 gives Fy > 0 (tan alpha =
               -v_y/v_x), so only alpha changes sign.
- ``iso-mirrored``  a left-wheel transducer mirrored in the x-z plane (y points outboard):
               a reflection, so the vectors' y components (Fy, v_y, alpha) and the moments'
               x and z components (Mx, Mz) change sign.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

QUANTITIES: tuple[str, ...] = ("fx", "fy", "fz", "mx", "my", "mz", "vx", "vy", "alpha")

_NEGATED: dict[str, frozenset[str]] = {
    "iso": frozenset(),
    "sae": frozenset({"fy", "fz", "my", "mz", "vy", "alpha"}),
    "pacejka": frozenset({"alpha"}),
    "iso-mirrored": frozenset({"fy", "mx", "mz", "vy", "alpha"}),
}
CONVENTIONS: tuple[str, ...] = tuple(_NEGATED)
V = TypeVar("V", float, NDArray[np.float64])


@dataclass(frozen=True)
class AxisMap:
    """internal quantity -> (sensor quantity, sign), for every quantity in QUANTITIES."""

    terms: Mapping[str, tuple[str, int]]

    def __post_init__(self) -> None:
        if set(self.terms) != set(QUANTITIES):
            missing = sorted(set(QUANTITIES) - set(self.terms))
            extra = sorted(set(self.terms) - set(QUANTITIES))
            raise ValueError(
                f"axis map needs exactly {QUANTITIES}; missing {missing}, extra {extra}"
            )
        sources = [src for src, _ in self.terms.values()]
        for src, sign in self.terms.values():
            if src not in QUANTITIES:
                raise ValueError(f"axis map: unknown sensor quantity {src!r}")
            if sign not in (1, -1):
                raise ValueError(f"axis map: sign must be +1 or -1, got {sign!r}")
        if len(set(sources)) != len(sources):
            raise ValueError("axis map: a sensor quantity is used twice")

    @classmethod
    def named(cls, convention: str) -> AxisMap:
        """One of CONVENTIONS."""
        try:
            negated = _NEGATED[convention]
        except KeyError:
            raise ValueError(
                f"unknown axis convention {convention!r}; expected one of {', '.join(CONVENTIONS)}"
            ) from None
        return cls({q: (q, -1 if q in negated else 1) for q in QUANTITIES})

    @classmethod
    def from_spec(cls, base: str = "iso", overrides: Mapping[str, str] | None = None) -> AxisMap:
        """A named convention with per-quantity overrides such as ``{"fy": "-fy"}``.

        An override reads ``[+|-]source``: ``"-fy"`` means internal Fy = -(sensor Fy).
        """
        terms = dict(cls.named(base).terms)
        for quantity, text in (overrides or {}).items():
            if quantity not in QUANTITIES:
                raise ValueError(f"axis map: unknown quantity {quantity!r}")
            text = text.strip()
            sign = -1 if text.startswith("-") else 1
            terms[quantity] = (text.lstrip("+-").strip(), sign)
        return cls(terms)

    def inverse(self) -> AxisMap:
        """The map from the internal convention back into the sensor's axes."""
        return AxisMap({src: (q, sign) for q, (src, sign) in self.terms.items()})

    def apply(self, sensor: Mapping[str, V]) -> dict[str, V]:
        """Internal quantities for every internal quantity whose source is in ``sensor``
        (floats, e.g. one decoded frame, or arrays of samples)."""
        return {q: sign * sensor[src] for q, (src, sign) in self.terms.items() if src in sensor}

    def columns(self, sources: tuple[str, ...]) -> tuple[tuple[str, ...], list[int], list[int]]:
        """:meth:`apply` for a table whose columns are ``sources``: the internal quantities
        it gives (in :meth:`apply`'s order), and each one's source column and sign."""
        terms = self.terms.items()
        kept = [(q, sources.index(src), sign) for q, (src, sign) in terms if src in sources]
        return tuple(q for q, _, _ in kept), [k for _, k, _ in kept], [s for _, _, s in kept]
