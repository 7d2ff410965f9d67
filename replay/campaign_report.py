"""The campaign report of a ``tiremu batch`` dataset: ``DATASET/report/summary.parquet``
and ``report.md`` with its figures (docs/campaign.md, "Report").

summary.parquet has one row per log and wheel over all of the log (``surface_mu`` null)
and, where the log has ground truth (its ``.truth.csv``), one per log, wheel and surface
(the true mu rounded to 0.1): duration, frames, ticks, the share of the ticks in each
quality state, and the 5/50/95 % quantiles of mu over the VALID ticks. A failed log has
one row with its error and no wheel.
"""

from __future__ import annotations

import datetime as dt
import os
from pathlib import Path
from typing import Any, Final

import numpy as np

from tiremu.dbc.quality import Quality
from tiremu.replay import dataset
from tiremu.replay import truth as truth_io

QUANTILES: Final = (0.05, 0.5, 0.95)
SURFACE_STEP: Final = 0.1
FIGURES: Final = ("mu_by_vehicle.png", "coverage.png")


def build_summary(root: Path, kind: str = "estimates") -> list[dict[str, Any]]:
    """The summary rows (see the module docstring) of every done and failed log."""

    done, failed = dataset.markers(root, kind)
    rows: list[dict[str, Any]] = []
    for m in done:
        cols = _log_columns(root, m, ("t_s", "wheel", "mu", "quality"))
        base = {k: m.get(k) for k in ("vehicle", "log", "source", "frames", "duration_s")}
        base |= {"date": m["partition"].split("date=")[1].split("/")[0], "error": None}
        base["wall_start_s"] = m.get("wall_start_s")
        truth_path = truth_io.sibling_csv(Path(m["source"]))
        truth = truth_io.read_csv(truth_path) if truth_path.is_file() else {}
        for wheel in dict.fromkeys(cols["wheel"].tolist()):
            sel = cols["wheel"] == wheel
            t, mu, q = cols["t_s"][sel], cols["mu"][sel].astype(float), cols["quality"][sel]
            rows.append(base | {"wheel": wheel, "surface_mu": None} | _stats(mu, q))
            true = truth_io.at(truth, wheel, t)
            if true is None:
                continue
            surface = np.round(true["mu"] / SURFACE_STEP) * SURFACE_STEP
            for s in np.unique(surface):
                on = surface == s
                rows.append(
                    base
                    | {"wheel": wheel, "surface_mu": round(float(s), 3)}
                    | _stats(mu[on], q[on])
                )
    for f in failed:
        source = Path(f.get("source", "?"))
        rows.append(
            {"vehicle": None, "log": source.name, "source": str(source), "error": f.get("error")}
        )
    return rows


def _log_columns(root: Path, marker: dict[str, Any], names: tuple[str, ...]) -> dict[str, Any]:
    """Columns of one log's parts as numpy arrays (empty for a log without rows)."""
    import pyarrow.parquet as pq

    parts = sorted((root / marker["partition"]).glob("part-*.parquet"))
    if not parts:
        return {n: np.empty(0, float if n in ("t_s", "mu") else object) for n in names}
    table = pq.read_table(parts, columns=list(names))
    return {n: table.column(n).to_numpy(zero_copy_only=False) for n in names}


def _stats(mu: np.ndarray, quality: np.ndarray) -> dict[str, Any]:
    n = int(quality.size)
    out: dict[str, Any] = {"ticks": n}
    for state in Quality:
        out[f"share_{state.name.lower()}"] = float((quality == state.name).sum() / n) if n else 0.0
    valid = mu[(quality == Quality.VALID.name) & np.isfinite(mu)]
    out["valid_ticks"] = int(valid.size)
    for p in QUANTILES:
        out[f"mu_p{round(p * 100):02d}"] = float(np.quantile(valid, p)) if valid.size else None
    return out


