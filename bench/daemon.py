"""The service's pipeline: per-frame and per-tick cost, the highest sustained input rate,
and, paced, backlog, tick lateness, missed ticks and the latency from an input frame to the
next estimate.

    .venv/bin/python bench/daemon.py           # full run (about 2 minutes), writes BENCHMARKS.md
    .venv/bin/python bench/daemon.py --quick   # smoke run for CI, no file update
    .venv/bin/python bench/daemon.py --baseline /tmp/base  # the same for another tree too
    .venv/bin/python bench/daemon.py --core-only --baseline /tmp/base  # the core alone

``--baseline`` takes a source tree of another commit (``git archive COMMIT | tar -x -C
/tmp/base``) and measures its core per tick and its paced runs in the same run,
alternating with this tree's in separate processes (this file's harness in both), so
that the figures are side by side under the same load. ``--core-only`` measures only the
core (no bus, no paced runs) and writes its own section of BENCHMARKS.md.

The paced runs feed the service in two ways: a thread in its process on python-can's
virtual bus (in-process only: the feeder's CPU and GIL are the service's too), and another
process over loopback UDP in SocketCAN's frame format (bench/udp_can.py).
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
from typing import Any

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


BURST_S = 0.001
"""The paced feeder sends the frames due every millisecond at once, sleeping in between."""


def _window(service: Service, seconds: float, window: list[float]) -> dict[str, Any]:
    """Sleep through a measuring window of ``seconds`` (``window`` set to its start and
    middle, perf_counter) and say what the service did in it: tick lateness [ms], missed
    ticks, frames handed to the core, wall time, process CPU, and each thread's CPU share
    (``share``: nan for a thread not alive at both ends)."""
    first_late, missed0, frames0 = (
        len(service.stats.tick_late_ns),
        service.core.missed_ticks,
        service.stats.frames,
    )
    cpu0, wall0, threads0 = time.process_time(), time.perf_counter(), _thread_cpu()
    window[:] = [wall0, wall0 + seconds / 2]
    time.sleep(seconds)
    threads1, wall1, cpu1 = _thread_cpu(), time.perf_counter(), time.process_time()
    wall = wall1 - wall0

    def share(tid: int | None) -> float:
        if tid not in threads0 or tid not in threads1:  # not seen at both ends: unknown
            return float("nan")
        return (threads1[tid] - threads0[tid]) / wall

    return {
        "late": np.array(service.stats.tick_late_ns[first_late:]) / 1e6,
        "missed": service.core.missed_ticks - missed0,
        "frames": service.stats.frames - frames0,
        "wall": wall,
        "cpu": (cpu1 - cpu0) / wall,
        "share": share,
        "threads": [i for i in threads1 if i in threads0],
    }


def _figures(
    w: dict[str, Any], rate: float, backlog: list[int], sends: list[int], est_times: list[int]
) -> dict[str, Any]:
    """A paced run's figures from its window ``w`` (:func:`_window`), the backlog's largest
    per half, and the input-to-estimate latency of every 20th sent frame (wall ns)."""
    est = np.array(est_times)
    lat = []
    for s in sends[::20]:
        i = np.searchsorted(est, s)
        if 0 < i < est.size:  # sent in the window, an estimate after it
            lat.append((est[i] - s) / 1e6)
    late = w["late"]
    return {
        "rate": rate,
        "received": w["frames"] / w["wall"],
        "backlog_max": float(max(backlog)),
        "backlog_halves": backlog,
        "tick_late_p99_ms": float(np.percentile(late, 99)) if late.size else float("nan"),
        "tick_late_max_ms": float(late.max()) if late.size else float("nan"),
        "missed": float(w["missed"]),
        "latency_median_ms": float(np.median(lat)) if lat else float("nan"),
        "latency_p90_ms": float(np.percentile(lat, 90)) if lat else float("nan"),
        "latency_p99_ms": float(np.percentile(lat, 99)) if lat else float("nan"),
    }


def paced(config_dir: Path, rate: float, seconds: float) -> dict[str, Any]:
    """A feeder thread at ``rate`` frames/s, in bursts every ``BURST_S`` (it sleeps between
    them, so it holds the GIL only while it sends); backlog, tick lateness, missed ticks and
    latency over a window of ``seconds`` that starts once the feeder runs."""
    channel = uuid.uuid4().hex
    cfg = load_config(write_config(config_dir, wheels=WHEELS, channel=channel))
    # the feeder's bus also receives the service's frames (not its own; read after the
    # window): no listener bus, which would receive (and python-can deepcopy) every input
    # frame a second time, and no harness thread woken by each estimate frame
    sender = can.Bus(interface="virtual", channel=channel)
    service = Service(cfg, notifier=Notifier(None), keep_tick_lateness=True)
    base = [m for _, m in _frames(1.0, WHEELS)]
    backlog = [0, 0]  # the largest in the window's first and second half
    window = [float("inf")] * 2  # its start and middle, perf_counter
    sends: list[int] = []  # wall ns of the 0x101 frames sent
    stop = threading.Event()

    def feed() -> None:
        t0, k = time.perf_counter(), 0
        while not stop.is_set():
            burst = int((time.perf_counter() - t0) * rate)
            for _ in range(burst - k):
                m = base[k % len(base)]
                sender.send(m)
                if m.arbitration_id == 0x101:
                    sends.append(time.time_ns())
                k += 1
            # sent and not yet handed to the core (frames wait for their tick by design)
            now = time.perf_counter()
            if now >= window[0]:
                half = int(now >= window[1])
                backlog[half] = max(backlog[half], k - service.stats.frames)
            stop.wait(BURST_S - (time.perf_counter() - t0) % BURST_S)

    svc = threading.Thread(target=service.run, kwargs={"duration_s": seconds + 5.0})
    svc.start()
    time.sleep(0.5)
    feeder = threading.Thread(target=feed)
    feeder.start()
    time.sleep(0.2)  # the feeder's start-up is not measured
    w = _window(service, seconds, window)
    stop.set()
    feeder.join()
    service.stop()
    svc.join(10)
    est_times = []
    while (m := sender.recv(timeout=0)) is not None:
        if m.arbitration_id == 0x301:
            est_times.append(round(m.timestamp * 1e9))  # the virtual bus stamps the send
    sender.shutdown()
    share = w["share"]
    main_tid = threading.main_thread().native_id
    named = {svc.native_id, feeder.native_id, main_tid}
    return {
        "cpu_process": w["cpu"],
        "cpu_service": share(svc.native_id),
        "cpu_bus_threads": sum(share(i) for i in w["threads"] if i not in named),
        "cpu_harness": share(feeder.native_id) + share(main_tid),
        **_figures(w, rate, backlog, sends, est_times),
    }


def paced_process(config_dir: Path, rate: float, seconds: float) -> dict[str, Any]:
    """:func:`paced` with the feeder in another process, over loopback UDP (bench.udp_can,
    given to the service by a bus factory): this process is the service alone (its main
    thread sleeps through the window). Backlog: frames sent and not yet handed to the core,
    sampled at each tick before it takes its frames."""
    import multiprocessing

    from bench import udp_can

    cfg = load_config(write_config(config_dir, wheels=WHEELS))
    port, peer = udp_can.free_port(), udp_can.free_port()
    frames = [udp_can.build_can_frame(m) for _, m in _frames(1.0, WHEELS)]
    ctx = multiprocessing.get_context("fork")  # before the service's threads exist
    here, there = ctx.Pipe()
    sent = ctx.Value("q", 0, lock=False)  # the feeder's count of frames sent
    feeder = ctx.Process(
        target=udp_can.feed_udp, args=(peer, port, frames, 0x101, 0x301, rate, BURST_S, there, sent)
    )
    feeder.start()

    def factory(config: Any, filters: Any) -> udp_can.UdpCanBus:
        return udp_can.UdpCanBus(port, peer, config.receive_buffer_bytes)

    service = Service(cfg, bus_factory=factory, notifier=Notifier(None), keep_tick_lateness=True)
    backlog, handed = [0, 0], [0]  # the largest in the window's halves; frames handed
    window = [float("inf")] * 2
    tick = service.core.tick

    def probed(t_ns: int, missed: int = 0) -> Any:
        now = time.perf_counter()
        if now >= window[0]:
            half = int(now >= window[1])
            backlog[half] = max(backlog[half], sent.value - handed[0])
        handed[0] = service.stats.frames
        return tick(t_ns, missed)

    service.core.tick = probed  # type: ignore[method-assign]
    svc = threading.Thread(target=service.run, kwargs={"duration_s": seconds + 5.0})
    svc.start()
    time.sleep(0.5)
    here.send(seconds + 0.2)
    time.sleep(0.2)  # the feeder's start-up is not measured
    w = _window(service, seconds, window)
    _, sends, est_times, feeder_cpu = here.recv()
    feeder.join(10)
    service.stop()
    svc.join(10)
    share = w["share"]
    others = sum(share(i) for i in w["threads"] if i != svc.native_id)
    return {
        "cpu_process": w["cpu"],
        "cpu_service": share(svc.native_id),
        "cpu_bus_threads": others - share(threading.main_thread().native_id),
        "cpu_harness": feeder_cpu / (seconds + 0.2),
        **_figures(w, rate, backlog, sends, est_times),
    }


_PACED_HARNESS = """from __future__ import annotations
import json, os, sys, tempfile, threading, time, types, uuid
from pathlib import Path
from typing import Any
sys.path.insert(0, ".")
import can
import numpy as np
from tiremu.daemon import service as service_module
from tiremu.daemon.config import load_config
from tiremu.daemon.notify import Notifier
from tiremu.daemon.service import Service
from tiremu.dbc import WHEELS
from tests.brush_frames import Point, wheel_frames
from tests.daemon_configs import write_config
"""


def paced_in(
    tree: Path, run: str, rate: float, seconds: float, switch_s: float | None
) -> dict[str, Any]:
    """:func:`paced` or :func:`paced_process` (``run``) in a fresh process importing
    ``tree``'s modules, with this tree's harness (this file's functions and bench.udp_can)
    in both trees; ``switch_s``: the GIL switch interval the service sets, if not its own."""
    from bench import udp_can

    shim = inspect.getsource(udp_can).replace("from __future__ import annotations\n", "")
    code = (
        _PACED_HARNESS
        + f"udp_can = types.ModuleType('bench.udp_can')\nexec({shim!r}, udp_can.__dict__)\n"
        + "sys.modules['bench.udp_can'] = udp_can\n"
        + "".join(inspect.getsource(f) for f in (_frames, _thread_cpu, _window, _figures))
        + f"BURST_S = {BURST_S}\n"
        + inspect.getsource(paced)
        + inspect.getsource(paced_process)
        + ("" if switch_s is None else f"service_module.SWITCH_INTERVAL_S = {switch_s}\n")
        + f"print(json.dumps({run}(Path(tempfile.mkdtemp()), {rate}, {seconds})))\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], cwd=tree, capture_output=True, text=True, check=True
    )
    return dict(json.loads(run.stdout.splitlines()[-1]), rate=rate)


def goal_verdict(runs: list[dict[str, Any]], goal: float = 16000.0) -> str:
    """Met or not, and by how much, from the paced run at the goal rate (if there is one)."""
    r = next((r for r in runs if r["rate"] == goal), None)
    if r is None:
        return f"Goal not measured in this run (no paced run at {goal:,.0f} frames/s)."
    short = []
    if r["received"] < 0.98 * goal:
        short.append(f"received {r['received']:,.0f} frames/s = {r['received'] / goal:.0%} of it")
    # bounded: it does not grow (a tick's frames wait for it by design, and a feeder or a
    # tick delayed by other load makes a burst), by more than one tick's worth
    first, second = r["backlog_halves"]
    if second > first + goal * 0.01:
        short.append(f"the backlog grew from {first:,.0f} to {second:,.0f} frames")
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


FEEDERS = {"paced": "thread, virtual bus", "paced_process": "process, UDP"}


def paced_runs(
    baseline: Path | None, rates: list[float], seconds: float
) -> list[tuple[str, str, dict[str, Any]]]:
    """The paced runs (feeder, tree, figures), each in a fresh process, the trees
    alternating per rate and feeder; at the top rate also this tree with CPython's default
    GIL switch interval (5 ms)."""
    here = Path(__file__).resolve().parents[1]
    runs = []
    for run in FEEDERS:
        for rate in rates:
            variants: list[tuple[str, Path, float | None]] = [("this tree", here, None)]
            if baseline is not None:
                variants.append(("baseline", baseline, None))
            if rate == rates[-1]:
                variants.append(("this tree, switch interval 5 ms", here, 0.005))
            for name, tree, switch_s in variants:
                runs.append((FEEDERS[run], name, paced_in(tree, run, rate, seconds, switch_s)))
    return runs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--baseline", type=Path, help="source tree of another commit")
    parser.add_argument("--core-only", action="store_true", help="the core alone, no bus")
    args = parser.parse_args()
    if args.core_only:
        return core_only(args.baseline, args.quick)
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        compared = None if args.baseline is None else side_by_side(args.baseline, args.quick)
        cost = per_frame_and_tick(d, args.quick)
        drain = drain_rate(d, 5_000 if args.quick else 60_000)
    rates = [2000.0] if args.quick else [4000.0, 8000.0, 16000.0]
    seconds = 1.0 if args.quick else 3.0
    runs = paced_runs(args.baseline, rates, seconds)
    load1 = os.getloadavg()
    assert drain["frames"] > 0 and all(r["received"] > 0 for _, _, r in runs)
    command = "bench/daemon.py" + (" --quick" if args.quick else "")
    if args.baseline is not None:
        command += f" --baseline {args.baseline}"
    lines = [
        "## Daemon pipeline (virtual bus, one process)",
        "",
        f"Command: `{nice_prefix()}.venv/bin/python {command}`; "
        f"machine: {machine_line()}; load average (1, 5, 15 min) "
        f"{', '.join(f'{x:.2f}' for x in load0)} at the start and "
        f"{', '.join(f'{x:.2f}' for x in load1)} at the end (2 shared cores). Four "
        "instrumented wheels (reference schedule: 3 frames at 500 Hz, 1 at 250 Hz and 1 at "
        "10 Hz per wheel), 10 ms tick.",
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
                f"{_ratio(compared):.1f}x; CPU time per tick: this tree "
                f"{_us(compared['this tree cpu'])}, baseline {_us(compared['baseline cpu'])}; "
                f"ratio {_ratio(compared, ' cpu'):.1f}x."
            ]
        ),
        f"- Whole service loop (virtual bus receive thread, queue, core, sends), draining a "
        f"pre-loaded bus: {drain['rate']:,.0f} frames/s sustained while ticking.",
        "",
        f"Paced input: the feeder sends the frames due every {BURST_S * 1e3:g} ms in one "
        "burst and sleeps in between. Feeder *thread, virtual bus*: a thread in the service's "
        "process on python-can's virtual bus; its bus also receives the service's frames, "
        "read after the window (latency from the virtual bus's send stamps). Feeder "
        "*process, UDP*: another process sends SocketCAN `struct can_frame`s over loopback "
        "UDP (bench/udp_can.py), which the service reads with python-can's SocketCAN receive "
        "function (`select`, `recvmsg`, the kernel's SO_TIMESTAMPNS stamp); the feeder reads "
        "the service's frames (latency from the kernel stamps). "
        f"Each run a fresh process, {seconds:g} s measured after the feeder started; the trees "
        "alternate per rate.",
        "",
        "| feeder | tree | input rate [frames/s] | received [frames/s] | max backlog, first / "
        "second half [frames] | tick lateness p99 / max [ms] | missed ticks | "
        "input-to-estimate latency median / p90 / p99 [ms] | CPU: process / service loop / "
        "bus receive threads / harness |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for feeder, name, r in runs:
        lines.append(
            f"| {feeder} | {name} | {r['rate']:,.0f} | {r['received']:,.0f} | "
            f"{r['backlog_halves'][0]:.0f} / {r['backlog_halves'][1]:.0f} | "
            f"{r['tick_late_p99_ms']:.2f} / {r['tick_late_max_ms']:.2f} | {r['missed']:.0f} | "
            f"{r['latency_median_ms']:.2f} / {r['latency_p90_ms']:.2f} / "
            f"{r['latency_p99_ms']:.2f} | {r['cpu_process']:.0%} / {r['cpu_service']:.0%} / "
            f"{r['cpu_bus_threads']:.0%} / {r['cpu_harness']:.0%} |"
        )
    lines += [
        "",
        "Backlog = frames sent and not yet handed to the core, sampled at every burst "
        "(thread) or at every tick (process: sent minus handed before the tick's own), its "
        "largest in the window's first and second half; a tick's frames wait for it by "
        "design (one tick's worth is normal), and a feeder or a tick delayed by other load "
        "makes a burst. CPU = CPU time / wall time over "
        "the window (100% = one core): the service's whole process, and split by thread: "
        "the service's main loop, the bus receive threads (the service's reader, which "
        "takes what is queued in batches, and with the virtual bus python-can's own), and "
        "the harness (thread: the feeder thread, python-can's deepcopy of each message it "
        "sends included, and the main thread, which sleeps through the window; process: "
        "the feeder process, not part of the process column).",
        "",
        "Goal: a saturated 1 Mbit/s bus (about 8,000 frames/s) with at least 2x "
        "headroom on one core, i.e. 16,000 frames/s sustained with a bounded backlog (it "
        "does not grow: the second half's largest at most one tick's worth above the "
        "first's), tick lateness p99 within one cycle (10 ms) and no missed tick.",
        *(
            f"Feeder {feeder}: "
            + goal_verdict([r for f, name, r in runs if f == feeder and name == "this tree"])
            for feeder in FEEDERS.values()
        ),
    ]
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        update_section("daemon", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
