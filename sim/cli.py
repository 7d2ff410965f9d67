"""``tiremu sim``: slip-angle sweeps to CSV/Parquet, the paper's assessment and the input-chain
sensitivity study, with figures.

This is the only layer of sim/ that touches files. Bad input becomes a one-line UsageError.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from tiremu.common.exit_codes import OK, UsageError
from tiremu.common.outputs import add_force_argument, check_output
from tiremu.common.progress import Progress, add_quiet_argument
from tiremu.sim.errors import ConvergenceError, ParameterError
from tiremu.sim.presets import Preset, load_preset, parse_wear, preset_names


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Subcommands ``sweep``, ``assess``, ``sensitivity`` and ``envelope``."""
    sub = parser.add_subparsers(dest="sim_command", metavar="SUBCOMMAND", required=True)
    sw = sub.add_parser("sweep", help="slip-angle sweeps by pressure, wear and preset")
    sw.add_argument(
        "--preset",
        nargs="+",
        default=["paper"],
        help=f"names ({', '.join(preset_names())}) or TOML files",
    )
    sw.add_argument("--pressure", nargs="+", type=float, default=[2.0, 2.4, 2.8], help="bar")
    sw.add_argument(
        "--wear", nargs="+", default=["new", "worn"], help="new, worn or a fraction 0..1"
    )
    sw.add_argument("--alpha-min", type=float, default=0.0, help="deg")
    sw.add_argument("--alpha-max", type=float, default=15.0, help="deg")
    sw.add_argument("--alpha-step", type=float, default=0.05, help="deg")
    sw.add_argument("--fz", type=float, default=None, help="vertical load [N] (preset default)")
    sw.add_argument("--speed", type=float, default=None, help="contact-centre speed [m/s]")
    sw.add_argument("--mu0", type=float, default=None, help="friction level of the new tyre")
    sw.add_argument("--extrapolate", action="store_true", help="allow pressures outside Table 1")
    sw.add_argument("--format", choices=("csv", "parquet"), default=None, help="default: by suffix")
    sw.add_argument("-o", "--output", default="-", help="output file, '-' for CSV on stdout")
    add_force_argument(sw)
    add_quiet_argument(sw)
    asm = sub.add_parser("assess", help="the paper's assessment: figures, summary.json, report.md")
    asm.add_argument("--preset", default="paper", help="preset name or TOML file")
    asm.add_argument("-o", "--output", required=True, help="output directory")
    asm.add_argument("--no-figures", action="store_true", help="only summary.json and report.md")
    add_quiet_argument(asm)
    sen = sub.add_parser(
        "sensitivity", help="estimation error versus slip when input-chain parameters are wrong"
    )
    sen.add_argument("-o", "--output", required=True, help="output directory")
    sen.add_argument("--no-figures", action="store_true", help="only summary.json")
    add_quiet_argument(sen)
    env = sub.add_parser(
        "envelope",
        help="the operating envelope through the service's core: coverage and error heat maps, "
        "checks E1-E6 (docs/envelope.md)",
    )
    env.add_argument("-o", "--output", required=True, help="output directory")
    env.add_argument("--quick", action="store_true", help="a small sub-grid (about a minute)")
    env.add_argument("--workers", type=int, default=None, help="processes (default: up to 2)")
    env.add_argument("--no-figures", action="store_true", help="only summary.json and report.md")
    add_quiet_argument(env)


def run(args: argparse.Namespace) -> int:
    """Dispatch to the subcommand; map parameter and convergence errors to UsageError."""
    try:
        if args.sim_command == "sweep":
            return _sweep(args)
        if args.sim_command == "sensitivity":
            return _sensitivity(args)
        if args.sim_command == "envelope":
            return _envelope(args)
        return _assess(args)
    except (ParameterError, ConvergenceError) as err:
        raise UsageError(str(err)) from err


