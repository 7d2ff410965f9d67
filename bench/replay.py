"""Replay timing: lateness per frame of ``tiremu replay`` against python-can's ``can.player``.

Three senders replay the same candump log onto python-can's virtual bus (one receiving
bus on the channel, so each send copies the frame), side by side, interleaved in rounds:

- ``tiremu replay``: :class:`replay.replayer.Replayer` on a
  :class:`replay.schedule.DeadlineScheduler` (what the command runs), reading with
  ``replay.io.read_log``;
- ``can.player``: ``for m in can.MessageSync(can.LogReader(log)): bus.send(m)``, the loop
  of python-can's ``can.player`` (sleeps only when more than 0.1 ms remain, so it may
  send early: negative lateness);
- busy wait: a pure spin on ``time.monotonic_ns`` to the same deadlines, frames preloaded:
  the noise floor of this machine.

Lateness = the time of the ``send`` call (taken by a wrapper bus) minus the scheduled time
``anchor + (t - t0)``, where the anchor is each sender's own start of the schedule: the
scheduler's anchor, the moment ``MessageSync`` pulls its first message (it takes its
start time just before), the busy loop's start.

Run: ``.venv/bin/python bench/replay.py`` (writes the "replay" section of BENCHMARKS.md);
``--quick`` for CI (short, prints only).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.report import machine_line, update_section
from tiremu.replay.io import read_log, write_log
from tiremu.replay.replayer import Replayer
from tiremu.replay.schedule import DeadlineScheduler, set_timer_slack


class TimedBus(can.BusABC):
    """Delegates to a bus and records ``time.monotonic_ns()`` when each send is called."""

    def __init__(self, inner: can.BusABC) -> None:
        super().__init__(channel="timed")
        self.inner = inner
        self.times: list[int] = []
        self.anchor_ns: int | None = None  # the sender's start of its schedule

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.times.append(time.monotonic_ns())
        self.inner.send(msg, timeout)


def make_log(path: Path, rate_hz: float, seconds: float) -> np.ndarray[Any, np.dtype[np.float64]]:
    """A candump log with frames every 1/rate s; returns the (relative) times."""
    n = int(rate_hz * seconds)
    t = 1_700_000_000.0 + np.arange(n) / rate_hz
    msgs = [
        can.Message(
            timestamp=float(t[i]),
            arbitration_id=0x100 + i % 16,
            is_extended_id=False,
            data=(i & 0xFFFFFFFF).to_bytes(4, "little") + b"\x00\x11\x22\x33",
            channel="vcan0",
        )
        for i in range(n)
    ]
    write_log(path, msgs, channel="vcan0")
    return np.asarray([f.t_s for f in read_log(path)], dtype=np.float64)  # as the readers see them


class _AnchorScheduler(DeadlineScheduler):
    """Remembers where the schedule was anchored."""

    first_anchor_ns: int | None = None

    def anchor(self, t_s: float, at_ns: int | None = None) -> None:
        super().anchor(t_s, at_ns)
        if self.first_anchor_ns is None:
            self.first_anchor_ns = self._anchor_ns


def run_tiremu(log: Path, bus: TimedBus) -> None:
    """What ``tiremu replay`` does with its defaults."""
    sched = _AnchorScheduler(speed=1.0, max_gap_s=1.0)
    Replayer({"b": bus}, lambda f: "b", scheduler=sched).play(read_log(log))
    bus.anchor_ns = sched.first_anchor_ns


def run_can_player(log: Path, bus: TimedBus) -> None:
    """The loop of python-can's can.player (default gap and skip)."""
    set_timer_slack(0)  # the thread's default, as can.player runs (tiremu lowered it)

    def messages(reader: Any) -> Iterator[can.Message]:
        bus.anchor_ns = time.monotonic_ns()  # MessageSync read perf_counter just before
        yield from reader

    with can.LogReader(str(log)) as reader:
        for msg in can.MessageSync(messages(reader), timestamps=True, gap=0.0001, skip=60.0):
            if msg.is_error_frame:
                continue
            bus.send(msg)


def run_busy_wait(log: Path, bus: TimedBus) -> None:
    """Spin to each deadline (frames preloaded): the noise floor."""
    set_timer_slack(0)
    frames = list(read_log(log))
    t0 = frames[0].t_s
    start = bus.anchor_ns = time.monotonic_ns()
    clock = time.monotonic_ns
    for f in frames:
        deadline = start + round((f.t_s - t0) * 1e9)
        while clock() < deadline:
            pass
        bus.send(f.msg)


METHODS: dict[str, Callable[[Path, TimedBus], None]] = {
    "tiremu replay": run_tiremu,
    "can.player (MessageSync)": run_can_player,
    "busy wait (floor)": run_busy_wait,
}


