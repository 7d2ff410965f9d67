"""``tiremu decode LOG --dbc DBC... -o OUT``: a log to physical signal values.

Output by the extension of OUT:

- ``.csv`` / ``.parquet``: a long table, one row per decoded signal value, columns
  ``t`` (log time, s), ``channel``, ``message``, ``signal``, ``value`` (float64). The log
  is read, decoded and written in batches (about 130,000 frames or an 8 MiB candump
  chunk; a Parquet row group each), so memory stays bounded; within a batch rows are
  grouped by message (DBC order), then signal, each group in frame order; a multiplexed
  signal has rows only for frames whose multiplexer selects it. Parquet compression:
  ``--compression`` (default snappy; zstd gives ~40% smaller files, slower). Pivot with e.g.
  ``df[df.message == "WFT_F_FL"].pivot_table(index="t", columns="signal", values="value")``.
- ``.mcap``: one JSON topic ``/dbc/<message>`` per DBC message (a JSON Schema per topic, so
  Foxglove plots it), one message per frame with ``channel`` and the signal values;
  ``log_time`` is the frame time.

``VAL_`` codes (NOT_AVAILABLE, ERROR, ...) are output as their raw code scaled like any
value. Counts of unknown IDs, error, remote and too-short frames go to stderr. A damaged
log: the frames before the damage are decoded and written, then one error line, exit 1
(``--tolerant``: damaged parts skipped and counted, exit 0).
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dbc.load import load_dbc_files
from replay.decode import Decoder, DecodeResult, MessageTable
from replay.logs import SUPPORTED, LogError, ReadStats, iter_log_arrays
from tiremu.cli import UsageError
from tiremu.outputs import add_force_argument, check_output

OUTPUTS = (".csv", ".parquet", ".mcap")
COMPRESSIONS = ("snappy", "lz4", "zstd", "gzip", "none")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``tiremu decode``."""
    parser.add_argument("log", help="input log (" + " ".join(SUPPORTED) + ")")
    parser.add_argument("--dbc", nargs="+", required=True, metavar="DBC", help="DBC file(s)")
    parser.add_argument("-o", "--output", required=True, help="output .csv, .parquet or .mcap")
    add_force_argument(parser)
    parser.add_argument(
        "--signals", metavar="REGEX", help="only signals whose name or Message.Signal matches"
    )
    parser.add_argument(
        "--tolerant", action="store_true", help="skip damaged parts of the log (counted)"
    )
    parser.add_argument(
        "--compression",
        choices=COMPRESSIONS,
        default="snappy",
        help="Parquet compression (default snappy: fast; zstd: smaller files)",
    )
    parser.add_argument(
        "--include-tx", action="store_true", help="MCAP input: also the /can/<bus>/tx frames"
    )


def _progress(label: str) -> Callable[[int, int], None] | None:
    if not sys.stderr.isatty():
        return None
    last = [0.0]

    def show(done: int, total: int) -> None:
        now = time.monotonic()
        if now - last[0] > 0.2 or done >= total:
            last[0] = now
            pct = 100.0 * done / total if total else 100.0
            print(f"\r{label}: {pct:5.1f}%", end="\n" if done >= total else "", file=sys.stderr)

    return show


def long_columns(
    result: DecodeResult, messages: list[str] | None = None, signals: list[str] | None = None
) -> dict[str, Any]:
    """The long table as numpy columns plus dictionaries (codes for channel/message/signal).

    ``messages``/``signals``: fixed name tables to code against (names are added if new).
    """
    ts, chans, msgs, sigs, vals = [], [], [], [], []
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
            nan = np.isnan(col)
            keep = ~nan if nan.any() else slice(None)
            ts.append(table.t[keep])
            chans.append(table.channel[keep])
            vals.append(col[keep])
            n = vals[-1].shape[0]
            msgs.append(np.full(n, mi, np.int32))
            sigs.append(np.full(n, si, np.int32))

    def cat(parts: list[Any], dtype: Any) -> Any:
        return np.concatenate(parts).astype(dtype, copy=False) if parts else np.empty(0, dtype)

    return {
        "t": cat(ts, np.float64),
        "channel": cat(chans, np.int32),
        "message": cat(msgs, np.int32),
        "signal": cat(sigs, np.int32),
        "value": cat(vals, np.float64),
        "channels": list(result.channels) or [""],
        "messages": message_names,
        "signals": signal_names,
    }


class _Sink:
    """Output of decoded batches in order; ``close`` finishes the file."""

    def __init__(self, path: Path, decoder: Decoder, compression: str) -> None:
        self.path = path
        self.compression = compression
        self.messages = [p.name for p in decoder.plans.values()]
        self.signals = list(
            dict.fromkeys(s.name for p in decoder.plans.values() for s in p.signals)
        )
        self.channels: dict[str, int] = {}

    def write(self, result: DecodeResult) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def _columns(self, result: DecodeResult) -> dict[str, Any]:
        """Long columns coded against the sink's tables (channels in first-seen order)."""
        c = long_columns(result, self.messages, self.signals)
        remap = np.array(
            [self.channels.setdefault(n, len(self.channels)) for n in c["channels"]], np.int32
        )
        c["channel"] = remap[c["channel"]]
        c["channels"] = list(self.channels) or [""]
        return c


