"""Damage valid logs at random and run the tools on them; classify what each tool did.

Every case takes a valid log of one format (:data:`FORMATS`, written from a simulated
drive), damages it once (:func:`damage`: truncation, changed, inserted or deleted bytes)
and runs one tool (:data:`TOOLS`) on it in a forked child, which keeps the imports of
the parent but gets its own memory, time limit and exit status. The outcome
(:data:`OUTCOMES`, docs/fuzzing.md):

- ``clean``: exit 0 or 1, and an error is one line naming its position; the output is a
  prefix of the undamaged output (for ``recover``: in its order, frames may be missing);
- ``undetectable``: the output is not such a prefix, but the damage only changed a frame
  or two into other valid frames (a changed hex digit): nothing can tell;
- ``garbage``: any other output that is not the undamaged output's prefix;
- ``traceback``, ``hang`` (over :data:`TIMEOUT_S`), ``memory`` (peak RSS more than
  :data:`MEMORY_MB` over the undamaged run), ``no_position`` (an error line without its
  position), ``bad_exit`` (another exit status).
"""

from __future__ import annotations

import contextlib
import gc
import json
import os
import resource
import signal
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import can
import numpy as np

FORMATS: Final = (".log", ".asc", ".blf", ".trc", ".csv", ".mcap", ".mf4")
TOOLS: Final = ("decode", "estimate", "replay", "recover")
OUTCOMES: Final = (
    "clean", "undetectable", "garbage", "traceback", "hang", "memory", "no_position", "bad_exit",
)  # fmt: skip
FAILURES: Final = frozenset(OUTCOMES) - {"clean", "undetectable"}
DAMAGES: Final = ("truncate", "change", "insert", "delete")
TIMEOUT_S: Final = 30.0
MEMORY_MB: Final = 200.0
POSITION: Final = (" at line ", " at byte offset ", " at record ", " at frame ")
DBC: Final = Path(__file__).parents[2] / "dbc" / "tiremu.dbc"


def formats() -> tuple[str, ...]:
    """The formats this machine can write and read (MF4 needs asammdf)."""
    try:
        import asammdf  # noqa: F401
    except ImportError:
        return tuple(f for f in FORMATS if f != ".mf4")
    return FORMATS


def tools(fmt: str) -> tuple[str, ...]:
    """The tools that take logs of ``fmt`` (``recover`` repairs MCAP files only)."""
    return TOOLS if fmt == ".mcap" else tuple(t for t in TOOLS if t != "recover")


def valid_log(directory: Path, fmt: str) -> Path:
    """A valid log of a short simulated drive (all wheel inputs) in format ``fmt``."""
    from tiremu.replay.feed import FeedOptions, simulate
    from tiremu.replay.io import write_log

    msgs = simulate(FeedOptions(seed=0, duration=0.3)).messages(channel="can0")
    path = directory / f"valid{fmt}"
    if fmt == ".mf4":
        from can.io.mf4 import MF4Writer

        with MF4Writer(str(path)) as w:
            for m in msgs:
                w.on_message_received(m)
    else:
        write_log(path, msgs, channel="can0")
    return path


