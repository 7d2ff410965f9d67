"""Slip-angle sweeps over pressure and wear cases, all solved in one vectorised call (docs/model.md
2.11)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiremu.sim.model import SteadyState, solve
from tiremu.sim.options import ModelOptions, TireParams
from tiremu.sim.presets import Preset, parse_wear

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Case:
    """One tyre case of a sweep: inflation pressure [bar] and wear ('new', 'worn' or 0..1)."""

    pressure: float
    wear: str | float

    @property
    def wear_fraction(self) -> float:
        return parse_wear(self.wear)

    @property
    def label(self) -> str:
        return f"{self.wear} {self.pressure:g} bar"


@dataclass(frozen=True)
class Sweep:
    """A sweep: cases x slip angles; ``state`` arrays have shape (len(cases), len(alpha))."""

    preset: Preset
    options: ModelOptions
    cases: tuple[Case, ...]
    alpha: FloatArray  # rad, Pacejka convention
    tires: tuple[TireParams, ...]
    state: SteadyState

    def column(self, name: str) -> FloatArray:
        """A tyre parameter per case, shape (len(cases), 1)."""
        return np.array([float(np.asarray(getattr(t, name))) for t in self.tires])[:, None]

    def index(self, pressure: float, wear: str | float) -> int:
        """Row of the case with this pressure and wear."""
        for i, c in enumerate(self.cases):
            if np.isclose(c.pressure, pressure) and c.wear_fraction == parse_wear(wear):
                return i
        raise KeyError(f"no case {wear} {pressure:g} bar in the sweep")


def stack_tires(tires: Sequence[TireParams]) -> TireParams:
    """One TireParams whose fields have shape (len(tires), 1): one row per case."""
    cols = {
        f.name: np.array([float(np.asarray(getattr(t, f.name))) for t in tires])[:, None]
        for f in fields(TireParams)
    }
    return TireParams(**cols)


def cases_of(pressures: Sequence[float], wears: Sequence[str | float]) -> tuple[Case, ...]:
    """All (pressure, wear) combinations, pressure-major."""
    return tuple(Case(float(p), w) for p in pressures for w in wears)


def run_sweep(
    preset: Preset,
    cases: Sequence[Case],
    alpha: ArrayLike,
    *,
    options: ModelOptions | None = None,
    fz: float | None = None,
    v_c: float | None = None,
    mu0: float | None = None,
    extrapolate: bool = False,
    nodes: bool = False,
) -> Sweep:
    """Solve every case at every slip angle [rad] in one call (docs/model.md 2.8a)."""
    opt = options or preset.options
    al = np.asarray(alpha, dtype=np.float64).reshape(-1)
    tires = tuple(
        preset.tire(c.pressure, c.wear, fz=fz, v_c=v_c, mu0=mu0, extrapolate=extrapolate)
        for c in cases
    )
    state = solve(al[None, :], stack_tires(tires), opt, nodes=nodes)
    return Sweep(preset, opt, tuple(cases), al, tires, state)
