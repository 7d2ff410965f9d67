"""The one output policy of every command that writes a file (decode, estimate, feed,
record, recover, tare, mu, sim sweep): an existing output is refused unless ``--force``
is given, and an input is never an output, also not through a symlink or a hard link.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Protocol

from tiremu.common.exit_codes import UsageError


class _Arguments(Protocol):
    """An argument parser or group."""

    def add_argument(self, *names: str, **options: Any) -> argparse.Action: ...


def add_force_argument(parser: _Arguments) -> None:
    """``--force``: allow replacing an existing output (never an input)."""
    parser.add_argument(
        "--force", action="store_true", help="replace an existing output file (never an input)"
    )


def check_output(output: Path, inputs: Iterable[Path], *, force: bool) -> None:
    """Raise :class:`UsageError` unless ``output`` may be written.

    It may not be the same file as any of ``inputs`` (compared by device and inode, so
    also through symlinks and hard links), nor a directory; it may exist (as a file or a
    symlink, even a dangling one) only with ``force``.
    """
    target = _stat(output)
    for item in inputs:
        source = _stat(item)
        if target is not None and source is not None and _same(target, source):
            raise UsageError(f"{output}: is the input {item}; refusing to overwrite it")
    if output.is_dir():
        raise UsageError(f"{output}: is a directory")
    if not force and (target is not None or output.is_symlink()):
        raise UsageError(f"{output}: exists already (give --force to replace it)")


def _stat(path: Path) -> os.stat_result | None:
    try:
        return path.stat()
    except (OSError, ValueError):
        return None


def _same(a: os.stat_result, b: os.stat_result) -> bool:
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)
