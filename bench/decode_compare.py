"""Log decoding side by side, each tool in its own process: frames/s, peak memory, agreement.

    .venv/bin/python bench/decode_compare.py          # writes the "decode-compare" section
    .venv/bin/python bench/decode_compare.py --quick  # small logs, 1 run, checks only
    .venv/bin/python bench/decode_compare.py --baseline /tmp/base  # also another tree's

The tools, on the same logs (the cached logs of bench/decode.py: a mixed log, reference
DBC + tests/data/mixed.dbc, and a regular reference-DBC log):

- ``tiremu decode LOG --dbc ... -o OUT.parquet`` (the console script);
- python-can + cantools: a script looping ``can.LogReader`` -> ``Message.decode`` per
  frame, collecting the rows and pickling them at the end;
- ``python -m cantools decode -s -c DBC < LOG > OUT.txt`` (the cantools command; it takes
  one DBC, so the mixed log uses a merged DBC written by cantools);
- asammdf: a script doing ``MDF(mf4).extract_bus_logging(...)`` and ``.save(OUT.mf4)`` on
  an MF4 of the same frames (written once by python-can's MF4Writer, untimed).

``--baseline DIR`` adds ``tiremu decode`` of another source tree (``python -P -m tiremu``
with ``PYTHONPATH=DIR``, e.g. ``git archive REV | tar -x -C DIR``) in the same interleaved
rounds, and checks that its Parquet output of every whole log equals this tree's.

Each is a real subprocess (GNU time gives its peak RSS and CPU time: bench.measure).
Per-frame cost = (median wall time on a subsample - median wall time on a 1,000-frame
head) / (frames difference), so interpreter start-up and imports are left out and
reported separately. The slow tools run on the first ``--sub`` frames only; ``tiremu
decode`` also on the whole log. Agreement: every tool's decoded values of the subsample
are compared value by value with the python-can + cantools loop (the cantools command
after leaving out the frames it handles differently by design, counted: it ignores the
IDE bit and rejects frames longer than the DBC length)."""

from __future__ import annotations

import argparse
import collections
import os
import pickle
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.measure import measure_process  # noqa: E402

CACHE = ROOT / "bench" / ".cache"
MIXED_DBC = ROOT / "tests" / "data" / "mixed.dbc"
PY = sys.executable
TIREMU = str(Path(sys.executable).parent / "tiremu")


def _log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- workers


def worker_pycan(log: str, out: str, dbcs: list[str]) -> None:
    """python-can LogReader + per-frame cantools decode; rows pickled at the end."""
    import logging

    import can

    logging.getLogger("can").setLevel(logging.ERROR)
    sys.path.insert(0, str(ROOT))
    from bench.baseline import per_frame_decoder

    decode = per_frame_decoder(dbcs)
    rows = []
    for msg in can.LogReader(log):
        got = decode(msg)
        if got is not None:
            rows.append((msg.timestamp, msg.channel, *got))
    with open(out, "wb") as f:
        pickle.dump(rows, f, protocol=pickle.HIGHEST_PROTOCOL)


def worker_asammdf(mf4: str, out: str, dbcs: list[str]) -> None:
    """asammdf: extract_bus_logging and save the decoded MF4."""
    from asammdf import MDF

    mdf = MDF(mf4)
    decoded = mdf.extract_bus_logging({"CAN": [(p, 0) for p in dbcs]})
    decoded.save(out, overwrite=True)


# --------------------------------------------------------------------------- inputs