def _alpha_grid(args: argparse.Namespace) -> np.ndarray:
    lo, hi, step = args.alpha_min, args.alpha_max, args.alpha_step
    if not (np.isfinite([lo, hi, step]).all() and step > 0 and lo <= hi):
        raise UsageError("need --alpha-step > 0 and --alpha-min <= --alpha-max")
    if max(abs(lo), abs(hi)) >= 89.0:
        raise UsageError("slip angles must lie within +-89 deg")
    n = int(np.floor((hi - lo) / step + 1e-9)) + 1
    if n > 1_000_000:
        raise UsageError(f"the slip-angle grid has {n} points; use a larger --alpha-step")
    return np.asarray(np.radians(np.round(lo + step * np.arange(n), 10)), dtype=np.float64)


def _check_inputs(args: argparse.Namespace) -> None:
    if args.fz is not None and not args.fz > 0:
        raise UsageError(f"--fz must be a positive load in N, got {args.fz:g}")
    if args.speed is not None and not args.speed > 0:
        raise UsageError(f"--speed must be > 0 m/s, got {args.speed:g}")
    if args.mu0 is not None and not args.mu0 > 0:
        raise UsageError(f"--mu0 must be > 0, got {args.mu0:g}")
    for w in args.wear:
        parse_wear(w)


def _sweep(args: argparse.Namespace) -> int:
    _check_inputs(args)
    if args.output != "-":
        presets_read = [Path(p) for p in args.preset if Path(p).is_file()]
        check_output(Path(args.output), presets_read, force=args.force)
    alpha = _alpha_grid(args)
    wears = [w if w in ("new", "worn") else parse_wear(w) for w in args.wear]
    presets: list[Preset] = [load_preset(p) for p in args.preset]
    tables = []
    with Progress(enabled=not args.quiet) as progress:
        progress.phase("sweeping", total=len(presets), unit="presets")
        for k, preset in enumerate(presets):
            tables.append(_one_sweep(args, preset, alpha, wears))
            progress.update(k + 1, len(presets))
    columns = {k: np.concatenate([t[k] for t in tables]) for k in tables[0]}
    fmt = args.format or ("parquet" if str(args.output).endswith(".parquet") else "csv")
    _write_table(columns, args.output, fmt)
    return OK


def _one_sweep(
    args: argparse.Namespace, preset: Preset, alpha: np.ndarray, wears: list[Any]
) -> dict[str, np.ndarray]:
    from tiremu.sim.sweep import cases_of, run_sweep
    from tiremu.sim.table import sweep_columns

    return sweep_columns(
        run_sweep(
            preset,
            cases_of(args.pressure, wears),
            alpha,
            fz=args.fz,
            v_c=args.speed,
            mu0=args.mu0,
            extrapolate=args.extrapolate,
        )
    )


def _write_table(columns: dict[str, np.ndarray], output: str, fmt: str) -> None:
    if fmt == "parquet":
        if output == "-":
            raise UsageError("Parquet output needs a file name (-o FILE.parquet)")
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise UsageError("Parquet output needs pyarrow (pip install tiremu[parquet])") from None
        pq.write_table(pa.table({k: pa.array(v) for k, v in columns.items()}), output)
        return
    names = list(columns)
    rows = zip(*(columns[k].tolist() for k in names), strict=True)
    if output == "-":
        _write_csv(sys.stdout, names, rows)
        return
    try:
        with open(output, "w", newline="") as f:
            _write_csv(f, names, rows)
    except OSError as err:
        raise UsageError(f"cannot write {output}: {err.strerror}") from err


def _write_csv(f: Any, names: list[str], rows: Any) -> None:
    w = csv.writer(f)
    w.writerow(names)
    for row in rows:
        w.writerow([f"{v:.10g}" if isinstance(v, float) else v for v in row])


def _output_dir(path: str) -> Path:
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"cannot create {out}: {err.strerror}") from err
    return out


