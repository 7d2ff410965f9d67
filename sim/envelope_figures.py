"""Figures of the envelope report (docs/envelope.md, "Figures"): heat maps of VALID coverage
and error over mu x |Fx|/Fz per load, the noise levels, and the tracking drive.

matplotlib is imported lazily with the Agg backend; each function returns a Figure and
writes nothing (the CLI saves it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from tiremu.sim.envelope import STEP_T, Run
from tiremu.sim.envelope_drives import Offsets

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def _figure(nrows: int, ncols: int, width: float, height: float) -> tuple[Figure, Any]:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    return fig, fig.subplots(nrows, ncols, squeeze=False)


def _heat(
    ax: Axes, z: np.ndarray, xs: Sequence[float], ys: Sequence[float], vmax: float, cmap: str
) -> Any:
    """A cell per (y, x) with its value written in; NaN cells stay grey."""
    import matplotlib

    colours = matplotlib.colormaps[cmap].with_extremes(bad="0.85")
    im = ax.imshow(
        np.ma.masked_invalid(z), origin="lower", aspect="auto", vmin=0.0, vmax=vmax, cmap=colours
    )
    ax.set_xticks(range(len(xs)), [f"{x:+g}" for x in xs], fontsize=7, rotation=90)
    ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys], fontsize=7)
    for (i, j), v in np.ndenumerate(z):
        text = "-" if not math.isfinite(v) else f"{v:.2f}"
        dark = cmap == "viridis" and math.isfinite(v) and v < 0.5 * vmax
        ax.text(j, i, text, ha="center", va="center", fontsize=6, color="w" if dark else "k")
    return im


def _table(
    rows: list[dict[str, Any]], key: str, xs: list[float], ys: list[float], scale: str | None
) -> np.ndarray:
    z = np.full((len(ys), len(xs)), np.nan)
    for r in rows:
        v = r[key]
        if v is None:
            continue
        z[ys.index(r["mu"]), xs.index(r["fx_fz"])] = v / r[scale] if scale else v
    return z


def _grid_panels(data: dict[str, Any], key: str, scale: str | None, title: str) -> Figure:
    """Rows: preset x config at noise x1; columns: loads; cells: mu x Fx/Fz."""
    pts = [r for r in data["points"] if r["family"] == "grid" and r["noise"] == 1.0]
    # per preset: the shipped defaults first, then the compared configurations by name
    keys = {(r["preset"], r["config"]) for r in pts}
    panels = sorted(keys, key=lambda k: (k[0], k[1] != "new", k[1]))
    loads = sorted({r["fz_n"] for r in pts})
    xs, ys = sorted({r["fx_fz"] for r in pts}), sorted({r["mu"] for r in pts})
    fig, axes = _figure(len(panels), len(loads), 3.2 * len(loads) + 1, 2.6 * len(panels) + 0.6)
    vmax, cmap = (1.0, "viridis") if scale is None else (2.0, "RdYlGn_r")
    im = None
    for i, (preset, config) in enumerate(panels):
        for j, fz in enumerate(loads):
            sel = [r for r in pts if (r["preset"], r["config"], r["fz_n"]) == (preset, config, fz)]
            im = _heat(axes[i, j], _table(sel, key, xs, ys, scale), xs, ys, vmax, cmap)
            axes[i, j].set_title(f"{preset}, {config}, Fz {fz / 1e3:g} kN", fontsize=8)
            axes[i, j].set_xlabel("Fx/Fz", fontsize=7)
            axes[i, j].set_ylabel("mu", fontsize=7)
    if im is not None:
        fig.colorbar(im, ax=axes, shrink=0.6, label=title)
    fig.suptitle(title, fontsize=9)
    return fig


def coverage_figure(data: dict[str, Any]) -> Figure:
    return _grid_panels(
        data, "coverage_band", None, "VALID share of the ticks with 0.3 <= lambda <= 0.75"
    )


def error_figure(data: dict[str, Any]) -> Figure:
    return _grid_panels(data, "p99_abs_err", "bound", "p99 |mu_act - mu_est| / E2 bound")


def noise_figure(data: dict[str, Any]) -> Figure:
    """Faithful, Fx = 0, new defaults: coverage and p99 error / bound per noise level."""
    pts = [
        r
        for r in data["points"]
        if r["family"] == "grid" and r["preset"] == "faithful" and r["config"] == "new"
    ]
    pts = [r for r in pts if r["fx_fz"] == 0.0]
    levels = sorted({r["noise"] for r in pts})
    loads, ys = sorted({r["fz_n"] for r in pts}), sorted({r["mu"] for r in pts})
    fig, axes = _figure(2, len(levels), 2.6 * len(levels) + 1, 5.4)
    for j, lvl in enumerate(levels):
        for i, (key, scale, vmax, cmap) in enumerate(
            (("coverage_band", None, 1.0, "viridis"), ("p99_abs_err", "bound", 2.0, "RdYlGn_r"))
        ):
            z = np.full((len(ys), len(loads)), np.nan)
            for r in pts:
                if r["noise"] == lvl and r[key] is not None:
                    v = r[key] / r[scale] if scale else r[key]
                    z[ys.index(r["mu"]), loads.index(r["fz_n"])] = v
            _heat(axes[i, j], z, [f / 1e3 for f in loads], ys, vmax, cmap)
            axes[i, j].set_xticks(range(len(loads)), [f"{f / 1e3:g}" for f in loads], fontsize=7)
            what = "coverage" if scale is None else "p99 err / bound"
            axes[i, j].set_title(f"noise x{lvl:g}: {what}", fontsize=8)
            axes[i, j].set_xlabel("Fz [kN]", fontsize=7)
            axes[i, j].set_ylabel("mu", fontsize=7)
    fig.suptitle("Faithful preset, pure side slip, new defaults, by sensor noise", fontsize=9)
    return fig


def tracking_figure(runs: Sequence[Run]) -> Figure:
    """The friction-step drive (E6) and the sine steers: estimate against the truth."""
    steps = [r for r in runs if r.family == "step"]
    sines = [r for r in runs if r.family == "sine" and r.offsets == Offsets()]
    fig, axes = _figure(1 + len(sines), 1, 8.0, 2.4 * (1 + len(sines)))
    for ax, r in zip(axes[:, 0], steps + sines, strict=False):
        v = r.ticks.valid
        ax.plot(r.ticks.t, r.mu_act, "k-", lw=1, label="mu_actual")
        ax.plot(r.ticks.t[v], r.ticks.mu[v], ".", ms=3, color="tab:blue", label="VALID")
        f = r.ticks.fresh & ~v
        ax.plot(r.ticks.t[f], r.ticks.mu[f], ".", ms=3, color="tab:orange", label="FULL_SLIDING")
        if r.family == "step":
            for ts in STEP_T:
                ax.axvline(ts, color="0.6", lw=0.8, ls="--")
        ax.set_title(f"{r.family}: {r.label}", fontsize=8)
        ax.set_ylabel("mu", fontsize=7)
        ax.legend(fontsize=6, loc="lower right")
    axes[-1, 0].set_xlabel("t [s]", fontsize=7)
    return fig


def figures(runs: Sequence[Run], data: dict[str, Any]) -> list[tuple[str, str, Figure]]:
    """(file, caption, figure) of every figure of the report."""
    return [
        (
            "envelope_coverage.png",
            "VALID coverage of the lambda band, noise x1",
            coverage_figure(data),
        ),
        ("envelope_error.png", "p99 error over E2's bound, noise x1", error_figure(data)),
        ("envelope_noise.png", "Coverage and error by sensor noise level", noise_figure(data)),
        ("envelope_tracking.png", "Friction steps (E6) and sine steers", tracking_figure(runs)),
    ]
