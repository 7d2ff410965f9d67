"""Vector BLF files: an own reader of the container format (byte offsets in errors, checked
against python-can's reader in the tests) and python-can's writer.

Only log containers that inflate completely, to the size their header states, are
parsed; after damage the reader resynchronises on the next ``LOBJ`` object.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, BinaryIO, Final

import can
import numpy as np
from numpy.typing import NDArray

from tiremu.replay.io.checks import MAX_BLF_OBJECT_BYTES, bad_rows, message_problem
from tiremu.replay.io.frames import FrameArray, LogError, ReadStats
from tiremu.replay.io.pycan import write_messages

__all__ = ["read_arrays", "write"]

_BLF_FILE_HEADER: Final = struct.Struct("<4sLBBBBBBBBQQLL8H8H")
_OBJ_BASE: Final = struct.Struct("<4sHHLL")
_OBJ_V1: Final = struct.Struct("<LHHQ")
_OBJ_V2: Final = struct.Struct("<LBxHQ8x")
_CONTAINER: Final = struct.Struct("<H6xL4x")
_CAN_MSG: Final = struct.Struct("<HBBL8s")
_CAN_FD: Final = struct.Struct("<HBBLLBBB5x64s")
_CAN_FD64: Final = struct.Struct("<BBBBLLLLLLLHBBL")
_CAN_ERR_EXT: Final = struct.Struct("<HHLBBBxLLH2x8s")
_LOG_CONTAINER, _CAN_MESSAGE, _CAN_MESSAGE2, _CAN_ERROR_EXT = 10, 1, 86, 73
_CAN_FD_MESSAGE, _CAN_FD_MESSAGE_64 = 100, 101
_MSG_EXT: Final = 0x80000000
_EDL, _BRS, _ESI = 1, 2, 4  # CAN_FD_MESSAGE flags (CAN_FD_MESSAGE_64: 12 bits higher)
_DLC2LEN: Final = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
_LOW_BYTES: Final = np.array([(1 << 8 * k) - 1 for k in range(9)], np.uint64)  # [k]: k bytes


class _BlfDamageError(Exception):
    def __init__(self, offset: int, what: str) -> None:
        super().__init__(what)
        self.offset = offset
        self.what = what


class _BlfObjects:
    """The parsed objects of one container's stream: runs of equal-sized CAN_MESSAGE
    objects (positions only, gathered in one pass by :meth:`result`) and the other
    objects as rows, each with its stream position."""

    def __init__(self, start_ts: float) -> None:
        self.start = start_ts
        self.runs: list[tuple[int, int, int, int]] = []  # position, count, size, header
        # position, t, id, extended, dlc, data, error, remote, FD flags (_EDL|_BRS|_ESI), channel
        self.rows: list[tuple[int, float, int, bool, int, bytes, bool, bool, int, int]] = []

    def run(self, pos: int, count: int, osize: int, version: int) -> None:
        """``count`` CAN_MESSAGE objects of ``osize`` bytes from ``pos``."""
        self.runs.append((pos, count, osize, 32 if version == 1 else 40))

    def single(self, stream: bytes, pos: int, version: int, otype: int, osize: int) -> None:
        """One object at ``pos`` parsed with struct (error, FD, or a run breaker)."""
        if version == 1:
            flags, _, _, ts = _OBJ_V1.unpack_from(stream, pos + 16)
            p = pos + 32
        else:
            flags, _, _, ts = _OBJ_V2.unpack_from(stream, pos + 16)
            p = pos + 16 + _OBJ_V2.size
        t = (ts / 1e5 if flags == 1 else ts / 1e9) + self.start
        if otype in (_CAN_MESSAGE, _CAN_MESSAGE2):
            ch, fl, dlc, cid, data = _CAN_MSG.unpack_from(stream, p)
            remote = bool(fl & 0x80)
            self.rows.append(
                (pos, t, cid & 0x1FFFFFFF, bool(cid & _MSG_EXT), dlc if remote else min(dlc, 8),
                 data[:dlc], False, remote, 0, ch - 1)
            )  # fmt: skip
        elif otype == _CAN_ERROR_EXT:
            m = _CAN_ERR_EXT.unpack_from(stream, p)
            dlc = min(m[5], 8)
            self.rows.append(
                (pos, t, m[7] & 0x1FFFFFFF, bool(m[7] & _MSG_EXT), dlc, m[9][:dlc], True, False,
                 0, m[0] - 1)
            )  # fmt: skip
        elif otype == _CAN_FD_MESSAGE:
            ch, fl, dlc, cid, _, _, fdf, valid, data = _CAN_FD.unpack_from(stream, p)
            remote = bool(fl & 0x80)
            n = min(valid, 64)
            self.rows.append(
                (pos, t, cid & 0x1FFFFFFF, bool(cid & _MSG_EXT),
                 _DLC2LEN[dlc & 15] if remote else n, data[:n], False, remote, fdf & 7, ch - 1)
            )  # fmt: skip
        elif otype == _CAN_FD_MESSAGE_64:
            m = _CAN_FD64.unpack_from(stream, p)
            ch, dlc, valid, cid, fdf, ext = m[0], m[1], m[2], m[4], m[6], m[13]
            hsize = struct.unpack_from("<H", stream, pos + 4)[0]
            length = min(valid, (ext or osize) - hsize - _CAN_FD64.size, 64)
            start = p + _CAN_FD64.size
            data = stream[start : start + max(length, 0)].ljust(min(valid, 64), b"\0")
            remote = bool(fdf & 0x10)
            self.rows.append(
                (pos, t, cid & 0x1FFFFFFF, bool(cid & _MSG_EXT),
                 _DLC2LEN[dlc & 15] if remote else len(data), data, False, remote,
                 (fdf >> 12) & 7, ch - 1)
            )  # fmt: skip

    def result(self, arr: NDArray[np.uint8]) -> FrameArray:
        """The frames in stream order (``arr``: the stream the positions index)."""
        runs, rows = self._run_columns(arr), self._row_columns()
        if rows is None:
            return _blf_part(*runs[1:]) if runs is not None else FrameArray.empty()
        if runs is None:
            return _blf_part(*rows[1:])
        order = np.argsort(np.concatenate([runs[0], rows[0]]), kind="stable")
        width = max(runs[5].shape[1], rows[5].shape[1])
        cols: list[Any] = []
        for a, b in zip(runs[1:], rows[1:], strict=True):
            if a.ndim == 2 and a.shape[1] < width:
                a = np.pad(a, ((0, 0), (0, width - a.shape[1])))
            if b.ndim == 2 and b.shape[1] < width:
                b = np.pad(b, ((0, 0), (0, width - b.shape[1])))
            cols.append(np.concatenate([a, b])[order])
        return _blf_part(*cols)

    def _run_columns(self, arr: NDArray[np.uint8]) -> tuple[NDArray[Any], ...] | None:
        """Positions and columns of every object of the runs, gathered in one pass."""
        if not self.runs:
            return None
        first, count, size, head_size = (
            np.array(c, np.int64) for c in zip(*self.runs, strict=True)
        )
        run = np.repeat(np.arange(first.size), count)
        offset = np.cumsum(count) - count
        pos = first[run] + (np.arange(run.size) - offset[run]) * size[run]
        words = np.ndarray((arr.size - 7,), "<u8", arr, 0, (1,))  # 8 bytes at every offset
        flags = words[pos + 16] & np.uint64(0xFFFFFFFF)
        ts = words[pos + 24]
        t = np.where(flags == 1, ts / 1e5, ts / 1e9) + self.start
        head = words[pos + head_size[run]]  # channel (2 bytes), flags, dlc, ID (4)
        can_id = head >> np.uint64(32)
        dlc = ((head >> np.uint64(24)) & np.uint64(0xFF)).astype(np.uint8)
        n = np.minimum(dlc, 8)
        data = words[pos + head_size[run] + 8] & _LOW_BYTES[n]
        remote = (head & np.uint64(0x800000)) != 0
        zeros = np.zeros(pos.size, np.bool_)
        return (
            pos, t, can_id & np.uint64(0x1FFFFFFF), (can_id & np.uint64(_MSG_EXT)) != 0,
            np.where(remote, dlc, n).astype(np.uint8), data.view(np.uint8).reshape(-1, 8),
            zeros, remote, np.zeros(pos.size, np.uint8),
            (head & np.uint64(0xFFFF)).astype(np.int64) - 1,
        )  # fmt: skip

    def _row_columns(self) -> tuple[NDArray[Any], ...] | None:
        """Positions and columns of the single objects."""
        if not self.rows:
            return None
        n = len(self.rows)
        width = 64 if any(len(r[5]) > 8 for r in self.rows) else 8
        data = np.frombuffer(
            b"".join(r[5].ljust(width, b"\0")[:width] for r in self.rows), np.uint8
        ).reshape(n, width)
        cols = list(zip(*self.rows, strict=True))
        return (
            np.array(cols[0], np.int64), np.array(cols[1], np.float64),
            np.array(cols[2], np.uint32), np.array(cols[3], np.bool_),
            np.array(cols[4], np.uint8), data, np.array(cols[6], np.bool_),
            np.array(cols[7], np.bool_), np.array(cols[8], np.uint8),
            np.array(cols[9], np.int64),
        )  # fmt: skip


def _blf_part(
    t: NDArray[np.float64],
    ids: NDArray[Any],
    ext: NDArray[np.bool_],
    dlc: NDArray[np.uint8],
    data: NDArray[np.uint8],
    error: NDArray[np.bool_],
    remote: NDArray[np.bool_],
    fd_flags: NDArray[np.uint8],
    chan: NDArray[np.int64],
) -> FrameArray:
    names, codes = _channel_codes(chan)
    fd = (fd_flags & _EDL) != 0
    return FrameArray(
        t=t.astype(np.float64),
        id=ids.astype(np.uint32),
        extended=ext,
        dlc=dlc,
        data=data,
        error=error,
        remote=remote,
        fd=fd,
        brs=fd & ((fd_flags & _BRS) != 0),
        esi=fd & ((fd_flags & _ESI) != 0),
        channel=codes,
        channels=tuple(str(c) for c in names),
    )


def _channel_codes(chan: NDArray[np.int64]) -> tuple[list[int], NDArray[np.uint16]]:
    """The distinct channel numbers, ascending, and each frame's index among them."""
    lo = int(chan.min())
    span = int(chan.max()) - lo + 1
    if span > 4096:
        names, codes = np.unique(chan, return_inverse=True)
        return names.tolist(), codes.reshape(-1).astype(np.uint16)
    seen = np.flatnonzero(np.bincount(chan - lo, minlength=span))
    lut = np.zeros(span, np.uint16)
    lut[seen] = np.arange(seen.size, dtype=np.uint16)
    return (seen + lo).tolist(), lut[chan - lo]


