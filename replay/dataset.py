"""The on-disk layout of a ``tiremu batch`` dataset and its crash-safe updates
(docs/campaign.md, "Dataset").

- ``DATASET/{kind}/vehicle=V/date=YYYY-MM-DD/log=NAME/part-NNNNN.parquet``: hive
  partitions (``kind``: estimates or decoded); values are percent-encoded.
- ``DATASET/_staging/{kind}/{key}/{run}/``: a log's parts while run ``run`` writes them;
  renamed to its partition only when every part is written, so a crash never leaves half
  a log in the dataset, and a task left over from a killed run writes only into its own
  run's directory.
- ``DATASET/_markers/{kind}/{key}.json``: the completion marker, written last (input and
  config hashes, tiremu version, partition, counts); ``{key}.failed.json``: why the last
  attempt failed. Readers skip the ``_`` directories (pyarrow, DuckDB, Spark by default).

Every file is written under a temporary name and renamed, so a reader or a re-run sees
either nothing or a whole file.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any, Final
from urllib.parse import quote

from tiremu.common.version import __version__

KINDS: Final = ("estimates", "decoded")
PART_FORMAT: Final = "part-{:05d}.parquet"


def log_key(vehicle: str, name: str) -> str:
    """The file-name-safe key of a log (unique while (vehicle, name) is)."""
    return f"{quote(vehicle, safe='')}--{quote(name, safe='')}"


def partition(kind: str, vehicle: str, date: str, name: str) -> str:
    """The partition directory of a log relative to the dataset root (posix)."""
    values = (("vehicle", vehicle), ("date", date), ("log", name))
    return "/".join([kind, *(f"{k}={quote(v, safe='')}" for k, v in values)])


def staging_dir(root: Path, kind: str, key: str, run: str) -> Path:
    return root / "_staging" / kind / key / run


def reset_staging(root: Path, kind: str, key: str, run: str) -> Path:
    """An empty staging directory for ``key`` in ``run`` (what earlier runs left of the
    log is removed)."""
    shutil.rmtree(root / "_staging" / kind / key, ignore_errors=True)
    d = staging_dir(root, kind, key, run)
    d.mkdir(parents=True)
    return d


def write_part(directory: Path, index: int, table: Any) -> Path:
    """Write a ``pyarrow.Table`` as part ``index`` of ``directory`` (temp name, rename)."""
    import pyarrow.parquet as pq

    path = directory / PART_FORMAT.format(index)
    tmp = directory / f".{path.name}.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def _marker_path(root: Path, kind: str, key: str, failed: bool = False) -> Path:
    return root / "_markers" / kind / (key + (".failed.json" if failed else ".json"))


def _write_json(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def read_marker(root: Path, kind: str, key: str) -> dict[str, Any] | None:
    """The completion marker of ``key``, or None (none, or unreadable)."""
    return _read_json(_marker_path(root, kind, key))


def is_done(root: Path, kind: str, key: str, input_hash: str, config_hash: str) -> bool:
    """Whether ``key``'s output is complete for these inputs and this tiremu version."""
    m = read_marker(root, kind, key)
    return (
        m is not None
        and m.get("input_sha256") == input_hash
        and m.get("config_sha256") == config_hash
        and m.get("tiremu_version") == __version__
        and (root / str(m.get("partition", "\0"))).is_dir()
    )


def commit(root: Path, kind: str, key: str, run: str, marker: dict[str, Any]) -> None:
    """Move ``key``'s staged parts to ``marker["partition"]`` (replacing an older output,
    also one at another partition) and write the completion marker last."""
    old = read_marker(root, kind, key)
    target = root / marker["partition"]
    _marker_path(root, kind, key).unlink(missing_ok=True)
    for stale in {target, *([root / old["partition"]] if old and "partition" in old else [])}:
        shutil.rmtree(stale, ignore_errors=True)
        for parent in stale.parents:  # the date= and vehicle= directories it leaves empty
            if parent == root or not parent.is_dir() or any(parent.iterdir()):
                break
            parent.rmdir()
    target.parent.mkdir(parents=True, exist_ok=True)
    os.replace(staging_dir(root, kind, key, run), target)
    with contextlib.suppress(OSError):  # the log's staging directory, empty now
        staging_dir(root, kind, key, run).parent.rmdir()
    _marker_path(root, kind, key, failed=True).unlink(missing_ok=True)
    _write_json(_marker_path(root, kind, key), {**marker, "tiremu_version": __version__})


def record_failure(root: Path, kind: str, key: str, source: Path, reason: str) -> None:
    """Keep why ``key`` failed (for the report) and drop its staged parts."""
    shutil.rmtree(root / "_staging" / kind / key, ignore_errors=True)
    _write_json(
        _marker_path(root, kind, key, failed=True), {"source": str(source), "error": reason}
    )


def markers(root: Path, kind: str) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(completion markers, failure records) of every log of ``kind``, in key order."""
    done: list[dict[str, Any]] = []
    failed: list[dict[str, Any]] = []
    d = root / "_markers" / kind
    for path in sorted(d.glob("*.json")) if d.is_dir() else []:
        data = _read_json(path)
        if data is not None:
            (failed if path.name.endswith(".failed.json") else done).append(data)
    return done, failed


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
    return h.hexdigest()
