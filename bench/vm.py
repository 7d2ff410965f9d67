"""Real SocketCAN (vcan) timing in the QEMU/TCG VM of tests/vm: replay and the daemon.

This host's kernel has no SocketCAN, so the script boots the VM of ``tests/vm/vm.py``
(``run_vm``: the host's root over 9p, the project's venv as it is) ONCE and runs itself
inside it (``--guest DIR``, standard library only: imports are slow there). The guest
leaves its candump captures and a ``meta.json`` in DIR (under ``build/``, visible in the
guest); the host computes the figures from the captures.

1. Replay timing. A generated candump log (interface vcan0, 500 frames/s) is replayed onto
   vcan0 by ``tiremu replay``, python-can's ``python -m can.player`` and can-utils'
   ``canplayer``, one after the other (order rotated per round), each captured by its own
   ``candump -L`` (the kernel's receive timestamp). Lateness of frame i =
   (rx_i - rx_first) - (t_i - t_first), t = log time; frames are matched by the counter
   in their payload.
2. The daemon. ``tiremu run`` with the one-wheel config of tests/socketcan (100 Hz
   transducer, 50 Hz slip, 10 Hz TPMS, 20 ms tick) fed by a raw-socket sender thread;
   one candump captures inputs and estimates. Latency = candump time of the next estimate
   frame (0x301) after an input frame (WFT_F_FR) minus the input's candump time; and the
   estimate frame intervals.
3. CPU where it belongs. Still fed, the service's CPU time (/proc/PID/stat) over
   ``flood_s`` without, then with, a ``cangen -g 0`` flood of an ID it does not subscribe
   to (at nice 19: other ECUs' traffic, not a fight for the CPU), ``flood_rounds`` such
   pairs alternating: the median ratio; and in the windows without, its CPU per 1,000
   input frames/s next to candump's per 1,000 frames/s.

The VM is emulated (TCG, Python about 13x slower): only figures relative to each other
within the same run mean anything.

Run: ``.venv/bin/python bench/vm.py`` (writes the "vm" section of BENCHMARKS.md);
``--quick`` (short, prints only). Without the VM's prerequisites it prints one line and
exits 0.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.report import update_section  # noqa: E402

RATE_HZ = 500.0
LOG_T0 = 1_700_000_000.0
N_IDS = 16
REPLAY_IDS = "100:7F0"  # candump filter: 0x100-0x10F
TOOLS = ("tiremu replay", "can.player", "canplayer")
# (seconds per replay, rounds, daemon warm-up [s], daemon measurement [s])
# overlap: start ``tiremu run`` before the replays (its ~35 s of imports in parallel with
# them: quicker, but the replay figures are then disturbed; quick mode only)
# flood_s: the service's CPU over that long without, then with, a cangen flood of an ID it
# does not subscribe to, flood_rounds times alternating (0 = not measured)
FULL = {
    "replay_s": 5.0,
    "rounds": 3,
    "warmup_s": 5.0,
    "measure_s": 20.0,
    "overlap": False,
    "flood_s": 6.0,
    "flood_rounds": 3,
}
QUICK = {
    "replay_s": 2.0,
    "rounds": 1,
    "warmup_s": 2.0,
    "measure_s": 4.0,
    "overlap": True,
    "flood_s": 0.0,
    "flood_rounds": 0,
}
FLOOD_ID = "555"  # in no input of the service's config: its kernel filters drop it
META = "meta.json"
# the last run's figures (JSON) and its captures; --quick has its own, not to overwrite these
RESULTS = ROOT / "build" / "vm-bench.json"
RUN_DIR = ROOT / "build" / "vm-bench"


def _load_vm_module() -> Any:
    spec = importlib.util.spec_from_file_location("tiremu_vm", ROOT / "tests" / "vm" / "vm.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


# -- inside the VM (standard library only) ----------------------------------------------
def write_log(path: Path, n: int) -> None:
    lines = []
    for i in range(n):
        data = (i & 0xFFFFFFFF).to_bytes(4, "little") + b"\x00\x11\x22\x33"
        t = LOG_T0 + i / RATE_HZ
        lines.append(f"({t:.6f}) vcan0 {0x100 + i % N_IDS:03X}#{data.hex().upper()}")
    path.write_text("\n".join(lines) + "\n")


def _tool_cmd(tool: str, log: Path, tiremu: str) -> list[str]:
    if tool == "tiremu replay":
        return [tiremu, "replay", "-i", "socketcan", "-c", "vcan0", "--no-progress", str(log)]
    if tool == "can.player":
        return [sys.executable, "-m", "can.player", "-i", "socketcan", "-c", "vcan0", str(log)]
    return ["canplayer", "-I", str(log), "vcan0=vcan0"]


class RawFeeder(threading.Thread):
    """The sensor schedule of tests/socketcan (Feeder) with frames packed on the host."""

    def __init__(self, wft: list[bytes], slip: bytes, pres: bytes, period_s: float) -> None:
        super().__init__(daemon=True, name="feeder")
        self.wft, self.slip, self.pres, self.period_s = wft, slip, pres, period_s
        self.sent = self.errors = self.stalls = 0
        self.halt = threading.Event()

    def run(self) -> None:
        from tests.socketcan import harness as h

        sock = h.raw_socket()
        t0, k = time.monotonic(), 0
        while not self.halt.is_set():
            k += 1
            delay = t0 + k * self.period_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.5:  # far behind: restart the grid, no burst
                t0, k = time.monotonic(), 0
                self.stalls += 1
            batch = list(self.wft)
            if k % h.SLIP_EVERY == 0:
                batch.append(self.slip)
            if k % h.PRES_EVERY == 0:
                batch.append(self.pres)
            for b in batch:
                try:
                    sock.send(b)
                    self.sent += 1
                except OSError:
                    self.errors += 1
        sock.close()


def cpu_s(pid: int) -> float:
    """A process's user + system CPU time so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rx_packets(iface: str) -> int:
    return int(Path(f"/sys/class/net/{iface}/statistics/rx_packets").read_text())