def _blf_objects(stream: bytes, objs: _BlfObjects, base: int, resync: bool = False) -> int:
    """Parse the complete objects of ``stream``; returns the offset of the first incomplete.

    Raises _BlfDamageError with the stream offset (plus ``base``) of a corrupt object.
    """
    size = len(stream)
    pos = 0
    if resync:  # after a skipped container: the stream may start inside an object
        pos = max(stream.find(b"LOBJ"), 0) if b"LOBJ" in stream else size
    while pos + 16 <= size:
        if stream[pos : pos + 4] != b"LOBJ":
            nxt = stream.find(b"LOBJ", pos, pos + 8)
            if nxt < 0:
                if pos + 8 > size:
                    return pos
                raise _BlfDamageError(base + pos, "corrupt BLF object (no LOBJ signature)")
            pos = nxt
            if pos + 16 > size:
                return pos
        _, hsize, version, osize, otype = _OBJ_BASE.unpack_from(stream, pos)
        if osize < 16 or version not in (1, 2) or hsize < 16 + (16 if version == 1 else 24):
            if osize >= 16 and version not in (1, 2):
                pos += osize  # unknown header version: skipped, as python-can does
                continue
            raise _BlfDamageError(base + pos, f"corrupt BLF object header (size {osize})")
        if pos + osize > size:
            return pos
        if otype in (_CAN_MESSAGE, _CAN_MESSAGE2) and osize == hsize + 16 and osize % 4 == 0:
            m = (size - pos) // osize  # the run: the objects with this one's header
            head = np.ndarray((m, 2), "<u8", stream, pos, (osize, 8))
            same = (head[:, 0] == head[0, 0]) & (head[:, 1] == head[0, 1])
            k = int(np.argmin(same)) or m  # same[0] is true: 0 means all are
            objs.run(pos, k, osize, version)
            pos += k * osize
            continue
        try:
            objs.single(stream, pos, version, otype, osize)
        except struct.error:
            raise _BlfDamageError(base + pos, f"corrupt BLF object of type {otype}") from None
        pos += osize
    return pos


