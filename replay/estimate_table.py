"""The estimates of an offline run as a table: the columns and Parquet schema of
``tiremu estimate`` (one home for both that command and ``tiremu batch``).

Rows are grouped by wheel (in the order the wheels first appear), each wheel's rows in
tick order. ``t_s`` is wall-clock time and ``t_mono_ns`` the tick's monotonic time
(docs/can-interface.md section 1; :mod:`replay.timebase`). A value field the estimate
frame reports as NOT_AVAILABLE or ERROR has no number: NaN in the arrays, null in
Parquet, an empty CSV cell; ``codes`` names each such field's code (``mu=NOT_AVAILABLE``,
``;``-separated), as the MCAP estimate's ``codes`` object does. ``gate`` is the tick's first
failing gate (``dbc.quality.Gate`` name, NONE when every gate passes; docs/plausibility.md
and docs/excitation.md list them), why a tick is not VALID.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from tiremu.common import arrow
from tiremu.common.units import NS
from tiremu.daemon.config import (
    ANALYSED_ROLES,
    DEFAULT_CONFIG,
    ROLES,
    ServiceConfig,
    load_config,
)
from tiremu.daemon.frames import Code
from tiremu.daemon.mcap_format import VALUE_FIELDS
from tiremu.dbc.quality import Quality
from tiremu.replay.timebase import WallClock

if TYPE_CHECKING:  # the engine is imported by a run, not by --help
    from tiremu.replay.offline import EstimateRow, OfflineResult

COLUMNS: Final = (
    "t_s", "t_mono_ns", "wheel", "mu", "quality", "mu_std", "age", "slip_angle",
    "lower_bound", "gate", "codes",
)  # fmt: skip
# ``--inputs``: the filtered inputs each tick used, internal axes after the axis map
# (docs/input-chain.md): role -> column; NaN (null) where the input had no value or was
# not healthy at the tick (timed out, or it sent an invalid sample: daemon/wheel.py `used`)
INPUT_COLUMNS: Final = {
    role: f"in_{role}_{ROLES[role].replace('/', 'p')}" for role in ANALYSED_ROLES
}  # in_fx_N ... in_speed_mps, in_pressure_bar: the role and its unit (daemon.config.ROLES)
Columns = dict[str, dict[str, np.ndarray]]  # wheel -> column -> values
# names by member (an enum's .name is a property: a lookup per row costs more)
_QUALITY_NAMES: Final = {q: q.name for q in Quality}
_CODE_NAMES: Final = {c: c.name for c in Code}


def column_names(inputs: bool = False) -> tuple[str, ...]:
    """The output columns, in order; ``inputs``: with the filtered inputs."""
    return COLUMNS + tuple(INPUT_COLUMNS.values()) if inputs else COLUMNS


def estimate_columns(result: OfflineResult, inputs: bool = False) -> Columns:
    """Per wheel: arrays of every output column (NaN where a field has a reserved code),
    ``t_s`` the ticks' own times (a recording's go on its wall clock in
    :meth:`EstimateRows.columns`). ``inputs``: also the filtered inputs of each row's tick
    and wheel (``result.inputs``, :data:`INPUT_COLUMNS`)."""
    names = column_names(inputs)
    by_wheel: dict[str, list[EstimateRow]] = {}
    for row in result.rows:
        by_wheel.setdefault(row.wheel, []).append(row)
    at_tick = dict(result.inputs) if inputs else {}
    out: Columns = {}
    for wheel, rows in by_wheel.items():
        mono = np.array([r.t_ns for r in rows], dtype=np.int64)
        mu, quality, mu_std, age, slip, lower = zip(*(r.estimate for r in rows), strict=True)
        values = {"mu": mu, "mu_std": mu_std, "age": age, "slip_angle": slip}
        codes: list[list[str]] = [[] for _ in rows]
        cols: dict[str, np.ndarray] = {}
        for name in VALUE_FIELDS:  # a reserved code: NaN, and its name in ``codes``
            column = values[name]
            for k in [k for k, v in enumerate(column) if v.__class__ is Code]:
                codes[k].append(f"{name}={_CODE_NAMES[column[k]]}")
            cols[name] = np.array([np.nan if v.__class__ is Code else v for v in column])
        cols["quality"] = np.array([_QUALITY_NAMES[q] for q in quality])
        cols["lower_bound"] = np.array(lower)
        cols["gate"] = np.array([r.gate for r in rows])
        cols["codes"] = np.array([";".join(c) for c in codes])
        cols["wheel"] = np.array([wheel] * len(rows))
        if inputs:
            filtered = [at_tick.get(r.t_ns, {}).get(wheel, {}) for r in rows]
            for role, name in INPUT_COLUMNS.items():
                got = [f.get(role) for f in filtered]
                cols[name] = np.array([np.nan if v is None else v for v in got], dtype=float)
        cols["t_mono_ns"], cols["t_s"] = mono, tick_times_s(mono, None)
        out[wheel] = {c: cols[c] for c in names}
    return out


def tick_times_s(mono_ns: np.ndarray, clock: WallClock | None) -> np.ndarray:
    """``t_s`` of ticks at monotonic ``mono_ns``: wall time [s] on a recording's clock
    (None: the log's own times, wall time already; docs/can-interface.md section 1)."""
    return (mono_ns if clock is None else clock.wall_ns(mono_ns)) / NS


@dataclass
class SentFrames:
    """A recording's frames: those the core built against those the service sent (its tx
    records), compared a part of the run at a time."""

    built: int = 0
    recorded: int = 0
    same: bool = True


class EstimateRows:
    """The output of consecutive runs (or parts of a run) of the core, for ``tiremu
    estimate`` and ``tiremu batch``: their counts in one OfflineResult (without rows and
    sent frames), the sent frames compared (:class:`SentFrames`) and their rows as compact
    columns per wheel (``input_columns``: with the filtered inputs; ``keep_inputs``: the
    result keeps them as the core gave them, too)."""

    def __init__(self, keep_inputs: bool, input_columns: bool = False) -> None:
        from tiremu.replay.offline import OfflineResult

        self.result = OfflineResult()
        self.sent = SentFrames()
        self.keep_inputs = keep_inputs
        self.input_columns = input_columns
        self.wants_inputs = keep_inputs or input_columns  # the runs must give the inputs
        self.parts: dict[str, list[dict[str, np.ndarray]]] = {}
        self.names: dict[str, str] = {}  # one str object per distinct text

    def add(self, result: OfflineResult) -> None:
        """One run's result (its rows then dropped by the caller), times as the core had
        them (:meth:`columns` puts them on a recording's wall clock)."""
        self.result.add_counts(result)
        if self.keep_inputs:
            self.result.inputs.extend(result.inputs)
        for wheel, cols in estimate_columns(result, self.input_columns).items():
            # t_s follows from t_mono_ns (columns): not kept
            compact = {c: self._compact(v) for c, v in cols.items() if c != "t_s"}
            self.parts.setdefault(wheel, []).append(compact)

    def compare_sent(self, result: OfflineResult) -> None:
        """A part's frames built against those the service sent (a recording's)."""
        self.sent.built += len(result.sent)
        self.sent.recorded += len(result.recorded_tx)
        self.sent.same &= result.sent == result.recorded_tx

    def _compact(self, values: np.ndarray) -> np.ndarray:
        """Text columns as objects of shared strings (8 bytes a row, not 4 a character)."""
        if values.dtype.kind != "U":
            return values
        names = self.names
        return np.array([names.setdefault(v, v) for v in values.tolist()], dtype=object)

    def columns(self, clock: WallClock | None = None) -> Columns:
        """Every run's columns joined, per wheel (in the order the wheels first appear);
        ``clock``: a recording's, for ``t_s`` (None: the times are wall time already)."""
        out: Columns = {}
        for wheel in list(self.parts):
            parts = self.parts.pop(wheel)
            rest = {c: np.concatenate([p[c] for p in parts]) for c in parts[0]}
            out[wheel] = {"t_s": tick_times_s(rest["t_mono_ns"], clock), **rest}
        return out


def arrow_table(columns: Columns) -> Any:
    """The Parquet table ``tiremu estimate -o X.parquet`` writes (a ``pyarrow.Table``):
    NaN in a value field (a reserved code) or an input (none) is a null."""
    import pyarrow as pa

    def column(name: str, values: np.ndarray) -> Any:
        if name in VALUE_FIELDS or name in INPUT_COLUMNS.values():
            floats = values.astype(np.float64)
            return arrow.array(floats, np.isnan(floats))
        return arrow.array(values)

    tables = [pa.table({c: column(c, v) for c, v in cols.items()}) for cols in columns.values()]
    return pa.concat_tables(tables) if tables else pa.table({})


def write_parquet(columns: Columns, path: Path) -> None:
    """:func:`arrow_table` written to ``path``, a wheel at a time: memory holds one wheel's
    table beside the columns, not a copy of them all."""
    import pyarrow.parquet as pq

    if not columns:
        pq.write_table(arrow_table(columns), path)
        return
    writer = None
    try:
        for wheel, cols in columns.items():
            table = arrow_table({wheel: cols})
            if writer is None:
                writer = pq.ParquetWriter(path, table.schema)
            writer.write_table(table)
            del table
    finally:
        if writer is not None:
            writer.close()


def is_recording(log: Path) -> bool:
    """Whether ``log`` is a tiremu recording (an MCAP file with a start event early on)."""
    if log.suffix != ".mcap":
        return False
    from tiremu.daemon import mcap_format as fmt
    from tiremu.replay.mcap_reader import RecordingError, read_records

    try:
        for i, rec in enumerate(read_records(log, tolerant=True)):
            if rec.topic == fmt.EVENTS_TOPIC and rec.data.get("kind") == fmt.START:
                return True
            if i > 1000:
                return False
    except RecordingError:
        return False
    return False


def add_log_arguments(parser: argparse.ArgumentParser) -> None:
    """LOG and ``--config``, as :func:`log_config` reads them."""
    parser.add_argument("log", type=Path, help="the log or recording")
    parser.add_argument(
        "--config",
        type=Path,
        help="service config (default: the recording's attached config, "
        f"else the shipped example {DEFAULT_CONFIG.name})",
    )


def log_config(path: Path | None, log: Path, tmp: Path) -> ServiceConfig:
    """The config ``tiremu estimate`` uses: ``path``, else a recording's attached config
    (written with its DBC files into ``tmp``), else the shipped one; raises ConfigError."""
    if path is not None:
        return load_config(path)
    if log.suffix == ".mcap":
        from tiremu.replay.mcap_reader import attachments

        files = attachments(log, tolerant=True)
        tomls = [a for a in files if a.name.endswith(".toml")]
        if tomls:
            for a in files:  # the config and the DBC files it names, side by side
                (tmp / Path(a.name).name).write_bytes(a.data)
            config = tmp / Path(tomls[0].name).name
            return load_config(config, check_permissions=False, attached=True)
    return load_config(DEFAULT_CONFIG)
