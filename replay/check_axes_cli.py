"""``tiremu check-axes LOG [--config FILE]``: are the signs of a drive's inputs consistent?

Runs gate 9's test (docs/plausibility.md) over the log through the service's core, as
configured and with each single sign flip of Fy, Mz and the slip angle, and prints per
wheel whether the signs are consistent and which axis override would make them so.
Exit status: 0 consistent (or too little excitation to tell), 1 a contradiction, 2 a
usage or config error.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from tiremu.common.exit_codes import FAILED, OK, UsageError
from tiremu.replay.check_axes import (
    MIN_VALID_S,
    ROLES,
    Verdict,
    WheelCheck,
    check_axes,
    log_replayer,
)
from tiremu.replay.estimate_table import add_log_arguments, log_config
from tiremu.replay.io import LogError
from tiremu.replay.mcap_reader import RecordingError

NAMES = {"fy": "Fy", "mz": "Mz", "alpha": "slip angle"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Check the signs of a log's inputs (gate 9: Fy, Mz and the slip angle must agree) "
        "and suggest the axis override that would make them consistent. Any log tiremu "
        "reads (.log .asc .blf .trc .csv .mf4 .mcap). Exit status 0: consistent, 1: a "
        "contradiction, 2: a usage or config error."
    )
    add_log_arguments(parser)
    parser.add_argument("--tolerant", action="store_true", help="skip damaged parts of the log")


def run(args: argparse.Namespace) -> int:
    from tiremu.daemon.schema import ConfigError

    log: Path = args.log
    if not log.is_file():
        raise UsageError(f"{log}: no such file")
    with tempfile.TemporaryDirectory() as tmp:
        try:
            config = log_config(args.config, log, Path(tmp))
        except ConfigError as err:
            raise UsageError(str(err)) from None
        try:
            replay, error = log_replayer(log, args.tolerant)
        except (RecordingError, LogError) as err:
            raise UsageError(str(err)) from None
        checks = check_axes(config, replay)
    if error is not None:
        print(f"tiremu check-axes: {error} (checked the log up to there)", file=sys.stderr)
    for c in checks:
        print(_describe(c))
    return FAILED if any(c.as_configured.verdict is Verdict.CONTRADICTION for c in checks) else OK


def _describe(c: WheelCheck) -> str:
    outcome = c.as_configured
    if outcome.verdict is Verdict.CONSISTENT:
        return f"{c.wheel}: signs consistent ({outcome.valid_s:.1f} s of VALID estimates)"
    if outcome.verdict is Verdict.UNDECIDED:
        return (
            f"{c.wheel}: {Verdict.UNDECIDED.value} ({outcome.valid_s:.1f} s of VALID estimates, "
            f"{MIN_VALID_S:g} s needed, and no contradiction)"
        )
    culprit, t_ns = outcome.confirmations[0]
    lines = [
        f"{c.wheel}: contradiction: the {culprit.value} sign looks wrong (gate 9 confirmed "
        f"{len(outcome.confirmations)} time(s), first at log time {t_ns / 1e9:.2f} s)"
    ]
    if c.suggestions:
        lines.append("  consistent with this axis override in the config:")
        lines += [f"    {line}" for f in c.suggestions for line in f.override().splitlines()]
    else:
        tried = ", ".join(NAMES[r] for r in ROLES)
        lines.append(
            f"  no single sign flip ({tried}) makes it consistent: check the axis map of "
            f"wheels.{c.wheel}.inputs (axes = iso, sae, pacejka or iso-mirrored)"
        )
    return "\n".join(lines)
