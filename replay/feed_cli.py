"""``tiremu feed``: a virtual vehicle on a bus (real time, or faster) or into a log."""

from __future__ import annotations

import argparse
import datetime as dt
import inspect
import os
import signal
import sys
import threading
import time
from pathlib import Path

from tiremu.common.exit_codes import OK, CommandError, UsageError
from tiremu.common.outputs import add_force_argument, check_output
from tiremu.common.progress import Progress, add_quiet_argument
from tiremu.daemon.bus import open_bus
from tiremu.replay import truth as truth_io
from tiremu.replay.bus_options import add_bus_arguments, bus_settings
from tiremu.replay.feed import Drive, FeedOptions, simulate
from tiremu.sim.errors import ConvergenceError
from tiremu.sim.presets import load_preset
from tiremu.sim.scenarios import SCENARIOS, Setup, params, scenario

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
        default="skid_pad",
        help=f"the drive: {', '.join(SCENARIOS)} (default: skid_pad, the paper's test)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a scenario parameter, e.g. mu_icy=0.2 or pressure=2.0 (repeatable; "
        "--list-scenarios shows them)",
    )
    parser.add_argument(
        "--list-scenarios",
        action="store_true",
        help="describe every scenario and its parameters with their defaults, and exit",
    )
    parser.add_argument("--wheels", default="FR", help="instrumented wheels (default: FR)")
    parser.add_argument("--preset", default="faithful", help="tire model preset (sim/presets)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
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
    out.add_argument(
        "--start",
        type=_start_time,
        metavar="TIME",
        help="-o: wall-clock time of the drive's start, ISO 8601 (2026-05-04T10:00:00Z; "
        "UTC if no zone) or seconds since the epoch; 0 gives relative times (default: now)",
    )
    out.add_argument("--speed", type=float, default=1.0, help="faster than real time by this")
    out.add_argument("--truth", type=Path, help="on a bus: write the truth CSV here")
    add_force_argument(out)
    add_quiet_argument(out)
    add_bus_arguments(parser, interface="socketcan", channel="vcan0")


def _start_time(text: str) -> float:
    """``--start``: seconds since the epoch, from a number or an ISO 8601 time."""
    try:
        return float(text)
    except ValueError:
        pass
    try:
        when = dt.datetime.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected an ISO 8601 time (2026-05-04T10:00:00Z) or seconds"
        ) from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=dt.UTC)
    return when.timestamp()


def parse_settings(items: list[str]) -> dict[str, str]:
    """``--set KEY=VALUE`` items as KEY -> VALUE text (the last one wins)."""
    out = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise UsageError(f"--set {item}: expected KEY=VALUE (--list-scenarios shows the keys)")
        out[key.strip()] = value
    return out


def check_scenario(name: str, settings: dict[str, str], preset: str) -> None:
    """UsageError naming the bad --scenario, --set or --preset, with the valid choices."""
    try:
        _, setup = scenario(name, settings)
    except ValueError as err:
        raise UsageError(f"{'--scenario' if name not in SCENARIOS else '--set'} {err}") from None
    try:
        tyre = load_preset(preset)
    except ValueError as err:
        raise UsageError(f"--preset {err}") from None
    try:
        setup.check(tyre)
    except ValueError as err:
        raise UsageError(f"--set {err}") from None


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
    wheels = tuple(w.strip().upper() for w in args.wheels.split(",") if w.strip())
    if not wheels or any(w not in ("FL", "FR", "RL", "RR") for w in wheels):
        raise UsageError(f"--wheels {args.wheels}: expected FL, FR, RL, RR separated by commas")
    if args.dropout is not None and not 0 <= args.dropout < 1:
        raise UsageError("--dropout must be in [0, 1)")
    if args.speed <= 0:
        raise UsageError("--speed must be > 0")
    settings = parse_settings(args.set)
    check_scenario(args.scenario, settings, args.preset)
    return FeedOptions(
        scenario=args.scenario,
        settings=settings,
        wheels=wheels,
        preset=args.preset,
        seed=args.seed,
        dropout=args.dropout,
        bias=bias,
        duration=args.duration,
    )


