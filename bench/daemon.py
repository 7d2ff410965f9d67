"""The service's pipeline on python-can's virtual bus: per-frame and per-tick cost, the
highest sustained input rate, and the latency from an input frame to the next estimate.

    .venv/bin/python bench/daemon.py           # full run (about 1 minute), writes BENCHMARKS.md
    .venv/bin/python bench/daemon.py --quick   # smoke run for CI, no file update
    .venv/bin/python bench/daemon.py --baseline /tmp/base  # also the core of another tree
    .venv/bin/python bench/daemon.py --core-only --baseline /tmp/base  # the core alone

``--baseline`` takes a source tree of another commit (``git archive COMMIT | tar -x -C
/tmp/base``) and measures its core per tick in the same run, alternating with this tree's
in separate processes, so that the two medians are side by side under the same load.
``--core-only`` measures only the core (no virtual bus, no paced runs) and writes its own
section of BENCHMARKS.md.

Measured on one core (the service is one Python process; the feeder runs as a thread in
the same process because the virtual bus is in-process, so paced figures include its cost).
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import can
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.report import machine_line, nice_prefix, update_section
from tests.brush_frames import Point, wheel_frames
from tests.daemon_configs import write_config
from tiremu.daemon.config import load_config, load_databases
from tiremu.daemon.core import Core
from tiremu.daemon.notify import Notifier
from tiremu.daemon.service import Service
from tiremu.dbc import WHEELS

MS = 1_000_000


def _frames(seconds: float, wheels: tuple[str, ...]) -> list[tuple[float, can.Message]]:
    """The reference schedule (WFT 500 Hz, slip 250 Hz, pressure 10 Hz) for some wheels."""
    out = []
    points = {w: Point(3.0 + i, 0.9) for i, w in enumerate(wheels)}
    for k in range(1, int(seconds / 0.002) + 1):
        for w, p in points.items():
            out.extend((k * 0.002, m) for m in wheel_frames(w, p, k * 0.002))
    return out


def per_frame_and_tick(config_dir: Path, quick: bool) -> dict[str, float]:
    cfg = load_config(write_config(config_dir, wheels=WHEELS))
    core = Core(cfg, load_databases(cfg.buses), 0)
    core.bus_opened(0, "meas")
    frames = _frames(0.5 if quick else 4.0, WHEELS)
    frame_us, tick_us, tick_cpu_us, cycle_cpu_us = [], [], [], []
    frames_cpu_ns = 0  # CPU time of the frames since the last tick
    next_tick = 10 * MS
    for t_s, msg in frames:
        t = int(t_s * 1e9)
        if t > next_tick:
            c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
            core.tick(next_tick)
            tick_us.append((time.perf_counter_ns() - t0) / 1e3)
            tick_cpu_ns = time.thread_time_ns() - c0
            tick_cpu_us.append(tick_cpu_ns / 1e3)
            cycle_cpu_us.append((tick_cpu_ns + frames_cpu_ns) / 1e3)
            frames_cpu_ns = 0
            next_tick += 10 * MS
        c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
        core.frame(t, "meas", msg)
        frame_us.append((time.perf_counter_ns() - t0) / 1e3)
        frames_cpu_ns += time.thread_time_ns() - c0
    return {
        "frame_median_us": statistics.median(frame_us),
        "tick_median_us": statistics.median(tick_us[30:]),
        "tick_p99_us": float(np.percentile(tick_us[30:], 99)),
        "tick_cpu_median_us": statistics.median(tick_cpu_us[30:]),
        # a tick's whole work: its frames (where they are screened and decoded) and the tick
        "cycle_cpu_median_us": statistics.median(cycle_cpu_us[30:]),
        "frames_per_tick": len(frame_us) / max(len(tick_us), 1),
    }


_HARNESS = """from __future__ import annotations
import json, statistics, sys, tempfile, time
from pathlib import Path
sys.path.insert(0, ".")
import numpy as np
from tiremu.daemon.config import load_config, load_databases
from tiremu.daemon.core import Core
from tiremu.dbc import WHEELS
from tests.brush_frames import Point, wheel_frames
from tests.daemon_configs import write_config
MS = 1_000_000
"""


def side_by_side(baseline: Path, quick: bool, rounds: int = 3) -> dict[str, list[float]]:
    """The core's per-tick medians (wall and CPU time) of this tree and of ``baseline``,
    alternating, each round a fresh process importing that tree's modules, measured by this
    file's harness in both; returns the medians per tree and measure."""
    here = Path(__file__).resolve().parents[1]
    code = (
        _HARNESS
        + inspect.getsource(_frames)
        + inspect.getsource(per_frame_and_tick)
        + f"print(json.dumps(per_frame_and_tick(Path(tempfile.mkdtemp()), {quick})))\n"
    )
    out: dict[str, list[float]] = {}
    for _ in range(rounds):
        for name, tree in (("baseline", baseline), ("this tree", here)):
            run = subprocess.run(
                [sys.executable, "-c", code], cwd=tree, capture_output=True, text=True, check=True
            )
            cost = json.loads(run.stdout.splitlines()[-1])
            out.setdefault(name, []).append(cost["tick_median_us"])
            out.setdefault(f"{name} cpu", []).append(cost["tick_cpu_median_us"])
            out.setdefault(f"{name} cycle", []).append(cost["cycle_cpu_median_us"])
    return out


