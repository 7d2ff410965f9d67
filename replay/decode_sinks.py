"""The long table (CSV, Parquet) and the MCAP topics of ``tiremu decode``: writers of
decoded batches (:class:`replay.decode.DecodeResult`), in order; ``close`` finishes the
file. The other table layouts are in :mod:`replay.decode_tables`."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiremu.common import arrow
from tiremu.common.exit_codes import UsageError
from tiremu.daemon import mcap_format as fmt
from tiremu.replay.decode import Decoder, DecodeResult, MessageTable
from tiremu.replay.decode_tables import SinkOptions, long_signals_metadata

STDIO = Path("-")  # LOG: a candump log on standard input; -o: CSV on standard output


def long_columns(
    result: DecodeResult,
    messages: list[str] | None = None,
    signals: list[str] | None = None,
    labels: dict[str, int] | None = None,
) -> dict[str, Any]:
    """The long table as numpy columns plus dictionaries (codes for channel/message/signal).

    ``messages``/``signals``: fixed name tables to code against (names are added if new).
    ``null``: rows whose value is a reserved code (None: no such row). ``labels``: the
    ``VAL_`` texts to code the ``label`` column against (-1: none); None: no label column.
    ``t_mono``: the monotonic receive times [ns] of a recording's frames (None: a log).
    """
    ts, monos, chans, vals, labs = [], [], [], [], []
    msgs, sigs, sizes = [], [], []  # the codes of every run of rows, and its length
    nulls: list[tuple[int, NDArray[np.bool_]]] = []  # (first row, mask) of columns with nulls
    size = 0
    message_names = list(messages or [])
    signal_names = list(signals or [])
    m_code = {n: i for i, n in enumerate(message_names)}
    s_code = {n: i for i, n in enumerate(signal_names)}
    for table in result.tables:
        mi = m_code.setdefault(table.name, len(m_code))
        if mi == len(message_names):
            message_names.append(table.name)
        for name, col in table.columns.items():
            si = s_code.setdefault(name, len(s_code))
            if si == len(signal_names):
                signal_names.append(name)
            keep: Any = table.present.get(name, slice(None))
            ts.append(table.t[keep])
            if table.t_mono is not None:
                monos.append(table.t_mono[keep])
            chans.append(table.channel[keep])
            vals.append(col[keep])
            n = vals[-1].shape[0]
            msgs.append(mi)
            sigs.append(si)
            sizes.append(n)
            null = table.null.get(name)
            if null is not None:
                nulls.append((size, null[keep]))
            size += n
            if labels is not None:
                codes = table.label_codes(name, labels)
                labs.append(np.full(n, -1, np.int32) if codes is None else codes[keep])

    def cat(parts: list[Any], dtype: Any) -> Any:
        return np.concatenate(parts).astype(dtype, copy=False) if parts else np.empty(0, dtype)

    return {
        "t": cat(ts, np.float64),
        "t_mono": cat(monos, np.int64) if len(monos) == len(ts) else None,
        "channel": cat(chans, np.int32),
        "message": np.repeat(np.array(msgs, np.int32), sizes),
        "signal": np.repeat(np.array(sigs, np.int32), sizes),
        "value": cat(vals, np.float64),
        "null": _mask(nulls, size),
        "label": cat(labs, np.int32) if labels is not None else None,
        "channels": list(result.channels) or [""],
        "messages": message_names,
        "signals": signal_names,
        "labels": list(labels or {}),
    }


def _mask(parts: list[tuple[int, NDArray[np.bool_]]], size: int) -> NDArray[np.bool_] | None:
    """One mask of ``size`` rows from (first row, mask) parts; None when there are none."""
    if not parts:
        return None
    out = np.zeros(size, np.bool_)
    for start, part in parts:
        out[start : start + part.shape[0]] = part
    return out


class _Sink:
    """Output of decoded batches in order; ``close`` finishes the file."""

    def __init__(self, path: Path, decoder: Decoder, options: SinkOptions) -> None:
        self.path = path
        self.options = options
        self.compression = options.compression
        choices = options.choices
        self.messages = [p.name for p in decoder.plans.values()]
        self.signals = list(
            dict.fromkeys(s.name for p in decoder.plans.values() for s in p.signals)
        )
        self.channels: dict[str, int] = {}
        self.labels: dict[str, int] | None = {} if choices else None

    def write(self, result: DecodeResult) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def _columns(self, result: DecodeResult) -> dict[str, Any]:
        """Long columns coded against the sink's tables (channels in first-seen order)."""
        c = long_columns(result, self.messages, self.signals, self.labels)
        remap = np.array(
            [self.channels.setdefault(n, len(self.channels)) for n in c["channels"]], np.int32
        )
        if not np.array_equal(remap, np.arange(remap.shape[0])):  # the usual: the same codes
            c["channel"] = remap[c["channel"]]
        c["channels"] = list(self.channels) or [""]
        return c