def make_inputs(n: int, sub: int, tiny: int) -> dict[str, dict[str, Any]]:
    """Per log: DBCs, the merged DBC, and {kind: path} for the full log and the heads."""
    import can
    import cantools

    sys.path.insert(0, str(ROOT))
    from tiremu.dbc import load_reference, reference_dbc_path
    from tiremu.replay import mixedlog
    from tiremu.replay.io import write_log

    CACHE.mkdir(parents=True, exist_ok=True)
    (CACHE / ".gitignore").write_text("*\n")
    specs = {
        "mixed": [reference_dbc_path(), MIXED_DBC],
        "regular": [reference_dbc_path()],
    }
    out: dict[str, dict[str, Any]] = {}
    for name, dbcs in specs.items():
        full = CACHE / f"{name}-{n}.log"  # the name bench/decode.py caches it under
        if not full.exists():
            dbs = [load_reference()] + [cantools.database.load_file(str(p)) for p in dbcs[1:]]
            make = mixedlog.mixed if name == "mixed" else mixedlog.regular
            _log(f"writing {full.name} ...")
            tmp = full.with_name(full.name + ".part.log")
            write_log(tmp, (f.msg for f in make(dbs, n).messages()))
            tmp.replace(full)
        paths: dict[str, Path] = {"full.log": full}
        lines = full.read_text().splitlines(keepends=True)
        for k in (sub, tiny):
            head = CACHE / f"{name}-{n}-head{k}.log"
            if not head.exists():
                head.write_text("".join(lines[:k]))
            paths[f"{k}.log"] = head
            for ext, writer in ((".blf", can.BLFWriter), (".mf4", can.io.MF4Writer)):
                p = head.with_suffix(ext)
                if not p.exists():
                    _log(f"writing {p.name} (python-can, untimed) ...")
                    part = p.with_name(p.stem + ".part" + ext)
                    with can.LogReader(str(head)) as reader, writer(str(part)) as w:
                        for msg in reader:
                            w.on_message_received(msg)
                    part.replace(p)
                paths[f"{k}{ext}"] = p
        full_mf4 = CACHE / f"{name}-{n}-all.mf4"  # asammdf is fast: time it on all frames
        if not full_mf4.exists():
            _log(f"writing {full_mf4.name} (python-can MF4Writer, untimed, slow) ...")
            part = full_mf4.with_name(full_mf4.stem + ".part.mf4")
            with can.LogReader(str(full)) as reader, can.io.MF4Writer(str(part)) as w:
                for msg in reader:
                    w.on_message_received(msg)
            part.replace(full_mf4)
        paths["full.mf4"] = full_mf4
        full_blf = CACHE / f"{name}-{n}.blf"
        if full_blf.exists():
            paths["full.blf"] = full_blf
        merged = CACHE / f"{name}-merged.dbc"
        if len(dbcs) == 1:
            merged = Path(dbcs[0])
        elif not merged.exists():
            db = cantools.database.Database()
            for p in dbcs:
                db.add_dbc_file(str(p))
            merged.write_text(db.as_dbc_string())
        out[name] = {
            "dbcs": [str(p) for p in dbcs],
            "merged": str(merged),
            "paths": paths,
            "sub": sub,
        }
    return out


# --------------------------------------------------------------------------- running


BASE = "tiremu decode, baseline"  # the tool name of --baseline's tree


