"""``tiremu estimate`` beside ``tiremu decode`` to Parquet, on the same 4-wheel logs.

    nice -n 10 .venv/bin/python bench/offline.py           # writes the "offline" section
    nice -n 10 .venv/bin/python bench/offline.py --quick   # 20k frames, 1 round, no write
    nice -n 10 .venv/bin/python bench/offline.py --baseline /tmp/base  # and another tree
    nice -n 10 .venv/bin/python bench/offline.py --hour    # one-hour log: peak memory

The log: one ``tiremu feed --scenario skid_pad --wheels FL,FR,RL,RR`` drive (cached in
bench/.cache), repeated back to back (each copy shifted by the drive's length) up to
``--frames`` frames, written as candump ``.log``, ``.blf`` and raw-frame ``.mcap`` (one
message per frame). Each command is a real subprocess, timed end to end (start-up and
imports included) through GNU time for its CPU time and peak RSS (bench.measure), the
tools alternating, ``--rounds`` rounds, medians. The config has the four wheels
(tests/daemon_configs.py).

Memory: ``tiremu estimate`` reads the log in batches (replay.io.iter_log_arrays), so the
frames never are in memory at once; what it keeps grows with the ticks (the rows it
writes at the end). A full run measures it (``--hour``: only that): one ``tiremu
estimate`` of a one-hour candump log (25M frames, about 1.2 GB, cached), its peak RSS
against the 1 GB goal (the "offline-hour" section).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.measure import measure_process  # noqa: E402
from bench.report import machine_line, nice_prefix, update_section  # noqa: E402

CACHE = ROOT / "bench" / ".cache"
PY = sys.executable
HOUR_FRAMES = 25_000_000  # a one-hour 4-wheel log at about 7,000 frames/s
WHEELS = "FL,FR,RL,RR"


def _log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _drive() -> Path:
    """The cached 4-wheel feed drive (candump)."""
    path = CACHE / "offline-skid4.log"
    if not path.is_file():
        CACHE.mkdir(exist_ok=True)
        part = path.with_name(path.name + ".part.log")
        cmd = [PY, "-m", "tiremu", "feed", "--scenario", "skid_pad", "--wheels", WHEELS]
        subprocess.run([*cmd, "-o", str(part), "--quiet", "--force"], check=True, cwd=ROOT)
        part.replace(path)
        part.with_suffix(".truth.csv").unlink(missing_ok=True)
    return path


def make_logs(
    frames: int, suffixes: tuple[str, ...] = (".log", ".blf", ".mcap")
) -> dict[str, Path]:
    """The drive repeated up to ``frames`` frames, in each format of ``suffixes`` (cached)."""
    out = {s: CACHE / f"offline-{frames}{s}" for s in suffixes}
    if all(p.is_file() for p in out.values()):
        return out
    from tiremu.replay.io import FrameArray, read_log_array, write_log

    one = read_log_array(_drive())
    span = float(one.t[-1] - one.t[0]) + 0.002
    parts = []
    for k in range(-(-frames // len(one))):
        copy = one.take(slice(None))
        copy.t = one.t + k * span
        parts.append(copy)
    frames_array = FrameArray.concat(parts).take(slice(0, frames))
    for suffix, path in out.items():
        part = path.with_name(path.name + ".part" + suffix)
        write_log(part, (f.msg for f in frames_array.messages()), channel="can0")
        part.replace(path)
    return out


def estimate_cmd(log: Path, config: Path, out: Path) -> list[str]:
    return [PY, "-m", "tiremu", "estimate", str(log), "--config", str(config), "-o", str(out)]


def decode_cmd(log: Path, out: Path) -> list[str]:
    return [PY, "-m", "tiremu", "decode", str(log), "--dbc", "reference", "-o", str(out)]


def _config(d: Path) -> Path:
    from tests.daemon_configs import write_config

    return write_config(d, wheels=tuple(WHEELS.split(",")))


def side_by_side(
    logs: dict[str, Path], config: Path, d: Path, rounds: int
) -> dict[str, dict[str, list[dict[str, float]]]]:
    """Per log format, per tool: the runs (alternating)."""
    out: dict[str, dict[str, list[dict[str, float]]]] = {}
    for suffix, log in logs.items():
        runs: dict[str, list[dict[str, float]]] = {"estimate": [], "decode": []}
        for r in range(rounds):
            _log(f"{log.name}: round {r + 1} of {rounds}")
            est = [*estimate_cmd(log, config, d / "est.parquet"), "--quiet", "--force"]
            runs["estimate"].append(measure_process(est, cwd=ROOT))
            dec = [*decode_cmd(log, d / "dec.parquet"), "--quiet", "--force"]
            runs["decode"].append(measure_process(dec, cwd=ROOT))
        out[suffix] = runs
    return out


def _median(runs: list[dict[str, float]], key: str) -> float:
    return statistics.median(r[key] for r in runs)


def _rows(result: dict[str, object]) -> list[dict[str, float]]:
    """The candump and BLF figures (the goals' logs) of a run."""
    return [r for k, r in result.items() if k in (".log", ".blf") and isinstance(r, dict)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--baseline", type=Path, help="source tree of another commit")
    parser.add_argument("--baseline-frames", type=int, default=100_000)
    parser.add_argument("--hour", action="store_true", help="only the one-hour log's memory")
    args = parser.parse_args()
    if args.hour:
        return one_hour()
    frames = 20_000 if args.quick else args.frames
    rounds = 1 if args.quick else args.rounds
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        config = _config(d)
        logs = make_logs(frames)
        if args.quick:
            logs = {".log": logs[".log"]}
        runs = side_by_side(logs, config, d, rounds)
        compared = None
        if args.baseline is not None:
            sub = make_logs(args.baseline_frames)[".log"]
            compared = {}
            for name, tree in (("baseline", args.baseline), ("this tree", ROOT)):
                cmd = [*estimate_cmd(sub, config, d / "b.parquet"), "--quiet", "--force"]
                compared[name] = measure_process(cmd, cwd=tree)
    lines = [
        "## Offline estimation beside decode",
        "",
        "Command: `"
        + nice_prefix()
        + " ".join([".venv/bin/python bench/offline.py", *sys.argv[1:]])
        + f"`; machine: {machine_line()}; load average {os.getloadavg()[0]:.1f} at the end. "
        f"{frames:,} frames of a 4-wheel `tiremu feed` drive (repeated), the four-wheel config; "
        f"each command a fresh process, timed end to end (start-up included), medians of "
        f"{rounds} alternating rounds.",
        "",
        "| log | estimate [s] | estimate [frames/s] | estimate CPU [s] | estimate [frames/CPU s] "
        "| decode to Parquet [s] | decode CPU [s] | estimate / decode | estimate peak RSS [MB] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    result: dict[str, object] = {"frames": frames}
    for suffix, tools in runs.items():
        est, dec = _median(tools["estimate"], "wall"), _median(tools["decode"], "wall")
        rss = _median(tools["estimate"], "rss_mib")
        cpu = _median(tools["estimate"], "cpu")
        lines.append(
            f"| {suffix} | {est:.1f} | {frames / est:,.0f} | {cpu:.1f} | {frames / cpu:,.0f} | "
            f"{dec:.1f} | "
            f"{_median(tools['decode'], 'cpu'):.1f} | {est / dec:.1f}x | {rss:.0f} |"
        )
        result[suffix] = {"estimate_s": est, "decode_s": dec, "rss_mb": rss}
    lines += [
        "",
        f"- Goals: at least 1M input frames/s end to end on candump and BLF, wall time at most "
        f"2x decode to Parquet, peak memory at most 1 GB for a one-hour log ({HOUR_FRAMES:,} "
        f"frames; measured in the next section).",
        "- Verdict in this run: "
        + "; ".join(
            f"{name} {'met' if ok else 'NOT met'}"
            for name, ok in (
                ("1M frames/s", min(frames / r["estimate_s"] for r in _rows(result)) >= 1e6),
                ("2x decode", max(r["estimate_s"] / r["decode_s"] for r in _rows(result)) <= 2),
            )
        )
        + " (candump and BLF).",
    ]
    if ".mcap" in runs and ".log" in runs:  # the goal set for MCAP logs (BENCHMARKS.md)
        ratio = _median(runs[".mcap"]["estimate"], "cpu") / _median(runs[".log"]["estimate"], "cpu")
        lines.append(
            "- MCAP (one JSON record per frame): goal at most 2x the candump estimate's CPU "
            "time on the same frames, i.e. reading the records may cost as much as the core "
            "itself; a chunk's ordinary records are parsed in one pass into frame arrays "
            f"(replay.io.mcap.read_arrays). This run: {ratio:.1f}x, "
            + ("met." if ratio <= 2 else "NOT met.")
        )
    if compared is not None:
        b, t = compared["baseline"], compared["this tree"]
        lines.append(
            f"- Before and after, {args.baseline_frames:,} frames (.log): baseline "
            f"{args.baseline} {b['wall']:.1f} s wall, {b['cpu']:.1f} s CPU; this tree "
            f"{t['wall']:.1f} s wall, {t['cpu']:.1f} s CPU ({b['cpu'] / t['cpu']:.1f}x in CPU)."
        )
        result["compared"] = compared
    text = "\n".join(lines)
    print(text)
    _log(json.dumps(result))
    if not args.quick:
        update_section("offline", text)
        return one_hour()
    return 0


def one_hour() -> int:
    """One ``tiremu estimate`` of a one-hour candump log: its peak RSS, measured."""
    log = make_logs(HOUR_FRAMES, (".log",))[".log"]
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        out = d / "est.parquet"
        r = measure_process([*estimate_cmd(log, _config(d), out), "--quiet"], cwd=ROOT)
        out_bytes = out.stat().st_size
    met = "met" if r["rss_mib"] <= 1024 else "NOT met"
    ran_as = ""  # the full run measures it too: say which command did
    if sys.argv[1:] != ["--hour"]:
        full = " ".join([".venv/bin/python bench/offline.py", *sys.argv[1:]])
        ran_as = f" (this section alone; measured this time by `{nice_prefix()}{full}`)"
    text = "\n".join(
        [
            "## Offline estimation of a one-hour log",
            "",
            f"Command: `{nice_prefix()}.venv/bin/python bench/offline.py --hour`{ran_as}; "
            f"machine: {machine_line()}; load average {os.getloadavg()[0]:.1f} at the end. "
            f"{HOUR_FRAMES:,} frames ({log.stat().st_size / 1e9:.2f} GB of candump) of the "
            "4-wheel drive repeated, the four-wheel config, to Parquet; one run, a fresh process.",
            "",
            f"- Peak RSS **{r['rss_mib']:,.0f} MB** (goal at most 1 GB: {met}); "
            f"{r['wall']:.0f} s wall, {r['cpu']:.0f} s CPU "
            f"({HOUR_FRAMES / r['cpu']:,.0f} frames per CPU second); "
            f"output {out_bytes / 1e6:.0f} MB.",
        ]
    )
    print(text)
    update_section("offline-hour", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