def drain_rate(config_dir: Path, n_frames: int) -> dict[str, float]:
    """Frames/s the service loop absorbs from a pre-loaded virtual bus while it ticks."""
    channel = uuid.uuid4().hex
    cfg = load_config(write_config(config_dir, wheels=WHEELS, channel=channel))
    sender = can.Bus(interface="virtual", channel=channel)
    service = Service(cfg, notifier=Notifier(None))
    done = threading.Event()
    frames = [m for _, m in _frames(n_frames / 1500 / 4, WHEELS)][:n_frames]
    service_thread = threading.Thread(target=lambda: (service.run(duration_s=120), done.set()))
    service_thread.start()
    time.sleep(0.3)
    t0 = time.perf_counter()
    for m in frames:
        sender.send(m)
    while service.stats.frames < len(frames) and time.perf_counter() - t0 < 100:
        time.sleep(0.01)
    elapsed = time.perf_counter() - t0
    service.stop()
    service_thread.join(10)
    sender.shutdown()
    return {
        "frames": float(len(frames)),
        "rate": len(frames) / elapsed,
        "ticks": service.stats.ticks,
    }


def _thread_cpu() -> dict[int, float]:
    """CPU seconds of each live Python thread of this process, by native thread id."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for t in threading.enumerate():
        if t.native_id is None:
            continue
        try:
            stat = Path(f"/proc/self/task/{t.native_id}/stat").read_text()
        except OSError:  # the thread ended meanwhile
            continue
        fields = stat.rsplit(")", 1)[1].split()  # after "pid (comm)": state is field 3
        out[t.native_id] = (int(fields[11]) + int(fields[12])) / tick  # utime + stime
    return out


def paced(config_dir: Path, rate: float, seconds: float) -> dict[str, float]:
    """A feeder thread at ``rate`` frames/s; backlog, tick lateness and latency."""
    channel = uuid.uuid4().hex
    cfg = load_config(write_config(config_dir, wheels=WHEELS, channel=channel))
    sender = can.Bus(interface="virtual", channel=channel)
    listener = can.Bus(interface="virtual", channel=channel)
    service = Service(cfg, notifier=Notifier(None), keep_tick_lateness=True)
    base = [m for _, m in _frames(1.0, WHEELS)]
    backlog = [0]
    sends: list[int] = []
    stop = threading.Event()

    def feed() -> None:
        period = 1.0 / rate
        t0 = time.perf_counter()
        k = 0
        while not stop.is_set():
            due = t0 + k * period
            now = time.perf_counter()
            if due > now:
                time.sleep(max(due - now - 0.0002, 0))
                while time.perf_counter() < due:
                    pass
            m = base[k % len(base)]
            sender.send(m)
            if m.arbitration_id == 0x101:
                sends.append(time.monotonic_ns())
            backlog[0] = max(backlog[0], service.events.qsize())
            k += 1

    svc = threading.Thread(target=service.run, kwargs={"duration_s": seconds + 0.5})
    svc.start()
    time.sleep(0.3)
    feeder = threading.Thread(target=feed)
    feeder.start()
    est_times = []
    cpu0, wall0, threads0 = time.process_time(), time.perf_counter(), _thread_cpu()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = listener.recv(timeout=0.01)
        if m is not None and m.arbitration_id == 0x301:
            est_times.append(time.monotonic_ns())
    threads1, wall1, cpu1 = _thread_cpu(), time.perf_counter(), time.process_time()
    stop.set()
    feeder.join()
    svc.join(10)
    sender.shutdown()
    listener.shutdown()
    late = np.array(service.stats.tick_late_ns[10:]) / 1e6
    est = np.array(est_times)
    lat = []
    for s in sends[::20]:
        i = np.searchsorted(est, s)
        if i < est.size:
            lat.append((est[i] - s) / 1e6)
    wall = wall1 - wall0

    def share(tid: int | None) -> float:
        if tid not in threads0 or tid not in threads1:  # not seen at both ends: unknown
            return float("nan")
        return (threads1[tid] - threads0[tid]) / wall

    main_tid = threading.main_thread().native_id
    named = {svc.native_id, feeder.native_id, main_tid}
    others = sum(share(i) for i in threads1 if i not in named and i in threads0)
    return {
        "cpu_process": (cpu1 - cpu0) / wall,
        "cpu_service": share(svc.native_id),
        "cpu_bus_threads": others,
        "cpu_harness": share(feeder.native_id) + share(main_tid),
        "rate": rate,
        "received": service.stats.frames / seconds,
        "backlog_max": float(backlog[0]),
        "tick_late_p99_ms": float(np.percentile(late, 99)) if late.size else float("nan"),
        "tick_late_max_ms": float(late.max()) if late.size else float("nan"),
        "missed": float(service.core.missed_ticks),
        "latency_median_ms": float(np.median(lat)) if lat else float("nan"),
        "latency_p90_ms": float(np.percentile(lat, 90)) if lat else float("nan"),
        "latency_p99_ms": float(np.percentile(lat, 99)) if lat else float("nan"),
    }


def goal_verdict(runs: list[dict[str, float]], goal: float = 16000.0) -> str:
    """Met or not, and by how much, from the paced run at the goal rate (if there is one)."""
    r = next((r for r in runs if r["rate"] == goal), None)
    if r is None:
        return f"Goal not measured in this run (no paced run at {goal:,.0f} frames/s)."
    short = []
    if r["received"] < 0.98 * goal:
        short.append(f"received {r['received']:,.0f} frames/s = {r['received'] / goal:.0%} of it")
    if r["backlog_max"] > goal * 0.01:  # more than one tick's worth of frames queued
        short.append(f"backlog reached {r['backlog_max']:,.0f} frames (> one tick's worth)")
    if not r["tick_late_p99_ms"] <= 10.0:
        short.append(f"tick lateness p99 {r['tick_late_p99_ms']:.1f} ms > 10 ms")
    if r["missed"] > 0:
        short.append(f"{r['missed']:.0f} ticks missed")
    if not short:
        return f"In this run at {goal:,.0f} frames/s: goal met."
    return f"In this run at {goal:,.0f} frames/s: goal NOT met: " + "; ".join(short) + "."


def core_only(baseline: Path | None, quick: bool) -> int:
    """The core's per-frame and per-tick cost (and a baseline tree's, side by side)."""
    with tempfile.TemporaryDirectory() as tmp:
        cost = per_frame_and_tick(Path(tmp), quick)
    compared = None if baseline is None else side_by_side(baseline, quick, rounds=5)
    command = "bench/daemon.py --core-only" + (" --quick" if quick else "")
    if baseline is not None:
        command += f" --baseline {baseline}"
    lines = [
        "## Daemon core per tick, side by side",
        "",
        f"Command: `{nice_prefix()}.venv/bin/python {command}`; machine: {machine_line()}; "
        f"load average {os.getloadavg()[0]:.1f} at the end. The deterministic core alone "
        "(no bus, no threads), four instrumented wheels on the reference schedule, 10 ms tick.",
        "",
        f"- Per input frame (Core.frame: kept for the tick, which screens and decodes the "
        f"tick's frames in one batch): median {cost['frame_median_us']:.1f} us.",
        f"- Per tick (screening and decoding the tick's frames, filters, transient test, noise "
        f"estimate, input chain, estimator, gates, 4 estimate frames + status): median "
        f"{cost['tick_median_us']:.0f} us, p99 {cost['tick_p99_us']:.0f} us "
        f"({cost['frames_per_tick']:.0f} input frames per tick); a tick's whole work (its "
        f"frames and the tick, CPU time): median {cost['cycle_cpu_median_us']:.0f} us.",
    ]
    if compared is not None:
        lines.append(
            f"- Side by side ({len(compared['this tree'])} alternating rounds, each a fresh "
            f"process): this tree {_us(compared['this tree'])}; baseline {baseline} "
            f"{_us(compared['baseline'])}; baseline / this tree = {_ratio(compared):.1f}x. "
            f"CPU time per tick (the same ticks, robust to other load): this tree "
            f"{_us(compared['this tree cpu'])}; baseline {_us(compared['baseline cpu'])}; "
            f"{_ratio(compared, ' cpu'):.1f}x. A tick's whole work, its frames included (CPU "
            f"time; the fair comparison when one tree decodes in Core.frame, the other in the "
            f"tick): this tree {_us(compared['this tree cycle'])}; baseline "
            f"{_us(compared['baseline cycle'])}; {_ratio(compared, ' cycle'):.1f}x."
        )
    text = "\n".join(lines)
    print(text)
    if not quick:
        update_section("daemon-core", text)
    return 0


def _ratio(compared: dict[str, list[float]], measure: str = "") -> float:
    base, this = compared[f"baseline{measure}"], compared[f"this tree{measure}"]
    return statistics.median(base) / statistics.median(this)


def _us(values: list[float]) -> str:
    return (
        f"median {statistics.median(values):.0f} us (rounds: "
        + ", ".join(f"{v:.0f}" for v in values)
        + ")"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--baseline", type=Path, help="source tree of another commit")
    parser.add_argument("--core-only", action="store_true", help="the core alone, no bus")
    args = parser.parse_args()
    if args.core_only:
        return core_only(args.baseline, args.quick)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        compared = None if args.baseline is None else side_by_side(args.baseline, args.quick)
        cost = per_frame_and_tick(d, args.quick)
        drain = drain_rate(d, 5_000 if args.quick else 60_000)
        rates = [2000.0] if args.quick else [4000.0, 8000.0, 16000.0]
        runs = [paced(d, r, 1.0 if args.quick else 4.0) for r in rates]
    assert drain["frames"] > 0 and all(r["received"] > 0 for r in runs)
    command = "bench/daemon.py" + (" --quick" if args.quick else "")
    if args.baseline is not None:
        command += f" --baseline {args.baseline}"
    lines = [
        "## Daemon pipeline (virtual bus, one process)",
        "",
        f"Command: `{nice_prefix()}.venv/bin/python {command}`; "
        f"machine: {machine_line()}. Four instrumented wheels (reference schedule: 3 frames "
        "at 500 Hz, 1 at 250 Hz and 1 at 10 Hz per wheel), 10 ms tick.",
        "",
        f"- Core, per input frame (kept for the tick): median {cost['frame_median_us']:.1f} us.",
        f"- Core, per tick (screening and decoding its frames, filters, input chain, "
        f"estimator, gates, 4 estimate frames + status): median {cost['tick_median_us']:.0f} "
        f"us, p99 {cost['tick_p99_us']:.0f} us ({cost['frames_per_tick']:.0f} input frames "
        f"per tick); its frames and the tick, CPU time: median "
        f"{cost['cycle_cpu_median_us']:.0f} us.",
        *(
            []
            if compared is None
            else [
                "- Core per tick, side by side in this run (median of each round, "
                f"{len(compared['this tree'])} alternating rounds in fresh processes): "
                f"this tree {_us(compared['this tree'])}, baseline "
                f"({args.baseline}) {_us(compared['baseline'])}; ratio "
                f"{_ratio(compared):.1f}x."
            ]
        ),
        f"- Whole service loop (virtual bus receive thread, queue, core, sends), draining a "
        f"pre-loaded bus: {drain['rate']:,.0f} frames/s sustained while ticking.",
        "",
        "Paced input (a feeder thread in the same process):",
        "",
        "| input rate [frames/s] | received [frames/s] | max backlog [frames] | tick lateness "
        "p99 / max [ms] | missed ticks | input-to-estimate latency median / p90 / p99 [ms] "
        "| CPU: process / service loop / bus receive threads / harness |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        lines.append(
            f"| {r['rate']:,.0f} | {r['received']:,.0f} | {r['backlog_max']:.0f} | "
            f"{r['tick_late_p99_ms']:.2f} / {r['tick_late_max_ms']:.2f} | {r['missed']:.0f} | "
            f"{r['latency_median_ms']:.2f} / {r['latency_p90_ms']:.2f} / "
            f"{r['latency_p99_ms']:.2f} | {r['cpu_process']:.0%} / {r['cpu_service']:.0%} / "
            f"{r['cpu_bus_threads']:.0%} / {r['cpu_harness']:.0%} |"
        )
    lines += [
        "",
        "CPU = CPU time / wall time over the paced window (100% = one core): the whole "
        "process, and split by thread: the service's main loop, the virtual-bus receive "
        "threads (python-can, feeding the service's queue), and the harness (the feeder "
        "thread, which busy-waits to its deadlines, and the listener).",
    ]
    lines += [
        "",
        "Goal: a saturated 1 Mbit/s bus (about 8,000 frames/s) with at least 2x "
        "headroom on one core, i.e. 16,000 frames/s sustained with a bounded backlog and the "
        "tick jitter within one cycle (10 ms).",
    ]
    lines.append(goal_verdict(runs))
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        update_section("daemon", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
