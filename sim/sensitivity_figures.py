"""Figures of the input-chain sensitivity study (sim.sensitivity).

One figure per parameter (mu_err against |alpha|, the parameter ignored or wrong versus
compensated), the combined acceptance scenario per wheel (chain off, the sum of the
single-fault errors, chain on), and an overview of the worst error in the valid range.
matplotlib is imported lazily with the Agg backend; functions return a Figure and write
nothing (the CLI saves them).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from tiremu.sim.sensitivity import TOL_2, CombinedWheel, Curve, SensitivityReport, Study

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

YLIM = (-0.35, 0.35)
IGNORED_COLOURS = ("tab:red", "tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:olive")


def _figure(
    nrows: int = 1, ncols: int = 1, size: tuple[float, float] = (7.5, 4.8)
) -> tuple[Figure, Any]:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.subplots(nrows, ncols, squeeze=False)


def _frame(ax: Axes, alpha_max: float) -> None:
    """Axes, the gated small-slip region and the P3 tolerance band."""
    ax.axvspan(0.0, 2.0, color="0.9", zorder=0, label="|α| < 2°: outside the valid range")
    ax.fill_between(
        [2.0, alpha_max], -TOL_2, TOL_2, color="tab:green", alpha=0.08, zorder=0,
        label=f"clean tolerance ±{TOL_2:g} (P3)",
    )  # fmt: skip
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set(
        xlim=(0.0, alpha_max),
        ylim=YLIM,
        xlabel="slip angle |α| [deg]",
        ylabel="estimation error μ_act − μ_est [–]",
    )
    ax.grid(True, alpha=0.3)


def _style(c: Curve, i: int) -> dict[str, Any]:
    if c.kind == "clean":
        return {"color": "0.45", "lw": 2.5, "alpha": 0.6}
    if c.kind == "compensated":
        return {"color": "k", "ls": "--", "lw": 1.4}
    colour = IGNORED_COLOURS[i % len(IGNORED_COLOURS)]
    return {"color": colour, "ls": "-" if c.kind == "ignored" else ":", "lw": 1.6}


def _plot(ax: Axes, curves: tuple[Curve, ...] | list[Curve]) -> None:
    k = 0
    for c in curves:
        style = _style(c, k)
        if c.kind not in ("clean", "compensated"):
            k += 1
        err = np.where(np.abs(c.err) < 50.0, c.err, np.nan)  # no root or absurd: gap
        ax.plot(c.alpha_deg, err, label=c.label, **style)


def study_figure(study: Study, report: SensitivityReport) -> Figure:
    """mu_err against |alpha| for one parameter: ignored or wrong, and compensated."""
    fig, axes = _figure()
    ax = axes[0, 0]
    cfg = report.config
    _frame(ax, cfg.alpha_max_deg)
    curves = study.curves
    if study.key == "load":  # colour by load, style by handling
        k = 0
        for c in curves:
            if c.kind == "clean":
                ax.plot(c.alpha_deg, c.err, label=c.label, **_style(c, 0))
                continue
            colour = IGNORED_COLOURS[k // 3]
            ls = {"ignored": "-", "wrong": ":", "compensated": "--"}[c.kind]
            err = np.where(np.abs(c.err) < 50.0, c.err, np.nan)
            ax.plot(c.alpha_deg, err, color=colour, ls=ls, lw=1.5, label=c.label)
            k += 1
    else:
        _plot(ax, curves)
    ax.legend(fontsize=7.5, loc="lower right", ncols=1)
    ax.set_title(
        f"{study.title}: {study.finding}\n"
        f"preset '{cfg.preset}', {cfg.wear} {cfg.pressure:g} bar, Fz = {cfg.fz_n:g} N, "
        f"wheel {cfg.wheel}, left turn",
        fontsize=9.5,
    )
    return fig


def combined_figure(report: SensitivityReport) -> Figure:
    """The acceptance scenario per wheel: chain off, sum of single-fault errors, chain on."""
    n = len(report.combined)
    fig, axes = _figure(1, n, (6.5 * n, 5.6))
    for ax, cw in zip(axes[0], report.combined, strict=True):
        hi = float(np.ceil(np.nanmax(cw.clean.alpha_deg)))
        _frame(ax, hi)
        _combined(ax, cw)
        ax.set_title(
            f"{cw.wheel}: skid pad (clockwise), camber, offsets, mounting tilt, load transfer\n"
            f"superposition misses up to {cw.gap():.3f} in the valid range",
            fontsize=9.5,
        )
        ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncols=3)
    return fig


def _combined(ax: Axes, cw: CombinedWheel) -> None:
    for i, c in enumerate(cw.singles):
        ax.plot(c.alpha_deg, c.err, color=IGNORED_COLOURS[i], lw=0.9, alpha=0.7, label=c.label)
    off = np.where(np.abs(cw.chain_off.err) < 50.0, cw.chain_off.err, np.nan)
    ax.plot(cw.chain_off.alpha_deg, off, color="k", lw=2.2, label=cw.chain_off.label)
    sup = np.where(np.abs(cw.superposition.err) < 50.0, cw.superposition.err, np.nan)
    ax.plot(
        cw.superposition.alpha_deg, sup, color="m", ls="-.", lw=1.6, label=cw.superposition.label
    )
    ax.plot(cw.chain_on.alpha_deg, cw.chain_on.err, color="tab:green", ls="--", lw=2.0,
            label=cw.chain_on.label)  # fmt: skip


def overview_figure(report: SensitivityReport) -> Figure:
    """max |mu_err| on [2, 15] deg (accepted samples) for every case, against the tolerance."""
    rows: list[tuple[str, float, str]] = []
    for st in report.studies:
        for c in st.curves:
            if c.kind != "clean" or st is report.studies[0]:
                rows.append((f"{st.title}: {c.label}", c.max_abs(2.0, 15.0), c.kind))
    for cw in report.combined:
        for c in (cw.chain_off, cw.chain_on):
            rows.append((f"combined {cw.wheel}: {c.label}", c.max_abs(2.0, 15.0), c.kind))
    fig, axes = _figure(1, 1, (8.5, 0.24 * len(rows) + 1.6))
    ax = axes[0, 0]
    colours = {
        "clean": "0.5",
        "compensated": "tab:green",
        "ignored": "tab:red",
        "wrong": "tab:orange",
    }
    y = np.arange(len(rows))[::-1]
    ax.barh(y, [r[1] for r in rows], color=[colours[r[2]] for r in rows])
    ax.set_yticks(y, [r[0] for r in rows], fontsize=7)
    ax.axvline(TOL_2, color="k", ls="--", lw=1.0)
    ax.set(
        xscale="log",
        xlim=(5e-4, 1.0),
        xlabel="max |μ_act − μ_est| on accepted samples, 2° ≤ |α| ≤ 15° [–] (log scale)",
        title=f"Worst error in the valid range; dashed: the clean tolerance {TOL_2:g} (P3)",
    )
    from matplotlib.patches import Patch

    ax.legend(
        handles=[Patch(color=v, label=k) for k, v in colours.items()], fontsize=8, loc="upper right"
    )
    ax.grid(True, axis="x", alpha=0.3)
    return fig


def figures(report: SensitivityReport) -> list[tuple[str, str, Figure]]:
    """(file name, caption, figure) of every figure of the report."""
    out = [
        (
            f"sensitivity_{st.key}.png",
            f"{st.title}: μ_err against slip angle",
            study_figure(st, report),
        )
        for st in report.studies
    ]
    out.append(
        (
            "sensitivity_combined.png",
            "Acceptance scenario: chain off, superposition, chain on",
            combined_figure(report),
        )
    )
    out.append(
        (
            "sensitivity_overview.png",
            "Worst error in the valid range, every case",
            overview_figure(report),
        )
    )
    return out
