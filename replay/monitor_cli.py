"""``tiremu monitor``: a live view of tiremu on any python-can bus, or of a log at its speed.

Reads only (it never sends): the estimate frames per wheel (E2E checked), the status frame
and the config's inputs against their rates (:mod:`replay.monitor`). On a terminal it is a
``rich`` live view; with ``--plain`` or when stdout is not a terminal it prints one line per
interval (ssh, tmux, logs). ``--foxglove [HOST:]PORT`` also serves it to Foxglove
(:mod:`replay.foxglove_live`).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tiremu.common.exit_codes import FAILED, OK, UsageError
from tiremu.daemon.bus import open_bus
from tiremu.replay.bus_options import add_bus_arguments, bus_settings

if TYPE_CHECKING:
    import can

    from tiremu.daemon.config import ServiceConfig
    from tiremu.replay.monitor import Monitor, Snapshot

Source = Iterator[tuple[float, "can.Message | None"]]  # (monitor time [s], frame or a pause)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Live view of tiremu on a bus: per wheel mu, quality, mu_std, age, slip angle, "
        "lower bound and E2E counts; the status frame; each input's rate and age against "
        "the config. Reads only, never sends."
    )
    parser.add_argument("--config", type=Path, help="service config (default: the shipped one)")
    parser.add_argument("--log", type=Path, help="replay this log at its own speed instead")
    parser.add_argument(
        "--speed", type=float, default=1.0, help="with --log: log seconds per second (default 1)"
    )
    parser.add_argument(
        "--plain",
        action="store_true",
        help="one line per interval (the default when stdout is not a terminal)",
    )
    parser.add_argument(
        "--interval", type=float, default=1.0, help="seconds between updates (default 1)"
    )
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument(
        "--foxglove",
        metavar="[HOST:]PORT",
        help="also serve the live data to Foxglove over WebSocket (host default 127.0.0.1)",
    )
    parser.add_argument(
        "--bus-name",
        help="bus name of the raw frames on Foxglove (default: the config's output bus)",
    )
    add_bus_arguments(parser, interface=None, channel=None, channel_note="the config's")


def run(args: argparse.Namespace) -> int:
    from tiremu.daemon.config import DEFAULT_CONFIG, load_config
    from tiremu.daemon.schema import ConfigError
    from tiremu.replay.monitor import reference_monitor

    if not args.interval > 0 or not args.speed > 0:
        raise UsageError("--interval and --speed must be > 0")
    try:
        config = load_config(args.config or DEFAULT_CONFIG)
    except ConfigError as err:
        raise UsageError(str(err)) from None
    monitor = reference_monitor(config)
    plain = args.plain or not sys.stdout.isatty()
    _need("rich", "the terminal view (or use --plain)", not plain)
    _need("foxglove", "--foxglove", bool(args.foxglove))
    publish = _foxglove(args, config, monitor) if args.foxglove else None
    bus = None
    try:
        if args.log is not None:
            source = _log_source(args.log, args.speed)
        else:
            bus = _open(args, config)
            source = _bus_source(bus, args.interval / 4)
        return _loop(monitor, source, args, plain, publish)
    finally:
        if bus is not None:
            bus.shutdown()
        if publish is not None:
            publish.close()


def _need(module: str, what: str, needed: bool) -> None:
    """UsageError naming the extra to install when ``module`` is needed and missing."""
    import importlib.util

    if needed and importlib.util.find_spec(module) is None:
        raise UsageError(f"{what} needs {module}: pip install 'tiremu[monitor]'")


def _open(args: argparse.Namespace, config: ServiceConfig) -> can.BusABC:
    out = config.buses[config.output_bus]
    defaults = {"interface": out.interface, "channel": out.channel}
    settings = {**bus_settings(args, defaults), "receive_own_messages": False}
    return open_bus(settings)  # BusOpenError: exit status BUS_UNAVAILABLE


def _bus_source(bus: can.BusABC, poll_s: float) -> Source:
    while True:
        msg = bus.recv(timeout=poll_s)
        yield time.monotonic(), msg


def _log_source(path: Path, speed: float) -> Source:
    from tiremu.replay.io import read_log
    from tiremu.replay.schedule import DeadlineScheduler

    sched = DeadlineScheduler(speed=speed, max_gap_s=None)
    t0: float | None = None
    for frame in read_log(path, include_tx=True):
        if t0 is None:
            t0 = frame.t_s
        sched.wait(frame.t_s - t0)
        yield frame.t_s - t0, frame.msg


def _loop(
    monitor: Monitor,
    source: Source,
    args: argparse.Namespace,
    plain: bool,
    publish: Any,
) -> int:
    from tiremu.replay.io import LogError

    show, close = (_print_plain, None) if plain else _rich_view(monitor)
    start: float | None = None
    next_show = 0.0
    t = 0.0
    try:
        for t, msg in source:
            if start is None:
                start = t
                next_show = t + args.interval
            if msg is not None:
                kind = monitor.feed(t, msg)
                if publish is not None:
                    publish.frame(t, msg, kind)
            while t >= next_show:
                snap = monitor.snapshot(next_show)
                show(snap, next_show - start)
                if publish is not None:
                    publish.snapshot(snap)
                next_show += args.interval
            if args.duration is not None and t - start >= args.duration:
                break
        else:
            if start is not None:
                show(monitor.snapshot(t), t - start)
            warning = monitor.never_seen()
            if warning is not None:
                print(f"tiremu monitor: warning: {warning}", file=sys.stderr)
    except LogError as err:
        print(f"tiremu monitor: error: {err}", file=sys.stderr)
        return FAILED
    finally:
        if close is not None:
            close()
    return OK


def _num(v: Any, spec: str) -> str:
    return format(v, spec) if isinstance(v, float) else str(v)


def wheel_text(w: Any) -> str:
    """One wheel in a line: ``FR mu 0.853 VALID std 0.012 age 0.01 s slip 3.20 lb 0 e2e ...``."""
    if w.fields is None:
        return f"{w.position} -"
    f = w.fields
    e = w.e2e
    return (
        f"{w.position} mu {_num(f['mu'], '.3f')} {f['quality']} std {_num(f['mu_std'], '.3f')} "
        f"age {_num(f['age'], '.2f')} slip {_num(f['slip_angle'], '.2f')} "
        f"lb {int(f['lower_bound'])} e2e ok {e['ok']} lost {e['lost']} seq {e['sequence']} "
        f"crc {e['crc']}"
    )


def status_text(snap: Snapshot) -> str:
    """The status frame in a line."""
    s = snap.status
    if s.service is None and s.rejected is None:
        return "status -"
    buses = " ".join(f"{b} {state}" for b, state in s.buses.items())
    gates = " ".join(f"{w} {g}" for w, g in s.gates.items())
    return (
        f"status {s.service} rec {s.recording} {buses} gate {gates} rejected {s.rejected} "
        f"missed {s.missed} e2e crc {s.e2e['crc']}"
    )


def input_text(snap: Snapshot) -> str:
    """The inputs in a line: ``name 0xID rate/expected Hz STATE`` (age when not OK)."""
    parts = []
    for i in snap.inputs:
        age = "" if i.state == "OK" or i.age_s is None else f" {i.age_s:.2f} s"
        parts.append(
            f"{i.name} {i.frame_id:#x} {i.rate_hz:.0f}/{i.expected_hz:g} Hz{age} {i.state}"
        )
    return "inputs " + ", ".join(parts)


def plain_line(snap: Snapshot, elapsed: float) -> str:
    """One line of ``--plain``: time, each wheel, the status, the inputs."""
    wheels = " | ".join(wheel_text(w) for w in snap.wheels)
    return f"{elapsed:7.1f} s | {wheels} | {status_text(snap)} | {input_text(snap)}"


def _print_plain(snap: Snapshot, elapsed: float) -> None:
    print(plain_line(snap, elapsed), flush=True)


def _rich_view(monitor: Monitor) -> tuple[Callable[[Snapshot, float], None], Callable[[], None]]:
    from rich.console import Group
    from rich.live import Live
    from rich.table import Table

    from tiremu.replay.monitor import sparkline

    live = Live(auto_refresh=False, screen=False)
    live.start()

    def show(snap: Snapshot, elapsed: float) -> None:
        wheels = Table(title=f"tiremu monitor  {elapsed:.0f} s", expand=True)
        cols = (
            "wheel",
            "mu",
            "quality",
            "mu_std",
            "age s",
            "slip °",
            "lower",
            "E2E ok/lost/seq/crc",
        )
        for col in (*cols, "mu, last 10 s"):
            wheels.add_column(col)
        for w in snap.wheels:
            f = w.fields or {}
            q = str(f.get("quality", "-"))
            style = "green" if q == "VALID" else "yellow" if q.startswith("HELD") else "red"
            e = w.e2e
            wheels.add_row(
                w.position,
                _num(f.get("mu", "-"), ".3f"),
                f"[{style}]{q}[/]",
                _num(f.get("mu_std", "-"), ".3f"),
                _num(f.get("age", "-"), ".2f"),
                _num(f.get("slip_angle", "-"), ".2f"),
                "yes" if f.get("lower_bound") else "no",
                f"{e['ok']}/{e['lost']}/{e['sequence']}/{e['crc']}",
                sparkline(w.mu_history),
            )
        inputs = Table(title="inputs", expand=True)
        for col in ("input", "ID", "rate Hz", "configured Hz", "age s", "state"):
            inputs.add_column(col)
        for i in snap.inputs:
            style = "green" if i.state == "OK" else "red"
            inputs.add_row(
                i.name,
                f"{i.frame_id:#x}",
                f"{i.rate_hz:.0f}",
                f"{i.expected_hz:g}",
                "-" if i.age_s is None else f"{i.age_s:.2f}",
                f"[{style}]{i.state}[/]",
            )
        live.update(Group(wheels, status_text(snap), inputs), refresh=True)

    return show, live.stop


def _foxglove(args: argparse.Namespace, config: ServiceConfig, monitor: Monitor) -> Any:
    from tiremu.replay.foxglove_live import FoxgloveLive, parse_address

    try:
        host, port = parse_address(args.foxglove)
    except ValueError as err:
        raise UsageError(f"--foxglove: {err}") from None
    bus_name = args.bus_name or config.output_bus
    try:
        server = FoxgloveLive(config, monitor, bus_name, host, port)
    except (RuntimeError, OSError, ValueError) as err:
        raise UsageError(f"--foxglove {args.foxglove}: {err}") from None
    print(f"tiremu monitor: Foxglove live view on ws://{host}:{server.port}", file=sys.stderr)
    return server
