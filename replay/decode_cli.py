"""``tiremu decode LOG --dbc DBC... -o OUT``: a log to physical signal values.

Output by the extension of OUT:

- ``.csv`` / ``.parquet``: a long table, one row per decoded signal value, columns
  ``t`` (log time, s), ``channel``, ``message``, ``signal``, ``value`` (float64). Rows are
  grouped by message (DBC order), then signal, each group in frame order; a multiplexed
  signal has rows only for frames whose multiplexer selects it. Pivot with e.g.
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
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from replay.decode import Decoder, DecodeResult, MessageTable, load_databases
from replay.logs import SUPPORTED, FrameArray, LogError, ReadStats, read_log_array
from tiremu.cli import UsageError

OUTPUTS = (".csv", ".parquet", ".mcap")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``tiremu decode``."""
    parser.add_argument("log", help="input log (" + " ".join(SUPPORTED) + ")")
    parser.add_argument("--dbc", nargs="+", required=True, metavar="DBC", help="DBC file(s)")
    parser.add_argument("-o", "--output", required=True, help="output .csv, .parquet or .mcap")
    parser.add_argument(
        "--signals", metavar="REGEX", help="only signals whose name or Message.Signal matches"
    )
    parser.add_argument(
        "--tolerant", action="store_true", help="skip damaged parts of the log (counted)"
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


def long_columns(result: DecodeResult) -> dict[str, Any]:
    """The long table as numpy columns plus dictionaries (codes for channel/message/signal)."""
    ts, chans, msgs, sigs, vals = [], [], [], [], []
    signal_names: list[str] = []
    for mi, table in enumerate(result.tables):
        for name, col in table.columns.items():
            keep = ~np.isnan(col) if np.isnan(col).any() else slice(None)
            ts.append(table.t[keep])
            chans.append(table.channel[keep])
            vals.append(col[keep])
            n = vals[-1].shape[0]
            msgs.append(np.full(n, mi, np.int32))
            sigs.append(np.full(n, len(signal_names), np.int32))
            signal_names.append(name)

    def cat(parts: list[Any], dtype: Any) -> Any:
        return np.concatenate(parts).astype(dtype, copy=False) if parts else np.empty(0, dtype)

    return {
        "t": cat(ts, np.float64),
        "channel": cat(chans, np.int32),
        "message": cat(msgs, np.int32),
        "signal": cat(sigs, np.int32),
        "value": cat(vals, np.float64),
        "channels": list(result.channels) or [""],
        "messages": [t.name for t in result.tables],
        "signals": signal_names,
    }


def _arrow_table(result: DecodeResult) -> Any:
    import pyarrow as pa

    c = long_columns(result)

    def dictionary(codes: Any, names: list[str]) -> Any:
        return pa.DictionaryArray.from_arrays(pa.array(codes), pa.array(names, pa.string()))

    return pa.table(
        {
            "t": pa.array(c["t"]),
            "channel": dictionary(c["channel"], c["channels"]),
            "message": dictionary(c["message"], c["messages"] or [""]),
            "signal": dictionary(c["signal"], c["signals"] or [""]),
            "value": pa.array(c["value"]),
        }
    )


def write_parquet(result: DecodeResult, path: Path) -> None:
    """The long table as Parquet (zstd)."""
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise UsageError("Parquet output needs pyarrow (pip install 'tiremu[parquet]')") from None
    pq.write_table(_arrow_table(result), str(path), compression="zstd")


def write_csv(result: DecodeResult, path: Path) -> None:
    """The long table as CSV (pyarrow's writer if installed, else the csv module)."""
    try:
        import pyarrow.csv as pacsv
    except ImportError:
        pacsv = None
    if pacsv is not None:
        table = _arrow_table(result)
        table = table.set_column(1, "channel", table.column("channel").cast("string"))
        table = table.set_column(2, "message", table.column("message").cast("string"))
        table = table.set_column(3, "signal", table.column("signal").cast("string"))
        pacsv.write_csv(table, str(path))
        return
    import csv

    c = long_columns(result)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "channel", "message", "signal", "value"])
        for t, ch, m, s, v in zip(
            c["t"], c["channel"], c["message"], c["signal"], c["value"], strict=True
        ):
            w.writerow([repr(float(t)), c["channels"][ch], c["messages"][m], c["signals"][s],
                        repr(float(v))])  # fmt: skip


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


def write_mcap(result: DecodeResult, path: Path) -> None:
    """One JSON topic ``/dbc/<message>`` per message, messages in frame order."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="tiremu decode")
        chan_ids = []
        for table in result.tables:
            schema = w.register_schema(
                table.name, "jsonschema", json.dumps(topic_schema(table)).encode()
            )
            chan_ids.append(w.register_channel(f"/dbc/{table.name}", "json", schema))
        rows = [(int(r), ti, i) for ti, t in enumerate(result.tables) for i, r in enumerate(t.row)]
        rows.sort()
        channels = result.channels or ("",)
        cols = [list(t.columns.items()) for t in result.tables]
        for seq, (_, ti, i) in enumerate(rows):
            table = result.tables[ti]
            parts = [f'"channel":{json.dumps(channels[table.channel[i]])}']
            for name, col in cols[ti]:
                v = float(col[i])
                if v == v and v not in (float("inf"), float("-inf")):
                    parts.append(f'"{name}":{v!r}')
            t_ns = round(float(table.t[i]) * 1e9)
            data = ("{" + ",".join(parts) + "}").encode()
            w.add_message(chan_ids[ti], log_time=t_ns, publish_time=t_ns, data=data, sequence=seq)
        w.finish()  # type: ignore[no-untyped-call]


WRITERS: dict[str, Callable[[DecodeResult, Path], None]] = {
    ".csv": write_csv,
    ".parquet": write_parquet,
    ".mcap": write_mcap,
}


def decode_file(
    log: str | os.PathLike[str],
    decoder: Decoder,
    out: str | os.PathLike[str],
    *,
    tolerant: bool = False,
    include_tx: bool = False,
    stats: ReadStats | None = None,
) -> tuple[DecodeResult, LogError | None]:
    """Read, decode and write; a damaged log's partial result is written before returning."""
    out_path = Path(out)
    writer = WRITERS[out_path.suffix.lower()]
    st = stats if stats is not None else ReadStats()
    error: LogError | None = None
    try:
        frames = read_log_array(
            log, tolerant=tolerant, stats=st, include_tx=include_tx, progress=_progress("reading")
        )
    except LogError as exc:
        error = exc
        frames = exc.partial if exc.partial is not None else FrameArray.empty()
    result = decoder.decode(frames, progress=_progress("decoding"))
    part = out_path.with_name(out_path.name + ".part")
    try:
        writer(result, part)
        os.replace(part, out_path)
    except OSError as exc:
        part.unlink(missing_ok=True)
        raise UsageError(f"{out_path}: cannot write: {exc.strerror or exc}") from None
    return result, error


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
    try:
        dbs = load_databases(args.dbc)
        decoder = Decoder(dbs, args.signals)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    except Exception as exc:  # re.error from a bad --signals
        raise UsageError(f"--signals: {' '.join(str(exc).split())}") from None
    stats = ReadStats()
    result, error = decode_file(
        log, decoder, out, tolerant=args.tolerant, include_tx=args.include_tx, stats=stats
    )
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
