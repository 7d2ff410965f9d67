"""The frame types of log I/O: :class:`LogFrame` (one frame), :class:`FrameArray` (frames
as columns), :class:`LogError` (a log that cannot be read further) and :class:`ReadStats`."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import can
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "COLUMNS",
    "MAX_ERRORS",
    "MESSAGES_PER_ARRAY",
    "FrameArray",
    "LogError",
    "LogFrame",
    "ReadStats",
    "message_arrays",
]

MAX_ERRORS: Final = 100  # problems kept in ReadStats.errors (all are counted)
MESSAGES_PER_ARRAY: Final = 4096  # python-can messages held before they become columns

COLUMNS: Final = (
    "t", "id", "extended", "dlc", "data", "error", "remote", "fd", "brs", "esi", "channel",
)  # fmt: skip
"""The column fields of :class:`FrameArray` (``channels`` is its name table)."""


@dataclass(frozen=True)
class LogFrame:
    """One frame of a log: the log's timestamp, channel, message and (MCAP only) times."""

    t_s: float
    channel: str | None
    msg: can.Message
    t_mono_ns: int | None = None
    sequence: int | None = None


class LogError(Exception):
    """A log that cannot be read further: one line ``"{path}: {what} at {position}"``."""

    def __init__(self, path: str | os.PathLike[str], what: str, position: str) -> None:
        self.path = Path(path)
        self.what = " ".join(what.split())
        self.position = position
        self.partial: FrameArray | None = None  # frames before the damage (read_log_array)
        super().__init__(f"{os.fspath(path)}: {self.what} at {position}")


@dataclass
class ReadStats:
    """What a reading saw: frames yielded, damaged items skipped (tolerant), problems."""

    frames: int = 0
    skipped: int = 0
    errors: list[str] = field(default_factory=list)

    def problem(self, text: str) -> None:
        """Count one skipped item and keep its description (the first 100)."""
        self.skipped += 1
        if len(self.errors) < MAX_ERRORS:
            self.errors.append(text)


