"""The ground truth of a simulated drive, written next to its log (CSV) or into it (MCAP).

Columns per instrumented wheel at the truth sensor's rate: time [s], wheel, mu (the road
friction the tire model used, speed-dependent as docs/model.md 2.11), slip angle [deg, ISO 8855],
lambda (adhesion fraction), Fz [N], a [m] (the simulator's own contact half-length).
"""

from __future__ import annotations

import csv
from array import array
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
COLUMNS = ("t_s", "wheel", "mu", "slip_angle_deg", "lambda", "fz", "a")
TRUTH_PREFIX = "/truth/"
TRUTH_SCHEMA_NAME = "tiremu.Truth"
TRUTH_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": TRUTH_SCHEMA_NAME,
    "description": "Ground truth of a simulated drive for one wheel.",
    "type": "object",
    "properties": {
        "wheel": {"type": "string"},
        "mu": {"type": "number"},
        "slip_angle_deg": {"type": "number"},
        "lambda": {"type": "number"},
        "fz": {"type": "number", "description": "N"},
        "a": {"type": "number", "description": "contact half-length, m"},
    },
}

Truth = dict[str, dict[str, FloatArray]]  # wheel -> column -> values (incl. "t_s")


def from_streams(truth_streams: dict[str, dict[str, FloatArray]]) -> Truth:
    """Truth from ``sim.vehicle_frames.truth_rows`` (slip angle in rad there)."""
    return {
        w: {
            "t_s": ch["t"],
            "mu": ch["mu"],
            "slip_angle_deg": np.degrees(ch["slip_angle"]),
            "lambda": ch["lam"],
            "fz": ch["fz"],
            "a": ch["a"],
        }
        for w, ch in truth_streams.items()
    }


class TruthRows:
    """The truth of a recording's ``/truth/<wheel>`` records, gathered as they stream past
    (typed arrays, 8 bytes a value: no record is kept)."""

    def __init__(self) -> None:
        self._rows: dict[str, dict[str, array[float]]] = {}

    def add(self, topic: str, log_time_ns: int, data: dict[str, Any]) -> None:
        """One record; records of other topics are passed over."""
        if not topic.startswith(TRUTH_PREFIX):
            return
        wheel = str(data["wheel"])
        values = [float(data[c]) for c in COLUMNS[2:]]  # KeyError/ValueError: nothing added
        cols = self._rows.get(wheel)
        if cols is None:
            cols = self._rows[wheel] = {c: array("d") for c in COLUMNS if c != "wheel"}
        cols["t_s"].append(log_time_ns / 1e9)
        for c, v in zip(COLUMNS[2:], values, strict=True):
            cols[c].append(v)

    def truth(self) -> Truth:
        """The rows gathered so far, per wheel."""
        return {
            w: {c: np.frombuffer(v, np.float64).copy() for c, v in cols.items()}
            for w, cols in self._rows.items()
        }


def sibling_csv(log: Path) -> Path:
    """Where the truth of ``drive.log`` lives: ``drive.truth.csv``."""
    return log.with_name(log.stem + ".truth.csv")


def write_csv(path: Path, truth: Truth) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(COLUMNS)
        for wheel, ch in truth.items():
            for i in range(ch["t_s"].size):
                w.writerow(
                    [f"{ch['t_s'][i]:.6f}", wheel] + [f"{ch[c][i]:.8g}" for c in COLUMNS[2:]]
                )


def read_csv(path: Path) -> Truth:
    """Read a truth CSV; a malformed line is one clear error naming the line."""
    rows: dict[str, dict[str, list[float]]] = {}
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or tuple(header) != COLUMNS:
            raise ValueError(f"{path}: line 1: expected the header {','.join(COLUMNS)}")
        for line, row in enumerate(reader, start=2):
            try:
                wheel = row[1]
                values = [float(row[0])] + [float(v) for v in row[2:7]]
            except (IndexError, ValueError):
                raise ValueError(f"{path}: line {line}: not a truth row") from None
            cols = rows.setdefault(wheel, {c: [] for c in COLUMNS if c != "wheel"})
            for c, v in zip([c for c in COLUMNS if c != "wheel"], values, strict=True):
                cols[c].append(v)
    return {w: {c: np.asarray(v) for c, v in cols.items()} for w, cols in rows.items()}


def at(truth: Truth, wheel: str, t_s: FloatArray) -> dict[str, FloatArray] | None:
    """Truth of ``wheel`` interpolated at times ``t_s`` (None if the wheel has none)."""
    ch = truth.get(wheel)
    if ch is None or ch["t_s"].size == 0:
        return None
    return {c: np.interp(t_s, ch["t_s"], ch[c]) for c in ch if c != "t_s"}
