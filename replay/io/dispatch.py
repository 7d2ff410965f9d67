"""The one dispatcher of log I/O: the reader or writer of a log chosen by its suffix.

:func:`read_log` yields :class:`~replay.io.frames.LogFrame` objects, :func:`read_log_array`
and :func:`iter_log_arrays` give the same frames as columns
(:class:`~replay.io.frames.FrameArray`); :func:`write_log` writes any writable format.
Every reading is also held to MAX_FRAMES_PER_S (:mod:`replay.io.checks`).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Final

import can

from tiremu.replay.io import asc, blf, candump, csv, mcap, mf4, trc
from tiremu.replay.io.checks import RateLimit
from tiremu.replay.io.frames import FrameArray, LogError, LogFrame, ReadStats, message_arrays

__all__ = [
    "SUPPORTED",
    "WRITABLE",
    "iter_log_arrays",
    "read_log",
    "read_log_array",
    "write_log",
]
ArrayReader = Callable[
    [Path, bool, ReadStats, Callable[[int, int], None] | None], Iterator[FrameArray]
]
SUPPORTED: Final = (".log", ".asc", ".blf", ".trc", ".csv", ".mf4", ".mcap")
_WRITERS: Final[dict[str, Callable[[Path, Iterable[can.Message], str], int]]] = {
    ".log": candump.write,
    ".asc": asc.write,
    ".blf": blf.write,
    ".trc": trc.write,
    ".csv": csv.write,
    ".mcap": mcap.write,
}
_FRAMES: Final[dict[str, Callable[[Path, bool, ReadStats], Iterator[LogFrame]]]] = {
    ".asc": asc.read_log_frames,
    ".trc": trc.read_log_frames,
    ".csv": csv.read_log_frames,
    ".mf4": mf4.read_log_frames,
}
WRITABLE: Final = tuple(_WRITERS)
_ARRAYS: Final[dict[str, ArrayReader]] = {".log": candump.read_arrays, ".blf": blf.read_arrays}
"""The formats read as columns (chunks, containers); the others frame by frame."""


def _suffix(path: Path, allowed: tuple[str, ...]) -> str:
    suffix = path.suffix.lower()
    if suffix not in allowed:
        raise LogError(
            path,
            f"unknown log format {path.suffix or '(no extension)'!r}; supported: "
            + " ".join(allowed),
            "byte offset 0",
        )
    return suffix


def _limited_frames(path: Path, frames: Iterator[LogFrame]) -> Iterator[LogFrame]:
    """``frames``, stopped with a LogError at the first over MAX_FRAMES_PER_S."""
    limit = RateLimit()
    for n, frame in enumerate(frames, 1):
        if limit.problem(frame.t_s) is not None:
            raise LogError(path, limit.text(), f"frame {n}")
        yield frame


def _limited_arrays(path: Path, parts: Iterator[FrameArray]) -> Iterator[FrameArray]:
    """``parts``, cut and stopped with a LogError at the first frame over MAX_FRAMES_PER_S."""
    limit = RateLimit()
    n = 0
    for part in parts:
        k = limit.first_over(part.t)
        if k is not None:
            if k:
                yield part.take(slice(0, k))
            raise LogError(path, limit.text(), f"frame {n + k + 1}")
        n += len(part)
        yield part


def read_log(
    path: str | os.PathLike[str],
    *,
    tolerant: bool = False,
    stats: ReadStats | None = None,
    include_tx: bool = False,
) -> Iterator[LogFrame]:
    """The frames of a log in file order; see :mod:`replay.io` for errors.

    ``include_tx`` adds the ``/can/<bus>/tx`` frames of an MCAP recording.
    """
    p = Path(path)
    suffix = _suffix(p, SUPPORTED)
    st = stats if stats is not None else ReadStats()
    if suffix in _ARRAYS:
        for part in _limited_arrays(p, _ARRAYS[suffix](p, tolerant, st, None)):
            yield from part.messages()
    elif suffix == ".mcap":
        yield from _limited_frames(p, mcap.read_log_frames(p, tolerant, st, include_tx))
    else:
        yield from _limited_frames(p, _FRAMES[suffix](p, tolerant, st))


_BATCH_FRAMES: Final = 1 << 17


def iter_log_arrays(
    path: str | os.PathLike[str],
    *,
    tolerant: bool = False,
    stats: ReadStats | None = None,
    include_tx: bool = False,
    progress: Callable[[int, int], None] | None = None,
    batch: int = _BATCH_FRAMES,
) -> Iterator[FrameArray]:
    """The frames of a log as consecutive batches of at least ``batch`` frames (but the
    last; a candump chunk may be larger), so memory stays bounded for huge logs.

    On damage (strict) the batches before it, the last one ending just before the
    damage, are yielded and then the :class:`LogError` is raised.
    """
    p = Path(path)
    suffix = _suffix(p, SUPPORTED)
    st = stats if stats is not None else ReadStats()
    if suffix == ".log":  # chunks of bounded size already
        yield from _limited_arrays(p, candump.read_arrays(p, tolerant, st, progress))
        return
    if suffix == ".blf":
        parts = _limited_arrays(p, blf.read_arrays(p, tolerant, st, progress))
    elif suffix == ".mcap":  # the arrays message_arrays(read_log(...)) gives
        parts = _limited_arrays(p, mcap.read_arrays(p, tolerant, st, include_tx))
    else:
        parts = message_arrays(read_log(p, tolerant=tolerant, stats=st, include_tx=include_tx))
    pending: list[FrameArray] = []
    size = 0
    try:
        for part in parts:
            pending.append(part)
            size += len(part)
            if size >= batch:
                yield FrameArray.concat(pending)
                pending, size = [], 0
    except LogError:
        if pending:
            yield FrameArray.concat(pending)
        raise
    if pending:
        yield FrameArray.concat(pending)


def read_log_array(
    path: str | os.PathLike[str],
    *,
    tolerant: bool = False,
    stats: ReadStats | None = None,
    include_tx: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> FrameArray:
    """All frames of a log as columns (:func:`iter_log_arrays` joined).

    On damage (strict) the :class:`LogError` carries the frames before it as ``partial``.
    ``progress(done, total)`` is called with bytes read (candump, BLF) as reading goes.
    """
    parts: list[FrameArray] = []
    try:
        batches = iter_log_arrays(
            path, tolerant=tolerant, stats=stats, include_tx=include_tx, progress=progress,
            batch=sys.maxsize,
        )  # fmt: skip
        parts.extend(batches)  # candump chunks; the other formats joined once
    except LogError as exc:
        exc.partial = FrameArray.concat(parts)
        raise
    return FrameArray.concat(parts)


def write_log(
    path: str | os.PathLike[str], frames: Iterable[can.Message], channel: str = "can0"
) -> int:
    """Write frames to a log whose format follows the extension; returns the frame count.

    ``channel`` is used for frames without one. ``.mcap`` writes tiremu's raw-frame schema
    (topic ``/can/<channel>``, no monotonic times).
    """
    p = Path(path)
    return _WRITERS[_suffix(p, WRITABLE)](p, frames, channel)