@dataclass
class FrameArray:
    """Frames as columns; ``dlc`` is the payload length in bytes, ``data`` zero padded.

    ``data`` has 8 columns, or 64 if any frame is longer than 8 bytes. ``channel`` indexes
    ``channels``. ``id`` of an error frame is its error class. ``brs`` (bit-rate switch)
    and ``esi`` (error state indicator) are the CAN FD flags, false for classic frames.
    """

    t: NDArray[np.float64]
    id: NDArray[np.uint32]
    extended: NDArray[np.bool_]
    dlc: NDArray[np.uint8]
    data: NDArray[np.uint8]
    error: NDArray[np.bool_]
    remote: NDArray[np.bool_]
    fd: NDArray[np.bool_]
    brs: NDArray[np.bool_]
    esi: NDArray[np.bool_]
    channel: NDArray[np.uint16]
    channels: tuple[str, ...] = ()
    # monotonic receive times [ns] of a tiremu recording's frames; None in other logs
    t_mono: NDArray[np.int64] | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @classmethod
    def empty(cls, width: int = 8) -> FrameArray:
        """No frames."""
        return cls(
            t=np.empty(0, np.float64),
            id=np.empty(0, np.uint32),
            extended=np.empty(0, np.bool_),
            dlc=np.empty(0, np.uint8),
            data=np.empty((0, width), np.uint8),
            error=np.empty(0, np.bool_),
            remote=np.empty(0, np.bool_),
            fd=np.empty(0, np.bool_),
            brs=np.empty(0, np.bool_),
            esi=np.empty(0, np.bool_),
            channel=np.empty(0, np.uint16),
        )

    def take(self, index: NDArray[Any] | slice) -> FrameArray:
        """The frames selected by a boolean mask, index array or slice."""
        return FrameArray(
            self.t[index],
            self.id[index],
            self.extended[index],
            self.dlc[index],
            self.data[index],
            self.error[index],
            self.remote[index],
            self.fd[index],
            self.brs[index],
            self.esi[index],
            self.channel[index],
            self.channels,
            None if self.t_mono is None else self.t_mono[index],
        )

    @classmethod
    def concat(cls, parts: Iterable[FrameArray]) -> FrameArray:
        """All frames of ``parts`` in order (channel tables merged, data widened)."""
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls.empty()
        if len(parts) == 1:
            return parts[0]
        channels: dict[str, int] = {}
        codes = []
        for p in parts:
            table = np.array([channels.setdefault(c, len(channels)) for c in p.channels] or [0])
            codes.append(table[p.channel].astype(np.uint16))
        width = max(p.data.shape[1] for p in parts)
        data = np.zeros((sum(len(p) for p in parts), width), np.uint8)
        row = 0
        for p in parts:
            data[row : row + len(p), : p.data.shape[1]] = p.data
            row += len(p)
        return cls(
            t=np.concatenate([p.t for p in parts]),
            id=np.concatenate([p.id for p in parts]),
            extended=np.concatenate([p.extended for p in parts]),
            dlc=np.concatenate([p.dlc for p in parts]),
            data=data,
            error=np.concatenate([p.error for p in parts]),
            remote=np.concatenate([p.remote for p in parts]),
            fd=np.concatenate([p.fd for p in parts]),
            brs=np.concatenate([p.brs for p in parts]),
            esi=np.concatenate([p.esi for p in parts]),
            channel=np.concatenate(codes),
            channels=tuple(channels),
            t_mono=(
                np.concatenate([p.t_mono for p in parts])
                if all(p.t_mono is not None for p in parts)
                else None
            ),
        )

    @classmethod
    def from_messages(cls, frames: Iterable[LogFrame]) -> FrameArray:
        """Columns of python-can messages (slow path for the per-frame readers)."""
        t: list[float] = []
        mono: list[int | None] = []
        ids: list[int] = []
        flags: list[tuple[bool, bool, bool, bool, bool, bool]] = []
        dlcs: list[int] = []
        payloads: list[bytes] = []
        chans: list[int] = []
        table: dict[str, int] = {}
        for f in frames:
            m = f.msg
            t.append(f.t_s)
            mono.append(f.t_mono_ns)
            ids.append(m.arbitration_id)
            fd = bool(m.is_fd)
            flags.append(
                (m.is_extended_id, m.is_error_frame, m.is_remote_frame, fd,
                 fd and m.bitrate_switch, fd and m.error_state_indicator)
            )  # fmt: skip
            payload = bytes(m.data) if m.data is not None else b""
            payloads.append(payload)
            dlcs.append(len(payload) if not m.is_remote_frame else min(m.dlc, 64))
            chans.append(table.setdefault(f.channel or "", len(table)))
        n = len(t)
        width = 64 if any(len(p) > 8 for p in payloads) else 8
        data = np.zeros((n, width), np.uint8)
        if n:
            joined = b"".join(p.ljust(width, b"\0")[:width] for p in payloads)
            data[:] = np.frombuffer(joined, np.uint8).reshape(n, width)
        fl = np.array(flags, np.bool_).reshape(n, 6)
        return cls(
            t=np.array(t, np.float64),
            id=np.array(ids, np.uint32),
            extended=fl[:, 0].copy(),
            dlc=np.array(dlcs, np.uint8),
            data=data,
            error=fl[:, 1].copy(),
            remote=fl[:, 2].copy(),
            fd=fl[:, 3].copy(),
            brs=fl[:, 4].copy(),
            esi=fl[:, 5].copy(),
            channel=np.array(chans, np.uint16),
            channels=tuple(table),
            t_mono=np.array(mono, np.int64) if mono and None not in mono else None,
        )

    def messages(self) -> Iterator[LogFrame]:
        """The frames as :class:`LogFrame` objects with python-can messages."""
        chans = self.channels
        for i in range(len(self)):
            n = int(self.dlc[i])
            remote = bool(self.remote[i])
            channel = chans[self.channel[i]] if chans else None
            msg = can.Message(
                timestamp=float(self.t[i]),
                arbitration_id=int(self.id[i]),
                is_extended_id=bool(self.extended[i]),
                is_remote_frame=remote,
                is_error_frame=bool(self.error[i]),
                is_fd=bool(self.fd[i]),
                bitrate_switch=bool(self.brs[i]),
                error_state_indicator=bool(self.esi[i]),
                dlc=n,
                data=b"" if remote else self.data[i, :n].tobytes(),
                channel=channel,
                check=False,
            )
            yield LogFrame(float(self.t[i]), channel, msg)


def message_arrays(
    frames: Iterable[LogFrame], size: int = MESSAGES_PER_ARRAY
) -> Iterator[FrameArray]:
    """Per-frame messages as columns, ``size`` frames an array (the last may be shorter).

    If reading ``frames`` raises :class:`LogError`, the frames before it come out as one
    last array first, and then the error is raised: nothing read is lost.
    """
    chunk: list[LogFrame] = []
    try:
        for frame in frames:
            chunk.append(frame)
            if len(chunk) == size:
                yield FrameArray.from_messages(chunk)
                chunk = []
    except LogError:
        if chunk:
            yield FrameArray.from_messages(chunk)
        raise
    if chunk:
        yield FrameArray.from_messages(chunk)