def cpu_window(
    pids: dict[str, int], seconds: float, iface: str, feeder: RawFeeder
) -> dict[str, float]:
    """CPU time of each process over ``seconds`` of wall time, the frames ``iface``
    carried then (vcan: every frame sent on it) and the input frames the feeder sent."""
    cpu0 = {name: cpu_s(pid) for name, pid in pids.items()}
    rx0, sent0, t0 = rx_packets(iface), feeder.sent, time.monotonic()
    time.sleep(seconds)
    wall = time.monotonic() - t0
    res = {f"{name}_cpu": (cpu_s(pid) - cpu0[name]) / wall for name, pid in pids.items()}
    res.update(
        wall_s=wall,
        frames_per_s=(rx_packets(iface) - rx0) / wall,
        inputs_per_s=(feeder.sent - sent0) / wall,
    )
    return res


def measure_flood(
    daemon_pid: int, candump_pid: int, seconds: float, rounds: int, feeder: RawFeeder
) -> list[dict[str, Any]]:
    """``rounds`` alternating pairs of windows: without, then with the flood."""
    pids = {"daemon": daemon_pid, "candump": candump_pid}
    pairs = []
    for _ in range(rounds):
        quiet = cpu_window(pids, seconds, "vcan0", feeder)
        cangen = ["cangen", "vcan0", "-g", "0", "-I", FLOOD_ID, "-L", "8", "-D", "r"]
        flood = subprocess.Popen(["nice", "-n", "19", *cangen])
        try:
            time.sleep(0.5)
            flooded = cpu_window(pids, seconds, "vcan0", feeder)
        finally:
            flood.terminate()
            flood.wait(timeout=10)
        time.sleep(0.5)
        pairs.append({"quiet": quiet, "flood": flooded})
    return pairs


