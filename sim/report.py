"""The assessment report as Markdown text (the CLI writes it next to the figures)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


def fmt(value: Any) -> str:
    """A measured value as the reports print it (floats to 4 significant digits)."""
    if isinstance(value, list):
        return ", ".join(fmt(v) for v in value)
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def check_table(checks: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str]]) -> list[str]:
    """A summary's ``checks`` as Markdown table lines: the ``(header, key)`` text columns,
    then measured, bound and pass (the ``sim assess`` and ``sim envelope`` layout)."""
    head = [h for h, _ in columns] + ["measured", "bound", "pass"]
    lines = [f"| {' | '.join(head)} |", "|" + "---|" * len(head)]
    for c in checks:
        cells = [str(c[k]) for _, k in columns]
        cells += [fmt(c["measured"]), str(c["bound"]), "yes" if c["pass"] else "**no**"]
        lines.append(f"| {' | '.join(cells)} |")
    return lines


def report_markdown(summary: dict[str, Any], figures: Sequence[tuple[str, str]]) -> str:
    """Markdown with the check table, the case table and the figures (file, caption)."""
    lines = [
        f"# TreadSim assessment: preset `{summary['preset']}`",
        "",
        f"Estimator trail form: `{summary['trail_form']}`; mu_err = mu_act - mu_est (paper eq 6).",
        f"All checks pass: **{summary['all_pass']}**.",
        "",
        "## Checks (docs/model.md 3.1, 3.2)",
        "",
        *check_table(
            summary["checks"], [("check", "name"), ("preset", "preset"), ("finding", "finding")]
        ),
    ]
    lines += [
        "",
        "## Cases",
        "",
        "| case | a model [mm] | a estimator [mm] | C_Fa [kN/rad] | C_Ma [Nm/rad] | t0 [mm] "
        "| peak Fy/Fz | peak abs Mz [Nm] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in summary["cases"]:
        lines.append(
            f"| {c['case']} | {1e3 * c['a_model_m']:.1f} | {1e3 * c['a_estimator_m']:.1f} "
            f"| {c['C_Falpha_kN_per_rad']:.1f} | {c['C_Malpha_Nm_per_rad']:.0f} | {c['t0_mm']:.2f} "
            f"| {c['peak_Fy_over_Fz']:.3f} | {c['peak_abs_Mz_Nm']:.1f} |"
        )
    lines += [
        "",
        "## Pressure-corrected estimator (docs/model.md 1.7), max |mu_err| by slip range [deg]",
        "",
        "| case | range | plain | corrected |",
        "|---|---|---|---|",
    ]
    for case, ranges in summary["corrected_estimator_max_abs_err"].items():
        for rng, v in ranges.items():
            lines.append(f"| {case} | {rng} | {v['plain']:.3f} | {v['corrected']:.3f} |")
    lines += ["", "## Figures", ""]
    for file, caption in figures:
        lines += [f"### {caption}", "", f"![{caption}]({file})", ""]
    return "\n".join(lines)