def _arrow_table(c: dict[str, Any], mono: bool = False) -> Any:
    """The long table as a ``pyarrow.Table``: a reserved code is a null value, the
    ``label`` column (with ``--choices``) null where the raw code has no ``VAL_`` text;
    ``mono``: with ``t_mono_ns`` (null in rows without one)."""
    import pyarrow as pa

    columns = {"t": arrow.array(c["t"])}
    if mono:
        n = c["t"].shape[0]
        columns["t_mono_ns"] = (
            pa.nulls(n, pa.int64()) if c["t_mono"] is None else arrow.array(c["t_mono"])
        )
    columns |= {
        "channel": arrow.dictionary(c["channel"], c["channels"]),
        "message": arrow.dictionary(c["message"], c["messages"]),
        "signal": arrow.dictionary(c["signal"], c["signals"]),
        "value": arrow.array(c["value"], c["null"]),
    }
    if c["label"] is not None:
        columns["label"] = arrow.dictionary(c["label"], c["labels"], c["label"] < 0)
    return pa.table(columns)


class _ParquetSink(_Sink):
    """The long table as Parquet: a row group per batch; dictionary pages only for the
    name columns (dictionary-encoding the float columns costs more than it saves);
    min/max statistics only for ``t`` (every row group has every name)."""

    def __init__(self, path: Path, decoder: Decoder, options: SinkOptions) -> None:
        super().__init__(path, decoder, options)
        try:
            import pyarrow.parquet as pq
        except ImportError:
            raise UsageError(
                "Parquet output needs pyarrow (pip install 'tiremu[parquet]')"
            ) from None
        import pyarrow as pa

        self.schema = pa.schema(
            [("t", pa.float64())] + [("t_mono_ns", pa.int64())] * options.mono
            + [("channel", pa.dictionary(pa.int32(), pa.string())),
             ("message", pa.dictionary(pa.int32(), pa.string())),
             ("signal", pa.dictionary(pa.int32(), pa.string())), ("value", pa.float64())]
            + ([("label", pa.dictionary(pa.int32(), pa.string()))] if options.choices else [])
        )  # fmt: skip
        self.signal_metadata = long_signals_metadata(decoder)
        self.writer = pq.ParquetWriter(
            str(path),
            self.schema,
            compression=options.compression,
            use_dictionary=["channel", "message", "signal", "label"],
            write_statistics=["t"],
        )

    def write(self, result: DecodeResult) -> None:
        table = _arrow_table(self._columns(result), self.options.mono)
        if table.num_rows:
            self.writer.write_table(table)

    def close(self) -> None:
        provenance = self.options.provenance
        meta = provenance.metadata() if provenance is not None else {}
        self.writer.add_key_value_metadata({**meta, **self.signal_metadata})
        self.writer.close()


class CsvSink(_Sink):
    """The long table as CSV (pyarrow's writer if installed, else the csv module); path
    ``-``: standard output."""

    def __init__(self, path: Path, decoder: Decoder, options: SinkOptions) -> None:
        super().__init__(path, decoder, options)
        self.stdout = path == STDIO
        self.file = sys.stdout.buffer if self.stdout else open(path, "wb")  # noqa: SIM115
        self.header = True

    def write(self, result: DecodeResult) -> None:
        c = self._columns(result)
        try:
            import pyarrow.csv as pacsv
        except ImportError:
            pacsv = None
        if pacsv is not None:
            table = _arrow_table(c, self.options.mono)
            for name in ("channel", "message", "signal", "label"):
                i = table.schema.get_field_index(name)
                if i < 0:
                    continue
                table = table.set_column(i, name, table.column(name).cast("string"))
            options = pacsv.WriteOptions(include_header=self.header)
            pacsv.write_csv(table, self.file, write_options=options)
            self.header = False
            return
        import csv
        import io

        text = io.StringIO(newline="")
        w = csv.writer(text)
        labelled = c["label"] is not None
        mono = self.options.mono
        if self.header:
            w.writerow(["t", *["t_mono_ns"] * mono, "channel", "message", "signal", "value"]
                       + ["label"] * labelled)  # fmt: skip
            self.header = False
        n = c["t"].shape[0]
        null = c["null"] if c["null"] is not None else np.zeros(n, np.bool_)
        label = c["label"] if labelled else np.full(n, -1, np.int32)
        t_mono = c["t_mono"] if c["t_mono"] is not None else np.full(n, -1, np.int64)
        for t, tm, ch, m, sg, v, no, lb in zip(
            c["t"], t_mono, c["channel"], c["message"], c["signal"], c["value"], null, label,
            strict=True,
        ):  # fmt: skip
            row = [repr(float(t)), *([str(tm) if tm >= 0 else ""] * mono), c["channels"][ch],
                   c["messages"][m], c["signals"][sg], "" if no else repr(float(v))]  # fmt: skip
            w.writerow(row + ([c["labels"][lb] if lb >= 0 else ""] if labelled else []))
        self.file.write(text.getvalue().encode())

    def close(self) -> None:
        if self.header:
            self.write(DecodeResult([], ()))
        if self.stdout:
            self.file.flush()
        else:
            self.file.close()