def guest(out: Path) -> int:
    from tests.socketcan import harness as h

    spec = json.loads((out / "input.json").read_text())
    p = spec["params"]
    meta: dict[str, Any] = {"params": p, "replays": [], "uname": os.uname().release}
    scratch = Path(tempfile.mkdtemp(prefix="vm-bench-"))  # tmpfs: captures, sockets
    h.vcan_add()
    n = int(RATE_HZ * p["replay_s"])
    log = scratch / "replay.log"
    write_log(log, n)
    shutil.copy(log, out / "replay.log")
    meta["frames"] = n

    def start_daemon() -> h.Daemon:
        work = scratch / "daemon"
        work.mkdir()
        cfg = work / "tiremu.toml"
        cfg.write_text(h.service_config())
        return h.Daemon(cfg, work)

    daemon: h.Daemon | None = None
    if p["overlap"]:
        t_d, daemon = time.monotonic(), start_daemon()
    t_start = time.monotonic()
    for r in range(p["rounds"]):
        order = TOOLS[r % 3 :] + TOOLS[: r % 3]
        for tool in order:
            name = f"cap-{tool.replace(' ', '_')}-{r}.log"
            cap = h.Candump(scratch / name, REPLAY_IDS)
            t0 = time.monotonic()
            proc = subprocess.run(
                _tool_cmd(tool, log, h.TIREMU),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
                timeout=300,
            )
            wall = time.monotonic() - t0
            cap.stop()
            shutil.copy(scratch / name, out / name)
            meta["replays"].append(
                {
                    "tool": tool,
                    "round": r,
                    "capture": name,
                    "rc": proc.returncode,
                    "wall_s": wall,
                    "stderr": proc.stderr[-2000:],
                }
            )
            print(f"vm-bench: {tool} round {r}: exit {proc.returncode}, {wall:.1f} s", flush=True)
    meta["replay_total_s"] = time.monotonic() - t_start

    # the daemon (quick: already started, its imports overlapping the replays)
    if daemon is None:
        t_d, daemon = time.monotonic(), start_daemon()
    d: dict[str, Any] = {"overlapped": p["overlap"]}
    try:
        d["startup_s"] = daemon.wait_ready(timeout=300)
        print(f"vm-bench: tiremu run READY=1 after {d['startup_s']:.1f} s", flush=True)
        fr = spec["frames"]
        feeder = RawFeeder(
            [bytes.fromhex(x) for x in fr["wft"]],
            bytes.fromhex(fr["slip"]),
            bytes.fromhex(fr["pres"]),
            h.WFT_PERIOD_S,
        )
        cap_name = "cap-daemon.log"
        cap = h.Candump(scratch / cap_name)
        feeder.start()
        d["t_feed_wall"] = time.time()
        time.sleep(p["warmup_s"])
        d["t_measure_wall"] = time.time()
        time.sleep(p["measure_s"])
        d["t_end_wall"] = time.time()
        if p["flood_s"]:
            d["flood"] = measure_flood(
                daemon.pid, cap.proc.pid, p["flood_s"], p["flood_rounds"], feeder
            )
        feeder.halt.set()
        feeder.join(timeout=5)
        cap.stop()
        shutil.copy(scratch / cap_name, out / cap_name)
        d.update(
            capture=cap_name,
            sent=feeder.sent,
            send_errors=feeder.errors,
            stalls=feeder.stalls,
            alive=daemon.alive(),
        )
    finally:
        d["rc"] = daemon.stop()
        d["log_tail"] = daemon.log()[-3000:]
        d["total_s"] = time.monotonic() - t_d
    meta["daemon"] = d
    (out / META).write_text(json.dumps(meta, indent=1))
    shutil.rmtree(scratch, ignore_errors=True)
    return 0


# -- on the host: boot, then the figures -------------------------------------------------
def _pct(values: Any, q: float) -> float:
    import numpy as np

    return float(np.percentile(np.asarray(values, dtype=float), q))


