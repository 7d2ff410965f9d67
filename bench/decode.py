"""Decode throughput: ``tiremu decode`` (log -> Parquet) against python-can + cantools.

Usage: ``.venv/bin/python bench/decode.py [--quick] [--runs N]``.

For a mixed log (reference DBC + tests/data/mixed.dbc, see replay/mixedlog.py) and a
regular reference-DBC log, each 1,000,000 frames as candump ``.log`` and ``.blf``
(generated once, cached in bench/.cache/): the median of N end-to-end runs of
``replay.decode_cli.decode_file`` to Parquet, then python-can's ``LogReader`` with a
per-frame cantools ``decode`` loop on the first 100,000 frames (scaled per frame), and
asammdf's ``extract_bus_logging`` on an MF4 of the first 100,000 frames if asammdf is
installed (the MF4 is written once, untimed). The decoded values of the subsample are
checked against cantools. ``--quick``: 20,000-frame logs, agreement checks only, and
BENCHMARKS.md is left alone.
"""

from __future__ import annotations

import argparse
import itertools
import logging
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.baseline import per_frame_decoder  # noqa: E402
from bench.report import machine_line, update_section  # noqa: E402
from tiremu.dbc import load_reference, reference_dbc_path  # noqa: E402
from tiremu.dbc.quality import reserved_codes  # noqa: E402
from tiremu.replay import mixedlog  # noqa: E402
from tiremu.replay.decode import Decoder  # noqa: E402
from tiremu.replay.decode_cli import decode_file  # noqa: E402
from tiremu.replay.io import read_log_array, write_log  # noqa: E402

CACHE = ROOT / "bench" / ".cache"
MIXED_DBC = ROOT / "tests" / "data" / "mixed.dbc"
logging.getLogger("can").setLevel(logging.ERROR)


def _log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def make_logs(n: int) -> dict[str, tuple[list[Path], dict[str, Path]]]:
    """The cached logs: name -> (DBC paths, {ext: path})."""
    CACHE.mkdir(parents=True, exist_ok=True)
    (CACHE / ".gitignore").write_text("*\n")
    ref = load_reference()
    test_db = cantools.database.load_file(str(MIXED_DBC))
    specs = {
        "mixed": ([reference_dbc_path(), MIXED_DBC], lambda: mixedlog.mixed([ref, test_db], n)),
        "regular": ([reference_dbc_path()], lambda: mixedlog.regular([ref], n)),
    }
    out: dict[str, tuple[list[Path], dict[str, Path]]] = {}
    for name, (dbcs, make) in specs.items():
        paths = {ext: CACHE / f"{name}-{n}{ext}" for ext in (".log", ".blf")}
        missing = [p for p in paths.values() if not p.exists()]
        if missing:
            frames = make()
            for p in missing:
                _log(f"writing {p.name} ...")
                tmp = p.with_name(p.name + ".part" + p.suffix)
                write_log(tmp, (f.msg for f in frames.messages()))
                tmp.replace(p)
        out[name] = (list(dbcs), paths)
    return out


def baseline(path: Path, dbcs: list[Path], n: int) -> tuple[float, list[Any]]:
    """Seconds per frame of LogReader + per-frame cantools decode, and the decoded rows."""
    decode = per_frame_decoder(str(p) for p in dbcs)
    rows: list[Any] = []
    t0 = time.perf_counter()
    count = 0
    for msg in itertools.islice(can.LogReader(str(path)), n):
        count += 1
        got = decode(msg)
        if got is not None:
            rows.append((msg.timestamp, *got))
    return (time.perf_counter() - t0) / count, rows


def check_agreement(path: Path, dbcs: list[Path], rows: list[Any], n: int) -> int:
    """Our values of the first n frames equal the baseline's; returns values compared."""
    dbs = [cantools.database.load_file(str(p)) for p in dbcs]
    frames = read_log_array(path).take(slice(0, n))
    result = Decoder(dbs).decode(frames)
    ours: dict[tuple[float, str], dict[str, float | None]] = {}
    for tab in result.tables:
        for i in range(len(tab)):
            ours[(float(tab.t[i]), tab.name)] = {
                k: None if k in tab.null and tab.null[k][i] else float(c[i])
                for k, c in tab.columns.items()
            }
    signals = {(m.name, sg.name): sg for db in dbs for m in db.messages for sg in m.signals}
    compared = 0
    for t, name, values in rows:
        mine = ours[(t, name)]
        for k, v in values.items():
            got = mine[k]
            if got is None:  # a reserved raw code (dbc.quality): null here, a number there
                sg = signals[(name, k)]
                codes = reserved_codes(sg.length)
                raw = round((float(v) - sg.offset) / sg.scale)
                assert raw in (codes.not_available, codes.error), (name, k, v)
            else:
                assert got == float(v) or (got != got and v != v), (name, k, got, v)
            compared += 1
    return compared


