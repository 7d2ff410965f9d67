"""``tiremu demo``: the main job on an embedded default, with no CAN hardware.

A virtual vehicle (``tiremu feed``'s dry_wet_icy drive: steady cornering over dry, wet and
icy stretches, 24 simulated seconds) and the service (``tiremu run`` with the shipped
config: the front-right wheel, as in the paper) share python-can's virtual bus in one
process, in real time (``--speed`` for faster); a third participant reads the estimate
frames like any receiver would (E2E checked), prints one line per simulated second with
the surface and the true and estimated mu, then the error per surface, and leaves
``demo.mcap`` (the service's recording, for Foxglove) and ``demo.png``. With
``--interface socketcan --channel vcan0`` the feeder runs as its own process on a real
bus, in real time. The bus options (replay.bus_options) apply to the feeder and the
reader; the service takes the interface, channel, bit rate and FD setting from them.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tiremu.common.exit_codes import OK, UsageError
from tiremu.daemon.bus import open_bus
from tiremu.replay.bus_options import add_bus_arguments, bus_settings

if TYPE_CHECKING:
    import can

    from tiremu.daemon.config import ServiceConfig
    from tiremu.replay.feed import Drive
    from tiremu.sim.scenarios import Surface

Seen = dict[str, list[tuple[float, dict[str, Any]]]]  # wheel -> (drive time, decoded frame)

UPDATE_S = 1.0  # simulated seconds between two lines of the live view
SCENARIO = "dry_wet_icy"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "The main job on an embedded default, with no CAN hardware: a virtual vehicle "
        "cornering over dry, wet and icy stretches and the service on python-can's virtual "
        "bus, in real time; prints the true and estimated mu as they arrive, the error per "
        "surface, and writes demo.mcap (the service's recording) and demo.png."
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="simulated seconds per second on the virtual bus (default 1: real time)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"a parameter of the {SCENARIO} drive, e.g. mu_icy=0.2 (repeatable; "
        "tiremu feed --list-scenarios shows them)",
    )
    parser.add_argument("--config", type=Path, help="service config (default: the shipped one)")
    parser.add_argument("--seed", type=int, default=1, help="random seed of the drive")
    parser.add_argument(
        "-o",
        "--output-dir",
        type=Path,
        default=Path("."),
        help="where demo.mcap and demo.png go (default: here)",
    )
    add_bus_arguments(
        parser, interface="virtual", channel=None, channel_note="a private virtual channel"
    )
    table = parser.add_argument_group("the estimator alone on the brush model")
    table.add_argument(
        "--brush-table",
        action="store_true",
        help="print the brush-model table of the estimator's conditioning instead",
    )
    table.add_argument("--mu", type=float, default=1.0, help="true mu for the table")
    table.add_argument("--samples", type=int, default=2000, help="noisy samples per row")


def run(args: argparse.Namespace) -> int:
    if args.brush_table:
        from tiremu.brush_table import print_table

        return print_table(args)
    from tiremu.daemon.config import DEFAULT_CONFIG, load_config
    from tiremu.daemon.schema import ConfigError
    from tiremu.replay.feed import FeedOptions, simulate
    from tiremu.replay.feed_cli import check_scenario, limit_note, parse_settings
    from tiremu.sim.errors import ConvergenceError

    bus = bus_settings(args)
    args.interface, args.channel = bus["interface"], bus.get("channel")
    virtual = args.interface == "virtual"
    speed = args.speed if virtual else 1.0
    if not speed > 0:
        raise UsageError("--speed must be > 0")
    channel = args.channel or (f"tiremu-demo-{uuid.uuid4().hex[:8]}" if virtual else "vcan0")
    try:
        config = load_config(args.config or DEFAULT_CONFIG)
    except ConfigError as err:
        raise UsageError(str(err)) from None
    buses = {
        n: dataclasses.replace(
            b,
            interface=args.interface,
            channel=channel,
            bitrate=bus.get("bitrate") or b.bitrate,
            data_bitrate=bus.get("data_bitrate") or b.data_bitrate,
            fd=bool(bus.get("fd")) or b.fd,
        )
        for n, b in config.buses.items()
    }
    config = dataclasses.replace(config, buses=buses)
    wheels = tuple(w.position for w in config.wheels)
    settings = parse_settings(args.set)
    check_scenario(SCENARIO, settings, "faithful")
    options = FeedOptions(SCENARIO, settings, wheels=wheels, seed=args.seed)
    print(
        f"tiremu demo: simulating dry, wet and icy stretches (TreadSim, "
        f"{', '.join(wheels)} instrumented)...",
        file=sys.stderr,
    )
    try:
        drive = simulate(options)
    except (ValueError, ConvergenceError) as err:
        raise UsageError(f"the {SCENARIO} drive: {err}") from None
    if drive.at_limit_s > 0:
        print(f"tiremu demo: note: {limit_note(drive)}", file=sys.stderr)
    out_dir: Path = args.output_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
        seen, missed, ticks = _run(config, drive, channel, speed, virtual, Path(tmp), args)
        segments = sorted(Path(tmp).glob("*.mcap"))
        mcap_path = out_dir / "demo.mcap"
        if segments:
            segments[0].replace(mcap_path)
    note = timing_note(missed, ticks, _timeouts(seen, drive))
    _summary(seen, drive, out_dir / "demo.png", mcap_path, config.gates.alpha_min_deg, note)
    return OK


class ScaledClock:
    """Monotonic ns running ``speed`` times faster than real time, from now."""

    def __init__(self, speed: float) -> None:
        self.speed = speed
        self.t0 = time.monotonic_ns()

    def __call__(self) -> int:
        return self.t0 + int((time.monotonic_ns() - self.t0) * self.speed)


def _run(
    config: ServiceConfig,
    drive: Drive,
    channel: str,
    speed: float,
    virtual: bool,
    tmp: Path,
    args: argparse.Namespace,
) -> tuple[Seen, int, int]:
    from tiremu.daemon.notify import Notifier
    from tiremu.daemon.recording import Recorder
    from tiremu.daemon.service import Service
    from tiremu.dbc import load_reference
    from tiremu.dbc.e2e import E2EReceiver, E2EStatus
    from tiremu.replay.schedule import DeadlineScheduler

    # four threads share one interpreter: switch often so that no tick waits long for it
    sys.setswitchinterval(0.0002)
    # missed ticks are expected faster than real time in one process: counted in the summary
    logging.getLogger("tiremu.service").setLevel(logging.ERROR)
    db = load_reference()
    est_ids = {w.estimate_id: w for w in config.wheels}
    receivers = {fid: E2EReceiver(w.data_id) for fid, w in est_ids.items()}
    listen = {**bus_settings(args), "channel": channel}
    listener = open_bus(listen)  # BusOpenError: exit status BUS_UNAVAILABLE
    recorder = Recorder(
        tmp,
        prefix="demo",
        attachments=[config.source],
        tire_state={"pressure_bar": drive.setup.pressure, "wear": drive.setup.wear},
    )
    recorder.start()
    clock = ScaledClock(speed)
    service = Service(config, clock=clock, speed=speed, notifier=Notifier(None), recorder=recorder)
    run_s = float(drive.t[-1]) + 0.5
    service_thread = threading.Thread(
        target=service.run, kwargs={"duration_s": run_s + 1.0}, daemon=True
    )
    service_thread.start()
    time.sleep(0.3 / speed if virtual else 1.0)
    anchor: dict[str, int] = {}
    if virtual:
        feeder = threading.Thread(
            target=_feed,
            args=(open_bus(listen), drive, speed, anchor, DeadlineScheduler),
            daemon=True,
        )
        feeder.start()
    else:
        truth_csv = tmp / "truth.csv"
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tiremu",
                "feed",
                *_bus_argv(args, channel),
                "--seed",
                str(args.seed),
                "--wheels",
                ",".join(w.position for w in config.wheels),
                "--scenario",
                SCENARIO,
                *(f"--set={item}" for item in args.set),
                "--truth",
                str(truth_csv),
            ]
        )
        anchor["ns"] = time.monotonic_ns()
    seen: Seen = {w.position: [] for w in config.wheels}
    e2e_bad = 0
    next_line = 0.0
    end = time.monotonic() + run_s / speed + 2.0
    print(
        f"{'t [s]':>6}  surface  "
        + "  ".join(f"{w}: true mu  estimate  quality               slip" for w in seen)
    )
    while time.monotonic() < end:
        msg = listener.recv(timeout=0.05)
        if msg is None or msg.arbitration_id not in est_ids or "ns" not in anchor:
            continue
        wheel = est_ids[msg.arbitration_id]
        if receivers[msg.arbitration_id].receive(bytes(msg.data)) not in (
            E2EStatus.OK,
            E2EStatus.INITIAL,
        ):
            e2e_bad += 1
        t_drive = (time.monotonic_ns() - anchor["ns"]) * speed / 1e9
        decoded = db.get_message_by_frame_id(msg.arbitration_id).decode(bytes(msg.data))
        fields: dict[str, Any] = dict(decoded)  # type: ignore[arg-type]
        seen[wheel.position].append((t_drive, fields))
        if t_drive >= next_line:
            next_line += UPDATE_S
            print(_line(t_drive, seen, drive), flush=True)
    service.stop()
    service_thread.join(5)
    listener.shutdown()
    if not virtual:
        proc.wait(10)
    print(
        f"\nservice: {service.stats.ticks} ticks of {config.tick_s * 1e3:g} ms at {speed:g}x "
        f"real time, {service.stats.frames} frames in, {service.stats.sent} sent; "
        f"{e2e_bad} estimate frames failed the E2E check"
    )
    return seen, service.core.missed_ticks, service.stats.ticks


def timing_note(missed: int, ticks: int, timeouts: int) -> str:
    """Skipped ticks and input timeouts, said so that a busy laptop does not look like a
    broken service (empty when there were none)."""
    if not missed and not timeouts:
        return ""
    share = 100.0 * missed / (missed + ticks)
    return (
        f"A note on timing: {missed} of {missed + ticks} ticks ({share:.1f} %) were skipped "
        f"and {timeouts} estimate frames say HELD_INPUT_TIMEOUT. On a busy machine that is "
        "normal for the demo: the vehicle, the service and this view share one Python process, "
        "so at times a tick or a sensor frame comes late. The service then skips the tick "
        "instead of sending a burst, and holds the estimate while an input is late. That costs "
        "estimates, not accuracy: the errors above are those of the estimates that were sent. "
        "`tiremu run` in its own process on a real bus does not share the CPU like this."
    )


def _bus_argv(args: argparse.Namespace, channel: str) -> list[str]:
    """The bus options of ``args`` (but not its filters) for ``tiremu feed``."""
    s = bus_settings(args)
    argv = ["--interface", str(s["interface"]), "--channel", channel]
    if s.get("bitrate"):
        argv += ["--bitrate", str(s["bitrate"])]
    if s.get("fd"):
        argv.append("--fd")
    if s.get("data_bitrate"):
        argv += ["--data-bitrate", str(s["data_bitrate"])]
    extra = getattr(args, "bus_kwargs", None) or {}
    if extra:
        argv += ["--bus-kwargs", *(f"{k}={v}" for k, v in extra.items())]
    return argv


def _feed(
    bus: can.BusABC,
    drive: Drive,
    speed: float,
    anchor: dict[str, int],
    scheduler_cls: Any,
) -> None:
    sched = scheduler_cls(speed=speed, max_gap_s=None)
    for msg in drive.messages():
        deadline = sched.wait(msg.timestamp)
        anchor.setdefault("ns", deadline)
        bus.send(msg)
    bus.shutdown()


def _timeouts(seen: Seen, drive: Drive) -> int:
    """Estimate frames during the drive that say HELD_INPUT_TIMEOUT (after its end the
    inputs stop, as they should)."""
    end = float(drive.t[-1])
    return sum(
        1
        for frames in seen.values()
        for t, f in frames
        if t <= end and str(f["Quality"]) == "HELD_INPUT_TIMEOUT"
    )


def _surfaces(drive: Drive, wheel: str) -> tuple[Surface, ...]:
    from tiremu.sim.scenarios import DryWetIcy

    if not isinstance(drive.scenario, DryWetIcy):
        raise TypeError(f"the demo drives {SCENARIO}, not {drive.scenario.name}")
    return drive.scenario.surfaces(wheel)


def _surface_at(surfaces: tuple[Surface, ...], t: float) -> str:
    return next((s.name for s in surfaces if t < s.end), surfaces[-1].name)


def _truth_at(drive: Drive, wheel: str, t: float) -> tuple[float, float]:
    ch = drive.truth[wheel]
    return (
        float(np.interp(t, ch["t_s"], ch["mu"])),
        float(np.interp(t, ch["t_s"], ch["slip_angle_deg"])),
    )


def _line(t: float, seen: Seen, drive: Drive) -> str:
    parts = []
    for wheel, frames in seen.items():
        if not frames:
            continue
        fields = frames[-1][1]
        mu_true, slip = _truth_at(drive, wheel, t)
        mu = fields["Mu"]
        est = f"{mu:8.3f}" if isinstance(mu, float) else "       -"
        parts.append(f"{wheel}: {mu_true:7.3f}  {est}  {fields['Quality']!s:20s} {slip:5.2f}°")
    surface = _surface_at(_surfaces(drive, "FL"), t)
    return f"{t:6.1f}  {surface:7s}  " + "  ".join(parts)


def _summary(
    seen: Seen, drive: Drive, png: Path, mcap_path: Path, alpha_min_deg: float, note: str
) -> None:
    from tiremu.demo_plot import plot_demo
    from tiremu.demo_summary import HEADER, surface_stats

    columns = {}
    end = float(drive.t[-1])
    for wheel, all_frames in seen.items():
        frames = [f for f in all_frames if f[0] <= end]  # after the drive the inputs stop
        if not frames:
            continue
        t = np.array([f[0] for f in frames])
        mu = np.array([f[1]["Mu"] if isinstance(f[1]["Mu"], float) else np.nan for f in frames])
        q = np.array([str(f[1]["Quality"]) for f in frames])
        ch = drive.truth[wheel]
        mu_true = np.interp(t, ch["t_s"], ch["mu"])
        columns[wheel] = {
            "t_s": t,
            "mu": mu,
            "quality": q,
            "mu_true": mu_true,
            "slip_true_deg": np.interp(t, ch["t_s"], ch["slip_angle_deg"]),
        }
        rows, changes = surface_stats(t, mu, q == "VALID", mu_true, _surfaces(drive, wheel))
        names, counts = np.unique(q, return_counts=True)
        print(
            f"\nsummary {wheel}: "
            + ", ".join(f"{c} {n}" for n, c in zip(names, counts, strict=True))
        )
        print("  error = true mu - estimate over the VALID ticks of each surface")
        print(HEADER)
        for row in rows:
            print(row.line())
        for change in changes:
            print(change.line())
    if note:
        print(f"\n{note}")
    try:
        surfaces = {w: _surfaces(drive, w) for w in columns}
        plot_demo(
            png, columns, surfaces, alpha_min_deg, "tiremu demo: dry, wet and icy on a virtual bus"
        )
    except ImportError:
        print(
            f"\nwrote {mcap_path} (open it in Foxglove); demo.png needs matplotlib: "
            "pip install 'tiremu[plot]'"
        )
        return
    print(f"\nwrote {mcap_path} (open it in Foxglove) and {png}")
