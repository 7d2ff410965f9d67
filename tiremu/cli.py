"""The ``tiremu`` command: a thin dispatcher that imports a subcommand only when it runs.

Each subcommand lives in its own module with two functions:
``add_arguments(parser)`` and ``run(args) -> int``. Startup stays fast because
``tiremu run`` never imports what ``tiremu sim`` needs, and vice versa.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import NamedTuple

from tiremu.common.blas import one_blas_thread
from tiremu.common.exit_codes import INTERRUPTED, OK, USAGE, CommandError
from tiremu.common.python_can import import_can_without_asammdf
from tiremu.common.version import __version__


class Subcommand(NamedTuple):
    """A subcommand: its module and the names of its two functions there."""

    name: str
    module: str
    help: str
    add_arguments: str = "add_arguments"
    run: str = "run"
    python_can: bool = True
    """Whether it may import python-can (then imported first, with asammdf hidden)."""


SUBCOMMANDS: tuple[Subcommand, ...] = (
    Subcommand(
        "run",
        "tiremu.daemon.cli",
        "run the estimation service on the configured buses",
        "add_run_arguments",
        "run_service",
    ),
    Subcommand(
        "check-config",
        "tiremu.daemon.cli",
        "validate a service config and print the mapping",
        "add_check_arguments",
        "run_check",
    ),
    Subcommand("demo", "tiremu.demo_command", "virtual vehicle and service on a virtual bus"),
    Subcommand(
        "feed", "tiremu.replay.feed_cli", "drive a bus (or a log) from a simulated scenario"
    ),
    Subcommand(
        "estimate", "tiremu.replay.estimate_cli", "offline estimation over a log, as the service"
    ),
    Subcommand(
        "batch", "tiremu.replay.batch_cli", "a campaign of logs on Dask into a Parquet dataset"
    ),
    Subcommand(
        "replay", "tiremu.replay.replay_cli", "replay a log onto a bus with its original timing"
    ),
    Subcommand(
        "monitor", "tiremu.replay.monitor_cli", "live view of mu, the status and the inputs"
    ),
    Subcommand("record", "tiremu.replay.record_cli", "record a bus into MCAP or a candump log"),
    Subcommand(
        "recover",
        "tiremu.replay.record_cli",
        "rebuild a valid MCAP file from a damaged one",
        "add_recover_arguments",
        "run_recover",
    ),
    Subcommand(
        "tare", "tiremu.replay.tare_cli", "transducer offsets from a lifted-wheel stretch of a log"
    ),
    Subcommand(
        "decode",
        "tiremu.replay.decode_cli",
        "decode a log to physical signals (CSV, Parquet, MCAP)",
    ),
    Subcommand(
        "check-axes",
        "tiremu.replay.check_axes_cli",
        "check the signs of a log's inputs (gate 9) and suggest axis overrides",
    ),
    Subcommand(
        "mu",
        "tiremu.mu_command",
        "estimate mu from Fy, Fz, Mz and a (values or a CSV)",
        python_can=False,
    ),
    Subcommand(
        "sim", "tiremu.sim.cli", "TreadSim tire model: sweeps, the paper's assessment, sensitivity"
    ),
)


def _build_parser(argv: Sequence[str]) -> tuple[argparse.ArgumentParser, Subcommand | None]:
    """The top-level parser with the arguments of the subcommand ``argv`` names."""
    parser, chosen, _ = _parsers(argv)
    return parser, chosen


def _parsers(
    argv: Sequence[str],
) -> tuple[argparse.ArgumentParser, Subcommand | None, argparse.ArgumentParser | None]:
    """The top-level parser, the subcommand ``argv`` names and that subcommand's parser."""
    parser = argparse.ArgumentParser(
        prog="tiremu",
        description="Tire-road friction potential (mu) from wheel forces, moments and slip.",
    )
    parser.add_argument("--version", action="version", version=f"tiremu {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    chosen = _named(argv)
    chosen_parser = None
    for command in SUBCOMMANDS:
        p = sub.add_parser(command.name, help=command.help, description=command.help)
        if command is chosen:
            getattr(importlib.import_module(command.module), command.add_arguments)(p)
            chosen_parser = p
    return parser, chosen, chosen_parser


def _named(argv: Sequence[str]) -> Subcommand | None:
    """The subcommand ``argv`` starts with, if any."""
    return next((c for c in SUBCOMMANDS if c.name in argv[:1]), None)


def parse(argv: Sequence[str]) -> tuple[argparse.Namespace, Subcommand | None]:
    """Parse ``argv`` (``None``: no subcommand given). A subcommand's positionals (a log,
    ``LOGCH=BUS`` mappings) and its options may come in any order, unless it has
    subcommands of its own (``sim``)."""
    parser, chosen, sub = _parsers(argv)
    if chosen is None or sub is None:
        return parser.parse_args(argv), None
    rest = list(argv[1:])
    args = sub.parse_intermixed_args(rest) if _intermixable(sub) else sub.parse_args(rest)
    args.command = chosen.name
    return args, chosen


def _intermixable(parser: argparse.ArgumentParser) -> bool:
    """Whether argparse can parse ``parser``'s arguments intermixed: no nested
    subcommands, no REMAINDER, no exclusive group holding a positional."""
    if any(a.nargs in (argparse.PARSER, argparse.REMAINDER) for a in parser._actions):
        return False
    return all(
        all(a.option_strings for a in g._group_actions) for g in parser._mutually_exclusive_groups
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tiremu`` console script; returns the exit status
    (tiremu.common.exit_codes)."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    one_blas_thread()  # before numpy is imported (tiremu.common.blas)
    named = _named(args_list)
    if named is not None and named.python_can:
        import_can_without_asammdf()  # before the subcommand's module imports it
    args, chosen = parse(args_list)
    if chosen is None:
        _build_parser(args_list)[0].print_help()
        return USAGE
    run = getattr(importlib.import_module(chosen.module), chosen.run)
    try:
        return int(run(args))
    except CommandError as err:  # UsageError, a bus that cannot be opened, ...
        print(f"tiremu {chosen.name}: error: {err}", file=sys.stderr)
        return err.code
    except BrokenPipeError:
        return OK
    except KeyboardInterrupt:
        return INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