def asammdf_rate(path: Path, dbcs: list[Path], n: int) -> float | None:
    """Seconds per frame of asammdf's extract_bus_logging, or None without asammdf."""
    try:
        from asammdf import MDF
    except ImportError:
        return None
    mf4 = CACHE / f"{path.stem}-{n}.mf4"
    if not mf4.exists():
        _log(f"writing {mf4.name} (python-can MF4Writer, slow) ...")
        frames = read_log_array(path).take(slice(0, n))
        with can.io.MF4Writer(str(mf4)) as w:
            for f in frames.messages():
                w.on_message_received(f.msg)
    t0 = time.perf_counter()
    mdf = MDF(str(mf4))
    mdf.extract_bus_logging({"CAN": [(str(p), 0) for p in dbcs]})
    return (time.perf_counter() - t0) / n


def _goals(rows: list[Any]) -> str:
    """Which goals the rows meet, as text."""
    parts = []
    for name, ext, _f, _v, _m, ours, base, mdf, *_ in rows:
        need = 20 if ext == ".log" else 10
        ok = base / ours >= need and (mdf is None or mdf > ours)
        parts.append(f"{name}{ext} {'met' if ok else 'missed'} ({base / ours:.1f}x of {need}x"
                     + (f", {mdf / ours:.1f}x asammdf" if mdf else "") + ")")  # fmt: skip
    return "; ".join(parts)


def main() -> int:
    """Run the benchmark; write the Decoding section of BENCHMARKS.md unless --quick."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small logs, no file update")
    parser.add_argument("--runs", type=int, default=5, help="runs of our decoder per log")
    args = parser.parse_args()
    n = 20_000 if args.quick else 1_000_000
    sub = 5_000 if args.quick else 100_000
    runs = 1 if args.quick else args.runs
    logs = make_logs(n)
    rows_out = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.parquet"
        for name, (dbcs, paths) in logs.items():
            dbs = [cantools.database.load_file(str(p)) for p in dbcs]
            decoder = Decoder(dbs)
            for ext, path in paths.items():
                times = []
                for _ in range(runs):
                    t0 = time.perf_counter()
                    result, error = decode_file(path, decoder, out)
                    times.append(time.perf_counter() - t0)
                    assert error is None
                med = statistics.median(times)
                per_base, rows = baseline(path, dbcs, sub)
                compared = check_agreement(path, dbcs, rows, sub)
                mdf = asammdf_rate(path, dbcs, sub) if not args.quick and ext == ".log" else None
                ours = med / result.frames
                rows_out.append((name, ext, result.frames, result.values, med, ours, per_base,
                                 mdf, compared, min(times), max(times)))  # fmt: skip
                _log(
                    f"{name}{ext}: ours {med:.3f} s ({1 / ours / 1e6:.2f} M frames/s), "
                    f"python-can+cantools {per_base * 1e6:.2f} us/frame -> {per_base / ours:.1f}x"
                    + (f", asammdf {mdf * 1e6:.2f} us/frame" if mdf else "")
                    + f"; {compared} values agree"
                )
    if args.quick:
        _log("quick: tools agree; BENCHMARKS.md not updated")
        return 0
    lines = [
        "## Decoding (`tiremu decode`, log -> Parquet)",
        "",
        f"Command: `.venv/bin/python bench/decode.py --runs {runs}`; machine: {machine_line()}, "
        f"python-can {can.__version__}, cantools {cantools.__version__}. "
        f"Ours: end to end (read, decode, write a snappy Parquet long table; batches of "
        f"~130k frames, written in a background thread), median of {runs} "
        f"runs. python-can + cantools: `LogReader` and a per-frame `Message.decode` loop "
        f"(no output written) on the first {sub:,} frames, scaled per frame; asammdf: "
        f"`MDF.extract_bus_logging` on an MF4 of the first {sub:,} frames of the candump log.",
        "",
        "| log | format | frames | values | ours median [s] | ours [M frames/s] | min-max [s] "
        "| python-can+cantools [us/frame] | ratio | asammdf [us/frame] | ratio asammdf |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, ext, frames, values, med, ours, base, mdf, _c, lo, hi in rows_out:
        lines.append(
            f"| {name} | {ext} | {frames:,} | {values:,} | {med:.3f} | {1 / ours / 1e6:.2f} | "
            f"{lo:.2f}-{hi:.2f} | {base * 1e6:.2f} | {base / ours:.1f}x | "
            + (f"{mdf * 1e6:.2f} | {mdf / ours:.1f}x |" if mdf else "- | - |")
        )
    agree = sum(r[8] for r in rows_out)
    lines += [
        "",
        f"Agreement: {agree:,} decoded values of the subsamples equal cantools "
        "`decode(decode_choices=False)` exactly.",
        "Goals: >= 20x python-can+cantools per frame for candump, >= 10x for BLF, and faster "
        "than asammdf: " + _goals(rows_out) + ".",
        "",
        "Where the time goes (CPU time per 1M frames, in-process, phase by phase; measured "
        "2026-12-17 on a loaded machine): reading candump 0.23 s (regular) to 0.29-0.34 s "
        "(mixed: the fixed-layout SWAR path, the newline scan, row gathers and the general "
        "parser for the odd lines), BLF 0.26-0.35 s (zlib about 0.1 s of it), decoding "
        "0.06-0.12 s, the long columns 0.04-0.08 s and the Parquet write 0.16-0.19 s, which "
        "the writer thread overlaps with reading only as far as the 2 cores and the GIL "
        "allow. The long table's size (t repeated per signal) bounds what is left.",
    ]
    update_section("decode", "\n".join(lines))
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
