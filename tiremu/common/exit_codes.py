"""The exit statuses of every ``tiremu`` command (README, "Exit status"), in one place.

A leaf module (it imports nothing of tiremu), so every layer may use it.
"""

from __future__ import annotations

from typing import Final

OK: Final = 0
"""Done."""

FAILED: Final = 1
"""Damaged input, after writing what came before the damage (also: a check that failed,
e.g. ``check-axes`` found a contradiction, or an output that failed while being written)."""

USAGE: Final = 2
"""Bad usage or config: a bad argument, config, DBC, calibration or output path."""

BUS_UNAVAILABLE: Final = 3
"""The CAN bus cannot be opened (``feed``, ``replay``, ``record``, ``monitor``, ``demo``)."""

NO_MATCH: Final = 4
"""With ``--strict``: a channel mapping, the DBC or the config's inputs matched nothing."""

INTERRUPTED: Final = 130
"""Stopped by Ctrl-C (SIGINT), as a shell reports it."""


class CommandError(Exception):
    """An error that ends a command: one line on stderr, then exit status :attr:`code`."""

    code: int = FAILED


class UsageError(CommandError):
    """Bad input from the user (argument, config, DBC, path): one line, exit status 2."""

    code = USAGE
