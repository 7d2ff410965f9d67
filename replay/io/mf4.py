"""ASAM MDF4 (``.mf4``) files, read with python-can's reader (needs asammdf: the ``mf4``
extra) once their block structure is checked (:mod:`replay.io.mf4_blocks`: no damaged
field makes asammdf allocate more than the file holds); asammdf's own reports of a
damaged file become one :class:`LogError` line."""

from __future__ import annotations

import contextlib
import gc
import importlib.util
import logging
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from tiremu.common.python_can import mf4_module
from tiremu.replay.io.frames import LogError, LogFrame, ReadStats
from tiremu.replay.io.mf4_blocks import check_blocks
from tiremu.replay.io.pycan import checked_frame

__all__ = ["read_log_frames"]


def read_log_frames(path: Path, tolerant: bool, stats: ReadStats) -> Iterator[LogFrame]:
    """The checked frames of an MF4 file, in file order."""
    if importlib.util.find_spec("asammdf") is None:
        raise LogError(path, "reading MF4 needs asammdf (pip install 'tiremu[mf4]')", "frame 0")
    reader_cls = mf4_module().MF4Reader

    try:
        check_blocks(path)
    except LogError as exc:
        if not tolerant:
            raise
        stats.problem(f"{exc.position}: {exc.what}")
        return
    with _quiet_asammdf():
        yield from _mf4_messages(reader_cls, path, tolerant, stats)


@contextlib.contextmanager
def _quiet_asammdf() -> Iterator[None]:
    """Silence asammdf's own reports of a damaged file, which the reader reports as one
    line: its logger (which logs the traceback of a corrupt data block) and its
    ``MDF4.__del__``, which fails on a file it could not open (an attribute ``__init__``
    never set). Other unraisable exceptions still reach the usual hook."""
    previous = sys.unraisablehook
    logger = logging.getLogger("asammdf")
    was_disabled = logger.disabled

    def hook(unraisable: Any) -> None:
        if getattr(unraisable.object, "__qualname__", "") != "MDF4.__del__":
            previous(unraisable)

    sys.unraisablehook = hook
    logger.disabled = True
    try:
        yield
    finally:
        gc.collect()  # the failed reader's destructor runs now, under the hook
        sys.unraisablehook = previous
        logger.disabled = was_disabled


def _mf4_messages(
    reader_cls: Any, path: Path, tolerant: bool, stats: ReadStats
) -> Iterator[LogFrame]:
    """The checked frames of python-can's MF4 reader. A reader failure is raised outside
    its ``except`` block, so nothing keeps asammdf's half-built objects alive."""
    n = 0
    failure: str | None = None
    try:
        for msg in reader_cls(str(path)):
            n += 1
            frame = checked_frame(msg, stats)
            if isinstance(frame, str):
                if not tolerant:
                    raise LogError(path, f"bad MF4 frame: {frame}", f"frame {n}")
                stats.problem(f"frame {n}: bad MF4 frame: {frame}")
                continue
            yield frame
    except LogError:
        raise
    except Exception as exc:
        failure = f"unreadable MF4 file ({type(exc).__name__}: {exc})"
    if failure is not None:
        gc.collect()
        if not tolerant:
            raise LogError(path, failure, f"frame {n + 1}")
        stats.problem(f"frame {n + 1}: {failure}")
