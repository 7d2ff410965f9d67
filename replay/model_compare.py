"""The paper's model validation workflow (its section 2.5, Fig 6): the measured normalised
lateral force Fy/Fz and aligning moment against slip angle, low-pass filtered (the
service's filters) and fitted with polynomials, overlaid with the TreadSim sweep for the
log's pressure and wear, so a tire engineer sees where the model and the tire part.

Both are drawn in one orientation: f = -sgn(alpha) Fy / Fz and m = sgn(alpha) Mz (ISO
8855, positive in the linear range), against |alpha|; TreadSim's Pacejka convention gives
the same f and m for alpha_ISO = -alpha_Pacejka (docs/model.md 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
POLY_DEGREE = 5


@dataclass(frozen=True)
class Measured:
    alpha_deg: FloatArray  # |slip angle|
    fy_fz: FloatArray
    mz: FloatArray
    pressure_bar: float


def measured_curves(
    inputs: list[tuple[int, dict[str, dict[str, float | None]]]],
    wheel: str,
    nominal_pressure: float,
) -> Measured:
    """The filtered inputs of ``wheel`` at every tick where all of them were available."""
    rows = []
    pressures = []
    for _, wheels in inputs:
        v = wheels.get(wheel)
        if v is None or any(v[k] is None for k in ("fy", "fz", "mz", "alpha")):
            continue
        alpha, fy, fz, mz = (float(v[k]) for k in ("alpha", "fy", "fz", "mz"))  # type: ignore[arg-type]
        if fz <= 500.0:
            continue
        s = np.sign(alpha)
        rows.append((abs(alpha), -s * fy / fz, s * mz))
        if v.get("pressure") is not None:
            pressures.append(float(v["pressure"]))  # type: ignore[arg-type]
    arr = np.asarray(rows, dtype=np.float64).reshape(-1, 3)
    pressure = float(np.median(pressures)) if pressures else nominal_pressure
    return Measured(arr[:, 0], arr[:, 1], arr[:, 2], pressure)


def odd_fit(x: FloatArray, y: FloatArray, degree: int = POLY_DEGREE) -> np.polynomial.Polynomial:
    """Least-squares polynomial in |alpha| (the paper fits the filtered curves likewise)."""
    return np.polynomial.Polynomial.fit(x, y, degree)


def model_curves(
    preset: str, pressure: float, wear: str | float, alpha_deg: FloatArray, fz: float
) -> tuple[FloatArray, FloatArray]:
    """TreadSim's f = Fy/Fz and m = -Mz (Pacejka) over |alpha| at the load ``fz``."""
    from tiremu.sim.presets import load_preset
    from tiremu.sim.sweep import cases_of, run_sweep

    sweep = run_sweep(
        load_preset(preset),
        cases_of([pressure], [wear]),
        np.radians(alpha_deg),
        fz=fz,
        extrapolate=True,
    )
    return sweep.state.fy[0] / fz, -sweep.state.mz[0]


def plot_comparison(
    path: Path, measured: Measured, preset: str, wear: str | float, wheel: str, fz: float
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.linspace(0.05, max(float(measured.alpha_deg.max(initial=1.0)), 1.0), 200)
    f_model, m_model = model_curves(preset, measured.pressure_bar, wear, grid, fz)
    fig, (ax_f, ax_m) = plt.subplots(1, 2, figsize=(13, 4.5))
    ax_f.plot(measured.alpha_deg, measured.fy_fz, ".", ms=2, color="0.7", label="measured")
    ax_m.plot(measured.alpha_deg, measured.mz, ".", ms=2, color="0.7", label="measured")
    if measured.alpha_deg.size > POLY_DEGREE + 1:
        ax_f.plot(
            grid,
            odd_fit(measured.alpha_deg, measured.fy_fz)(grid),
            "b-",
            label=f"measured, polynomial fit (degree {POLY_DEGREE})",
        )
        ax_m.plot(
            grid,
            odd_fit(measured.alpha_deg, measured.mz)(grid),
            "b-",
            label=f"measured, polynomial fit (degree {POLY_DEGREE})",
        )
    label = f"TreadSim {preset}, {measured.pressure_bar:.2f} bar, {wear}, Fz {fz:.0f} N"
    ax_f.plot(grid, f_model, "r--", label=label)
    ax_m.plot(grid, m_model, "r--", label=label)
    ax_f.set_ylabel("normalised lateral force |Fy|/Fz [-]")
    ax_m.set_ylabel("aligning moment [Nm]")
    for ax in (ax_f, ax_m):
        ax.set_xlabel("|slip angle| [deg]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{wheel}: measurement against the model (cf. paper Fig 6)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