def replay_stats(out: Path, meta: dict[str, Any]) -> dict[str, Any]:
    from tests.socketcan import harness as h

    n = meta["frames"]
    t_log = [LOG_T0 + i / RATE_HZ for i in range(n)]  # as written, 6 decimals
    t_log = [float(f"{t:.6f}") for t in t_log]
    per_tool: dict[str, Any] = {}
    for rep in meta["replays"]:
        frames = h.parse_candump((out / rep["capture"]).read_text().splitlines())
        idx = [int.from_bytes(f.data[:4], "little") for f in frames]
        lat: list[float] = []
        if frames:
            rx0, i0 = frames[0].t, idx[0]
            lat = [
                ((f.t - rx0) - (t_log[i] - t_log[i0])) * 1e3
                for f, i in zip(frames, idx, strict=True)
            ]
        tool = per_tool.setdefault(rep["tool"], {"rounds": [], "lateness_ms": [], "above_ms": []})
        tool["lateness_ms"] += lat
        tool["above_ms"] += [x - min(lat) for x in lat]  # this run's own earliest frame: 0
        tool["rounds"].append(
            {
                "rc": rep["rc"],
                "wall_s": rep["wall_s"],
                "received": len(frames),
                "unique": len(set(idx)),
                "in_order": idx == sorted(idx),
                "median_ms": _pct(lat, 50) if lat else None,
                "above_median_ms": _pct(lat, 50) - min(lat) if lat else None,
                "above_p90_ms": _pct(lat, 90) - min(lat) if lat else None,
                "p90_ms": _pct(lat, 90) if lat else None,
                "stderr": rep["stderr"],
            }
        )
    for tool in per_tool.values():
        lat = tool.pop("lateness_ms")
        above = tool.pop("above_ms")
        tool["frames"] = len(lat)
        if lat:
            tool["above"] = {"median_ms": _pct(above, 50), "p90_ms": _pct(above, 90)}
            tool["above"]["p99_ms"] = _pct(above, 99)
            tool["above"]["max_ms"] = max(above)
            tool["above"]["over_5ms"] = sum(x > 5.0 for x in above) / len(above)
            tool.update(
                median_ms=_pct(lat, 50),
                p10_ms=_pct(lat, 10),
                p90_ms=_pct(lat, 90),
                max_ms=max(lat),
                min_ms=min(lat),
            )
    return per_tool


def daemon_stats(out: Path, meta: dict[str, Any], input_id: int) -> dict[str, Any]:
    from tests.socketcan import harness as h

    d = dict(meta["daemon"])
    d.pop("log_tail", None)
    if "capture" not in d:
        return d
    frames = h.parse_candump((out / d["capture"]).read_text().splitlines())
    lo, hi = d["t_measure_wall"], d["t_end_wall"]
    est = h.of_id(frames, h.EST_FR)
    inputs = [f for f in h.of_id(frames, input_id) if lo <= f.t <= hi]
    est_in = [f for f in est if lo <= f.t <= hi]
    lat = []
    j = 0
    for f in inputs:
        while j < len(est) and est[j].t <= f.t:
            j += 1
        if j < len(est):
            lat.append((est[j].t - f.t) * 1e3)
    iv = h.intervals_ms(est_in)
    qualities = [h.quality(f) for f in est_in]
    d.update(
        inputs=len(inputs),
        input_rate_hz=len(inputs) / (hi - lo),
        estimates=len(est_in),
        estimate_rate_hz=len(est_in) / (hi - lo),
        valid_share=qualities.count("VALID") / len(qualities) if qualities else 0.0,
        qualities=sorted(set(qualities)),
    )
    if lat:
        d["latency_ms"] = {q: _pct(lat, v) for q, v in (("median", 50), ("p90", 90), ("p99", 99))}
        d["latency_ms"]["max"] = max(lat)
    if iv:
        dev = [abs(x - h.TICK_MS) for x in iv]
        d["interval_ms"] = {
            "median": _pct(iv, 50),
            "p1": _pct(iv, 1),
            "p99": _pct(iv, 99),
            "max": max(iv),
            "abs_dev_p90": _pct(dev, 90),
            "abs_dev_p99": _pct(dev, 99),
        }
    return d


def _f(x: float | None, nd: int = 2) -> str:
    return "-" if x is None else f"{x:,.{nd}f}"


