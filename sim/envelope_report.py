"""The envelope report as Markdown text (the CLI writes it next to summary.json)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from tiremu.sim.report import check_table, fmt


def report_markdown(summary: dict[str, Any], figures: Sequence[tuple[str, str]]) -> str:
    """The checks, the configurations compared, the combined-slip and tracking tables, and
    the figures (file, caption); docs/envelope.md says how to read them."""
    lines = [
        f"# Operating envelope ({summary['grid']} grid)",
        "",
        "mu_err = mu_actual - mu_estimate, mu_actual the friction at the actual sliding speed; "
        "every point is a drive through the service's core (docs/envelope.md).",
        f"Checks E1-E6 all pass: **{summary['all_pass']}**.",
        "",
        *check_table(summary["checks"], [("check", "name"), ("finding", "finding")]),
    ]
    lines += [
        "",
        "## Configurations",
        "",
        "| name | overrides | not in the config |",
        "|---|---|---|",
    ]
    for name, c in summary["configs"].items():
        over = ", ".join(f"{k} = {v}" for k, v in c["overrides"].items()) or "(shipped defaults)"
        lines.append(f"| {name} | {over} | {', '.join(c['not_in_config']) or '-'} |")
    cs = summary["combined_slip"]
    lines += [
        "",
        "## Combined slip (faithful)",
        "",
        f"fx_max from the envelope: **{fmt(cs['fx_max'])}**.",
        "",
        "| abs Fx/Fz | corrected: worst noise-free err / E2 bound "
        "| uncorrected (old): p99 abs err |",
        "|---|---|---|",
    ]
    for lvl, v in cs["corrected_worst_err_over_bound"].items():
        lines.append(f"| {lvl} | {fmt(v)} | {fmt(cs['uncorrected_p99_abs_err'].get(lvl))} |")
    lines += ["", "## Tracking (E6) and transient sine steer", ""]
    for k, v in summary["tracking"].items():
        lines.append(
            f"- {k}: first close VALID after {fmt(v['first_close_valid_s'])} s, "
            f"{v['stray_valid_ticks']} stray VALID ticks"
        )
    for k, v in summary["transient_sine_steer"].items():
        lines.append(
            f"- sine {k}: {v['valid_ticks']} VALID ticks, p99 abs err "
            f"{fmt(v['p99_abs_err'])}, rms {fmt(v['rms_err'])}"
        )
    lines += ["", "## Figures", ""]
    for file, caption in figures:
        lines += [f"### {caption}", "", f"![{caption}]({file})", ""]
    return "\n".join(lines)
