"""``tiremu demo``: the main job on an embedded default, with no CAN hardware.

A virtual vehicle (``tiremu feed``'s skid pad, about 20 simulated seconds) and the service
(``tiremu run`` with the shipped config: the front-right wheel, as in the paper) share
python-can's virtual bus in one process, faster than real time; a third participant reads
the estimate frames like any receiver would (E2E checked), prints one line per update
with the true and estimated mu, then a summary of the error per slip-angle band, and
leaves ``demo.mcap`` (the service's recording, for Foxglove) and ``demo.png``.
With ``--interface socketcan --channel vcan0`` the feeder runs as its own process on a real
bus, in real time.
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

from tiremu.cli import UsageError

if TYPE_CHECKING:
    from daemon.config import ServiceConfig
    from replay.feed import Drive

Seen = dict[str, list[tuple[float, dict[str, Any]]]]  # wheel -> (drive time, decoded frame)

UPDATE_S = 1.0  # simulated seconds between two lines of the live view


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "The main job on an embedded default, with no CAN hardware: a virtual skid pad and "
        "the service on python-can's virtual bus, faster than real time; prints true and "
        "estimated mu as they arrive, a summary of the error per slip-angle band, and writes "
        "demo.mcap (the service's recording) and demo.png."
    )
    parser.add_argument("--interface", default="virtual", help="python-can interface")
    parser.add_argument("--channel", help="channel (default: a private virtual channel)")
    parser.add_argument(
        "--speed",
        type=float,
        default=2.0,
        help="simulated seconds per second on the virtual bus (default 2)",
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
    from daemon.config import DEFAULT_CONFIG, load_config
    from daemon.schema import ConfigError
    from replay.feed import FeedOptions, simulate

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
        n: dataclasses.replace(b, interface=args.interface, channel=channel)
        for n, b in config.buses.items()
    }
    config = dataclasses.replace(config, buses=buses)
    wheels = tuple(w.position for w in config.wheels)
    options = FeedOptions(wheels=wheels, seed=args.seed, scenario_args={"accel": 0.7})
    print(
        f"tiremu demo: simulating a skid pad (TreadSim, {', '.join(wheels)} instrumented)...",
        file=sys.stderr,
    )
    drive = simulate(options)
    out_dir: Path = args.output_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
        seen = _run(config, drive, channel, speed, virtual, Path(tmp), args)
        segments = sorted(Path(tmp).glob("*.mcap"))
        mcap_path = out_dir / "demo.mcap"
        if segments:
            segments[0].replace(mcap_path)
    _summary(seen, drive, out_dir / "demo.png", mcap_path)
    return 0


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
) -> Seen:
    import can

    from daemon.notify import Notifier
    from daemon.recording import Recorder
    from daemon.service import Service
    from dbc import load_reference
    from dbc.e2e import E2EReceiver, E2EStatus
    from replay.schedule import DeadlineScheduler

    # four threads share one interpreter: switch often so that no tick waits long for it
    sys.setswitchinterval(0.0002)
    # missed ticks are expected faster than real time in one process: counted in the summary
    logging.getLogger("tiremu.service").setLevel(logging.ERROR)
    db = load_reference()
    est_ids = {w.estimate_id: w for w in config.wheels}
    receivers = {fid: E2EReceiver(w.data_id) for fid, w in est_ids.items()}
    recorder = Recorder(
        tmp,
        prefix="demo",
        attachments=[config.source],
        tire_state={"pressure_bar": 2.4, "wear": "new"},
    )
    recorder.start()
    clock = ScaledClock(speed)
    service = Service(config, clock=clock, speed=speed, notifier=Notifier(None), recorder=recorder)
    listener = can.Bus(interface=args.interface, channel=channel)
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
            args=(args.interface, channel, drive, speed, anchor, DeadlineScheduler),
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
                "--interface",
                args.interface,
                "--channel",
                channel,
                "--seed",
                str(args.seed),
                "--truth",
                str(truth_csv),
            ]
        )
        anchor["ns"] = time.monotonic_ns()
    seen: Seen = {w.position: [] for w in config.wheels}
    e2e_bad = 0
    next_line = 0.0
    end = time.monotonic() + run_s / speed + 2.0
    print(f"{'t [s]':>6}  " + "  ".join(f"{w}: true  est   quality       slip" for w in seen))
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
        f"\nservice: {service.stats.ticks} ticks, {service.core.missed_ticks} missed "
        f"(one process, {speed:g}x real time), {service.stats.frames} frames in, "
        f"{service.stats.sent} sent; {e2e_bad} estimate frames failed the E2E check"
    )
    return seen


def _feed(
    interface: str,
    channel: str,
    drive: Drive,
    speed: float,
    anchor: dict[str, int],
    scheduler_cls: Any,
) -> None:
    import can

    bus = can.Bus(interface=interface, channel=channel)
    sched = scheduler_cls(speed=speed, max_gap_s=None)
    for msg in drive.messages():
        deadline = sched.wait(msg.timestamp)
        anchor.setdefault("ns", deadline)
        bus.send(msg)
    bus.shutdown()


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
        est = f"{mu:5.3f}" if isinstance(mu, float) else "  -  "
        parts.append(f"{wheel}: {mu_true:5.3f} {est} {fields['Quality']!s:13s} {slip:5.2f}°")
    return f"{t:6.1f}  " + "  ".join(parts)


def _summary(seen: Seen, drive: Drive, png: Path, mcap_path: Path) -> None:
    from replay.accuracy import band_errors
    from replay.estimate_plot import plot_estimates

    columns = {}
    for wheel, frames in seen.items():
        if not frames:
            continue
        t = np.array([f[0] for f in frames])
        mu = np.array([f[1]["Mu"] if isinstance(f[1]["Mu"], float) else np.nan for f in frames])
        q = np.array([str(f[1]["Quality"]) for f in frames])
        slip = np.array(
            [f[1]["SlipAngle"] if isinstance(f[1]["SlipAngle"], float) else np.nan for f in frames]
        )
        ch = drive.truth[wheel]
        mu_true = np.interp(t, ch["t_s"], ch["mu"])
        slip_true = np.interp(t, ch["t_s"], ch["slip_angle_deg"])
        columns[wheel] = {
            "t_s": t,
            "mu": mu,
            "quality": q,
            "slip_deg": slip,
            "mu_true": mu_true,
            "slip_true_deg": slip_true,
        }
        print(f"\nsummary {wheel}: error mu_true - mu_est of the fresh estimates by |slip angle|")
        fresh = np.isin(q, ("VALID", "FULL_SLIDING"))
        for band in band_errors(slip_true, mu, mu_true, fresh):
            print(f"  {band.line()}")
        valid = np.isin(q, ("VALID",))
        print(
            f"  {int(valid.sum())} VALID of {len(frames)} frames; below 2 deg the estimator is "
            "held back (ill-conditioned, spec 1.5)"
        )
    try:
        plot_estimates(png, columns, "tiremu demo: skid pad on a virtual bus")
    except ImportError:
        print(
            f"\nwrote {mcap_path} (open it in Foxglove); demo.png needs matplotlib: "
            "pip install 'tiremu[plot]'"
        )
        return
    print(f"\nwrote {mcap_path} (open it in Foxglove) and {png}")