def _arrow_table(c: dict[str, Any]) -> Any:
    import pyarrow as pa

    def dictionary(codes: Any, names: list[str]) -> Any:
        return pa.DictionaryArray.from_arrays(pa.array(codes), pa.array(names or [""], pa.string()))

    return pa.table(
        {
            "t": pa.array(c["t"]),
            "channel": dictionary(c["channel"], c["channels"]),
            "message": dictionary(c["message"], c["messages"]),
            "signal": dictionary(c["signal"], c["signals"]),
            "value": pa.array(c["value"]),
        }
    )


class _ParquetSink(_Sink):
    """The long table as Parquet: a row group per batch; dictionary pages only for the
    name columns (dictionary-encoding the float columns costs more than it saves)."""

    def __init__(self, path: Path, decoder: Decoder, compression: str) -> None:
        super().__init__(path, decoder, compression)
        try:
            import pyarrow.parquet as pq
        except ImportError:
            raise UsageError(
                "Parquet output needs pyarrow (pip install 'tiremu[parquet]')"
            ) from None
        import pyarrow as pa

        self.schema = pa.schema(
            [("t", pa.float64()), ("channel", pa.dictionary(pa.int32(), pa.string())),
             ("message", pa.dictionary(pa.int32(), pa.string())),
             ("signal", pa.dictionary(pa.int32(), pa.string())), ("value", pa.float64())]
        )  # fmt: skip
        self.writer = pq.ParquetWriter(
            str(path),
            self.schema,
            compression=compression,
            use_dictionary=["channel", "message", "signal"],
            write_statistics=["t", "channel", "message", "signal"],
        )

    def write(self, result: DecodeResult) -> None:
        table = _arrow_table(self._columns(result))
        if table.num_rows:
            self.writer.write_table(table)

    def close(self) -> None:
        self.writer.close()


class _CsvSink(_Sink):
    """The long table as CSV (pyarrow's writer if installed, else the csv module)."""

    def __init__(self, path: Path, decoder: Decoder, compression: str) -> None:
        super().__init__(path, decoder, compression)
        self.file = open(path, "wb")  # noqa: SIM115 - closed in close()
        self.header = True

    def write(self, result: DecodeResult) -> None:
        c = self._columns(result)
        try:
            import pyarrow.csv as pacsv
        except ImportError:
            pacsv = None
        if pacsv is not None:
            table = _arrow_table(c)
            for i, name in ((1, "channel"), (2, "message"), (3, "signal")):
                table = table.set_column(i, name, table.column(name).cast("string"))
            options = pacsv.WriteOptions(include_header=self.header)
            pacsv.write_csv(table, self.file, write_options=options)
            self.header = False
            return
        import csv
        import io

        text = io.StringIO(newline="")
        w = csv.writer(text)
        if self.header:
            w.writerow(["t", "channel", "message", "signal", "value"])
            self.header = False
        for t, ch, m, sg, v in zip(
            c["t"], c["channel"], c["message"], c["signal"], c["value"], strict=True
        ):
            w.writerow([repr(float(t)), c["channels"][ch], c["messages"][m], c["signals"][sg],
                        repr(float(v))])  # fmt: skip
        self.file.write(text.getvalue().encode())

    def close(self) -> None:
        if self.header:
            self.write(DecodeResult([], ()))
        self.file.close()


def topic_schema(table: MessageTable) -> dict[str, Any]:
    """JSON Schema of a decoded message's topic."""
    props: dict[str, Any] = {"channel": {"type": "string"}}
    for name in table.columns:
        unit = table.units.get(name, "")
        props[name] = {"type": "number", **({"description": unit} if unit else {})}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": table.name,
        "description": f"Decoded DBC message {table.name} (ID {table.frame_id:#x})",
        "type": "object",
        "properties": props,
        "required": ["channel"],
    }


