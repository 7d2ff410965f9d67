"""The campaign manifest of ``tiremu batch``: which vehicle a log belongs to and the
config, calibration and DBC files its runs use (docs/campaign.md, "Manifest").

TOML (``[[vehicle]]`` tables) or CSV (header ``vehicle,logs,config,calibration,dbc``;
several globs or DBC files in one cell are separated by ``;``). Paths are relative to the
manifest's directory. A log belongs to the first entry with a glob that matches (fnmatch)
its path relative to that directory, its absolute path or its file name. ``config``
defaults to the shipped one; ``calibration`` replaces the config's input chain; ``dbc``
are the files ``--decode`` decodes with (default: the DBC files of the config's buses).
"""

from __future__ import annotations

import csv
import dataclasses
import fnmatch
import hashlib
import tomllib
from dataclasses import dataclass
from pathlib import Path

from tiremu.daemon.config import DEFAULT_CONFIG, ServiceConfig, load_config
from tiremu.daemon.schema import ConfigError
from tiremu.estimator.calibration import load_calibration

DEFAULT_VEHICLE = "default"
_KEYS = ("vehicle", "logs", "config", "calibration", "dbc")


@dataclass(frozen=True)
class VehicleEntry:
    """One manifest entry; ``config`` None is the shipped config (or a recording's own)."""

    vehicle: str
    logs: tuple[str, ...] = ("*",)
    config: Path | None = None
    calibration: Path | None = None
    dbc: tuple[Path, ...] = ()

    def matches(self, log: Path, base: Path) -> bool:
        """Whether one of the globs matches ``log`` (see the module docstring)."""
        absolute = log.resolve()
        try:
            relative = absolute.relative_to(base.resolve()).as_posix()
        except ValueError:
            relative = absolute.as_posix()
        names = (relative, absolute.as_posix(), log.name)
        return any(fnmatch.fnmatchcase(n, g) for g in self.logs for n in names)

    def service_config(self, attached: ServiceConfig | None = None) -> ServiceConfig:
        """The config of this entry's logs (``attached``: a recording's, used when the
        entry names none); raises ConfigError naming the file."""
        if self.config is not None:
            config = load_config(self.config)
        else:
            config = attached if attached is not None else load_config(DEFAULT_CONFIG)
        if self.calibration is None:
            return config
        try:
            calibration = load_calibration(
                self.calibration, required=[w.position for w in config.wheels]
            )
        except (OSError, ValueError) as err:
            raise ConfigError(f"{self.calibration}: {err}") from None
        return dataclasses.replace(
            config, calibration=calibration, calibration_file=self.calibration
        )

    def decode_dbcs(self, config: ServiceConfig) -> tuple[Path, ...]:
        """The DBC files ``--decode`` uses: the entry's, else every bus's of ``config``."""
        if self.dbc:
            return self.dbc
        return tuple(dict.fromkeys(p for b in config.buses.values() for p in b.dbc_files))

    def config_hash(self, config: ServiceConfig) -> str:
        """SHA-256 over the bytes of every file that decides the output (config,
        calibration, the buses' and the decode DBC files) and the vehicle's name."""
        h = hashlib.sha256(self.vehicle.encode())
        files = [config.source, *(p for b in config.buses.values() for p in b.dbc_files)]
        if config.calibration_file is not None:
            files.append(config.calibration_file)
        for path in (*files, *self.decode_dbcs(config)):
            h.update(path.name.encode() + b"\0" + path.read_bytes())
        return h.hexdigest()


@dataclass(frozen=True)
class Manifest:
    """The entries in file order and the directory their paths and globs are relative to."""

    entries: tuple[VehicleEntry, ...]
    base: Path

    def entry_for(self, log: Path) -> VehicleEntry | None:
        """The first entry whose globs match ``log``."""
        return next((e for e in self.entries if e.matches(log, self.base)), None)


DEFAULT_MANIFEST = Manifest((VehicleEntry(DEFAULT_VEHICLE),), Path("."))


def load_manifest(path: Path) -> Manifest:
    """Read a TOML or CSV manifest; raises ConfigError (one line naming file and entry)."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read: {getattr(err, 'strerror', None) or err}") from None
    if path.suffix == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"{path}: not valid TOML: {err}") from None
        unknown = set(data) - {"vehicle"}
        if unknown:
            raise ConfigError(f"{path}: unknown key {sorted(unknown)[0]!r} (expected [[vehicle]])")
        items = data.get("vehicle", [])
        if not isinstance(items, list):
            raise ConfigError(f"{path}: vehicle: expected [[vehicle]] tables")
        where = [f"vehicle[{i}]" for i in range(len(items))]
    elif path.suffix == ".csv":
        rows = list(csv.DictReader(text.splitlines()))
        items = [
            {k: (v.split(";") if k in ("logs", "dbc") else v) for k, v in r.items() if v}
            for r in rows
        ]
        where = [f"line {i + 2}" for i in range(len(items))]
    else:
        raise ConfigError(f"{path}: unknown manifest format (use .toml or .csv)")
    base = path.parent
    entries = tuple(
        _entry(item, base, f"{path}: {w}") for item, w in zip(items, where, strict=True)
    )
    if not entries:
        raise ConfigError(f"{path}: no vehicle entries")
    return Manifest(entries, base)


def _entry(item: object, base: Path, where: str) -> VehicleEntry:
    if not isinstance(item, dict):
        raise ConfigError(f"{where}: expected a table")
    unknown = set(item) - set(_KEYS)
    if unknown:
        raise ConfigError(f"{where}: unknown key {sorted(unknown)[0]!r}")
    name = item.get("vehicle")
    if not isinstance(name, str) or not name or "/" in name:
        raise ConfigError(f"{where}: vehicle: expected a name without '/'")
    logs = item.get("logs", ["*"])
    dbc = item.get("dbc", [])
    for key, value in (("logs", logs), ("dbc", dbc)):
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
            raise ConfigError(f"{where}: {key}: expected a list of strings")
    paths: dict[str, Path | None] = {}
    for key in ("config", "calibration"):
        value = item.get(key)
        if value is not None and not isinstance(value, str):
            raise ConfigError(f"{where}: {key}: expected a file name")
        paths[key] = None if value is None else base / value
    for p in (*(q for q in paths.values() if q is not None), *(base / d for d in dbc)):
        if not p.is_file():
            raise ConfigError(f"{where}: {p}: no such file")
    return VehicleEntry(
        name, tuple(logs), paths["config"], paths["calibration"], tuple(base / d for d in dbc)
    )