def _sensitivity(args: argparse.Namespace) -> int:
    from tiremu.sim.sensitivity import run_sensitivity, summary

    out = _output_dir(args.output)
    with Progress(enabled=not args.quiet) as progress:
        progress.phase("sweeping the faults and the acceptance scenario", unit="")
        report = run_sensitivity()
        if not args.no_figures:
            from tiremu.sim.sensitivity_figures import figures

            progress.phase("figures", unit="")
            for file, _caption, fig in figures(report):
                fig.savefig(out / file, dpi=110)
    data = summary(report)
    (out / "summary.json").write_text(json.dumps(data, indent=2) + "\n")
    must_fail = [c["name"] for c in data["checks"] if not c["pass"]]
    verdict = "pass" if data["compensated_pass"] else "FAIL"
    print(
        f"{out}: {len(data['checks'])} cases; compensated and clean cases {verdict}; "
        f"{len(must_fail)} outside the clean tolerance (ignored or wrong parameters)"
    )
    return 0 if data["compensated_pass"] else 1


def _assess(args: argparse.Namespace) -> int:
    from tiremu.sim.assessment import assess, summary
    from tiremu.sim.report import report_markdown

    preset = load_preset(args.preset)
    out = _output_dir(args.output)
    figures: list[tuple[str, str]] = []
    with Progress(enabled=not args.quiet) as progress:
        progress.phase("sweeping and estimating the Table 1 cases", unit="")
        result = assess(preset)
        if not args.no_figures:
            from tiremu.sim.figures import FIGURES

            progress.phase("figures", total=len(FIGURES), unit="figures")
            for k, (file, caption, make) in enumerate(FIGURES):
                fig = make(result.evaluation)
                fig.savefig(out / file, dpi=110)
                figures.append((file, caption))
                progress.update(k + 1, len(FIGURES))
    data = summary(result)
    (out / "summary.json").write_text(json.dumps(data, indent=2) + "\n")
    (out / "report.md").write_text(report_markdown(data, figures) + "\n")
    failed = [c["name"] for c in data["checks"] if not c["pass"]]
    print(f"{out}: {len(data['checks'])} checks, {len(failed)} failed {' '.join(failed)}".rstrip())
    return OK


def _envelope(args: argparse.Namespace) -> int:
    import time

    from tiremu.sim.envelope import build_jobs, full_grid, quick_grid, run_jobs, scenario_jobs
    from tiremu.sim.envelope_checks import summary
    from tiremu.sim.envelope_report import report_markdown

    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    out = _output_dir(args.output)
    start = time.monotonic()
    grid = quick_grid() if args.quick else full_grid()
    figures: list[tuple[str, str]] = []
    with Progress(enabled=not args.quiet) as progress:
        # a log (no terminal) gets a line every 5 % of a run that takes up to an hour
        lines = not progress.enabled and not args.quiet
        if lines:
            print("tiremu sim envelope: solving the grid's steady states...", file=sys.stderr)
        progress.phase("solving the grid's steady states", unit="")
        jobs = build_jobs(grid) + ([] if args.quick else scenario_jobs())
        progress.phase("drives through the core", total=len(jobs), unit="drives")

        def done_so_far(done: int, total: int) -> None:
            progress.update(done, total)
            if lines and (done == total or done % max(total // 20, 1) == 0):
                print(f"  {done}/{total} drives through the core", file=sys.stderr)

        runs = run_jobs(jobs, args.workers, done_so_far)
        progress.phase("checks", unit="")
        data = summary(runs, args.quick)
        data["runtime_s"] = round(time.monotonic() - start, 1)
        if not args.no_figures:
            from tiremu.sim.envelope_figures import figures as make_figures

            progress.phase("figures", unit="")
            for file, caption, fig in make_figures(runs, data):
                fig.savefig(out / file, dpi=110)
                figures.append((file, caption))
    (out / "summary.json").write_text(json.dumps(data, indent=2) + "\n")
    (out / "report.md").write_text(report_markdown(data, figures) + "\n")
    failed = [c["name"] for c in data["checks"] if not c["pass"]]
    print(
        f"{out}: {len(data['checks'])} checks in {data['runtime_s']:.0f} s, {len(failed)} failed"
        + (": " + "; ".join(failed) if failed else "")
    )
    return OK
