"""The figure of ``tiremu estimate --plot``: the estimate with its quality against time and
against slip angle (like the paper's Fig 7), with the truth where the log has it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

QUALITY_COLOURS = {
    "VALID": "tab:green",
    "FULL_SLIDING": "tab:blue",
    "HELD_LOW_EXCITATION": "tab:orange",
    "HELD_INPUT_TIMEOUT": "tab:red",
    "HELD_INPUT_INVALID": "tab:red",
    "BUS_FAULT": "tab:purple",
}


def plot_estimates(
    path: Path,
    wheels: dict[str, dict[str, NDArray[Any]]],
    title: str,
    alpha_min_deg: float,
) -> None:
    """``wheels``: wheel -> t_s (s, or datetime64 wall-clock time), mu (NaN where not
    available), quality (names), slip_deg,
    and optionally mu_true, slip_true_deg; ``alpha_min_deg``: the slip-angle floor shaded
    (docs/excitation.md)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(wheels), 2, figsize=(13, 4.2 * len(wheels)), squeeze=False)
    for row, (wheel, d) in enumerate(wheels.items()):
        ax_t, ax_a = axes[row]
        q = np.asarray(d["quality"])
        for name, colour in QUALITY_COLOURS.items():
            sel = q == name
            if sel.any():
                ax_t.plot(d["t_s"][sel], d["mu"][sel], ".", ms=2.5, color=colour, label=name)
                if name in ("VALID", "FULL_SLIDING"):
                    ax_a.plot(
                        np.abs(d["slip_deg"][sel]),
                        d["mu"][sel],
                        ".",
                        ms=2.5,
                        color=colour,
                        label=f"estimate ({name})",
                    )
        if "mu_true" in d:
            ax_t.plot(d["t_s"], d["mu_true"], "k-", lw=1.2, label="true mu (model)")
            order = np.argsort(np.abs(d["slip_true_deg"]))
            ax_a.plot(
                np.abs(d["slip_true_deg"])[order],
                d["mu_true"][order],
                "k-",
                lw=1.2,
                label="true mu (model)",
            )
        slip = d.get("slip_true_deg", d["slip_deg"])
        ax_s = ax_t.twinx()
        ax_s.plot(d["t_s"], np.abs(slip), color="0.55", lw=0.8, ls="--")
        ax_s.set_ylabel("|slip angle| [deg] (dashed)", color="0.4")
        ax_s.set_ylim(0, max(8.0, float(np.nanmax(np.abs(slip))) * 1.1 if slip.size else 8.0))
        if np.issubdtype(np.asarray(d["t_s"]).dtype, np.datetime64):  # wall-clock time
            import matplotlib.dates as mdates

            locator = mdates.AutoDateLocator()  # type: ignore[no-untyped-call]
            ax_t.xaxis.set_major_locator(locator)
            formatter = mdates.ConciseDateFormatter(locator)  # type: ignore[no-untyped-call]
            ax_t.xaxis.set_major_formatter(formatter)
            ax_t.set_xlabel("time (UTC)")
        else:
            ax_t.set_xlabel("time [s]")
        ax_t.set_ylabel("mu [-]")
        ax_t.set_title(f"{wheel}: estimate by quality against time")
        ax_a.set_xlabel("|slip angle| [deg]")
        ax_a.set_ylabel("mu [-]")
        ax_a.axvspan(0, alpha_min_deg, color="0.9", label=f"below the {alpha_min_deg:g} deg floor")
        ax_a.set_title(f"{wheel}: estimate against slip angle (cf. paper Fig 7)")
        for ax in (ax_t, ax_a):
            ax.grid(True, alpha=0.3)
            ax.set_ylim(0, 1.6)
            ax.legend(loc="lower right", fontsize=8, markerscale=3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