class _McapSink(_Sink):
    """One JSON topic ``/dbc/<message>`` per message, messages in frame order."""

    def __init__(self, path: Path, decoder: Decoder, compression: str) -> None:
        super().__init__(path, decoder, compression)
        from mcap.writer import Writer

        self.file = open(path, "wb")  # noqa: SIM115 - closed in close()
        self.writer = Writer(self.file)
        self.writer.start(profile="", library="tiremu decode")
        self.topics: dict[str, int] = {}
        self.seq = 0

    def write(self, result: DecodeResult) -> None:
        w = self.writer
        chan_ids = []
        for table in result.tables:
            if table.name not in self.topics:
                schema = w.register_schema(
                    table.name, "jsonschema", json.dumps(topic_schema(table)).encode()
                )
                self.topics[table.name] = w.register_channel(f"/dbc/{table.name}", "json", schema)
            chan_ids.append(self.topics[table.name])
        rows = [(int(r), ti, i) for ti, t in enumerate(result.tables) for i, r in enumerate(t.row)]
        rows.sort()
        channels = result.channels or ("",)
        cols = [list(t.columns.items()) for t in result.tables]
        for _, ti, i in rows:
            table = result.tables[ti]
            parts = [f'"channel":{json.dumps(channels[table.channel[i]])}']
            for name, col in cols[ti]:
                v = float(col[i])
                if v == v and v not in (float("inf"), float("-inf")):
                    parts.append(f'"{name}":{v!r}')
            t_ns = round(float(table.t[i]) * 1e9)
            data = ("{" + ",".join(parts) + "}").encode()
            w.add_message(
                chan_ids[ti], log_time=t_ns, publish_time=t_ns, data=data, sequence=self.seq
            )
            self.seq += 1

    def close(self) -> None:
        self.writer.finish()  # type: ignore[no-untyped-call]
        self.file.close()


SINKS: dict[str, type[_Sink]] = {
    ".csv": _CsvSink,
    ".parquet": _ParquetSink,
    ".mcap": _McapSink,
}


class _Background:
    """Runs the sink in a thread so writing batch k overlaps reading batch k + 1."""

    def __init__(self, sink: _Sink) -> None:
        self.sink = sink
        self.queue: queue.Queue[DecodeResult | None] = queue.Queue(maxsize=2)
        self.failure: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="tiremu-decode-writer", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while (item := self.queue.get()) is not None:
            if self.failure is None:
                try:
                    self.sink.write(item)
                except BaseException as exc:  # re-raised in the main thread by close()
                    self.failure = exc

    def put(self, result: DecodeResult) -> None:
        if self.failure is not None:
            raise self.failure
        self.queue.put(result)

    def close(self) -> None:
        self.queue.put(None)
        self.thread.join()
        try:
            if self.failure is not None:
                raise self.failure
        finally:
            self.sink.close()


def decode_file(
    log: str | os.PathLike[str],
    decoder: Decoder,
    out: str | os.PathLike[str],
    *,
    tolerant: bool = False,
    include_tx: bool = False,
    stats: ReadStats | None = None,
    compression: str = "snappy",
) -> tuple[DecodeResult, LogError | None]:
    """Read, decode and write batch by batch; a damaged log's rows before the damage are
    written before returning. The result has the counts, not the tables."""
    out_path = Path(out)
    st = stats if stats is not None else ReadStats()
    part = out_path.with_name(out_path.name + ".part")
    error: LogError | None = None
    total = DecodeResult([], ())
    try:
        sink = _Background(SINKS[out_path.suffix.lower()](part, decoder, compression))
        try:
            batches = iter_log_arrays(
                log, tolerant=tolerant, stats=st, include_tx=include_tx,
                progress=_progress("reading"),
            )  # fmt: skip
            try:
                for frames in batches:
                    result = decoder.decode(frames)
                    sink.put(result)
                    total.absorb(result)
                    total.channels = result.channels
            except LogError as exc:
                error = exc
        finally:
            sink.close()
        os.replace(part, out_path)
    except OSError as exc:
        part.unlink(missing_ok=True)
        raise UsageError(f"{out_path}: cannot write: {exc.strerror or exc}") from None
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    return total, error


def run(args: argparse.Namespace) -> int:
    """Run ``tiremu decode``."""
    log, out = Path(args.log), Path(args.output)
    if log.suffix.lower() not in SUPPORTED:
        raise UsageError(
            f"{log}: unknown log format {log.suffix or '(none)'!r}; supported: "
            + " ".join(SUPPORTED)
        )
    if not log.is_file():
        raise UsageError(f"{log}: no such file")
    if out.suffix.lower() not in OUTPUTS:
        raise UsageError(f"{out}: unknown output format; use one of " + " ".join(OUTPUTS))
    check_output(out, [log, *map(Path, args.dbc)], force=args.force)
    try:
        decoder = Decoder([load_dbc_files([Path(p) for p in args.dbc])], args.signals)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    except Exception as exc:  # re.error from a bad --signals
        raise UsageError(f"--signals: {' '.join(str(exc).split())}") from None
    stats = ReadStats()
    result, error = decode_file(
        log, decoder, out, tolerant=args.tolerant, include_tx=args.include_tx, stats=stats,
        compression=args.compression,
    )  # fmt: skip
    print(f"tiremu decode: {out}: {result.values} values; {result.summary()}", file=sys.stderr)
    if stats.skipped:
        print(
            f"tiremu decode: skipped {stats.skipped} damaged parts of {log}; first: "
            f"{stats.errors[0] if stats.errors else '?'}",
            file=sys.stderr,
        )
    if error is not None:
        print(f"tiremu decode: error: {error}", file=sys.stderr)
        return 1
    return 0
