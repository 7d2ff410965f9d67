"""The table layouts of ``tiremu decode`` besides the long table, and the metadata every
Parquet output carries.

- **per-message**: a directory with one Parquet file per message (``<message>.parquet``):
  ``t`` (s), ``t_mono_ns`` (a recording's frames only), ``channel``, then one column per
  signal; null where the value is a reserved
  code or the multiplexer does not select the signal; with ``--choices`` a
  ``<signal>_label`` column beside each signal that has a ``VAL_`` table.
- **wide**: one table on a time raster (``--raster``): ``t`` = whole multiples of the
  raster from the first frame on, and one column ``<message>.<signal>`` per signal with
  the last value at or before ``t`` (an as-of join, like asammdf's
  ``to_dataframe(raster=...)``; null before the signal's first value and while its last
  value is a reserved code). A message on several channels is one column. The log must
  be in time order (a frame older than the last raster point already written does not
  change it).

Parquet field metadata: each signal's ``unit``, ``scale``, ``offset``, ``comment`` and
``choices`` (the ``VAL_`` table, JSON); file metadata: the source log and the DBC files
with their SHA-256, the layout and the raster (:class:`Provenance`).
"""

from __future__ import annotations

import json
import re
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from tiremu.common import arrow
from tiremu.dbc.signals import SignalSpec
from tiremu.replay.decode import Decoder, DecodeResult, MessageTable

LAYOUTS: Final = ("long", "per-message", "wide")
_UNITS: Final = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}


def parse_raster(text: str) -> int:
    """``--raster`` (``10ms``, ``0.5s``, ``200us``; a bare number is seconds) in ns > 0."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:e-?[0-9]+)?)\s*(s|ms|us|ns)?\s*", text)
    if m is None:
        raise ValueError(f"--raster {text!r}: expected a time such as 10ms, 0.5s or 200us")
    ns = round(float(m.group(1)) * _UNITS[m.group(2) or "s"])
    if ns <= 0:
        raise ValueError(f"--raster {text!r}: must be at least 1 ns")
    return ns


class Provenance:
    """What an output was made from: the log and DBC files, hashed in a background thread
    (hashlib releases the GIL) while the log is decoded; :meth:`metadata` waits for it."""

    def __init__(self, log: Path, dbcs: list[Path], layout: str, raster_ns: int | None) -> None:
        self.fixed = {
            "tiremu.source": str(log),
            "tiremu.layout": layout,
            **({"tiremu.raster_ns": str(raster_ns)} if raster_ns else {}),
        }
        self._paths = [log, *dbcs]
        self._hashes: list[str] = []
        self._thread = threading.Thread(target=self._hash, name="tiremu-decode-hash", daemon=True)
        self._thread.start()

    def _hash(self) -> None:
        from tiremu.replay.dataset import file_sha256

        self._hashes = [file_sha256(p) for p in self._paths]

    def metadata(self) -> dict[str, str]:
        """The file metadata (string keys and values)."""
        from tiremu.common.version import __version__

        self._thread.join()
        log_hash, *dbc_hashes = self._hashes or [""] * len(self._paths)
        dbcs = [{"path": str(p), "sha256": h} for p, h in zip(self._paths[1:], dbc_hashes,
                                                               strict=True)]  # fmt: skip
        return {
            **self.fixed,
            "tiremu.source_sha256": log_hash,
            "tiremu.dbc": json.dumps(dbcs),
            "tiremu.version": __version__,
        }


@dataclass
class SinkOptions:
    """How decoded batches are written."""

    compression: str = "snappy"
    choices: bool = False  # the VAL_ texts too
    layout: str = "long"
    raster_ns: int | None = None  # wide only
    csv: bool = False  # wide only: CSV, not Parquet
    mono: bool = False  # the log has monotonic times (a recording): t_mono_ns beside t
    provenance: Provenance | None = None


@dataclass
class _Column:
    message: str
    spec: SignalSpec
    frame_id: int


def signal_fields(decoder: Decoder) -> dict[tuple[str, str], _Column]:
    """Every output signal of the decoder, by (message, signal), in DBC order."""
    return {
        (p.name, s.name): _Column(p.name, s, p.frame_id)
        for p in decoder.plans.values()
        for s in p.signals
        if s.name in p.wanted
    }


def field_metadata(spec: SignalSpec, frame_id: int) -> dict[str, str]:
    """A signal's Parquet field metadata."""
    meta = {
        "unit": spec.unit,
        "scale": repr(float(spec.scale)),
        "offset": repr(float(spec.offset)),
        "frame_id": hex(frame_id),
    }
    if spec.comment:
        meta["comment"] = spec.comment
    if spec.choices:
        meta["choices"] = json.dumps({str(k): v for k, v in spec.choices})
    if spec.reserved:
        meta["reserved_codes"] = json.dumps(list(spec.reserved))
    return meta