def topic_schema(table: MessageTable) -> tuple[str, bytes]:
    """Schema name and JSON Schema of a decoded message's topic (daemon.mcap_format): a
    value is a number, or null (a reserved code, named in ``codes``, or a NaN float);
    ``labels``: the ``VAL_`` texts (``--choices``)."""
    topic = fmt.decoded_topic(table.name)
    units = {name: table.units.get(name, "") for name in table.columns}
    signals = {name: {"description": unit} if unit else {} for name, unit in units.items()}
    text = f"Decoded DBC message {table.name} (ID {table.frame_id:#x})"
    return fmt.decoded_schema_name(topic), fmt.decoded_schema(topic, text, signals)


class _McapSink(_Sink):
    """One JSON topic ``/decoded/<message>`` per message, messages in frame order."""

    def __init__(self, path: Path, decoder: Decoder, options: SinkOptions) -> None:
        super().__init__(path, decoder, options)
        from tiremu.daemon.mcap_writer import McapWriter

        self.file = open(path, "wb")  # noqa: SIM115 - closed in close()
        self.writer = McapWriter(self.file, header=fmt.header_metadata())
        self.topics: dict[str, str] = {}
        self.seq = 0

    def write(self, result: DecodeResult) -> None:
        w = self.writer
        topics = []
        for table in result.tables:
            if table.name not in self.topics:
                topic = self.topics[table.name] = fmt.decoded_topic(table.name)
                w.channel(topic, topic_schema(table))
            topics.append(self.topics[table.name])
        rows = [(int(r), ti, i) for ti, t in enumerate(result.tables) for i, r in enumerate(t.row)]
        rows.sort()
        channels = result.channels or ("",)
        cols = [
            [(name, col, t.present.get(name), t.null.get(name)) for name, col in t.columns.items()]
            for t in result.tables
        ]
        for _, ti, i in rows:
            table = result.tables[ti]
            parts = [f'"bus":{json.dumps(channels[table.channel[i]])}']
            if table.t_mono is not None:
                parts.append(f'"t_mono_ns":{int(table.t_mono[i])}')
            codes, labels = [], []
            for name, col, present, null in cols[ti]:
                if present is not None and not present[i]:
                    continue
                v = float(col[i])
                finite = v == v and v not in (float("inf"), float("-inf"))
                parts.append(f'"{name}":{v!r}' if finite else f'"{name}":null')
                table_choices = table.choices.get(name)
                if table_choices:
                    text = table_choices.get(int(table.raw[name][i]))
                    if text is not None and null is not None and null[i]:
                        codes.append(f'"{name}":{json.dumps(text)}')
                    if text is not None and self.labels is not None:
                        labels.append(f'"{name}":{json.dumps(text)}')
            if codes:
                parts.append('"codes":{' + ",".join(codes) + "}")
            if labels:
                parts.append('"labels":{' + ",".join(labels) + "}")
            t_ns = round(float(table.t[i]) * 1e9)
            data = ("{" + ",".join(parts) + "}").encode()
            w.message(topics[ti], log_time=t_ns, data=data, sequence=self.seq)
            self.seq += 1

    def close(self) -> None:
        self.writer.finish()
        self.file.close()


SINKS: dict[str, type[_Sink]] = {
    ".csv": CsvSink,
    ".parquet": _ParquetSink,
    ".mcap": _McapSink,
}
