"""``tiremu mu``: the estimator for forces from any source (values or a CSV file)."""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
from pathlib import Path
from typing import TextIO

import numpy as np
from numpy.typing import NDArray

from tiremu.common.exit_codes import OK, UsageError
from tiremu.common.outputs import add_force_argument, check_output
from tiremu.estimator import Estimate, EstimatorConfig, estimate
from tiremu.estimator.axes import AxisMap
from tiremu.estimator.corrected import estimate_skewed
from tiremu.estimator.status import Status

INPUT_COLUMNS = ("Fy", "Fz", "Mz", "a")
OUTPUT_COLUMNS = ("mu", "lambda", "x_pa", "status", "mu_std")
CONVENTIONS = ("iso", "sae", "pacejka")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Estimate the friction potential mu from Fy, Fz, Mz and the contact half-length a "
        "(paper eqs 1-4). Values are in the chosen axis convention (default ISO 8855: Fz > 0 "
        "under load; in SAE J670 z points down, so Fz < 0 under load)."
    )
    single = parser.add_argument_group("one operating point")
    single.add_argument("--fy", type=float, help="lateral force Fy [N]")
    single.add_argument("--fz", type=float, help="vertical load Fz [N]")
    single.add_argument("--mz", type=float, help="aligning moment Mz [Nm]")
    single.add_argument("--a", type=float, help="contact half-length a [m]")
    single.add_argument(
        "--epsilon",
        type=float,
        default=0.0,
        help="pressure skew of the corrected estimator (docs/model.md 1.7); 0 = eqs 1-4",
    )
    batch = parser.add_argument_group("a CSV file")
    batch.add_argument(
        "--csv",
        type=Path,
        metavar="IN.csv",
        help="input with columns Fy,Fz,Mz,a (optional epsilon)",
    )
    batch.add_argument(
        "-o",
        "--output",
        type=Path,
        metavar="OUT.csv",
        help="output CSV: the input columns plus mu,lambda,x_pa,status,mu_std "
        "(default: standard output)",
    )
    add_force_argument(batch)
    parser.add_argument(
        "--convention",
        choices=CONVENTIONS,
        default="iso",
        help="axis convention of the inputs (default: iso)",
    )
    parser.add_argument(
        "--trail-form",
        choices=("sign-aware", "magnitude"),
        default="sign-aware",
        help="x_pa = -Mz/(a Fy) (sign-aware, default) or |Mz|/(a|Fy|) (the paper's)",
    )


def run(args: argparse.Namespace) -> int:
    config = EstimatorConfig(trail_form=args.trail_form)
    axes = AxisMap.named(args.convention)
    if args.csv is not None:
        if any(v is not None for v in (args.fy, args.fz, args.mz, args.a)):
            raise UsageError("give either --csv or --fy/--fz/--mz/--a, not both")
        if args.output is not None:
            check_output(args.output, [args.csv], force=args.force)
        return _run_csv(args.csv, args.output, axes, config)
    missing = [f"--{n}" for n in ("fy", "fz", "mz", "a") if getattr(args, n) is None]
    if missing:
        raise UsageError(f"missing {', '.join(missing)} (or use --csv IN.csv)")
    fy, fz, mz = _to_internal(axes, np.array([args.fy]), np.array([args.fz]), np.array([args.mz]))
    result = _estimate(fy, fz, mz, np.array([args.a]), np.array([args.epsilon]), config)
    for name, value in zip(OUTPUT_COLUMNS, _row_fields(result, 0), strict=True):
        print(f"{name:8s} {value if value else 'nan'}")
    return OK