def long_signals_metadata(decoder: Decoder) -> dict[str, str]:
    """The long table's file metadata for its ``value`` column: each ``message.signal``'s
    field metadata, as JSON (one column holds every signal)."""
    cols = signal_fields(decoder)
    return {
        "tiremu.signals": json.dumps(
            {f"{m}.{s}": field_metadata(c.spec, c.frame_id) for (m, s), c in cols.items()}
        )
    }


def _missing(table: MessageTable, name: str) -> NDArray[np.bool_] | None:
    """Rows of ``table`` without a number for ``name`` (unselected, or a reserved code)."""
    present = table.present.get(name)
    null = table.null.get(name)
    if present is None:
        return null
    return ~present if null is None else ~present | null


def _label_column(table: MessageTable, name: str) -> Any:
    import pyarrow as pa

    texts: dict[str, int] = {}
    codes = table.label_codes(name, texts)
    if codes is None:
        return pa.nulls(len(table), pa.string())
    missing = codes < 0
    present = table.present.get(name)
    if present is not None:
        missing |= ~present
    return arrow.dictionary(codes, list(texts), missing).cast(pa.string())


class PerMessageSink:
    """One Parquet file per message in a directory, a row group per batch."""

    def __init__(self, path: Path, decoder: Decoder, options: SinkOptions) -> None:
        self.dir = path
        self.dir.mkdir()
        self.options = options
        self.columns = signal_fields(decoder)
        self.writers: dict[str, Any] = {}

    def _schema(self, table: MessageTable) -> Any:
        import pyarrow as pa

        fields = [pa.field("t", pa.float64())]
        if self.options.mono:
            fields.append(pa.field("t_mono_ns", pa.int64()))
        fields.append(pa.field("channel", pa.string()))
        for name in table.columns:
            col = self.columns[(table.name, name)]
            meta = field_metadata(col.spec, col.frame_id)
            fields.append(pa.field(name, pa.float64(), metadata=meta))
            if self.options.choices and col.spec.choices:
                fields.append(pa.field(f"{name}_label", pa.string()))
        return pa.schema(fields)

    def write(self, result: DecodeResult) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        channels = list(result.channels)
        for table in result.tables:
            schema = self._schema(table)
            writer = self.writers.get(table.name)
            if writer is None:
                writer = self.writers[table.name] = pq.ParquetWriter(
                    str(self.dir / f"{table.name}.parquet"),
                    schema,
                    compression=self.options.compression,
                )
            arrays = [arrow.array(table.t)]
            if self.options.mono:
                mono = table.t_mono
                arrays.append(
                    pa.nulls(len(table), pa.int64()) if mono is None else arrow.array(mono)
                )
            arrays.append(arrow.dictionary(table.channel, channels).cast(pa.string()))
            for name, values in table.columns.items():
                arrays.append(arrow.array(values, _missing(table, name)))
                if self.options.choices and self.columns[(table.name, name)].spec.choices:
                    arrays.append(_label_column(table, name))
            writer.write_table(pa.Table.from_arrays(arrays, schema=schema))

    def close(self) -> None:
        meta = self.options.provenance.metadata() if self.options.provenance else {}
        for writer in self.writers.values():
            writer.add_key_value_metadata(meta)
            writer.close()


@dataclass
class _Carry:
    """A wide column's last sample before the raster points still to come."""

    value: float = np.nan
    null: bool = True


