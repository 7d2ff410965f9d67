"""Figures like the paper's Figs 3, 4, 7, 8, 9 and 10, from an Evaluation (sim.assessment).

matplotlib is imported lazily inside each function with the Agg backend; every function
returns a Figure and writes nothing (the CLI saves it).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from tiremu.sim.assessment import DEG, PRESSURES, WEARS, Evaluation

if TYPE_CHECKING:
    from matplotlib.figure import Figure

COLOURS = {2.0: "tab:blue", 2.4: "tab:green", 2.8: "tab:red"}
STYLES = {"new": "-", "worn": "--"}


def _figure(ncols: int = 1, width: float = 7.0) -> tuple[Figure, Any]:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, 4.2), layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    return fig, axes


def _style(p: float, w: str) -> dict[str, Any]:
    return {
        "color": COLOURS.get(p, "k"),
        "linestyle": STYLES.get(w, ":"),
        "label": f"{w}, {p:g} bar",
    }


def _title(ev: Evaluation) -> str:
    return f"TreadSim preset '{ev.sweep.preset.name}', Fz = {ev.sweep.column('fz')[0, 0]:.0f} N"


def _forces(ev: Evaluation, select: Callable[[float, str], bool], caption: str) -> Figure:
    fig, (ax_f, ax_m) = _figure(2, 11.0)
    deg = ev.sweep.alpha / DEG
    for i, c in enumerate(ev.sweep.cases):
        if select(c.pressure, str(c.wear)):
            st = _style(c.pressure, str(c.wear))
            ax_f.plot(deg, ev.sweep.state.fy[i], **st)
            ax_m.plot(deg, ev.sweep.state.mz[i], **st)
    ax_f.set(xlabel="slip angle α [deg]", ylabel="lateral force Fy [N]", title="Lateral force")
    ax_m.set(xlabel="slip angle α [deg]", ylabel="aligning moment Mz [Nm]", title="Aligning moment")
    for ax in (ax_f, ax_m):
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle(f"{caption} ({_title(ev)}; TreadSim signs: α > 0 gives Fy > 0, Mz < 0)")
    return fig


def fig3_pressure(ev: Evaluation) -> Figure:
    """Fig 3 analogue: Fy and Mz versus slip angle by inflation pressure (new tyre)."""
    return _forces(ev, lambda p, w: w == "new", "Influence of inflation pressure, new tyre")


def fig4_wear(ev: Evaluation) -> Figure:
    """Fig 4 analogue: Fy and Mz versus slip angle, new versus worn at 2.4 bar."""
    return _forces(ev, lambda p, w: bool(np.isclose(p, 2.4)), "Influence of tread wear at 2.4 bar")


def fig7_mu(ev: Evaluation) -> Figure:
    """Fig 7 analogue: mu in the model (mu_act) and the estimate versus slip angle."""
    fig, axes = _figure(2, 11.0)
    deg = ev.sweep.alpha / DEG
    for ax, wear in zip(axes, WEARS, strict=True):
        for i, c in enumerate(ev.sweep.cases):
            if c.wear == wear:
                st = _style(c.pressure, wear)
                st["label"] = f"estimate, {c.pressure:g} bar"
                ax.plot(deg, ev.mu_est[i], **st)
        i = ev.sweep.index(2.4, wear)
        ax.plot(deg, ev.mu_act[i], "k-", lw=2.5, alpha=0.6, label="μ_act in the model")
        ax.set(xlabel="slip angle α [deg]", ylabel="friction coefficient μ [-]", ylim=(0.6, 1.6))
        ax.set_title(f"{wear} tyre: μ_act versus μ_est ({ev.trail_form} x_pa)")
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle(f"Friction estimates of the brush-model estimator ({_title(ev)})")
    return fig


def fig8_error(ev: Evaluation) -> Figure:
    """Fig 8 analogue: estimation error versus slip angle at 2.4 bar, new and worn."""
    fig, (ax,) = _figure(1, 8.0)
    deg = ev.sweep.alpha / DEG
    for wear in WEARS:
        i = ev.sweep.index(2.4, wear)
        ax.plot(deg, ev.err[i], **_style(2.4, wear))
    ax.axhline(0.0, color="k", lw=0.8)
    ax.axhspan(-0.1, 0.1, color="0.9", zorder=0, label="|μ_err| ≤ 0.1")
    ax.set(xlabel="slip angle α [deg]", ylabel="μ_err = μ_act − μ_est [-]", ylim=(-0.1, 0.9))
    ax.set_title(f"Estimation error at 2.4 bar ({_title(ev)})")
    ax.grid(True, alpha=0.3)
    ax.legend()
    return fig


def fig9_error_pressure(ev: Evaluation) -> Figure:
    """Fig 9 analogue: estimation error versus slip angle by pressure (log slip axis)."""
    fig, axes = _figure(2, 11.0)
    deg = ev.sweep.alpha / DEG
    for ax, wear in zip(axes, WEARS, strict=True):
        for p in PRESSURES:
            i = ev.sweep.index(p, wear)
            ax.plot(deg[1:], ev.err[i, 1:], **_style(p, wear))
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set(xlabel="slip angle α [deg] (log scale)", ylabel="μ_err = μ_act − μ_est [-]")
        ax.set_title(f"{wear} tyre: error by inflation pressure")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.suptitle(f"Estimation error by inflation pressure ({_title(ev)})")
    return fig


def fig10_map(ev: Evaluation) -> Figure:
    """Fig 10 analogue: error map over slip angle and case, |mu_err| > 0.1 marked."""
    fig, (ax,) = _figure(1, 10.0)
    deg = ev.sweep.alpha / DEG
    order = [ev.sweep.index(p, w) for w in WEARS for p in PRESSURES]
    err = ev.err[order]
    rows = np.arange(len(order))
    from matplotlib.colors import ListedColormap

    mesh = ax.pcolormesh(deg, rows, err, cmap="coolwarm", vmin=-0.1, vmax=0.1, shading="nearest")
    over = np.ma.masked_where(~(np.abs(err) > 0.1), np.ones_like(err))
    ax.pcolormesh(deg, rows, over, cmap=ListedColormap(["yellow"]), shading="nearest")
    ax.axvline(2.0, color="k", ls=":", lw=1.0, label="α = 2°")
    ax.legend(loc="upper right")
    ax.set_yticks(rows, [ev.sweep.cases[i].label for i in order])
    ax.set(xlabel="slip angle α [deg]", ylabel="tyre case")
    ax.set_title(f"Estimation error μ_err; yellow: |μ_err| > 0.1 ({_title(ev)})")
    fig.colorbar(mesh, ax=ax, label="μ_err = μ_act − μ_est [-]")
    return fig


def fig_corrected(ev: Evaluation) -> Figure:
    """Plain versus pressure-corrected estimator (docs/model.md 1.7) on the same data."""
    fig, axes = _figure(2, 11.0)
    deg = ev.sweep.alpha / DEG
    for ax, wear in zip(axes, WEARS, strict=True):
        for p in PRESSURES:
            i = ev.sweep.index(p, wear)
            st = _style(p, wear)
            ax.plot(deg[1:], ev.err[i, 1:], color=st["color"], ls="--", label=f"plain, {p:g} bar")
            ax.plot(
                deg[1:],
                ev.err_corrected[i, 1:],
                color=st["color"],
                ls="-",
                label=f"corrected, {p:g} bar",
            )
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set(xlabel="slip angle α [deg] (log scale)", ylabel="μ_err = μ_act − μ_est [-]")
        ax.set_title(f"{wear} tyre: plain (eq 3) vs pressure-corrected (docs/model.md 1.7)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, ncols=2)
    fig.suptitle(f"Pressure-corrected estimator with ε(P) of the preset ({_title(ev)})")
    return fig


FIGURES: tuple[tuple[str, str, Callable[[Evaluation], Figure]], ...] = (
    ("fig3_pressure.png", "Fig 3: Fy and Mz by inflation pressure", fig3_pressure),
    ("fig4_wear.png", "Fig 4: Fy and Mz, new versus worn", fig4_wear),
    ("fig7_mu.png", "Fig 7: mu in the model versus the estimate", fig7_mu),
    ("fig8_error.png", "Fig 8: estimation error versus slip angle", fig8_error),
    ("fig9_error_pressure.png", "Fig 9: estimation error by pressure", fig9_error_pressure),
    ("fig10_map.png", "Fig 10: error map, |mu_err| > 0.1 in yellow", fig10_map),
    ("fig_corrected.png", "Pressure-corrected estimator versus the plain one", fig_corrected),
)