def section(res: dict[str, Any]) -> str:
    p = res["params"]
    rp, dm = res["replay"], res["daemon"]
    lines = [
        "## Real SocketCAN (vcan in a QEMU/TCG VM)",
        "",
        f"Command: `.venv/bin/python bench/vm.py` (one VM boot: {res['vm_s']:.0f} s wall, "
        f"kernel {res['kernel']}); host: {res['machine']}; host load average (1 min) "
        f"{res['load'][0]:.2f} before, {res['load'][1]:.2f} after (the VM itself loads it). "
        "The VM is emulated (TCG, 2 vCPUs, Python about 13x slower than on the host): "
        "absolute figures say little about real hardware; compare the tools within this run "
        "only. All times are candump -L kernel receive timestamps on vcan0.",
        "",
        f"### Replay onto vcan0: {res['frames']:,} frames at {RATE_HZ:.0f} frames/s "
        f"({p['replay_s']:.0f} s) per run, {p['rounds']} round(s) per tool, tools one after "
        "the other (order rotated per round)",
        "",
        "Lateness of frame i = (rx_i - rx_first) - (t_i - t_first), t = log time, ms, "
        "relative to each run's own first received frame (a tool's start-up is not counted). "
        "That reference carries the first frame's own delay: a first frame sent late makes "
        "every later frame look early (negative). So the table also gives the lateness above "
        "each run's earliest frame (lateness - its minimum in that run; 0 = the most punctual "
        "frame), which does not depend on the first frame; the comparison uses that.",
        "",
        "| tool | frames received / sent | vs first frame: median / p90 / max [ms] "
        "| p10 .. p90 spread [ms] | above the earliest: median / p90 / p99 / max [ms] "
        "| frames > 5 ms above the earliest | above the earliest, median / p90 per round [ms] |",
        "|---|---|---|---|---|---|---|",
    ]
    for tool in TOOLS:
        t = rp.get(tool)
        if not t or "above" not in t:
            lines.append(f"| {tool} | not run | | | | | |")
            continue
        sent = res["frames"] * len(t["rounds"])
        per_round = ", ".join(
            f"{_f(r['above_median_ms'], 2)} / {_f(r['above_p90_ms'], 1)}" for r in t["rounds"]
        )
        ab = t["above"]
        lines.append(
            f"| `{tool}` | {t['frames']:,} / {sent:,} | {_f(t['median_ms'], 3)} / "
            f"{_f(t['p90_ms'], 3)} / {_f(t['max_ms'], 1)} | {t['p90_ms'] - t['p10_ms']:.3f} | "
            f"{_f(ab['median_ms'], 3)} / {_f(ab['p90_ms'], 3)} / {_f(ab['p99_ms'], 3)} / "
            f"{_f(ab['max_ms'], 1)} | {ab['over_5ms']:.1%} | {per_round} |"
        )
    if p["overlap"]:
        lines += ["", "(Quick run: `tiremu run` was starting during the replays: disturbed.)"]
    lines += ["", res["verdict"], ""]
    spans = []
    for tool in TOOLS:
        rounds = rp.get(tool, {}).get("rounds", [])
        r50 = [r["above_median_ms"] for r in rounds if r["above_median_ms"] is not None]
        r90 = [r["above_p90_ms"] for r in rounds if r["above_p90_ms"] is not None]
        if r90:
            spans.append(
                f"{tool} median {min(r50):.2f}-{max(r50):.2f} ms, p90 {min(r90):.1f}-"
                f"{max(r90):.1f} ms"
            )
    lines += [
        f"Spread between rounds (above the earliest, per round): {'; '.join(spans)}. Late "
        "frames come in episodes (stalls of the emulated machine) that hit every tool, "
        "can-utils' C canplayer too (see the > 5 ms column), so under emulation p90 mostly "
        "counts how many such episodes fell into a run; the Python tools, which spend far "
        "more (emulated) CPU per frame, are caught by them more often.",
        "",
    ]
    lines += [
        f"### Daemon: `tiremu run`, one wheel, tick {res['tick_ms']:.0f} ms, fed at 100 Hz "
        "(transducer; slip 50 Hz, TPMS 10 Hz) by a raw-socket sender thread",
        "",
    ]
    if "latency_ms" in dm and "interval_ms" in dm:
        lat, iv = dm["latency_ms"], dm["interval_ms"]
        lines += [
            f"- exec -> READY=1: {dm['startup_s']:.1f} s (imports under emulation"
            f"{'; started during the replays' if dm.get('overlapped') else ''}); then "
            f"{p['warmup_s']:.0f} s fed before a {p['measure_s']:.0f} s measurement window.",
            f"- In the window: {dm['inputs']:,} WFT_F_FR input frames "
            f"({dm['input_rate_hz']:.1f}/s), {dm['estimates']:,} estimate frames 0x301 "
            f"({dm['estimate_rate_hz']:.1f}/s, VALID {dm['valid_share']:.0%}; one per tick "
            f"would be {1000 / res['tick_ms']:.0f}/s: the rest are ticks missed under emulation).",
            f"- Input frame -> next estimate frame: median {lat['median']:.1f} ms, p90 "
            f"{lat['p90']:.1f} ms, p99 {lat['p99']:.1f} ms, max {lat['max']:.1f} ms "
            f"(a {res['tick_ms']:.0f} ms tick alone gives 0-{res['tick_ms']:.0f} ms, median "
            f"about {res['tick_ms'] / 2:.0f}: mostly the tick phase).",
            f"- Estimate frame interval: median {iv['median']:.2f} ms, p1 {iv['p1']:.2f}, p99 "
            f"{iv['p99']:.2f}, max {iv['max']:.2f} ms; |interval - {res['tick_ms']:.0f} ms| "
            f"p90 {iv['abs_dev_p90']:.2f} ms, p99 {iv['abs_dev_p99']:.2f} ms.",
            f"- Sender: {dm['sent']:,} frames, {dm['send_errors']} send errors, "
            f"{dm['stalls']} stalls > 0.5 s; daemon exit status {dm['rc']}.",
            *flood_lines(dm, p),
        ]
    else:
        lines.append(f"- Not measured: {json.dumps(dm)[:500]}")
    return "\n".join(lines)