def limit_note(drive: Drive) -> str:
    """What a drive at the front axle's limit means (its a_y is more than mu carries)."""
    return (
        f"the front axle is at its lateral limit for {drive.at_limit_s:.1f} s of the drive: "
        "a lateral acceleration above what the road's mu carries (lower the a_y setting to "
        "keep the tyre short of full sliding)"
    )


def listing() -> str:
    """Every scenario with its description and parameters (defaults), then :class:`Setup`'s."""
    lines = ["tiremu feed --scenario NAME [--set KEY=VALUE ...]", ""]
    for name, cls in SCENARIOS.items():
        lines.append(f"{name}:")
        lines += [
            f"    {line}".rstrip() for line in inspect.cleandoc(cls.__doc__ or "").splitlines()
        ]
        lines += [f"  {p.line()}" for p in params(cls)]
        lines.append("")
    lines.append("every scenario also takes:")
    lines += [f"  {p.line()}" for p in params(Setup)]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.list_scenarios:
        print(listing())
        return OK
    outputs = (
        [args.truth] if args.output is None else [args.output, truth_io.sibling_csv(args.output)]
    )
    for output in outputs:
        if output is not None:
            check_output(output, [], force=args.force)
    options = _options(args)
    if args.output is not None:
        if args.output.suffix not in LOG_FORMATS:
            raise UsageError(f"{args.output}: unknown log format (use {', '.join(LOG_FORMATS)})")
        start = round(time.time(), 3) if args.start is None else args.start
        with Progress(enabled=not args.quiet) as progress:
            progress.phase("simulating", unit="")
            drive = _simulate(options)
            return _to_log(args.output, drive, start, progress)
    drive = _simulate(options)
    if args.truth is not None:
        truth_io.write_csv(args.truth, drive.truth)
    return _to_bus(args, args.speed, drive)


def _simulate(options: FeedOptions) -> Drive:
    """The drive, and its summary line on stderr."""
    try:
        drive = simulate(options)
    except (ValueError, KeyError, ConvergenceError) as err:
        raise UsageError(f"scenario {options.scenario}: {err}") from None
    print(
        f"tiremu feed: {options.scenario}, {len(drive.payloads)} frames over "
        f"{drive.t[-1] if drive.t.size else 0:.1f} s for {','.join(options.wheels)}",
        file=sys.stderr,
    )
    if drive.at_limit_s > 0:
        print(f"tiremu feed: note: {limit_note(drive)}", file=sys.stderr)
    return drive


def _to_log(path: Path, drive: Drive, start_s: float, progress: Progress) -> int:
    """The drive into a log and its truth beside it, its times from ``start_s`` (wall
    clock). Each file is written under a temporary name and renamed when complete, so a
    full disk leaves no truncated log: one error line, exit status FAILED."""
    from tiremu.replay.io import write_log

    truth = truth_io.sibling_csv(path)
    shifted = {w: {**ch, "t_s": ch["t_s"] + start_s} for w, ch in drive.truth.items()}
    messages = drive.messages("vcan0")
    for m in messages:
        m.timestamp += start_s
    parts = [_partial(path), _partial(truth)]
    try:
        progress.phase("writing", total=len(messages), unit="frames")
        n = write_log(parts[0], progress.count(messages, len(messages)), channel="vcan0")
        truth_io.write_csv(parts[1], shifted)
        os.replace(parts[0], path)
        os.replace(parts[1], truth)
    except OSError as err:
        for part in parts:
            part.unlink(missing_ok=True)
        raise CommandError(f"{path}: cannot write: {err.strerror or err}") from None
    print(f"tiremu feed: wrote {n} frames to {path}, truth to {truth}", file=sys.stderr)
    return OK


def _partial(path: Path) -> Path:
    """The temporary name of ``path`` while it is written (same directory and suffix)."""
    return path.with_name(f".{path.stem}.partial{path.suffix}")


def _to_bus(args: argparse.Namespace, speed: float, drive: Drive) -> int:
    import can

    from tiremu.replay.schedule import DeadlineScheduler

    bus = open_bus(bus_settings(args))  # BusOpenError: exit status BUS_UNAVAILABLE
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
    return OK