def _to_internal(
    axes: AxisMap, fy: NDArray[np.float64], fz: NDArray[np.float64], mz: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    internal = axes.apply({"fy": fy, "fz": fz, "mz": mz})
    return internal["fy"], internal["fz"], internal["mz"]


def _estimate(
    fy: NDArray[np.float64],
    fz: NDArray[np.float64],
    mz: NDArray[np.float64],
    a: NDArray[np.float64],
    epsilon: NDArray[np.float64],
    config: EstimatorConfig,
) -> Estimate:
    """eqs 1-4 where epsilon is 0, the corrected estimator (docs/model.md 1.7) per distinct
    epsilon."""
    result = estimate(fy, fz, mz, a, config)
    bad_eps = ~np.isfinite(epsilon) | (np.abs(epsilon) >= 1.0 / 3.0)
    for eps in np.unique(epsilon[~bad_eps & (epsilon != 0.0)]):
        rows = epsilon == eps
        part = estimate_skewed(fy[rows], fz[rows], mz[rows], a[rows], float(eps), config)
        for field in ("mu", "lam", "x_pa", "status", "mu_std", "kappa_x"):
            getattr(result, field)[rows] = getattr(part, field)
    if bad_eps.any():
        result.status[bad_eps] = Status.INVALID_INPUT
        for field in ("mu", "lam", "x_pa", "mu_std", "kappa_x"):
            getattr(result, field)[bad_eps] = np.nan
    return result


def _fmt(value: float) -> str:
    return "" if math.isnan(value) else f"{value:.10g}"


def _row_fields(result: Estimate, i: int) -> list[str]:
    return [
        _fmt(float(result.mu[i])),
        _fmt(float(result.lam[i])),
        _fmt(float(result.x_pa[i])),
        Status(int(result.status[i])).word,
        _fmt(float(result.mu_std[i])),
    ]


def _column(rows: list[list[str]], index: int, empty: float = np.nan) -> NDArray[np.float64]:
    """A numeric column; cells that are not numbers become NaN (and so invalid_input)."""
    cells = [row[index].strip() if index < len(row) else "" for row in rows]
    cells = [cell or str(empty) for cell in cells]
    try:
        return np.array(cells, dtype=np.float64)
    except ValueError:
        out = np.empty(len(cells))
        for i, cell in enumerate(cells):
            try:
                out[i] = float(cell)
            except ValueError:
                out[i] = np.nan
        return out


def _run_csv(path: Path, output: Path | None, axes: AxisMap, config: EstimatorConfig) -> int:
    try:
        with path.open(newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise UsageError(
                    f"{path}: empty file, expected a header with {','.join(INPUT_COLUMNS)}"
                )
            rows = list(reader)
    except OSError as err:
        raise UsageError(f"{path}: {err.strerror}") from None
    except (csv.Error, UnicodeDecodeError) as err:
        raise UsageError(f"{path}: not a readable CSV file: {err}") from None
    names = [h.strip() for h in header]
    missing = [c for c in INPUT_COLUMNS if c not in names]
    if missing:
        raise UsageError(
            f"{path}: missing column(s) {', '.join(missing)} (found: {', '.join(names)})"
        )
    fy, fz, mz, a = (_column(rows, names.index(c)) for c in INPUT_COLUMNS)
    if "epsilon" in names:
        eps = _column(rows, names.index("epsilon"), empty=0.0)
    else:
        eps = np.zeros(len(rows))
    fy, fz, mz = _to_internal(axes, fy, fz, mz)
    result = _estimate(fy, fz, mz, a, eps, config)
    width = len(names)
    if output is None:
        _write_rows(sys.stdout, header, rows, width, result)
        return OK
    part = output.with_name(output.name + ".part")
    try:
        with part.open("w", newline="") as f:
            _write_rows(f, header, rows, width, result)
        os.replace(part, output)
    except OSError as err:
        raise UsageError(f"{output}: {err.strerror}") from None
    counts = np.bincount(result.status, minlength=len(Status))
    summary = ", ".join(f"{counts[s]} {s.word}" for s in Status if counts[s])
    print(f"tiremu mu: {len(rows)} rows -> {output} ({summary or 'no rows'})", file=sys.stderr)
    return OK


def _write_rows(
    f: TextIO, header: list[str], rows: list[list[str]], width: int, result: Estimate
) -> None:
    writer = csv.writer(f, lineterminator="\n")
    writer.writerow([*header, *OUTPUT_COLUMNS])
    for i, row in enumerate(rows):
        padded = (row + [""] * width)[:width]
        writer.writerow([*padded, *_row_fields(result, i)])