def flood_lines(dm: dict[str, Any], p: dict[str, Any]) -> list[str]:
    """The CPU-where-it-belongs lines (a full run only)."""
    import statistics

    pairs = dm.get("flood")
    if not pairs:
        return ["- Flood of an unsubscribed ID: not measured in this run (quick)."]
    ratios = [r["flood"]["daemon_cpu"] / r["quiet"]["daemon_cpu"] for r in pairs]
    ratio = statistics.median(ratios)

    def med(window: str, key: str) -> float:
        return statistics.median(r[window][key] for r in pairs)

    per_k = statistics.median(
        r["quiet"]["daemon_cpu"] / (r["quiet"]["inputs_per_s"] / 1000) for r in pairs
    )
    dump_k = statistics.median(
        r["quiet"]["candump_cpu"] / (r["quiet"]["frames_per_s"] / 1000) for r in pairs
    )
    return [
        f"- Flood of ID 0x{FLOOD_ID} (not subscribed; `cangen -g 0` at nice 19), still fed: "
        f"{len(pairs)} alternating pairs of {p['flood_s']:.0f} s windows without and with it "
        f"(medians): vcan0 carried {med('quiet', 'frames_per_s'):,.0f} then "
        f"{med('flood', 'frames_per_s'):,.0f} frames/s; the service's CPU "
        f"{med('quiet', 'daemon_cpu'):.1%} then {med('flood', 'daemon_cpu'):.1%} of a core: "
        f"ratio {ratio:.2f} (per pair {', '.join(f'{x:.2f}' for x in ratios)}; goal <= 1.10: "
        f"{'met' if ratio <= 1.10 else 'NOT met'}); candump's (every frame) "
        f"{med('quiet', 'candump_cpu'):.1%} then {med('flood', 'candump_cpu'):.1%}.",
        f"- CPU per 1,000 frames/s (the windows without the flood): the service "
        f"{per_k:.1%} of a core per 1,000 input frames/s (about "
        f"{med('quiet', 'inputs_per_s'):,.0f}/s in), candump {dump_k:.1%} per 1,000 frames/s "
        f"received: ratio {per_k / dump_k:.0f}x (the service filters, decodes, estimates and "
        "sends; candump prints).",
    ]


