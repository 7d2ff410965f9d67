"""``tiremu run`` (the service) and ``tiremu check-config``."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from tiremu.common.exit_codes import OK, UsageError
from tiremu.daemon.config import DEFAULT_CONFIG, ServiceConfig, describe, load_config
from tiremu.daemon.journal import configure_logging
from tiremu.daemon.schema import ConfigError


def add_check_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = "Validate a service config and its DBC files; print the resolved mapping."
    parser.add_argument(
        "config",
        type=Path,
        nargs="?",
        default=DEFAULT_CONFIG,
        help=f"the config file (default: the shipped example {DEFAULT_CONFIG.name})",
    )


def run_check(args: argparse.Namespace) -> int:
    """The validation ``run`` does (load_config resolves and checks everything it derives),
    and each SocketCAN bus's configured bit rate against its interface here, if it exists
    (daemon.linkinfo): a mismatch is a usage error naming the key."""
    from tiremu.daemon.linkinfo import bitrate_check

    try:
        config = load_config(args.config)
    except ConfigError as err:
        raise UsageError(str(err)) from None
    print(describe(config))
    for bus in config.buses.values():
        matches, said = bitrate_check(bus)
        if not matches:
            raise UsageError(f"{config.source}: {said}")
        print(said)
    return OK


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Run the friction estimation service: read the configured buses, publish mu per wheel "
        "every tick, notify systemd (Type=notify, watchdog). Stops cleanly on SIGTERM/SIGINT."
    )
    parser.add_argument(
        "--config",
        type=Path,
        default=Path("/etc/tiremu/tiremu.toml"),
        help="the config file (default: /etc/tiremu/tiremu.toml)",
    )
    parser.add_argument("--interface", help="override the interface of every bus (e.g. virtual)")
    parser.add_argument("--channel", help="override the channel of every bus (e.g. vcan0)")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument(
        "--record",
        type=Path,
        metavar="DIR",
        help="record to MCAP in DIR (overrides the config's recording)",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def run_service(args: argparse.Namespace) -> int:
    configure_logging(logging.DEBUG if args.verbose else logging.INFO)
    try:
        config = load_config(args.config)
    except ConfigError as err:
        raise UsageError(str(err)) from None
    config = _override(config, args)
    from tiremu.daemon.runner import build_service

    try:
        service = build_service(config, record_dir=args.record)
    except ConfigError as err:
        raise UsageError(str(err)) from None
    except OSError as err:  # the recording directory cannot be created or written
        raise UsageError(f"{err.filename or args.config}: {err.strerror or err}") from None
    service.install_signal_handlers()
    stats = service.run(duration_s=args.duration)
    logging.getLogger("tiremu.service").info(
        "stopped: %d ticks, %d frames in, %d sent, %d send failures",
        stats.ticks,
        stats.frames,
        stats.sent,
        stats.send_failures,
    )
    return OK


def _override(config: ServiceConfig, args: argparse.Namespace) -> ServiceConfig:
    """--interface/--channel replace those of every bus (e.g. virtual, vcan0)."""
    import dataclasses

    if not (args.interface or args.channel):
        return config
    buses = {
        name: dataclasses.replace(
            bus,
            interface=args.interface or bus.interface,
            channel=args.channel or bus.channel,
        )
        for name, bus in config.buses.items()
    }
    return dataclasses.replace(config, buses=buses)
