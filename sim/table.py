"""A sweep as flat columns (one row per case and slip angle) for CSV or Parquet output."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tiremu.sim.sweep import Sweep

COLUMNS: tuple[tuple[str, str], ...] = (
    ("fx_N", "fx"),
    ("fy_N", "fy"),
    ("mz_Nm", "mz"),
    ("trail_m", "trail"),
    ("x_pa", "x_pa"),
    ("lambda", "lam"),
    ("sliding_fraction", "sliding_fraction"),
    ("mu_b", "mu_b"),
    ("iterations", "iterations"),
    ("y_m_m", "y_m"),
    ("c_s_rad", "c_s"),
    ("c_c_per_m", "c_c"),
)


def sweep_columns(sweep: Sweep) -> dict[str, NDArray[np.generic]]:
    """Columns in TreadSim's sign convention (docs/model.md 0: alpha > 0 gives Fy > 0, Mz < 0)."""
    n_c, n_a = len(sweep.cases), sweep.alpha.size

    def rep(v: object) -> NDArray[np.generic]:
        return np.repeat(np.asarray(v), n_a)

    out: dict[str, NDArray[np.generic]] = {
        "preset": rep([sweep.preset.name] * n_c),
        "pressure_bar": rep([c.pressure for c in sweep.cases]),
        "wear": rep([str(c.wear) for c in sweep.cases]),
        "alpha_deg": np.tile(np.degrees(sweep.alpha), n_c),
        "fz_N": rep(sweep.column("fz")[:, 0]),
        "a_m": rep(sweep.column("a")[:, 0]),
        "mu0": rep(sweep.column("mu0")[:, 0]),
        "v_c_mps": rep(sweep.column("v_c")[:, 0]),
    }
    for name, attr in COLUMNS:
        out[name] = np.asarray(getattr(sweep.state, attr)).reshape(-1)
    return out