def damage(data: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    """One random damage of ``data``: its kind (with where) and the damaged bytes."""
    kind = DAMAGES[int(rng.integers(len(DAMAGES)))]
    n = len(data)
    at = int(rng.integers(n)) if n else 0
    if kind == "truncate":
        return f"truncate at {at}", data[:at]
    if kind == "change":  # 1 to 4 bytes within 8 bytes from ``at``
        out = bytearray(data)
        k = int(rng.integers(1, 5))
        for i in (at + rng.integers(0, 8, k)).tolist():
            if i < n:
                out[i] = int(rng.integers(256))
        return f"change {k} bytes from {at}", bytes(out)
    size = int(rng.integers(1, 65))
    if kind == "insert":
        junk = bytes(rng.integers(0, 256, size, dtype=np.uint8))
        return f"insert {size} at {at}", data[:at] + junk + data[at:]
    return f"delete {size} at {at}", data[:at] + data[at + size :]


@dataclass
class Run:
    """What one tool run in a child did."""

    code: int | None  # exit status, None after a timeout
    stderr: str
    seconds: float
    rss_mb: float
    output: list[Any]


def _argv(tool: str, log: Path, out: Path) -> list[str]:
    if tool == "decode":
        return ["decode", str(log), "--dbc", str(DBC), "-o", str(out / "d.mcap")]
    if tool == "estimate":
        return ["estimate", str(log), "--config", _config(), "-o", str(out / "e.csv")]
    if tool == "replay":
        return ["replay", str(log), "-i", "virtual", "-c", f"fuzz{os.getpid()}",
                "--speed", "50", "--max-gap", "0.02", "--no-progress"]  # fmt: skip
    return ["recover", str(log), "-o", str(out / "r.mcap")]


def _config() -> str:
    from tiremu.daemon.config import DEFAULT_CONFIG

    return str(DEFAULT_CONFIG)


def _child(tool: str, log: Path, out: Path) -> None:
    """The child: run the tool through ``tiremu.cli.main``; never returns."""
    code = 99
    try:
        err = os.open(out / "stderr", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        os.dup2(err, 2)
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        # the streams may be another's (pytest's capture): write to these descriptors
        sys.stderr = open(2, "w", errors="replace", closefd=False)  # noqa: SIM115
        sys.stdout = open(1, "w", closefd=False)  # noqa: SIM115
        from tiremu.cli import main

        if tool == "replay":
            channel = f"fuzz{os.getpid()}"
            listener = can.Bus(interface="virtual", channel=channel)
            code = main(_argv(tool, log, out))
            got = []
            while (m := listener.recv(0)) is not None:
                got.append([m.arbitration_id, m.is_extended_id, m.is_fd, m.data.hex()])
            (out / "sent.json").write_text(json.dumps(got))
        else:
            code = main(_argv(tool, log, out))
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 98
    except BaseException:
        import traceback

        traceback.print_exc()
        code = 97
    finally:
        with contextlib.suppress(Exception):
            sys.stderr.flush()
        os._exit(code)


def run(tool: str, log: Path, out: Path, timeout_s: float = TIMEOUT_S) -> Run:
    """Run ``tool`` on ``log`` in a forked child writing to the directory ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    for old in out.iterdir():
        old.unlink()
    gc.collect()  # no garbage of the parent's left for a child to finalise
    began = time.monotonic()
    pid = os.fork()
    if pid == 0:
        _child(tool, log, out)
    code: int | None = None
    rss = 0.0
    while True:
        done, status, usage = os.wait4(pid, os.WNOHANG)
        if done:
            code = os.waitstatus_to_exitcode(status)
            rss = usage.ru_maxrss / 1024
            break
        if time.monotonic() - began > timeout_s:
            os.kill(pid, signal.SIGKILL)
            _, _, usage = os.wait4(pid, 0)
            rss = usage.ru_maxrss / 1024
            break
        time.sleep(0.005)
    seconds = time.monotonic() - began
    stderr = (out / "stderr").read_text(errors="replace") if (out / "stderr").exists() else ""
    return Run(code, stderr, seconds, rss, _output(tool, out))


def _output(tool: str, out: Path) -> list[Any]:
    """The tool's output as comparable items in order (empty when it wrote nothing)."""
    try:
        if tool == "decode":
            return _mcap_items(out / "d.mcap", lambda topic, t, data: (topic, t, data))
        if tool == "recover":
            return _mcap_items(out / "r.mcap", lambda topic, t, data: (topic, t, data))
        if tool == "estimate":
            lines = (out / "e.csv").read_text().splitlines()[1:]
            return [tuple(line.split(",")) for line in lines]
        return [tuple(x) for x in json.loads((out / "sent.json").read_text())]
    except (OSError, ValueError):
        return []


def _mcap_items(path: Path, item: Callable[[str, int, bytes], Any]) -> list[Any]:
    from mcap.reader import make_reader

    if not path.exists():
        return []
    with open(path, "rb") as f:
        return [
            item(channel.topic, message.log_time, bytes(message.data))
            for _, channel, message in make_reader(f).iter_messages(log_time_order=False)
        ]


def _frames(path: Path) -> list[tuple[Any, ...]]:
    """The frames tiremu's reader gives up to any damage (the parent's view)."""
    from tiremu.replay.io import LogError, read_log

    got: list[tuple[Any, ...]] = []
    with contextlib.suppress(LogError):
        for f in read_log(path):
            m = f.msg
            got.append((round(f.t_s, 6), m.arbitration_id, m.is_extended_id, m.is_fd,
                        m.is_remote_frame, m.is_error_frame, bytes(m.data)))  # fmt: skip
    return got


def _local_change(damaged: list[Any], ref: list[Any]) -> bool:
    """Whether ``damaged`` is ``ref`` with at most two frames changed, added or removed,
    or a prefix of it whose last two frames at most were changed (the reading stopped
    at damage just after valid frames that the same damage had changed)."""
    i = 0
    while i < min(len(damaged), len(ref)) and damaged[i] == ref[i]:
        i += 1
    if len(damaged) - i <= 2 and len(damaged) < len(ref):
        return True
    j = 0
    while j < min(len(damaged), len(ref)) - i and damaged[-1 - j] == ref[-1 - j]:
        j += 1
    return len(damaged) - i - j <= 2 and len(ref) - i - j <= 2


def _in_order(items: Sequence[Any], ref: Sequence[Any]) -> bool:
    """Whether ``items`` is a subsequence of ``ref``."""
    it = iter(ref)
    return all(any(x == r for r in it) for x in items)


def classify(tool: str, r: Run, ref: Run, damaged_frames: list[Any], ref_frames: list[Any]) -> str:
    """The outcome of a run against the undamaged run (see the module docstring)."""
    if r.code is None:
        return "hang"
    if "Traceback" in r.stderr or r.code in (97, 98, 99):
        return "traceback"
    if r.rss_mb > ref.rss_mb + MEMORY_MB:
        return "memory"
    if r.code not in (0, 1):
        return "bad_exit"
    errors = [ln for ln in r.stderr.splitlines() if ": error: " in ln]
    if errors and not any(p in errors[-1] for p in POSITION) and "recover" not in tool:
        return "no_position"
    out, want = r.output, ref.output
    if tool == "estimate":  # the last tick follows the last frame read: it may differ
        out = out[: max(0, len(out) - 4)]
    ok = _in_order(out, want) if tool == "recover" else out == want[: len(out)]
    if ok:
        return "clean"
    return "undetectable" if _local_change(damaged_frames, ref_frames) else "garbage"


@dataclass
class Case:
    fmt: str
    tool: str
    index: int
    damage: str
    outcome: str
    detail: str


def _preload() -> None:
    """Import what the tools import, once in the parent: the children start at once."""
    import importlib

    for name in (
        "tiremu.replay.decode_cli",
        "tiremu.replay.estimate_cli",
        "tiremu.replay.replay_cli",
        "tiremu.replay.record_cli",
        "tiremu.replay.offline",
        "tiremu.daemon.core",
        "can.interfaces.virtual",
    ):
        importlib.import_module(name)  # fmt: skip


def fuzz(
    n: int,
    seed: int,
    directory: Path,
    fmts: Sequence[str] | None = None,
    report: Callable[[Case], None] | None = None,
) -> list[Case]:
    """``n`` damaged logs per format (formats in turn), every tool on each; the cases."""
    import logging

    logging.getLogger("can").setLevel(logging.ERROR)
    _preload()
    rng = np.random.default_rng(seed)
    work = directory / "out"
    base: dict[str, tuple[bytes, dict[str, Run], list[Any]]] = {}
    for fmt in fmts or formats():
        good = valid_log(directory, fmt)
        refs = {tool: run(tool, good, work / f"ref-{tool}") for tool in tools(fmt)}
        for tool, ref in refs.items():
            if ref.code != 0:
                raise RuntimeError(f"{tool} fails on the valid {fmt} log: {ref.stderr[-500:]}")
        base[fmt] = good.read_bytes(), refs, _frames(good)
    gc.collect()
    gc.freeze()  # the imports are no garbage: each run's collect scans only what is new
    cases: list[Case] = []
    for i in range(n):
        for fmt, (data, refs, ref_frames) in base.items():
            what, bad = damage(data, rng)
            log = directory / f"damaged{fmt}"
            log.write_bytes(bad)
            damaged_frames = _frames(log)
            for tool in tools(fmt):
                r = run(tool, log, work / tool)
                outcome = classify(tool, r, refs[tool], damaged_frames, ref_frames)
                last = r.stderr.strip().splitlines()[-1:] or [""]
                case = Case(fmt, tool, i, what, outcome, last[0][:300])
                cases.append(case)
                if report is not None:
                    report(case)
    return cases


def table(cases: Sequence[Case]) -> str:
    """Counts per format, tool and outcome as a Markdown table."""
    counts = Counter((c.fmt, c.tool, c.outcome) for c in cases)
    keys = sorted({(c.fmt, c.tool) for c in cases}, key=lambda k: (FORMATS.index(k[0]), k[1]))
    head = "| format | tool | " + " | ".join(OUTCOMES) + " |"
    rows = [head, "|" + "---|" * (len(OUTCOMES) + 2)]
    for fmt, tool in keys:
        cells = " | ".join(str(counts[(fmt, tool, o)]) for o in OUTCOMES)
        rows.append(f"| {fmt} | {tool} | {cells} |")
    return "\n".join(rows)


def limit_memory() -> None:
    """Cap the address space (children inherit it) so a runaway case cannot swap."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = 4 << 30
    if soft == resource.RLIM_INFINITY or soft > cap:
        resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
