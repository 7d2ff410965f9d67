"""demo.png: per wheel, the estimate by quality against the true mu over the marked surfaces,
and the slip angle against the service's slip-angle floor."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiremu.replay.estimate_plot import QUALITY_COLOURS
from tiremu.sim.scenarios import Surface

SURFACE_COLOURS = {"dry": "#e9dcc3", "wet": "#cfe3f3", "icy": "#eef6fb"}


def plot_demo(
    path: Path,
    wheels: dict[str, dict[str, NDArray[Any]]],
    surfaces: Mapping[str, Sequence[Surface]],
    alpha_min_deg: float,
    title: str,
) -> None:
    """``wheels``: wheel -> t_s, mu (NaN where none), quality (names), mu_true and
    slip_true_deg at t_s; ``surfaces``: wheel -> its stretches in driving order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        2 * len(wheels),
        1,
        figsize=(12, 6.0 * len(wheels)),
        sharex=True,
        squeeze=False,
        gridspec_kw={"height_ratios": [2.2, 1.0] * len(wheels)},
    )
    for row, (wheel, d) in enumerate(wheels.items()):
        ax_mu, ax_slip = axes[2 * row, 0], axes[2 * row + 1, 0]
        for s in surfaces[wheel]:
            end = min(s.end, float(d["t_s"][-1])) if d["t_s"].size else s.end
            for ax in (ax_mu, ax_slip):
                ax.axvspan(s.start, end, color=SURFACE_COLOURS.get(s.name, "0.95"), zorder=0)
            ax_mu.text(
                (s.start + end) / 2,
                1.5,
                f"{s.name}: mu {s.mu:.2f}, a_y {s.a_y:g} m/s²",
                ha="center",
                va="top",
                fontsize=10,
            )
        q = np.asarray(d["quality"])
        ax_mu.plot(d["t_s"], d["mu_true"], "k-", lw=1.2, label="true mu (model)")
        for name, colour in QUALITY_COLOURS.items():
            sel = q == name
            if sel.any():
                ax_mu.plot(d["t_s"][sel], d["mu"][sel], ".", ms=2.5, color=colour, label=name)
        ax_mu.set_ylim(0, 1.6)
        ax_mu.set_ylabel("mu [-]")
        ax_mu.set_title(f"{wheel}: the estimate following each change of surface")
        ax_mu.legend(loc="center right", fontsize=8, markerscale=3)
        ax_slip.plot(
            d["t_s"], np.abs(d["slip_true_deg"]), color="0.3", lw=1.0, label="|slip angle|"
        )
        ax_slip.axhline(
            alpha_min_deg,
            color="tab:red",
            ls="--",
            lw=0.9,
            label=f"the service's slip-angle floor ({alpha_min_deg:g}°)",
        )
        ax_slip.set_ylim(0, max(4.0, float(np.nanmax(np.abs(d["slip_true_deg"]))) * 1.15))
        ax_slip.set_ylabel("|slip angle| [deg]")
        ax_slip.legend(loc="upper right", fontsize=8)
        for ax in (ax_mu, ax_slip):
            ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("drive time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