def verdict(rp: dict[str, Any]) -> str:
    a, c = rp.get("tiremu replay"), rp.get("canplayer")
    if not a or not c or "above" not in a or "above" not in c:
        return "Goal (tiremu replay no worse than canplayer): not measured."
    aa, ca = a["above"], c["above"]
    ok = aa["median_ms"] <= ca["median_ms"] and aa["p90_ms"] <= ca["p90_ms"]
    return (
        "Goal: `tiremu replay` no worse than `canplayer` in median and p90 (above the "
        f"earliest frame): {'met' if ok else 'NOT met'} (median {aa['median_ms']:.3f} vs "
        f"{ca['median_ms']:.3f} ms, p90 {aa['p90_ms']:.3f} vs {ca['p90_ms']:.3f} ms)."
    )


def host(quick: bool) -> int:
    vm = _load_vm_module()
    missing = vm.vm_missing()
    if missing:
        print(f"bench/vm.py: no VM here (missing {'; '.join(missing)}); no figures", flush=True)
        return 0
    from tests.brush_frames import Point
    from tests.socketcan import harness as h

    params = QUICK if quick else FULL
    wft, slip, pres = h.point_frames(Point(4.0, 0.8))
    input_id = int.from_bytes(wft[0][:4], "little")
    vm.BUILD.mkdir(exist_ok=True)
    tag = "-quick" if quick else ""
    out = RUN_DIR.with_name(RUN_DIR.name + tag)  # the last run's captures stay for a look
    results = RESULTS.with_name(f"{RESULTS.stem}{tag}.json")
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    (out / "input.json").write_text(
        json.dumps(
            {
                "params": params,
                "frames": {"wft": [x.hex() for x in wft], "slip": slip.hex(), "pres": pres.hex()},
            }
        )
    )
    py = shlex.quote(vm._venv_python())
    script = (
        f"cd {shlex.quote(str(ROOT))} || exit 1\nexport PYTHONUNBUFFERED=1\n"
        f"exec {py} bench/vm.py --guest {shlex.quote(str(out))}\n"
    )
    load0 = os.getloadavg()[0]
    t0 = time.monotonic()
    status, _ = vm.run_vm(script, timeout_s=150 if quick else 900, out=out)
    vm_s = time.monotonic() - t0
    if status != 0 or not (out / META).is_file():
        print(f"bench/vm.py: the VM run failed (status {status}); files in {out}", flush=True)
        return 1
    meta = json.loads((out / META).read_text())
    from bench.report import machine_line

    rp = replay_stats(out, meta)
    res = {
        "params": params,
        "vm_s": vm_s,
        "load": (load0, os.getloadavg()[0]),
        "kernel": meta["uname"],
        "machine": machine_line(),
        "frames": meta["frames"],
        "tick_ms": h.TICK_MS,
        "replay": rp,
        "daemon": daemon_stats(out, meta, input_id),
        "verdict": verdict(rp),
        "daemon_log_tail": meta["daemon"].get("log_tail", ""),
    }
    results.write_text(json.dumps(res, indent=1))
    text = section(res)
    print(text)
    print(f"bench/vm.py: {vm_s:.0f} s in the VM; results in {results}", flush=True)
    bad = [r for t in rp.values() for r in t["rounds"] if r["rc"] != 0 or r["received"] == 0]
    if not quick:
        update_section("vm", text)
    if bad or "latency_ms" not in res["daemon"]:
        print(f"bench/vm.py: FAILED parts: {len(bad)} replay run(s); daemon {res['daemon']}")
        return 1
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--quick", action="store_true", help="short runs, no BENCHMARKS.md update")
    ap.add_argument("--guest", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.guest is not None:
        return guest(args.guest)
    return host(args.quick)


if __name__ == "__main__":
    sys.exit(main())
