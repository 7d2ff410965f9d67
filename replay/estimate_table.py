"""The estimates of an offline run as a table: the columns and Parquet schema of
``tiremu estimate`` (one home for both that command and ``tiremu batch``).

Rows are grouped by wheel (in the order the wheels first appear), each wheel's rows in
tick order; a field the estimate frame reports as not available is NaN.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

import numpy as np

from daemon.config import DEFAULT_CONFIG, ServiceConfig, load_config
from replay.offline import OfflineResult, rows_as_columns

COLUMNS: Final = ("t_s", "wheel", "mu", "quality", "mu_std", "age", "slip_angle", "lower_bound")
Columns = dict[str, dict[str, np.ndarray]]  # wheel -> column -> values


def estimate_columns(result: OfflineResult) -> Columns:
    """Per wheel: arrays of every output column (NaN where a field is not available)."""
    per: dict[str, dict[str, list[Any]]] = {}
    for row in rows_as_columns(result.rows):
        cols = per.setdefault(row["wheel"], {c: [] for c in COLUMNS})
        for c in COLUMNS:
            v = row[c]
            cols[c].append(np.nan if isinstance(v, str) and c not in ("quality", "wheel") else v)
    return {w: {c: np.asarray(v) for c, v in cols.items()} for w, cols in per.items()}


def arrow_table(columns: Columns) -> Any:
    """The Parquet table ``tiremu estimate -o X.parquet`` writes (a ``pyarrow.Table``)."""
    import pyarrow as pa

    tables = [pa.table({c: cols[c] for c in COLUMNS}) for cols in columns.values()]
    return pa.concat_tables(tables) if tables else pa.table({})


def is_recording(log: Path) -> bool:
    """Whether ``log`` is a tiremu recording (an MCAP file with a start event early on)."""
    if log.suffix != ".mcap":
        return False
    from daemon import mcap_format as fmt
    from replay.mcap_reader import RecordingError, read_records

    try:
        for i, rec in enumerate(read_records(log, tolerant=True)):
            if rec.topic == fmt.EVENTS_TOPIC and rec.data.get("kind") == "start":
                return True
            if i > 1000:
                return False
    except RecordingError:
        return False
    return False


def log_config(path: Path | None, log: Path, tmp: Path) -> ServiceConfig:
    """The config ``tiremu estimate`` uses: ``path``, else a recording's attached config
    (written with its DBC files into ``tmp``), else the shipped one; raises ConfigError."""
    if path is not None:
        return load_config(path)
    if log.suffix == ".mcap":
        from replay.mcap_reader import attachments

        files = attachments(log, tolerant=True)
        tomls = [a for a in files if a.name.endswith(".toml")]
        if tomls:
            for a in files:  # the config and the DBC files it names, side by side
                (tmp / Path(a.name).name).write_bytes(a.data)
            config = tmp / Path(tomls[0].name).name
            return load_config(config, check_permissions=False, attached=True)
    return load_config(DEFAULT_CONFIG)
