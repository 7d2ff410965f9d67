"""What a log reader may emit: frame validity and the explicit limits of every reader.

Every reader of :mod:`replay.io` checks each frame before it yields it; a frame that
fails is damage (the reader stops there, or skips it when tolerant), never output. A
valid frame has:

- an identifier in range for its type: at most 0x7FF (standard) or 0x1FFFFFFF
  (extended, and the class of an error frame);
- a length allowed for its kind: 0 to 8 bytes for a classic frame, one of the CAN FD
  lengths (0-8, 12, 16, 20, 24, 32, 48, 64) for an FD frame; no payload for a remote
  frame, whose DLC is at most 8 (remote frames do not exist in CAN FD);
- a finite timestamp in [0, :data:`MAX_TIMESTAMP_S`].

The limits below bound memory and work whatever the input: a longer line, a larger BLF
object, or more frames in one second of log time is an error naming the limit.
"""

from __future__ import annotations

import math
from typing import Final

import can
import numpy as np
from numpy.typing import NDArray

from tiremu.replay.io.frames import FrameArray

__all__ = [
    "FD_LENGTHS",
    "MAX_BLF_OBJECT_BYTES",
    "MAX_FRAMES_PER_S",
    "MAX_LINE_BYTES",
    "MAX_TIMESTAMP_S",
    "RateLimit",
    "bad_rows",
    "frame_problem",
    "message_problem",
]

MAX_LINE_BYTES: Final = 65536  # a text log line, newline included
MAX_TIMESTAMP_S: Final = 9.2e9  # the year 2261: every time fits int64 nanoseconds (9.22e9 s)
MAX_FRAMES_PER_S: Final = 1_000_000  # in one second of log time (8 saturated FD buses: 200k)
MAX_BLF_OBJECT_BYTES: Final = 64 << 20  # a BLF object, and a log container's inflated data
FD_LENGTHS: Final = frozenset((*range(9), 12, 16, 20, 24, 32, 48, 64))

_FD_OK: Final = np.zeros(65, np.bool_)
_FD_OK[sorted(FD_LENGTHS)] = True


def frame_problem(
    t_s: float, ident: int, extended: bool, error: bool, remote: bool, fd: bool, dlc: int,
    length: int,
) -> str | None:  # fmt: skip
    """Why a frame is not valid (see the module docstring), or ``None``.

    ``dlc``: the frame's DLC field as a length in bytes (python-can's ``Message.dlc``),
    ``length``: the payload bytes actually present.
    """
    if not (math.isfinite(t_s) and 0.0 <= t_s <= MAX_TIMESTAMP_S):
        return f"timestamp {t_s!r} s outside [0, {MAX_TIMESTAMP_S:g}] (MAX_TIMESTAMP_S)"
    limit = 0x1FFFFFFF if extended or error else 0x7FF
    if not 0 <= ident <= limit:
        kind = "extended" if extended else "standard"
        return f"{kind} frame ID {ident:#x} above {limit:#x}"
    if remote:
        if fd or length or not 0 <= dlc <= 8:
            return f"remote frame with DLC {dlc}, {length} data bytes{' (FD)' if fd else ''}"
        return None
    if fd:
        if length not in FD_LENGTHS or dlc != length:
            return f"CAN FD frame of {length} bytes with DLC {dlc}"
    elif not 0 <= length <= 8 or dlc != length:
        return f"classic CAN frame of {length} bytes with DLC {dlc}"
    return None


def message_problem(msg: can.Message) -> str | None:
    """Why a python-can message may not be emitted (:func:`frame_problem`), or ``None``."""
    n = 0 if msg.data is None else len(msg.data)
    return frame_problem(
        float(msg.timestamp), msg.arbitration_id, msg.is_extended_id, msg.is_error_frame,
        msg.is_remote_frame, msg.is_fd, msg.dlc, n,
    )  # fmt: skip


def bad_rows(frames: FrameArray) -> NDArray[np.bool_]:
    """Which frames are not valid (:func:`frame_problem` vectorised; the payload length
    is ``dlc``, a remote frame's its DLC)."""
    remote, fd = frames.remote, frames.fd
    with np.errstate(invalid="ignore"):
        bad = ~((frames.t >= 0.0) & (frames.t <= MAX_TIMESTAMP_S))  # NaN fails both
    limit = np.where(frames.extended | frames.error, 0x1FFFFFFF, 0x7FF)
    bad |= frames.id.astype(np.int64) > limit
    n = frames.dlc.astype(np.intp)
    bad |= remote & (fd | (n > 8))
    bad |= ~remote & fd & ~_FD_OK[np.minimum(n, 64)]
    bad |= ~remote & ~fd & (n > 8)
    return bad


class RateLimit:
    """Counts frames per whole second of log time; more than :data:`MAX_FRAMES_PER_S`
    in one second is an error. Frames out of order start a new count (bounded memory)."""

    def __init__(self) -> None:
        self.second = -1
        self.count = 0

    def problem(self, t_s: float) -> str | None:
        """Count one frame at ``t_s`` (valid: finite); the error text if over the limit."""
        s = int(t_s)
        if s == self.second:
            self.count += 1
        else:
            self.second, self.count = s, 1
        return self.text() if self.count > MAX_FRAMES_PER_S else None

    def first_over(self, t: NDArray[np.float64]) -> int | None:
        """Count a batch of valid times; the index of the first frame over the limit."""
        if t.size == 0:
            return None
        s = np.floor(t).astype(np.int64)
        new = np.ones(s.size, np.bool_)
        new[1:] = s[1:] != s[:-1]
        starts = np.flatnonzero(new)
        count = np.arange(1, s.size + 1) - np.repeat(starts, np.diff(np.append(starts, s.size)))
        if s[0] == self.second:  # the first run continues the last batch's second
            count[: starts[1] if starts.size > 1 else s.size] += self.count
        over = np.flatnonzero(count > MAX_FRAMES_PER_S)
        k = int(over[0]) if over.size else s.size - 1  # text() names the second over
        self.second, self.count = int(s[k]), int(count[k])
        return k if over.size else None

    def text(self) -> str:
        """The error text for the second counted last."""
        return (
            f"more than {MAX_FRAMES_PER_S:,} frames in the second {self.second} s of log "
            "time (MAX_FRAMES_PER_S)"
        )
