"""The combined-slip table of docs/combined-slip.md: mu error under drive and brake force.

    .venv/bin/python bench/combined_slip.py            # faithful preset, both carcass options

Prints, per |Fx|/Fz level, the largest noise-free |mu error| over VALID points (estimator
VALID, |alpha| >= 0.5 deg, |Fx| <= 0.3 mu_est Fz) without and with the correction, as a
fraction of the E2 bound max(0.02, 0.05 mu), and the default fx_max (sim.combined). No
timing, no asserts: tests/test_combined_slip.py checks a reduced grid.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tiremu.sim.combined import (
    CombinedTable,
    combined_table,
    fx_induced,
    fx_max,
    worst_by_level,
)
from tiremu.sim.presets import load_preset
from tiremu.sim.ring import RingCarcass


def _worst_abs(t: CombinedTable, err: np.ndarray, valid: np.ndarray, level: float) -> float:
    sel = np.isclose(np.abs(t.fx_ratio), level) & valid
    return float(np.max(np.abs(err[sel]))) if sel.any() else float("nan")


def table(t: CombinedTable, induced: bool) -> list[str]:
    """Markdown rows: level, max |err| raw / corrected [and the Fx-induced part], bound ratios."""
    levels = np.unique(np.abs(t.grid.fx_ratio))
    raw_r = worst_by_level(t, t.err_raw, t.valid_raw)
    cor_r = worst_by_level(t, t.err_cor, t.valid_cor)
    both = t.valid_raw & t.valid_cor
    head = "| abs(Fx)/Fz | max err, raw | max err, corrected | raw / bound | corrected / bound |"
    rows = [head + (" Fx-induced raw | Fx-induced corrected |" if induced else "")]
    rows.append("|---" * (7 if induced else 5) + "|")
    di_raw, di_cor = fx_induced(t, t.err_raw), fx_induced(t, t.err_cor)
    for lv, rr, cr in zip(levels, raw_r, cor_r, strict=True):
        line = (
            f"| {lv:.3f} | {_worst_abs(t, t.err_raw, t.valid_raw, lv):.3f} "
            f"| {_worst_abs(t, t.err_cor, t.valid_cor, lv):.3f} | {rr:.2f} | {cr:.2f} |"
        )
        if induced:
            line += (
                f" {_worst_abs(t, di_raw, both, lv):.3f} | {_worst_abs(t, di_cor, both, lv):.3f} |"
            )
        rows.append(line)
    return rows


def main() -> None:
    preset = load_preset("faithful")
    a = combined_table(preset)
    print("Option A (lumped carcass, the faithful preset), 2.4 bar")
    print("\n".join(table(a, induced=False)))
    print(f"fx_max = {fx_max(a):g} with fx_rel = {a.grid.fx_rel:g}")
    for rel in (0.2, 0.15):
        print(f"fx_max = {fx_max(a.regated(rel)):g} with fx_rel = {rel:g}")
    levels = np.unique(np.abs(a.grid.fx_ratio))
    for mu in a.grid.mu0:
        sel = a.valid_cor & np.isclose(a.mu0, mu)
        worst = [_worst_abs(a, a.err_cor, sel, lv) for lv in levels]
        print(f"  mu0 = {mu:g}: corrected max |err| by level", np.round(worst, 3))
    b = combined_table(preset, options=preset.options.with_(ring=RingCarcass()))
    print("\nOption B (ring beam scaled to KCL), 2.4 bar")
    print("\n".join(table(b, induced=True)))


if __name__ == "__main__":
    main()