def tool_commands(
    spec: dict[str, Any], size: str, tmp: Path, baseline: Path | None = None
) -> dict[str, dict[str, Any]]:
    """The command line of each tool for one input size ('full', or a head length)."""
    p, dbcs = spec["paths"], spec["dbcs"]
    me = str(Path(__file__).resolve())
    cmds: dict[str, dict[str, Any]] = {}
    for ext in (".log", ".blf"):
        log = p.get(f"{size}{ext}")
        if log is None:
            continue
        cmds[f"tiremu decode ({ext})"] = {
            "cmd": [TIREMU, "decode", str(log), "--dbc", *dbcs, "-o", str(tmp / f"t{ext}.parquet")],
            "out": tmp / f"t{ext}.parquet",
        }
        if baseline is not None:
            out = tmp / f"b{ext}.parquet"
            cmds[f"{BASE} ({ext})"] = {
                # -P: no current directory first on sys.path (this tree's tiremu/)
                "cmd": [
                    PY,
                    "-P",
                    "-m",
                    "tiremu",
                    "decode",
                    str(log),
                    "--dbc",
                    *dbcs,
                    "-o",
                    str(out),
                ],
                "out": out,
                "env": {**os.environ, "PYTHONPATH": str(baseline)},
            }
        if size != "full":
            cmds[f"python-can + cantools loop ({ext})"] = {
                "cmd": [PY, me, "--worker", "pycan", str(log), str(tmp / f"p{ext}.pkl"), *dbcs],
                "out": tmp / f"p{ext}.pkl",
            }
    cmds["asammdf extract_bus_logging (.mf4)"] = {
        "cmd": [
            PY,
            me,
            "--worker",
            "asammdf",
            str(p[f"{size}.mf4"]),
            str(tmp / "a.mf4"),
            *dbcs,
        ],
        "out": tmp / "a.mf4",
    }
    if size != "full":
        cmds["cantools decode command (.log)"] = {
            "cmd": [PY, "-m", "cantools", "decode", "-s", "-c", spec["merged"]],
            "stdin": p[f"{size}.log"],
            "out": tmp / "c.txt",
        }
    return cmds