@dataclass
class WideState:
    """The raster position and the last sample of every column."""

    next_ns: int | None = None
    carry: dict[tuple[str, str], _Carry] = field(default_factory=dict)


class WideSink:
    """The wide table on a raster (Parquet or CSV), a row group per batch."""

    def __init__(self, path: Path, decoder: Decoder, options: SinkOptions) -> None:
        import pyarrow as pa

        if options.raster_ns is None:
            raise ValueError("the wide layout needs a raster")
        self.path = path
        self.options = options
        self.raster = options.raster_ns
        self.columns = signal_fields(decoder)
        self.state = WideState(carry={k: _Carry() for k in self.columns})
        fields = [pa.field("t", pa.float64())]
        for (m, s), col in self.columns.items():
            meta = field_metadata(col.spec, col.frame_id)
            fields.append(pa.field(f"{m}.{s}", pa.float64(), metadata=meta))
        self.schema = pa.schema(fields)
        self.csv = options.csv
        self.writer: Any = None
        self.header = True

    def write(self, result: DecodeResult) -> None:
        if result.last_t is None:
            return
        end_ns = round(result.last_t * 1e9)
        if self.state.next_ns is None:
            assert result.first_t is not None
            first = round(result.first_t * 1e9)
            self.state.next_ns = -(-first // self.raster) * self.raster
        grid = np.arange(self.state.next_ns, end_ns + 1, self.raster, dtype=np.int64)
        tables = {t.name: t for t in result.tables}
        arrays = [grid / 1e9]
        masks: list[NDArray[np.bool_] | None] = [None]
        for key in self.columns:
            values, null = self._as_of(key, tables.get(key[0]), grid)
            arrays.append(values)
            masks.append(null)
        if grid.size:
            self.state.next_ns = int(grid[-1]) + self.raster
            self._emit(arrays, masks)

    def _as_of(
        self, key: tuple[str, str], table: MessageTable | None, grid: NDArray[np.int64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """The column's last value at or before each raster point, and where it is null."""
        carry = self.state.carry[key]
        values = np.full(grid.size, carry.value)
        null = np.full(grid.size, carry.null)
        if table is None:
            return values, null
        name = key[1]
        keep = table.present.get(name)
        t = table.t if keep is None else table.t[keep]
        if t.size == 0:
            return values, null
        v = table.columns[name] if keep is None else table.columns[name][keep]
        n = table.null.get(name)
        nv = np.zeros(t.size, np.bool_) if n is None else (n if keep is None else n[keep])
        t_ns = np.round(t * 1e9).astype(np.int64)
        if t_ns.size > 1 and np.any(t_ns[1:] < t_ns[:-1]):
            order = np.argsort(t_ns, kind="stable")
            t_ns, v, nv = t_ns[order], v[order], nv[order]
        k = np.searchsorted(t_ns, grid, side="right") - 1
        seen = k >= 0
        values[seen] = v[k[seen]]
        null[seen] = nv[k[seen]]
        carry.value, carry.null = float(v[-1]), bool(nv[-1])
        return values, null

    def _emit(self, arrays: list[Any], masks: list[Any]) -> None:
        import pyarrow as pa

        table = pa.Table.from_arrays(
            [arrow.array(a, m) for a, m in zip(arrays, masks, strict=True)], schema=self.schema
        )
        if self.csv:
            import pyarrow.csv as pacsv

            if self.writer is None:
                self.writer = pacsv.CSVWriter(str(self.path), self.schema)
            self.writer.write_table(table)
            return
        if self.writer is None:
            import pyarrow.parquet as pq

            self.writer = pq.ParquetWriter(
                str(self.path), self.schema, compression=self.options.compression
            )
        self.writer.write_table(table)

    def close(self) -> None:
        if self.writer is None:  # no frame: the header (CSV) or an empty table
            self._emit([np.empty(0)] * len(self.schema), [None] * len(self.schema))
        if not self.csv and self.options.provenance is not None:
            self.writer.add_key_value_metadata(self.options.provenance.metadata())
        self.writer.close()