def lateness_us(bus: TimedBus, t: np.ndarray[Any, np.dtype[np.float64]]) -> np.ndarray[Any, Any]:
    """Send time minus scheduled time (anchor + t - t0), microseconds."""
    sent = np.asarray(bus.times, dtype=np.int64)
    if len(sent) != len(t) or bus.anchor_ns is None:
        raise RuntimeError(f"sent {len(sent)} frames, the log has {len(t)}")
    sched = bus.anchor_ns + np.round((t - t[0]) * 1e9).astype(np.int64)
    late: np.ndarray[Any, Any] = (sent - sched) / 1e3
    return late


def measure(
    rates: list[float], seconds: float, rounds: int
) -> dict[tuple[float, str], np.ndarray[Any, Any]]:
    """Pooled lateness samples per (rate, method), the methods interleaved round by round."""
    out: dict[tuple[float, str], list[np.ndarray[Any, Any]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for rate in rates:
            log = Path(tmp) / f"bench-{int(rate)}.log"
            t = make_log(log, rate, seconds)
            for r in range(rounds):
                names = list(METHODS)
                names = names[r % len(names) :] + names[: r % len(names)]  # rotate the order
                for name in names:
                    channel = f"bench-replay-{os.getpid()}"
                    rx = can.Bus(interface="virtual", channel=channel)
                    tx = can.Bus(interface="virtual", channel=channel)
                    bus = TimedBus(tx)
                    try:
                        METHODS[name](log, bus)
                    finally:
                        bus.shutdown()
                        tx.shutdown()
                        rx.shutdown()
                    out.setdefault((rate, name), []).append(lateness_us(bus, t))
    return {k: np.concatenate(v) for k, v in out.items()}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print the table; write BENCHMARKS.md unless --quick."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--quick", action="store_true", help="short run for CI, prints only")
    ap.add_argument("--seconds", type=float, default=None, help="log length per run")
    ap.add_argument("--rounds", type=int, default=None, help="runs per method and rate")
    ns = ap.parse_args(argv)
    seconds = ns.seconds or (1.0 if ns.quick else 2.0)
    rounds = ns.rounds or (1 if ns.quick else 6)
    rates = [1000.0, 5000.0]
    load_before = os.getloadavg()[0]
    results = measure(rates, seconds, rounds)
    load_after = os.getloadavg()[0]

    rows = []
    verdicts = []
    for rate in rates:
        stats = {}
        for name in METHODS:
            x = results[(rate, name)]
            stats[name] = (float(np.median(x)), float(np.percentile(x, 90)), float(np.max(x)))
        ours, theirs = stats["tiremu replay"], stats["can.player (MessageSync)"]
        ratio_med = ours[0] / theirs[0] if theirs[0] > 0 else float("nan")
        ratio_p90 = ours[1] / theirs[1] if theirs[1] > 0 else float("nan")
        for name in METHODS:
            med, p90, mx = stats[name]
            n = len(results[(rate, name)])
            rows.append(
                f"| {rate / 1000:g} kHz | {name} | {n:,} | {med:,.1f} | {p90:,.1f} | {mx:,.0f} |"
            )
        ok = ours[0] <= 0.5 * abs(theirs[0]) and ours[1] <= theirs[1]
        verdicts.append(
            f"{rate / 1000:g} kHz: tiremu / can.player = {ratio_med:.2f} (median), "
            f"{ratio_p90:.2f} (p90); goal {'met' if ok else 'NOT met'}"
        )

    floor_p90 = max(float(np.percentile(results[(r, "busy wait (floor)")], 90)) for r in rates)
    caveat = (
        f"The busy-wait floor's p90 of {floor_p90:,.0f} us shows a loaded machine (other "
        "processes took the CPUs): p90 and max measure the scheduler of the OS more than the "
        "senders; a sender that spins (the floor, and tiremu's last 0.1 ms) loses most there."
        if floor_p90 > 50
        else "The busy-wait floor is quiet: the machine was not loaded."
    )
    cmd = ".venv/bin/python bench/replay.py" + (" --quick" if ns.quick else "")
    text = "\n".join(
        [
            "## Replay timing",
            "",
            f"Command: `{cmd}`; machine: {machine_line()}, python-can {can.__version__}; "
            f"{rounds} round(s) x {seconds:g} s per sender and rate, interleaved; load average "
            f"{load_before:.2f} before, {load_after:.2f} after (1 min).",
            "",
            "Lateness = time of the `send` call minus the scheduled time (each sender's own "
            "anchor + log time offset), microseconds, onto python-can's virtual bus (one "
            "receiver). Negative = early (can.player sends up to 0.1 ms early).",
            "",
            "| rate | sender | frames | median [us] | p90 [us] | max [us] |",
            "|---|---|---|---|---|---|",
            *rows,
            "",
            "Ratios: " + "; ".join(verdicts) + ".",
            "",
            "Goal: median lateness at most half of can.player's, p90 no worse.",
            "",
            caveat,
        ]
    )
    print(text)
    if not ns.quick:
        update_section("replay", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