def count_frames(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(1 for _ in f)


# --------------------------------------------------------------------------- agreement

Key = tuple[float, str, str, str, str]  # t, channel, message, signal, repr(value)
Rows = collections.Counter[Key]


def _v(x: Any) -> str:
    return repr(float(x) + 0.0)


def rows_pycan(path: Path) -> Rows:
    with open(path, "rb") as f:
        rows = pickle.load(f)
    return collections.Counter(
        (t, str(ch), m, s, _v(v)) for t, ch, m, values in rows for s, v in values.items()
    )


def rows_parquet(path: Path) -> Rows:
    import pyarrow.parquet as pq

    tab = pq.read_table(str(path)).to_pydict()
    return collections.Counter(
        (t, str(ch), m, s, "null" if v is None else _v(v))  # null: a reserved raw code
        for t, ch, m, s, v in zip(
            tab["t"], tab["channel"], tab["message"], tab["signal"], tab["value"], strict=True
        )
    )


def rows_cantools_cmd(path: Path) -> Rows:
    """The values the cantools command printed (lines with an error text are skipped)."""
    rows: Rows = collections.Counter()
    for line in path.read_text().splitlines():
        raw, _, decoded = line.partition(" :: ")
        name, paren, body = decoded.partition("(")
        if not paren or " " in name:  # "Unknown frame id ...", "Wrong data size ..."
            continue
        stamp, chan, _frame = raw.split()
        t = float(stamp[1:-1])
        for item in body[:-1].split(", "):
            sig, _, rest = item.partition(": ")
            rows[(t, chan, name, sig, _v(rest.split(" ")[0]))] += 1
    return rows


def rows_asammdf(path: Path, db: Any) -> Rows:
    """The decoded MF4's values: raw samples scaled as the DBC says (no VAL_ texts)."""
    from asammdf import MDF

    rows: Rows = collections.Counter()
    mdf = MDF(str(path))
    start = mdf.header.start_time.timestamp()
    for gi, g in enumerate(mdf.groups):
        acq = g.channel_group.acq_name or ""  # "CAN0 message ID=0x100 ..."
        parts = (g.channel_group.comment or "").split()  # "CAN0 - message WFT_F_FL 0x100"
        if len(parts) < 4 or parts[2] != "message":
            continue
        chan, msg = acq.split()[0].lower(), parts[3]
        signals = {s.name: s for s in db.get_message_by_name(msg).signals}
        for ci, c in enumerate(g.channels):
            if c.name not in signals:
                continue
            s = signals[c.name]
            sig = mdf.get(group=gi, index=ci, raw=True)
            ts = [round(start + x, 6) for x in sig.timestamps.tolist()]
            scale, offset = s.scale, s.offset
            plain = scale == 1 and offset == 0
            for t, raw in zip(ts, sig.samples.tolist(), strict=True):
                rows[(t, chan, msg, c.name, _v(raw if plain else raw * scale + offset))] += 1
    return rows


def log_frames(path: Path) -> dict[tuple[float, str, int, bool], int]:
    """(t, channel, ID, extended) -> data bytes (-1: remote) of the frames of a candump log."""
    out = {}
    for line in path.read_text().splitlines():
        stamp, chan, frame = line.split()[:3]
        ident, _, data = frame.partition("#")
        if len(ident) == 8 and int(ident, 16) & 0x20000000:
            continue  # error frame
        size = -1 if data.startswith("R") else len(data) // 2
        out[(float(stamp[1:-1]), chan, int(ident, 16), len(ident) == 8)] = size
    return out


# the differences a tool may have from the loop by design, and how each is told apart
CATEGORIES = {
    "nan": "NaN float values the long table leaves out",
    "mux": "frames whose multiplexer selects nothing decoded (cantools raises)",
    "ide": "extended-ID frames decoded as the standard-ID message of the same number",
    "long": "frames longer than the DBC length rejected",
    "short": "frames shorter than the DBC length decoded (the loop rejects them)",
    "remote": "remote frames decoded as data (all bits 0)",
    "reserved": "reserved raw codes (VAL_ NOT_AVAILABLE/ERROR) written as null, not a number",
}


def compare(rows: Rows, ref: Rows, frames: dict, db: Any, allowed: set[str]) -> tuple[str, bool]:
    """A note on how rows differ from the loop's ref, and whether all of it is by design."""
    missing, extra = ref - rows, rows - ref
    ref_frames = {k[:3] for k in ref}
    row_frames = {k[:3] for k in rows}
    counts: collections.Counter[str] = collections.Counter()
    unexplained: list[Any] = []

    def frame_kind(key: tuple[float, str, str], is_extra: bool) -> str | None:
        m = db.get_message_by_name(key[2])
        size = frames.get((*key[:2], m.frame_id, m.is_extended_frame))
        if size is None:
            other = frames.get((*key[:2], m.frame_id, not m.is_extended_frame))
            return "ide" if is_extra and other is not None else None
        if is_extra and size < 0:
            return "remote"
        if is_extra and key not in ref_frames and size < m.length:
            return "short"
        if is_extra and key not in ref_frames and m.is_multiplexed():
            return "mux"
        if not is_extra and size > m.length and key not in row_frames:
            return "long"
        return None

    seen: dict[tuple[Any, bool], str | None] = {}
    nulls = {k[:4] for k in extra if k[4] == "null"}
    for diff, is_extra in ((missing, False), (extra, True)):
        for k, n in diff.items():
            if k[:4] in nulls and "reserved" in allowed:  # null here, the scaled code there
                counts["reserved"] += n if is_extra else 0
                continue
            if not is_extra and k[4] == "nan":
                kind: str | None = "nan"
                counts[kind] += n
                continue
            fk = (k[:3], is_extra)
            if fk not in seen:
                seen[fk] = kind = frame_kind(k[:3], is_extra)
                if kind is not None:
                    counts[kind] += 1
            kind = seen[fk]
            if kind is None or kind not in allowed:
                unexplained.append((k, "extra" if is_extra else "missing"))
    note = f"{sum((rows & ref).values()):,} values equal"
    if counts:
        note += "; by design: " + ", ".join(
            f"{n:,} {CATEGORIES[c]}" for c, n in sorted(counts.items())
        )
    if unexplained:
        note += f"; DIFFERS: {len(unexplained):,} values, e.g. {unexplained[:2]}"
    return note, not unexplained


def agreement(spec: dict[str, Any], outs: dict[str, Path]) -> dict[str, tuple[str, bool]]:
    """Compare every tool with the python-can + cantools loop; (note, ok) per tool."""
    import cantools

    db = cantools.database.Database()
    for p in spec["dbcs"]:
        db.add_dbc_file(p)
    frames = log_frames(spec["paths"][f"{spec['sub']}.log"])
    ref = rows_pycan(outs["python-can + cantools loop (.log)"])
    ours = rows_parquet(outs["tiremu decode (.log)"])
    notes = {
        "python-can + cantools loop (.log)": (f"reference ({sum(ref.values()):,} values)", True),
        "tiremu decode (.log)": compare(ours, ref, frames, db, {"nan", "mux", "reserved"}),
        "cantools decode command (.log)": compare(
            rows_cantools_cmd(outs["cantools decode command (.log)"]), ref, frames, db,
            {"ide", "long"},
        ),
        "asammdf extract_bus_logging (.mf4)": compare(
            rows_asammdf(outs["asammdf extract_bus_logging (.mf4)"], db), ref, frames, db,
            {"short", "mux", "nan", "remote"},
        ),
    }  # fmt: skip

    def values(c: Rows) -> collections.Counter[Any]:  # BLF: other times and channel names
        out: collections.Counter[Any] = collections.Counter()
        for k, count in c.items():
            out[k[2:]] += count
        return out

    for tool, log_rows in (("tiremu decode", ours), ("python-can + cantools loop", ref)):
        if f"{tool} (.blf)" in outs:
            read = rows_parquet if tool.startswith("tiremu") else rows_pycan
            same = values(read(outs[f"{tool} (.blf)"])) == values(log_rows)
            notes[f"{tool} (.blf)"] = (
                "same values as from the .log" if same else "DIFFERS from the .log",
                same,
            )
    return notes


def same_parquet(wholes: dict[str, Path], tool: str) -> tuple[str, bool]:
    """Whether the baseline tree's Parquet of the whole log equals this tree's: the same
    schema, rows in the same order, the same values and nulls, NaN equal to NaN (tables
    compared, not file bytes)."""
    import numpy as np
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    ours = wholes[tool.replace(BASE, "tiremu decode")]
    a, b = pq.read_table(str(ours)), pq.read_table(str(wholes[tool]))

    def same_column(x: Any, y: Any) -> bool:
        if x.equals(y):
            return True
        return (
            x.type == y.type == "double"
            and pc.is_null(x).equals(pc.is_null(y))
            and np.array_equal(x.to_numpy(), y.to_numpy(), equal_nan=True)  # NaN floats kept
        )

    same = a.schema == b.schema and all(same_column(a[c], b[c]) for c in a.column_names)
    text = "the same table as" if same else "a table that DIFFERS from"
    return f"whole-log Parquet: {a.num_rows:,} rows, {text} this tree's", same


# --------------------------------------------------------------------------- main


def _fmt_rate(per_frame: float) -> str:
    """Frames per second from a time per frame; a difference at or below zero is noise."""
    if per_frame <= 0:
        return "n/a (below noise)"
    fps = 1 / per_frame
    return f"{fps / 1e6:.2f} M" if fps >= 1e6 else f"{fps / 1e3:,.0f} k"


def _fmt_us(per_frame: float) -> str:
    """A time per frame in microseconds; a difference at or below zero is noise."""
    return f"{per_frame * 1e6:.2f}" if per_frame > 0 else "n/a"


def _ratio(num: float, den: float, digits: int = 1) -> str:
    """num / den as "N.Nx", or "n/a" when either per-frame difference is noise (<= 0)."""
    return f"{num / den:.{digits}f}x" if num > 0 and den > 0 else "n/a"


def _goal(theirs: float, mine: float, ext: str, goal: int) -> str:
    """The loop's time per frame over tiremu's, against the goal ratio."""
    if mine <= 0 or theirs <= 0:
        return f"n/a on {ext} (goal {goal}x: not measurable, the logs are too small)"
    met = "met" if theirs >= goal * mine else "NOT met"
    return f"{theirs / mine:.1f}x on {ext} (goal {goal}x: {met})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--quick", action="store_true", help="20k-frame logs, 1 run, no file update")
    ap.add_argument("--runs", type=int, default=3, help="runs per tool and size")
    ap.add_argument("--sub", type=int, default=100_000, help="subsample for the slow tools")
    ap.add_argument(
        "--baseline", type=Path, metavar="DIR", help="also tiremu decode of the tree in DIR"
    )
    ap.add_argument("--worker", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        kind, src, out, *dbcs = args.worker
        {"pycan": worker_pycan, "asammdf": worker_asammdf}[kind](src, out, dbcs)
        return 0

    n = 20_000 if args.quick else 1_000_000
    sub = 5_000 if args.quick else args.sub
    tiny = 500 if args.quick else 1_000
    runs = 1 if args.quick else args.runs
    if not tiny < sub < n:
        ap.error(f"--sub must lie between {tiny:,} and {n:,} frames (the start-up log, the log)")
    inputs = make_inputs(n, sub, tiny)
    results: dict[str, dict[str, Any]] = {}
    started = time.perf_counter()
    for name, spec in inputs.items():
        with tempfile.TemporaryDirectory() as tmpdir:
            tmp = Path(tmpdir)
            sizes = ["full", str(sub), str(tiny)]
            frames = {s: count_frames(spec["paths"][f"{s}.log"]) for s in sizes}
            walls: dict[tuple[str, str], list[dict]] = {}
            outs: dict[str, Path] = {}
            wholes: dict[str, Path] = {}  # the Parquet of the whole log, per tiremu tree
            for r in range(runs):
                for size in sizes:
                    cmds = tool_commands(spec, size, tmp, args.baseline)
                    order = list(cmds)
                    order = order[r % len(order) :] + order[: r % len(order)]
                    for tool in order:
                        c = cmds[tool]
                        c["out"].unlink(missing_ok=True)  # tiremu refuses to overwrite
                        res = measure_process(
                            c["cmd"], c.get("stdin"), c["out"] if "stdin" in c else None,
                            c.get("env"),
                        )  # fmt: skip
                        walls.setdefault((tool, size), []).append(res)
                        if size == "full" and r == 0 and tool.startswith("tiremu"):
                            keep = tmp / f"whole-{len(wholes)}{c['out'].suffix}"
                            c["out"].replace(keep)
                            wholes[tool] = keep
                        if size == str(sub) and r == 0:
                            keep = tmp / f"keep-{len(outs)}{c['out'].suffix}"
                            c["out"].replace(keep)
                            outs[tool] = keep
            notes = agreement(spec, outs)
            for tool in [t for t in outs if t.startswith(BASE)]:
                notes[tool] = same_parquet(wholes, tool)
            table = {}
            for tool in outs:
                size = "full" if (tool, "full") in walls else str(sub)
                w = [x["wall"] for x in walls[(tool, size)]]
                w0 = [x["wall"] for x in walls[(tool, str(tiny))]]
                med = statistics.median(w)
                table[tool] = {
                    "frames": frames[size],
                    "wall": med,
                    "spread": (max(w) - min(w)) / med,
                    "startup": statistics.median(w0),
                    "per_frame": (med - statistics.median(w0)) / (frames[size] - frames[str(tiny)]),
                    "rss": max(x["rss_mib"] for x in walls[(tool, size)]),
                    "rss_sub": max(x["rss_mib"] for x in walls[(tool, str(sub))]),
                    "wall_sub": statistics.median(x["wall"] for x in walls[(tool, str(sub))]),
                    "cpu": statistics.median(x["cpu"] / x["wall"] for x in walls[(tool, size)]),
                    # the same in CPU time: what other jobs on the machine change least
                    "cpu_frame": (
                        statistics.median(x["cpu"] for x in walls[(tool, size)])
                        - statistics.median(x["cpu"] for x in walls[(tool, str(tiny))])
                    )
                    / (frames[size] - frames[str(tiny)]),
                    "cpu_sub": statistics.median(x["cpu"] for x in walls[(tool, str(sub))]),
                }
            results[name] = {"table": table, "notes": notes, "frames": frames}
        for tool, r in results[name]["table"].items():
            _log(
                f"{name} {tool} [{r['frames']}]: {r['wall']:.2f} s, start-up {r['startup']:.2f} s,"
                f" {_fmt_rate(r['per_frame'])} frames/s, peak {r['rss']:.0f} MiB; "
                + results[name]["notes"][tool][0]
            )
    elapsed = time.perf_counter() - started
    bad = [
        f"{name}: {tool}: {note}"
        for name, res in results.items()
        for tool, (note, ok) in res["notes"].items()
        if not ok
    ]
    text = report(results, args, sub, tiny, runs, elapsed)
    print(text)
    if not args.quick:
        sys.path.insert(0, str(ROOT))
        from bench.report import update_section

        update_section("decode-compare", text)
    if bad:
        _log("DISAGREEMENT:\n" + "\n".join(bad))
        return 1
    _log("decode_compare: every tool agrees with the python-can + cantools loop")
    return 0


def report(
    results: dict[str, Any], args: argparse.Namespace, sub: int, tiny: int, runs: int,
    elapsed: float,
) -> str:  # fmt: skip
    import asammdf
    import can
    import cantools
    import pyarrow

    cmd = ".venv/bin/python bench/decode_compare.py" + (" --quick" if args.quick else "")
    if args.runs != 3 and not args.quick:
        cmd += f" --runs {args.runs}"
    if args.baseline is not None:
        cmd += f" --baseline {args.baseline}"
    lines = [
        "## Decoding side by side (each tool a process: frames/s, peak memory, agreement)",
        "",
        f"Command: `{cmd}`; python-can {can.__version__}, cantools {cantools.__version__}, "
        f"asammdf {asammdf.__version__}, pyarrow {pyarrow.__version__}; {runs} run(s) per "
        f"tool and input, the tools interleaved (rotated each round); took {elapsed:.0f} s."
        + (" QUICK RUN: the logs are too small, rates are noise." if args.quick else ""),
        "",
        "Each tool is its own process (commands: `tiremu decode LOG --dbc DBC... -o "
        "OUT.parquet`; `python -m cantools decode -s -c DBC < LOG > OUT.txt`, one DBC, so "
        "the mixed log gets a merged DBC written by cantools; the python-can loop and asammdf "
        "as small scripts, `bench/decode_compare.py --worker`). tiremu and asammdf decode the "
        f"whole log, the others the first {sub:,} frames. frames/s = (median wall time on N "
        f"frames - median wall time on the first {tiny:,} frames) / (N - {tiny:,}), so interpreter "
        "start-up and imports (the start-up column, which is the wall time on those "
        f"{tiny:,} frames) are left out. Ratio = the tool's time per frame / tiremu's on the "
        "same format (asammdf and the cantools command: tiremu on the candump log). CPU per "
        "frame: the same difference in process CPU time (user + system; on a shared machine "
        "the steadier figure), and its ratio. Peak RSS "
        "= the process's maximum resident set (GNU time `%M`), at N and on the subsample "
        "(the same frames for every tool). CPU = process CPU time / wall time. Every tool "
        "writes its result: tiremu a Parquet long table (snappy, the default), the loop a "
        "pickle of its rows (collected in a list), the cantools command its text, asammdf a "
        "decoded MF4 "
        "(`save`). asammdf reads an MF4 of the same frames written beforehand by "
        "python-can's `MF4Writer` (untimed). Agreement: on the subsample, every decoded value "
        "(time, channel, message, signal, value) equals the loop's, except differences by "
        "design that are told apart frame by frame from the log and counted."
        + (
            f" `{BASE}`: `tiremu decode` of the tree in {args.baseline} (`python -P -m tiremu`, "
            "its PYTHONPATH), in the same rounds; its agreement: its Parquet of the whole log "
            "compared with this tree's as tables (rows, order, values, nulls)."
            if args.baseline is not None
            else ""
        ),
        "",
    ]
    for name, res in results.items():
        table, notes = res["table"], res["notes"]
        dbcs = "reference DBC + tests/data/mixed.dbc" if name == "mixed" else "reference DBC"
        lines += [
            f"### {name} log ({dbcs}; {res['frames']['full']:,} frames)",
            "",
            "| tool | N | wall median [s] | spread | start-up [s] | frames/s | ratio | "
            "CPU per frame [us] (ratio) | "
            "peak RSS at N / on subsample [MiB] | CPU | agreement (subsample) |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for tool, r in table.items():
            ext = ".blf" if tool.endswith("(.blf)") else ".log"
            ours = table[f"tiremu decode ({ext})"]["per_frame"]
            ours_cpu = table[f"tiremu decode ({ext})"]["cpu_frame"]
            mine = tool.startswith("tiremu decode (")
            ratio = "1" if mine else _ratio(r["per_frame"], ours)
            cpu_ratio = "1" if mine else _ratio(r["cpu_frame"], ours_cpu)
            lines.append(
                f"| {tool} | {r['frames']:,} | {r['wall']:.2f} | {r['spread']:.0%} | "
                f"{r['startup']:.2f} | {_fmt_rate(r['per_frame'])} | {ratio} | "
                f"{_fmt_us(r['cpu_frame'])} ({cpu_ratio}) | "
                f"{r['rss']:.0f} / {r['rss_sub']:.0f} | {r['cpu']:.0%} | {notes[tool][0]} |"
            )
        loop = "python-can + cantools loop"
        per = {tool: r["per_frame"] for tool, r in table.items()}
        formats = [
            (e, g) for e, g in ((".log", 20), (".blf", 10)) if f"tiremu decode ({e})" in table
        ]
        ratios = [
            _goal(per[f"{loop} ({e})"], per[f"tiremu decode ({e})"], e, g) for e, g in formats
        ]
        whole = [  # the same frames, start-up and imports included
            _ratio(table[f"{loop} ({e})"]["wall_sub"], table[f"tiremu decode ({e})"]["wall_sub"])
            + f" on {e}"
            for e, _ in formats
        ]
        cpu = {tool: r["cpu_frame"] for tool, r in table.items()}
        in_cpu = [
            _ratio(cpu[f"{loop} ({e})"], cpu[f"tiremu decode ({e})"]) + f" on {e}"
            for e, _ in formats
        ]
        whole_cpu = [
            _ratio(table[f"{loop} ({e})"]["cpu_sub"], table[f"tiremu decode ({e})"]["cpu_sub"])
            + f" on {e}"
            for e, _ in formats
        ]
        base = [
            _ratio(per[f"{BASE} ({e})"], per[f"tiremu decode ({e})"], 2)
            + f" on {e} (CPU time: "
            + _ratio(cpu[f"{BASE} ({e})"], cpu[f"tiremu decode ({e})"], 2)
            + ")"
            for e, _ in formats
            if f"{BASE} ({e})" in per
        ]
        lines += [
            "",
            "tiremu decode / the python-can + cantools loop, per frame (start-up left out), "
            f"this run: {', '.join(ratios)}. With start-up, the wall time of each process on "
            f"the same {sub:,} frames: {', '.join(whole)}. In CPU time (the process's user + "
            f"system; other jobs on the machine change it least): {', '.join(in_cpu)} per "
            f"frame, {', '.join(whole_cpu)} with start-up."
            + (
                f" The baseline tree ({args.baseline}) / this tree, per frame: {', '.join(base)}."
                if base
                else ""
            ),
            "",
        ]
    return "\n".join(lines).rstrip()


if __name__ == "__main__":
    sys.exit(main())