def write_report(root: Path, kind: str = "estimates") -> Path:
    """Write ``root/report/`` (summary.parquet, report.md, figures); returns report.md."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = build_summary(root, kind)
    out = root / "report"
    out.mkdir(parents=True, exist_ok=True)
    names = list(dict.fromkeys(k for r in rows for k in r))
    table = pa.table({n: [r.get(n) for r in rows] for n in names}) if rows else pa.table({})
    tmp = out / ".summary.parquet.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, out / "summary.parquet")
    figures = _figures(root, out, rows)
    md = out / "report.md"
    tmp_md = out / ".report.md.tmp"
    tmp_md.write_text(_markdown(rows, figures))
    os.replace(tmp_md, md)
    return md


def _markdown(rows: list[dict[str, Any]], figures: list[str]) -> str:
    ok = [r for r in rows if r.get("error") is None and r.get("surface_mu") is None]
    failed = [r for r in rows if r.get("error") is not None]
    logs = {(r["vehicle"], r["log"]): r for r in ok}
    driven = sum(r["duration_s"] or 0.0 for r in logs.values())
    lines = [
        "# Campaign report",
        "",
        f"{len(logs)} logs estimated, {len(failed)} failed; "
        f"{driven:.0f} s of driving. Per-log figures are in summary.parquet.",
        "",
        "## mu over the VALID ticks",
        "",
        "| vehicle | log | wheel | VALID share | mu p05 | mu p50 | mu p95 |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in ok:
        q = [("-" if r[k] is None else f"{r[k]:.3f}") for k in ("mu_p05", "mu_p50", "mu_p95")]
        lines.append(
            f"| {r['vehicle']} | {r['log']} | {r['wheel']} | {r['share_valid']:.0%} | "
            + " | ".join(q)
            + " |"
        )
    lines += ["", *(f"![{f}]({f})" for f in figures), "", "## Failed logs", ""]
    lines += [f"- `{r['source']}`: {r['error']}" for r in failed] or ["none"]
    return "\n".join(lines) + "\n"


def _figures(root: Path, out: Path, rows: list[dict[str, Any]]) -> list[str]:
    """The figures (none without matplotlib or estimates): mu per vehicle and wheel,
    coverage in time."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.dates as mdates
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    done, _ = dataset.markers(root, "estimates")
    groups: dict[str, list[np.ndarray]] = {}
    for m in done:
        cols = _log_columns(root, m, ("wheel", "mu", "quality"))
        wheel, mu = cols["wheel"], cols["mu"].astype(float)
        valid = (cols["quality"] == Quality.VALID.name) & np.isfinite(mu)
        for w in np.unique(wheel):
            groups.setdefault(f"{m['vehicle']} {w}", []).append(mu[valid & (wheel == w)])
    if not groups:
        return []
    fig, ax = plt.subplots(figsize=(8, 4))
    labels = sorted(groups)
    ax.boxplot([np.concatenate(groups[k]) for k in labels], tick_labels=labels)
    ax.set_ylabel("mu (VALID ticks)")
    ax.set_title("mu per vehicle and wheel")
    fig.tight_layout()
    fig.savefig(out / FIGURES[0])
    plt.close(fig)
    ok = [r for r in rows if r.get("error") is None and r.get("surface_mu") is None]
    fig, ax = plt.subplots(figsize=(8, 1 + 0.3 * len(ok)))
    for i, r in enumerate(ok):
        wall = dt.datetime.fromtimestamp(r["wall_start_s"] or 0.0, dt.UTC)
        start = mdates.date2num(wall)  # type: ignore[no-untyped-call]
        width = (r["duration_s"] or 0.0) / 86400.0  # date numbers are days
        ax.barh(i, width, left=start, color=plt.cm.viridis(r["share_valid"]))
    ax.set_yticks(range(len(ok)), [f"{r['vehicle']} {r['log']} {r['wheel']}" for r in ok])
    ax.xaxis_date()
    fig.autofmt_xdate()
    ax.set_xlabel("wall time (UTC); colour: VALID share (dark: none, yellow: all)")
    ax.set_title("coverage over time")
    fig.tight_layout()
    fig.savefig(out / FIGURES[1])
    plt.close(fig)
    return list(FIGURES)