_SCAN_BYTES: Final = 1 << 20  # block size of the search for the next object after damage


def _next_signature(f: BinaryIO, start: int, size: int) -> int:
    """Offset of the next ``LOBJ`` at or after ``start`` (``size`` if none), read in blocks."""
    pos = start
    while pos < size:
        f.seek(pos)
        block = f.read(_SCAN_BYTES)
        found = block.find(b"LOBJ")
        if found >= 0:
            return pos + found
        if len(block) < _SCAN_BYTES:
            break
        pos += len(block) - 3
    return size


def _inflate(body: bytes) -> tuple[bytes, str | None]:
    """The object stream of a log container's body, or why it cannot be trusted.

    The stream must inflate completely, to exactly the size the container header states.
    """
    try:
        method, usize = _CONTAINER.unpack_from(body)
    except struct.error:
        return b"", "log container header incomplete"
    payload = body[_CONTAINER.size :]
    if method == 0:
        chunk = payload
    elif method == 2:
        d = zlib.decompressobj()
        try:
            chunk = d.decompress(payload, MAX_BLF_OBJECT_BYTES)
        except zlib.error as exc:
            return b"", f"zlib error: {exc}"
        if d.unconsumed_tail:
            return b"", f"inflates to more than {MAX_BLF_OBJECT_BYTES} bytes (MAX_BLF_OBJECT_BYTES)"
        if not d.eof:
            return b"", "incomplete compressed data"
    else:
        return b"", f"unknown compression method {method}"
    if len(chunk) != usize:
        return b"", f"{len(chunk)} bytes of objects, the container header says {usize}"
    return chunk, None


