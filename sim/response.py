"""A precomputed steady-state response table for quasi-static driving (docs/model.md 2.8a per
point).

The model is solved once on a grid of (speed, load, |alpha|) for each surface friction level;
the contact half-length at each load follows the simulator's vertical law (sim.vertical).
Lookups are bilinear in (speed, load) and linear in |alpha|; the table is odd in alpha
(symmetric rows, no camber or ply-steer), so signs are restored from alpha.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tiremu.sim.model import solve
from tiremu.sim.presets import Preset

FloatArray = NDArray[np.float64]
DEG = np.pi / 180.0


def default_alpha_grid() -> FloatArray:
    """|alpha| grid [rad]: 0.05 deg steps to 3 deg, then 0.25 deg steps to 15 deg."""
    return np.concatenate([np.arange(0.0, 3.0, 0.05), np.arange(3.0, 15.0 + 1e-9, 0.25)]) * DEG


@dataclass(frozen=True)
class ResponseTable:
    """Fy, Mz, lambda and a on the grid (mu level, speed, load, |alpha|), Pacejka signs."""

    mu_levels: FloatArray  # surface friction levels mu0 (new tyre) [-]
    speed: FloatArray  # m/s
    fz: FloatArray  # N
    alpha: FloatArray  # rad, >= 0
    fy: FloatArray  # (mu, speed, fz, alpha) N
    mz: FloatArray  # Nm
    lam: FloatArray
    a: FloatArray  # (fz,) m, contact half-length by the vertical law
    mu0_tyre: FloatArray  # (mu,) mu0 of the tyre at this wear
    a_mu: float

    def curves(
        self, level: NDArray[np.intp], speed: FloatArray, fz: FloatArray
    ) -> dict[str, FloatArray]:
        """Per-sample curves over alpha, shape (T, len(alpha)), bilinear in speed and load."""
        iv, wv = _bracket(self.speed, speed)
        iz, wz = _bracket(self.fz, fz)
        out = {}
        for name in ("fy", "mz", "lam"):
            tab = getattr(self, name)
            v = 0.0
            for dv, cv in ((0, 1.0 - wv), (1, wv)):
                for dz, cz in ((0, 1.0 - wz), (1, wz)):
                    jv = np.minimum(iv + dv, self.speed.size - 1)
                    v = v + (cv * cz)[:, None] * tab[level, jv, iz + dz]
            out[name] = np.asarray(v)
        return out


def _bracket(grid: FloatArray, x: FloatArray) -> tuple[NDArray[np.intp], FloatArray]:
    """Lower index and weight of linear interpolation on ``grid``, clamped to its range."""
    if grid.size == 1:
        return np.zeros(x.shape, dtype=np.intp), np.zeros(x.shape)
    xc = np.clip(x, grid[0], grid[-1])
    i = np.clip(np.searchsorted(grid, xc) - 1, 0, grid.size - 2)
    return i, (xc - grid[i]) / (grid[i + 1] - grid[i])


def build_table(
    preset: Preset,
    pressure: float,
    wear: str | float,
    mu_levels: FloatArray,
    speed: FloatArray,
    fz: FloatArray,
    alpha: FloatArray | None = None,
) -> ResponseTable:
    """Solve the model on the whole grid in one vectorised call."""
    al = default_alpha_grid() if alpha is None else np.asarray(alpha, dtype=np.float64)
    mu_levels, speed, fz = (
        np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (mu_levels, speed, fz)
    )
    base = preset.tire(pressure, wear)
    a_ref = float(np.asarray(base.a))
    a = preset.vertical.half_length(fz, a_ref)
    mu_t = np.array([preset.mu_level(wear, m) for m in mu_levels])
    grid = np.meshgrid(mu_t, speed, fz, al, indexing="ij")
    a_grid = np.broadcast_to(a[None, None, :, None], grid[0].shape)
    tire = base.with_(mu0=grid[0], v_c=grid[1], fz=grid[2], a=a_grid)
    s = solve(grid[3], tire, preset.options)
    return ResponseTable(mu_levels, speed, fz, al, s.fy, s.mz, s.lam, a, mu_t, preset.options.a_mu)
