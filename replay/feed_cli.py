"""``tiremu feed``: a virtual vehicle on a bus (real time, or faster) or into a log."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

from replay import truth as truth_io
from replay.feed import SCENARIOS, Drive, FeedOptions, simulate
from tiremu.cli import UsageError

LOG_FORMATS = (".log", ".asc", ".blf", ".mcap")
BIAS_CHANNELS = ("fx", "fy", "fz", "mz")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Simulate a drive with the TreadSim tire model and send the wheel-force-transducer, "
        "slip-sensor and pressure frames of the reference DBC at each sensor's own rate: on a "
        "bus in real time on absolute monotonic deadlines (or faster with --speed), or into a "
        "log as fast as possible (-o). The ground truth goes next to the log (.truth.csv)."
    )
    parser.add_argument(
        "--scenario",
        choices=SCENARIOS,
        default="skid_pad",
        help="the drive (default: skid_pad, the paper's test)",
    )
    parser.add_argument("--wheels", default="FR", help="instrumented wheels (default: FR)")
    parser.add_argument("--preset", default="faithful", help="tire model preset (sim/presets)")
    parser.add_argument("--pressure", type=float, default=2.4, help="inflation pressure [bar]")
    parser.add_argument("--wear", default="new", help="new, worn or a tread depth in mm")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument(
        "--noise-scale", type=float, default=1.0, help="scale every sensor's noise (0: noise-free)"
    )
    parser.add_argument("--dropout", type=float, help="probability that a sample is lost")
    parser.add_argument(
        "--bias",
        action="append",
        default=[],
        metavar="CH=VALUE",
        help="transducer offset, e.g. fy=80 or mz=-2 (repeatable)",
    )
    parser.add_argument("--duration", type=float, help="cut the drive after this many seconds")
    out = parser.add_argument_group("where the frames go")
    out.add_argument("-o", "--output", type=Path, help=f"a log: {', '.join(LOG_FORMATS)}")
    out.add_argument("--interface", default="socketcan", help="python-can interface")
    out.add_argument("--channel", default="vcan0", help="python-can channel")
    out.add_argument("--speed", type=float, default=1.0, help="faster than real time by this")
    out.add_argument("--truth", type=Path, help="on a bus: write the truth CSV here")


def _options(args: argparse.Namespace) -> FeedOptions:
    bias = {}
    for item in args.bias:
        key, _, value = item.partition("=")
        if key not in BIAS_CHANNELS:
            raise UsageError(f"--bias {item}: channel must be one of {', '.join(BIAS_CHANNELS)}")
        try:
            bias[key] = float(value)
        except ValueError:
            raise UsageError(f"--bias {item}: not a number") from None
    try:
        wear: str | float = float(args.wear)
    except ValueError:
        wear = args.wear
    wheels = tuple(w.strip().upper() for w in args.wheels.split(",") if w.strip())
    if not wheels or any(w not in ("FL", "FR", "RL", "RR") for w in wheels):
        raise UsageError(f"--wheels {args.wheels}: expected FL, FR, RL, RR separated by commas")
    if args.noise_scale < 0:
        raise UsageError("--noise-scale must be >= 0")
    if args.dropout is not None and not 0 <= args.dropout < 1:
        raise UsageError("--dropout must be in [0, 1)")
    if args.speed <= 0:
        raise UsageError("--speed must be > 0")
    return FeedOptions(
        args.scenario,
        wheels,
        args.preset,
        args.pressure,
        wear,
        args.seed,
        args.noise_scale,
        args.dropout,
        bias,
        args.duration,
    )


def run(args: argparse.Namespace) -> int:
    options = _options(args)
    try:
        drive = simulate(options)
    except (ValueError, KeyError) as err:
        raise UsageError(f"scenario {options.scenario}: {err}") from None
    print(
        f"tiremu feed: {options.scenario}, {len(drive.payloads)} frames over "
        f"{drive.t[-1] if drive.t.size else 0:.1f} s for {','.join(options.wheels)}",
        file=sys.stderr,
    )
    if args.output is not None:
        return _to_log(args.output, drive)
    if args.truth is not None:
        truth_io.write_csv(args.truth, drive.truth)
    return _to_bus(args.interface, args.channel, args.speed, drive)


def _to_log(path: Path, drive: Drive) -> int:
    from replay.logs import write_log

    if path.suffix not in LOG_FORMATS:
        raise UsageError(f"{path}: unknown log format (use {', '.join(LOG_FORMATS)})")
    try:
        n = write_log(path, drive.messages("vcan0"), channel="vcan0")
        truth_io.write_csv(truth_io.sibling_csv(path), drive.truth)
    except OSError as err:
        raise UsageError(f"{path}: {err.strerror}") from None
    print(
        f"tiremu feed: wrote {n} frames to {path}, truth to {truth_io.sibling_csv(path)}",
        file=sys.stderr,
    )
    return 0


def _to_bus(interface: str, channel: str, speed: float, drive: Drive) -> int:
    import can

    from replay.schedule import DeadlineScheduler

    try:
        bus = can.Bus(interface=interface, channel=channel)
    except (can.CanError, OSError, ValueError) as err:
        raise UsageError(f"cannot open {interface} {channel}: {err}") from None
    stop = False

    def on_signal(*_: object) -> None:
        nonlocal stop
        stop = True

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, on_signal)
    sched = DeadlineScheduler(speed=speed, max_gap_s=None)
    retries = sent = 0
    try:
        for msg in drive.messages():
            if stop:
                break
            deadline = sched.wait(msg.timestamp)
            while True:
                try:
                    bus.send(msg, timeout=0.01)
                    break
                except can.CanError:  # a full transmit queue is back-pressure, not an abort
                    retries += 1
                    time.sleep(0.0005)
            sched.sent(deadline)
            sent += 1
    except KeyboardInterrupt:
        pass
    finally:
        bus.shutdown()
    print(
        f"tiremu feed: sent {sent} frames ({retries} retries); lateness "
        f"{sched.lateness.summary().line()}",
        file=sys.stderr,
    )
    return 0