def _checked_part(part: FrameArray) -> tuple[FrameArray, str | None]:
    """The valid frames of a parsed container up to the first invalid one, and its problem."""
    bad = bad_rows(part)
    if not bad.any():
        return part, None
    k = int(np.argmax(bad))
    what = message_problem(next(part.take(slice(k, k + 1)).messages()).msg)
    return part.take(slice(0, k)), what or "invalid frame"


def read_arrays(
    path: Path, tolerant: bool, stats: ReadStats, progress: Callable[[int, int], None] | None
) -> Iterator[FrameArray]:
    """Frames of a BLF file, one FrameArray per log container, read object by object.

    Only containers that inflate completely are parsed, and only their valid frames
    are yielded; after damage the reading resynchronises on the next ``LOBJ``.
    """
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise LogError(path, f"cannot open: {exc.strerror}", "byte offset 0") from None
    with f:
        yield from _blf_stream(f, path, tolerant, stats, progress)


def _blf_stream(
    f: BinaryIO,
    path: Path,
    tolerant: bool,
    stats: ReadStats,
    progress: Callable[[int, int], None] | None,
) -> Iterator[FrameArray]:
    """The body of :func:`read_arrays` on the open file ``f``."""
    size = os.fstat(f.fileno()).st_size
    head = f.read(_BLF_FILE_HEADER.size)
    if len(head) < _BLF_FILE_HEADER.size or head[:4] != b"LOGG":
        raise LogError(path, "not a BLF file (no LOGG header)", "byte offset 0")
    header = _BLF_FILE_HEADER.unpack_from(head)
    if not _BLF_FILE_HEADER.size <= header[1] <= size:
        raise LogError(path, f"corrupt BLF file header (header size {header[1]})", "byte offset 4")
    from can.io.blf import systemtime_to_timestamp

    start = systemtime_to_timestamp(header[14:22])
    pos = header[1]
    tail = b""
    tail_base = 0
    resync = False

    def damage(offset: int, what: str) -> None:
        if not tolerant:
            raise LogError(path, what, f"byte offset {offset}")
        stats.problem(f"byte offset {offset}: {what}")

    while pos < size:
        f.seek(pos)
        obj = f.read(16)
        if len(obj) < 16:
            damage(pos, f"truncated BLF file (incomplete object header, {len(obj)} bytes)")
            break
        sig, _, _, osize, otype = _OBJ_BASE.unpack_from(obj)
        if sig != b"LOBJ" or not 16 <= osize <= MAX_BLF_OBJECT_BYTES:
            what = (
                "corrupt BLF file (no LOBJ object where one must start)"
                if sig != b"LOBJ" or osize < 16
                else f"BLF object of {osize} bytes (MAX_BLF_OBJECT_BYTES {MAX_BLF_OBJECT_BYTES})"
            )
            damage(pos, what)
            pos, tail, resync = _next_signature(f, pos + 1, size), b"", True
            continue
        here, pos = pos, pos + osize + osize % 4
        truncated = here + osize > size
        if otype != _LOG_CONTAINER:
            if truncated:
                damage(here, "truncated BLF file (incomplete object)")
            continue
        body = f.read(osize - 16)
        problem: str | None
        if truncated:
            left = size - here
            chunk, problem = (
                b"",
                f"truncated BLF file (log container of {osize} bytes, {left} left)",
            )
        else:
            chunk, problem = _inflate(body)
        if problem is not None:
            what = problem if truncated else f"corrupt log container: {problem}"
            damage(here, what)
            tail, resync = b"", True
            continue
        objs = _BlfObjects(start)
        stream = tail + chunk
        try:
            used = _blf_objects(stream, objs, here, resync)
            bad = None
        except _BlfDamageError as exc:
            used, bad = len(stream), exc
        part, invalid = _checked_part(objs.result(np.frombuffer(stream, np.uint8)))
        stats.frames += len(part)
        if len(part):
            yield part
        if invalid is not None:
            damage(here, f"invalid frame in the log container: {invalid}")
            tail, resync = b"", True
        elif bad is not None:
            damage(here, f"corrupt BLF object in the log container ({bad.what})")
            tail, resync = b"", True
        else:
            tail, tail_base, resync = stream[used:], here, False
        if progress is not None:
            progress(min(pos, size), size)
    if len(tail) >= 16:
        damage(tail_base, "truncated BLF file (incomplete object at the end)")
    elif size < header[10]:
        damage(size, f"truncated BLF file (the header says {header[10]} bytes, {size} found)")


def write(path: str | os.PathLike[str], frames: Iterable[can.Message], channel: str) -> int:
    """Write a BLF file with python-can's writer; returns the frame count."""
    del channel  # BLF channels are numbers: python-can's writer takes the frames' own
    return write_messages(can.BLFWriter(str(path)), frames)
