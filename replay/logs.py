"""One reader API for every CAN log format tiremu handles.

:func:`read_log` yields :class:`LogFrame` objects from candump ``.log`` (own vectorised
parser), ``.asc``, ``.trc``, ``.csv`` (python-can's readers), ``.blf`` (own parser of
Vector's container format, byte offsets in errors, checked against python-can's reader
in the tests), ``.mf4`` (python-can's reader, needs asammdf) and ``.mcap`` (tiremu's
raw-frame recordings, via :mod:`replay.mcap_reader`). :func:`read_log_array` returns the
same frames as numpy arrays (:class:`FrameArray`) for bulk decoding.

Damage (a truncated or corrupt file) stops the reading with one :class:`LogError`
``"{path}: {what} at {position}"`` (``line N`` for text formats, ``byte offset N`` for
BLF, ``record N`` for MCAP, ``frame N`` for MF4) after every frame before it was
yielded; :func:`read_log_array` attaches those frames to the error as ``partial``. With
``tolerant=True`` damaged lines, containers and records are skipped and counted in
:class:`ReadStats`. A text log whose last line has no newline counts as truncated.

Every frame is checked before it is yielded (ID range per ID type, length per classic or
FD, a finite plausible timestamp: :mod:`replay.log_checks`); one that fails is damage.
Readers stream (lines, 8 MiB candump chunks, BLF objects, MCAP chunks), and the limits
of :mod:`replay.log_checks` (line length, BLF object size, frames per second of log
time) bound memory and work; exceeding one is an error naming it (docs/fuzzing.md).
"""

from __future__ import annotations

import contextlib
import gc
import importlib.util
import logging
import os
import re
import struct
import sys
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Final, TextIO

import can
import numpy as np
from numpy.typing import NDArray

from replay.log_checks import (
    MAX_BLF_OBJECT_BYTES,
    MAX_LINE_BYTES,
    RateLimit,
    bad_rows,
    frame_problem,
)

__all__ = [
    "SUPPORTED",
    "FrameArray",
    "LogError",
    "LogFrame",
    "ReadStats",
    "iter_log_arrays",
    "read_log",
    "read_log_array",
    "write_log",
]

SUPPORTED: Final = (".log", ".asc", ".blf", ".trc", ".csv", ".mf4", ".mcap")
WRITABLE: Final = (".log", ".asc", ".blf", ".trc", ".csv", ".mcap")

CAN_ERR_FLAG: Final = 0x20000000
_CHUNK_BYTES: Final = 8 << 20
_MAX_ERRORS: Final = 100  # problems kept in ReadStats.errors (all are counted)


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
        if len(self.errors) < _MAX_ERRORS:
            self.errors.append(text)


@dataclass
class FrameArray:
    """Frames as columns; ``dlc`` is the payload length in bytes, ``data`` zero padded.

    ``data`` has 8 columns, or 64 if any frame is longer than 8 bytes. ``channel`` indexes
    ``channels``. ``id`` of an error frame is its error class.
    """

    t: NDArray[np.float64]
    id: NDArray[np.uint32]
    extended: NDArray[np.bool_]
    dlc: NDArray[np.uint8]
    data: NDArray[np.uint8]
    error: NDArray[np.bool_]
    remote: NDArray[np.bool_]
    fd: NDArray[np.bool_]
    channel: NDArray[np.uint16]
    channels: tuple[str, ...] = ()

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
            self.channel[index],
            self.channels,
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
            channel=np.concatenate(codes),
            channels=tuple(channels),
        )

    @classmethod
    def from_messages(cls, frames: Iterable[LogFrame]) -> FrameArray:
        """Columns of python-can messages (slow path for the per-frame readers)."""
        t: list[float] = []
        ids: list[int] = []
        flags: list[tuple[bool, bool, bool, bool]] = []
        dlcs: list[int] = []
        payloads: list[bytes] = []
        chans: list[int] = []
        table: dict[str, int] = {}
        for f in frames:
            m = f.msg
            t.append(f.t_s)
            ids.append(m.arbitration_id)
            flags.append((m.is_extended_id, m.is_error_frame, m.is_remote_frame, m.is_fd))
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
        fl = np.array(flags, np.bool_).reshape(n, 4)
        return cls(
            t=np.array(t, np.float64),
            id=np.array(ids, np.uint32),
            extended=fl[:, 0].copy(),
            dlc=np.array(dlcs, np.uint8),
            data=data,
            error=fl[:, 1].copy(),
            remote=fl[:, 2].copy(),
            fd=fl[:, 3].copy(),
            channel=np.array(chans, np.uint16),
            channels=tuple(table),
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
                dlc=n,
                data=b"" if remote else self.data[i, :n].tobytes(),
                channel=channel,
                check=False,
            )
            yield LogFrame(float(self.t[i]), channel, msg)


# --------------------------------------------------------------------------- candump


def _lut(chars: bytes, values: Iterable[int]) -> NDArray[np.uint8]:
    table = np.full(256, 255, np.uint8)
    for c, v in zip(chars, values, strict=True):
        table[c] = v
    return table


_HEX: Final = _lut(b"0123456789abcdefABCDEF", [*range(16), *range(10, 16)])
_DEC: Final = _lut(b"0123456789", range(10))
_POW10: Final = 10 ** np.arange(19, dtype=np.int64)


_PAD: Final = 136  # bytes of padding on both sides of a chunk: every window stays inside


def _windows(buf: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """Zero-copy view: row i is the 128 bytes starting at padded position i."""
    return np.lib.stride_tricks.sliding_window_view(buf, 128)


def _gather(win: NDArray[np.uint8], start: NDArray[np.int64], width: int) -> NDArray[np.uint8]:
    """``width`` bytes from every (chunk) position ``start`` (a row copy per start)."""
    return win[start + _PAD, :width]


def _at(positions: NDArray[np.int64], j: NDArray[np.int64], k: int) -> NDArray[np.int64]:
    """positions[j + k], or a huge value where past the end."""
    big = np.iinfo(np.int64).max
    ext = np.concatenate([positions, np.full(k + 1, big, np.int64)])
    return ext[j + k]


def _digits(
    chars: NDArray[np.uint8],
    count: NDArray[np.int64],
    table: NDArray[np.uint8],
    base: int,
    ok: NDArray[np.bool_],
) -> NDArray[np.float64]:
    """Value of right-aligned digits (the last ``count`` columns of ``chars``), exact < 2**53."""
    width = chars.shape[1]
    lo, hi = (int(count.min()), int(count.max())) if count.size else (0, 0)
    if lo == hi:  # the usual case: one width for the whole chunk, no masks
        vals = table[chars[:, width - lo :]]
        ok &= ~np.any(vals == 255, axis=1)
        weights = float(base) ** np.arange(lo - 1, -1, -1, dtype=np.float64)
        return vals.astype(np.float64) @ weights
    vals = table[chars]
    mask = np.arange(width) >= (width - count)[:, None]
    ok &= ~np.any(mask & (vals == 255), axis=1)
    vals[~mask] = 0
    weights = float(base) ** np.arange(width - 1, -1, -1, dtype=np.float64)
    return vals.astype(np.float64) @ weights


@dataclass
class _Parsed:
    frames: FrameArray
    line: NDArray[np.int64]  # line number of every frame
    bad: NDArray[np.int64]  # line numbers of malformed lines


def _channel_codes(cbytes: NDArray[np.uint8]) -> tuple[NDArray[np.intp], tuple[str, ...]]:
    """Codes of the (zero padded, at most 16-byte) channel names and the name table."""
    m, k = cbytes.shape
    if k == 8 and cbytes.flags.c_contiguous:
        keys = [cbytes.view("<u8").ravel()]
    elif k <= 8:
        key = np.zeros(m, np.uint64)
        for j in range(k):
            key |= cbytes[:, j].astype(np.uint64) << np.uint64(8 * j)
        keys = [key]
    else:
        padded = np.zeros((m, 16), np.uint8)
        padded[:, :k] = cbytes
        words = padded.view("<u8")
        keys = [words[:, 0], words[:, 1]]
    codes = np.full(m, -1, np.intp)
    names: list[str] = []
    while len(names) < 8:  # a few channels: one pass each, no sort
        todo = np.flatnonzero(codes < 0)
        if not todo.size:
            return codes, tuple(names)
        first = todo[0]
        same = keys[0] == keys[0][first]
        for w in keys[1:]:
            same &= w == w[first]
        codes[same] = len(names)
        names.append(cbytes[first].tobytes().rstrip(b"\0").decode("ascii", "replace"))
    padded = np.zeros((m, 16), np.uint8)
    padded[:, :k] = cbytes
    table, inverse = np.unique(padded.view("S16").ravel(), return_inverse=True)
    return inverse.reshape(-1), tuple(n.decode("ascii", "replace") for n in table)


def _parse_general(buf: NDArray[np.uint8], line_numbers: NDArray[np.int64]) -> _Parsed:
    """Frames of complete candump lines of any layout (``buf`` ends with a newline).

    ``line_numbers``: the line number of every line of ``buf``.
    """
    pad = np.zeros(_PAD, np.uint8)
    win = _windows(np.concatenate([pad, buf, pad]))
    nl = np.flatnonzero(buf == 10)
    starts = np.empty_like(nl)
    starts[:1] = 0
    starts[1:] = nl[:-1] + 1
    ends = nl.copy()
    cr = (ends > starts) & (buf[np.maximum(ends - 1, 0)] == 13)
    ends[cr] -= 1
    lines = line_numbers
    keep = ends > starts  # empty lines are skipped, as by candump/canplayer
    starts, ends, lines = starts[keep], ends[keep], lines[keep]
    n = starts.shape[0]
    spaces = np.flatnonzero(buf == 32)
    js = np.searchsorted(spaces, starts)
    sp1, sp2, sp3, sp4 = (_at(spaces, js, k) for k in range(4))
    ok = (sp2 < ends) & (sp4 >= ends) & (buf[starts] == 40)
    has_dir = sp3 < ends
    tok_end = np.where(has_dir, sp3, ends)
    last = buf[np.maximum(ends - 1, 0)]
    ok &= ~has_dir | ((ends - sp3 == 2) & np.isin(last, np.frombuffer(b"RTrt", np.uint8)))
    sp1 = np.minimum(sp1, ends)
    sp2 = np.minimum(sp2, ends)
    ok &= buf[np.maximum(sp1 - 1, 0)] == 41
    # timestamp "(int.frac)"
    dots = np.flatnonzero(buf == 46)
    dot = np.minimum(_at(dots, np.searchsorted(dots, starts), 0), ends)
    ni = dot - starts - 1
    nf = sp1 - 2 - dot
    ok &= (ni >= 1) & (ni <= 10) & (nf >= 1) & (nf <= 9)
    ni, nf = np.clip(ni, 0, 10), np.clip(nf, 0, 9)
    whole = _digits(_gather(win, dot - 10, 10), ni, _DEC, 10, ok)
    frac = _digits(_gather(win, sp1 - 10, 9), nf, _DEC, 10, ok)  # the 9 bytes before ")"
    scale = _POW10[nf]
    t = (whole.astype(np.int64) * scale + frac.astype(np.int64)).astype(np.float64) / scale
    # channel name
    clen = sp2 - sp1 - 1
    ok &= (clen >= 1) & (clen <= 16)
    cbytes = _gather(win, sp1 + 1, 16)
    cbytes[np.arange(16) >= clen[:, None]] = 0
    chan, channels = _channel_codes(cbytes)
    # identifier
    hashes = np.flatnonzero(buf == 35)
    jh = np.searchsorted(hashes, sp2)
    h = np.minimum(_at(hashes, jh, 0), ends)
    ok &= h < tok_end
    idlen = np.clip(h - sp2 - 1, 0, 8)
    ok &= (h - sp2 - 1 >= 1) & (h - sp2 - 1 <= 8)
    raw_id = _digits(_gather(win, h - 8, 8), idlen, _HEX, 16, ok).astype(np.int64)
    extended = idlen > 3
    error = extended & (idlen == 8) & ((raw_id & CAN_ERR_FLAG) != 0)
    arb = np.where(error, raw_id & 0x1FFFFFFF, raw_id)
    ok &= (arb <= np.where(extended, 0x1FFFFFFF, 0x7FF)) & (raw_id >> 30 == 0)
    extended &= ~error
    # payload: "##F" marks FD (one flags digit), "R[dlc]" a remote frame
    after = _gather(win, h + 1, 3)
    fd = (h + 1 < tok_end) & (after[:, 0] == 35)
    ok &= ~fd | ((h + 2 < tok_end) & (_HEX[after[:, 1]] != 255))
    d0 = np.where(fd, h + 3, h + 1)
    c0 = np.where(fd, after[:, 2], after[:, 0])
    remote = (d0 < tok_end) & ((c0 == 82) | (c0 == 114))
    nchar = tok_end - d0
    rdlc = _DEC[buf[np.minimum(d0 + 1, buf.shape[0] - 1)]]
    ok &= ~remote | (nchar == 1) | ((nchar == 2) & (rdlc <= 8))
    ok &= remote | ((nchar >= 0) & (nchar % 2 == 0) & (nchar <= np.where(fd, 128, 16)))
    nbytes = np.where(remote, np.where(nchar == 2, rdlc, 0), nchar // 2)
    hexd = _HEX[_gather(win, d0, 16)]
    dmask = np.arange(16) < np.where(remote, 0, nchar)[:, None]
    ok &= ~np.any(dmask & (hexd == 255), axis=1)
    hexd[~dmask] = 0
    wide = np.flatnonzero(fd & ~remote & (nchar > 16))
    width = 64 if wide.size else 8
    payload = np.zeros((n, width), np.uint8)
    payload[:, :8] = (hexd[:, 0::2] << 4) | hexd[:, 1::2]
    if wide.size:
        whex = _HEX[_gather(win, d0[wide], 128)]
        wmask = np.arange(128) < nchar[wide, None]
        ok[wide[np.any(wmask & (whex == 255), axis=1)]] = False
        whex[~wmask] = 0
        payload[wide] = (whex[:, 0::2] << 4) | whex[:, 1::2]
    frames = FrameArray(
        t=t[ok],
        id=arb[ok].astype(np.uint32),
        extended=extended[ok],
        dlc=nbytes[ok].astype(np.uint8),
        data=payload[ok],
        error=error[ok],
        remote=remote[ok],
        fd=fd[ok],
        channel=chan[ok].astype(np.uint16),
        channels=channels,
    )
    return _Parsed(frames, lines[ok], lines[~ok])


# Fixed-layout fast path: most lines of a log share one layout (``(s.u) iface III#DD..``),
# so the lines of one length are a byte matrix whose fields are fixed columns.


@dataclass(frozen=True)
class _Layout:
    """Columns of the fields of a plain data-frame line ``(int.frac) chan ID#HEX``."""

    dot: int
    close: int  # ")"
    sp2: int  # the space before the ID
    hash: int


def _layout_of(line: bytes) -> _Layout | None:
    """The layout of one line if it is a plain data frame (no FD, remote, direction)."""
    dot, close = line.find(b"."), line.find(b")")
    sp2 = line.find(b" ", close + 2)
    hsh = line.find(b"#", sp2 + 1)
    if not (line[:1] == b"(" and 1 < dot < close and line[close + 1 : close + 2] == b" "):
        return None
    if not (close + 2 < sp2 < hsh and sp2 - close - 2 <= 16):
        return None
    whole, frac = line[1:dot], line[dot + 1 : close]
    ident, data = line[sp2 + 1 : hsh], line[hsh + 1 :]
    hexdigits = b"0123456789abcdefABCDEF"
    if not (whole.isdigit() and frac.isdigit() and len(whole) <= 10 and len(frac) <= 9):
        return None
    if not (1 <= len(ident) <= 8 and len(data) <= 16 and len(data) % 2 == 0):
        return None
    if any(c not in hexdigits for c in ident + data):
        return None
    return _Layout(dot, close, sp2, hsh)


def _u64(value: int) -> np.uint64:
    return np.uint64(value)


_BYTES_01: Final = _u64(0x0101010101010101)
_LANE8: Final = _u64(0x00FF00FF00FF00FF)
_LANE16: Final = _u64(0x0000FFFF0000FFFF)
_LANE32: Final = _u64(0xFFFFFFFF)
# _KEEP[k + 8]: a mask of the low k bytes of a word (k from -8 to 16, clipped to 0..8)
_KEEP: Final = np.array([(1 << (8 * min(max(k, 0), 8))) - 1 for k in range(-8, 17)], np.uint64)


def _swar_decimal(words: NDArray[np.uint64]) -> tuple[NDArray[np.uint64], NDArray[np.uint64]]:
    """Values of 8 ASCII decimal digits per little-endian word (first digit in the low byte),
    and a word that is non-zero where one of the 8 is not a digit."""
    x = words ^ (_BYTES_01 * _u64(0x30))
    bad = ((x + _BYTES_01 * _u64(0x76)) | x) & (_BYTES_01 * _u64(0x80))
    x = (x * _u64(10) + (x >> _u64(8))) & _LANE8
    x = (x * _u64(100) + (x >> _u64(16))) & _LANE16
    x = (x * _u64(10000) + (x >> _u64(32))) & _LANE32
    return x, bad


def _swar_hex(words: NDArray[np.uint64]) -> tuple[NDArray[np.uint64], NDArray[np.uint64]]:
    """Nibbles of 8 ASCII hex digits per word, and a word non-zero where one is not hex."""
    b80 = _BYTES_01 * _u64(0x80)
    low = words & ~b80  # bytes below 0x80: the comparisons below cannot carry
    lower = low | (_BYTES_01 * _u64(0x20))
    digit = (low + _BYTES_01 * _u64(0x50)) & ~(low + _BYTES_01 * _u64(0x46))
    letter = (lower + _BYTES_01 * _u64(0x1F)) & ~(lower + _BYTES_01 * _u64(0x19))
    bad = (words | ~(digit | letter)) & b80
    nib = (words & (_BYTES_01 * _u64(0x0F))) + _u64(9) * ((words >> _u64(6)) & _BYTES_01)
    return nib, bad


def _swar_hex_bytes(nibbles: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """8 nibbles per word (first in the low byte) to 4 bytes in the low half, in order."""
    x = ((nibbles & _LANE8) << _u64(4)) | ((nibbles >> _u64(8)) & _LANE8)
    x = (x | (x >> _u64(8))) & _LANE16
    out: NDArray[np.uint64] = (x | (x >> _u64(16))) & _LANE32
    return out


def _parse_fixed(
    rows: NDArray[np.uint8], nhex: NDArray[np.int64], lay: _Layout
) -> tuple[FrameArray, NDArray[np.bool_]]:
    """Frames of the lines (rows: their first bytes) that have layout ``lay``, and which
    rows do; ``nhex``: characters after the "#" of every line.

    The fields are copied into fixed slots (digits right aligned, padded with "0") that
    SWAR arithmetic on 64-bit words converts, 8 characters at a time.
    """
    m = rows.shape[0]
    ni, nf = lay.dot - 1, lay.close - lay.dot - 1
    idlen = lay.hash - lay.sp2 - 1
    clen = lay.sp2 - lay.close - 2
    ok = (rows[:, 0] == 40) & (rows[:, lay.dot] == 46) & (rows[:, lay.close] == 41)
    ok &= (rows[:, lay.close + 1] == 32) & (rows[:, lay.sp2] == 32) & (rows[:, lay.hash] == 35)
    dig = np.full((m, 32), 48, np.uint8)
    dig[:, 16 - ni : 16] = rows[:, 1 : lay.dot]
    dig[:, 32 - nf :] = rows[:, lay.dot + 1 : lay.close]
    values, bad = _swar_decimal(dig.view("<u8"))
    ok &= (bad[:, 0] | bad[:, 1] | bad[:, 2] | bad[:, 3]) == 0
    v = values.astype(np.int64)
    whole = v[:, 0] * 10**8 + v[:, 1]
    frac = v[:, 2] * 10**8 + v[:, 3]
    scale = 10**nf
    t = (whole * scale + frac).astype(np.float64) / float(scale)
    hx = np.full((m, 24), 48, np.uint8)
    hx[:, 8 - idlen : 8] = rows[:, lay.sp2 + 1 : lay.hash]
    avail = min(16, rows.shape[1] - lay.hash - 1)
    hx[:, 8 : 8 + avail] = rows[:, lay.hash + 1 : lay.hash + 1 + avail]
    ok &= (nhex >= 0) & (nhex <= avail) & (nhex % 2 == 0)
    n = np.clip(nhex, 0, 16)
    nib, bad = _swar_hex(hx.view("<u8"))
    ok &= (bad[:, 0] | (bad[:, 1] & _KEEP[n + 8]) | (bad[:, 2] & _KEEP[n])) == 0
    raw_id = _swar_hex_bytes(nib[:, 0]).byteswap().astype(np.int64) >> 32
    payload = _swar_hex_bytes(nib[:, 1]) | (_swar_hex_bytes(nib[:, 2]) << _u64(32))
    payload &= _KEEP[n // 2 + 8]  # the bytes past the line's payload
    if clen <= 8:
        chan = np.zeros((m, 8), np.uint8)
        chan[:, :clen] = rows[:, lay.close + 2 : lay.sp2]
        word = chan.view("<u8").ravel() ^ (_BYTES_01 * _u64(0x20))  # a space becomes 0
        ok &= ((word - _BYTES_01) & ~word & (_BYTES_01 * _u64(0x80))) == 0
    else:
        chan = np.ascontiguousarray(rows[:, lay.close + 2 : lay.sp2])
        ok &= ~np.any(chan == 32, axis=1)
    codes, channels = _channel_codes(chan)
    if idlen > 3:
        error = (raw_id & CAN_ERR_FLAG) != 0 if idlen == 8 else np.zeros(m, np.bool_)
        arb = np.where(error, raw_id & 0x1FFFFFFF, raw_id)
        ok &= (arb <= 0x1FFFFFFF) & (raw_id >> 30 == 0)
        extended = ~error
    else:
        error = np.zeros(m, np.bool_)
        arb = raw_id
        ok &= arb <= 0x7FF
        extended = np.zeros(m, np.bool_)
    frames = FrameArray(
        t=t,
        id=arb.astype(np.uint32),
        extended=extended,
        dlc=(n // 2).astype(np.uint8),
        data=payload.view(np.uint8).reshape(m, 8),
        error=error,
        remote=np.zeros(m, np.bool_),
        fd=np.zeros(m, np.bool_),
        channel=codes.astype(np.uint16),
        channels=channels,
    )
    return frames, ok


def _merge_channels(parts: list[FrameArray]) -> tuple[list[NDArray[np.uint16]], tuple[str, ...]]:
    """Channel codes of every part in one shared name table."""
    table: dict[str, int] = {}
    codes = []
    for p in parts:
        remap = np.array([table.setdefault(c, len(table)) for c in p.channels] or [0], np.uint16)
        codes.append(remap[p.channel])
    return codes, tuple(table)


_BLOCK_ROWS: Final = 16384  # lines converted at a time: the temporaries stay in the cache


def _parse_candump(data: bytes, line0: int) -> _Parsed:
    """Frames of complete candump lines (``data`` ends with a newline); line0 = lines before.

    Lines with the layout of a sampled plain data-frame line (up to three layouts) go
    through the fixed-layout path; the rest (and lines that do not fit) through
    :func:`_parse_general`.
    """
    buf = np.frombuffer(data, np.uint8)
    nl = np.flatnonzero(buf == 10)
    count = nl.shape[0]
    starts = np.empty_like(nl)
    starts[:1] = 0
    starts[1:] = nl[:-1] + 1
    lens = nl - starts
    numbers = line0 + 1 + np.arange(count, dtype=np.int64)
    fast: list[tuple[FrameArray, NDArray[np.intp]]] = []  # frames and their line indexes
    done = np.zeros(count, np.bool_)
    uniform = count > 0 and (nl[0] + 1) * count == buf.shape[0]
    tried: set[_Layout] = set()
    for attempt in range(3):
        if attempt == 0 and uniform:  # every line of one length: a zero-copy matrix
            todo = np.arange(count)
        else:
            todo = np.flatnonzero(~done)
            if todo.size < max(64, count // 64 if fast else 0):
                break
        lay = None
        for i in todo[:: max(1, todo.size // 8)][:8].tolist():
            lay = _layout_of(data[starts[i] : nl[i]])
            if lay is not None and lay not in tried:
                break
            lay = None
        if lay is None:
            break
        tried.add(lay)
        width = lay.hash + 17
        if attempt == 0 and uniform:
            sel = todo
            rows = buf.reshape(count, -1)
        else:
            ln = lens[todo]
            sel = todo[(ln > lay.hash) & (ln <= width) & (starts[todo] + width <= buf.size)]
            rows = np.lib.stride_tricks.sliding_window_view(buf, width)[starts[sel]]
        nhex = lens[sel] - lay.hash - 1
        blocks = [
            _parse_fixed(rows[b : b + _BLOCK_ROWS], nhex[b : b + _BLOCK_ROWS], lay)
            for b in range(0, sel.shape[0], _BLOCK_ROWS)
        ]
        ok = np.concatenate([k for _, k in blocks]) if blocks else np.zeros(0, np.bool_)
        frames = FrameArray.concat([f for f, _ in blocks])
        if not ok.all():
            frames = frames.take(ok)
            sel = sel[ok]
        fast.append((frames, sel))
        done[sel] = True
    if not fast:
        return _parse_general(buf, numbers)
    rest = np.flatnonzero(~done)
    parts = [f for f, _ in fast]
    where = [i for _, i in fast]
    bad = np.empty(0, np.int64)
    dropped = np.empty(0, np.intp)  # lines without a frame (empty or malformed)
    if rest.size:
        size = lens[rest] + 1
        ends = np.cumsum(size)
        take = np.repeat(starts[rest] - (ends - size), size) + np.arange(int(ends[-1]))
        slow = _parse_general(buf[take], numbers[rest])
        parts.append(slow.frames)
        where.append(slow.line - line0 - 1)
        bad = slow.bad
        dropped = rest[~np.isin(rest, where[-1])]
    if len(parts) == 1:
        return _Parsed(parts[0], numbers[where[0]], bad)
    codes, channels = _merge_channels(parts)
    n = count - dropped.shape[0]
    out = FrameArray.empty(max(p.data.shape[1] for p in parts))
    cols = {
        name: np.zeros((n, *getattr(out, name).shape[1:]), getattr(out, name).dtype)
        for name in ("t", "id", "extended", "dlc", "data", "error", "remote", "fd", "channel")
    }
    line = np.empty(n, np.int64)
    for p, w, c in zip(parts, where, codes, strict=True):
        pos = w - np.searchsorted(dropped, w)
        line[pos] = numbers[w]
        for name, col in cols.items():
            src = c if name == "channel" else getattr(p, name)
            if name == "data":
                col[pos, : src.shape[1]] = src
            else:
                col[pos] = src
    return _Parsed(FrameArray(**cols, channels=channels), line, bad)


def _candump_chunks(
    path: Path, tolerant: bool, stats: ReadStats, progress: Callable[[int, int], None] | None
) -> Iterator[FrameArray]:
    """Parsed chunks of a candump log; raises LogError (strict) after the good part."""
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise LogError(path, f"cannot open: {exc.strerror}", "byte offset 0") from None
    with f:
        size = os.fstat(f.fileno()).st_size
        lines_before = 0
        rest = b""
        done = 0
        while True:
            block = f.read(_CHUNK_BYTES)
            data = rest + block
            if not block:
                if data.strip():
                    where = f"line {lines_before + 1}"
                    text = f"truncated (last line has no newline: {data[:60]!r})"
                    if not tolerant:
                        raise LogError(path, text, where)
                    stats.problem(f"{where}: {text}")
                return
            cut = data.rfind(b"\n") + 1
            data, rest = data[:cut], data[cut:]
            if len(rest) > MAX_LINE_BYTES:
                long_line = lines_before + data.count(b"\n") + 1
                what = f"line longer than {MAX_LINE_BYTES} bytes (MAX_LINE_BYTES)"
                raise LogError(path, what, f"line {long_line}")
            if not data:
                continue
            parsed = _parse_candump(data, lines_before)
            done += len(data)
            if parsed.bad.size:
                first = int(parsed.bad[0])
                if not tolerant:
                    good = parsed.frames.take(parsed.line < first)
                    stats.frames += len(good)
                    if len(good):
                        yield good
                    line = data.split(b"\n")[first - lines_before - 1]
                    raise LogError(path, f"malformed candump line {line[:60]!r}", f"line {first}")
                for b in parsed.bad:
                    line = (
                        data.split(b"\n")[int(b) - lines_before - 1]
                        if len(stats.errors) < 5
                        else b""
                    )
                    stats.problem(f"line {int(b)}: malformed candump line {line[:60]!r}")
            lines_before += data.count(b"\n")
            stats.frames += len(parsed.frames)
            if progress is not None:
                progress(done, size)
            yield parsed.frames


def write_candump(path: str | os.PathLike[str], frames: Iterable[can.Message], channel: str) -> int:
    """Write a candump ``.log`` (``(sec.usec) iface ID#DATA``); returns the frame count."""
    n = 0
    out: list[str] = []
    with open(path, "w", encoding="ascii", newline="\n") as f:
        for m in frames:
            ch = channel if m.channel is None else str(m.channel)
            if ch.isdigit():
                ch = f"can{ch}"
            if m.is_error_frame:
                ident = f"{CAN_ERR_FLAG | (m.arbitration_id & 0x1FFFFFFF):08X}"
            elif m.is_extended_id:
                ident = f"{m.arbitration_id:08X}"
            else:
                ident = f"{m.arbitration_id:03X}"
            if m.is_remote_frame:
                body = "R" if not m.dlc else f"R{m.dlc}"
            elif m.is_fd:
                flags = (1 if m.bitrate_switch else 0) | (2 if m.error_state_indicator else 0)
                body = f"#{flags:X}{bytes(m.data).hex().upper()}"
            else:
                body = bytes(m.data).hex().upper()
            out.append(f"({m.timestamp or 0.0:.6f}) {ch} {ident}#{body}\n")
            n += 1
            if len(out) >= 65536:
                f.write("".join(out))
                out.clear()
        f.write("".join(out))
    return n


# --------------------------------------------------------------------------- BLF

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
_DLC2LEN: Final = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


class _BlfDamageError(Exception):
    def __init__(self, offset: int, what: str) -> None:
        super().__init__(what)
        self.offset = offset
        self.what = what


class _BlfObjects:
    """Accumulates parsed objects of the uncompressed BLF stream as columns."""

    def __init__(self, start_ts: float) -> None:
        self.start = start_ts
        self.parts: list[FrameArray] = []
        self.rows: list[tuple[float, int, bool, int, bytes, bool, bool, bool, int]] = []

    def flush_rows(self) -> None:
        if not self.rows:
            return
        n = len(self.rows)
        width = 64 if any(len(r[4]) > 8 for r in self.rows) else 8
        data = np.frombuffer(
            b"".join(r[4].ljust(width, b"\0")[:width] for r in self.rows), np.uint8
        ).reshape(n, width)
        cols = list(zip(*self.rows, strict=True))
        self.parts.append(
            _blf_part(
                np.array(cols[0], np.float64),
                np.array(cols[1], np.uint32),
                np.array(cols[2], np.bool_),
                np.array(cols[3], np.uint8),
                data,
                np.array(cols[5], np.bool_),
                np.array(cols[6], np.bool_),
                np.array(cols[7], np.bool_),
                np.array(cols[8], np.int64),
            )
        )
        self.rows.clear()

    def run(self, block: NDArray[np.uint8], version: int) -> None:
        """A run of equal-sized CAN_MESSAGE objects (rows of ``block``)."""
        self.flush_rows()
        h = 32 if version == 1 else 40
        flags = np.ascontiguousarray(block[:, 16:20]).view("<u4").ravel()
        ts = np.ascontiguousarray(block[:, 24:32]).view("<u8").ravel()
        t = np.where(flags == 1, ts / 1e5, ts / 1e9) + self.start
        chan = np.ascontiguousarray(block[:, h : h + 2]).view("<u2").ravel().astype(np.int64) - 1
        mflags = block[:, h + 2]
        dlc = block[:, h + 3]
        can_id = np.ascontiguousarray(block[:, h + 4 : h + 8]).view("<u4").ravel()
        data = block[:, h + 8 : h + 16].copy()
        n = np.minimum(dlc, 8)
        data[np.arange(8) >= n[:, None]] = 0
        remote = (mflags & 0x80) != 0
        self.parts.append(
            _blf_part(
                t,
                can_id & 0x1FFFFFFF,
                (can_id & _MSG_EXT) != 0,
                np.where(remote, dlc, n).astype(np.uint8),
                data,
                np.zeros(len(t), np.bool_),
                remote,
                np.zeros(len(t), np.bool_),
                chan,
            )
        )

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
                (t, cid & 0x1FFFFFFF, bool(cid & _MSG_EXT), dlc if remote else min(dlc, 8),
                 data[:dlc], False, remote, False, ch - 1)
            )  # fmt: skip
        elif otype == _CAN_ERROR_EXT:
            m = _CAN_ERR_EXT.unpack_from(stream, p)
            dlc = min(m[5], 8)
            self.rows.append(
                (t, m[7] & 0x1FFFFFFF, bool(m[7] & _MSG_EXT), dlc, m[9][:dlc], True, False,
                 False, m[0] - 1)
            )  # fmt: skip
        elif otype == _CAN_FD_MESSAGE:
            ch, fl, dlc, cid, _, _, fdf, valid, data = _CAN_FD.unpack_from(stream, p)
            remote = bool(fl & 0x80)
            n = min(valid, 64)
            self.rows.append(
                (t, cid & 0x1FFFFFFF, bool(cid & _MSG_EXT), _DLC2LEN[dlc & 15] if remote else n,
                 data[:n], False, remote, bool(fdf & 1), ch - 1)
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
                (t, cid & 0x1FFFFFFF, bool(cid & _MSG_EXT),
                 _DLC2LEN[dlc & 15] if remote else len(data), data, False, remote,
                 bool(fdf & 0x1000), ch - 1)
            )  # fmt: skip

    def result(self) -> FrameArray:
        self.flush_rows()
        return FrameArray.concat(self.parts)


def _blf_part(
    t: NDArray[np.float64],
    ids: NDArray[Any],
    ext: NDArray[np.bool_],
    dlc: NDArray[np.uint8],
    data: NDArray[np.uint8],
    error: NDArray[np.bool_],
    remote: NDArray[np.bool_],
    fd: NDArray[np.bool_],
    chan: NDArray[np.int64],
) -> FrameArray:
    names, codes = np.unique(chan, return_inverse=True)
    return FrameArray(
        t=t.astype(np.float64),
        id=ids.astype(np.uint32),
        extended=ext,
        dlc=dlc,
        data=data,
        error=error,
        remote=remote,
        fd=fd,
        channel=codes.reshape(-1).astype(np.uint16),
        channels=tuple(str(int(c)) for c in names),
    )


def _blf_objects(stream: bytes, objs: _BlfObjects, base: int, resync: bool = False) -> int:
    """Parse the complete objects of ``stream``; returns the offset of the first incomplete.

    Raises _BlfDamageError with the stream offset (plus ``base``) of a corrupt object.
    """
    arr = np.frombuffer(stream, np.uint8)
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
            m = (size - pos) // osize
            block = arr[pos : pos + m * osize].reshape(m, osize)
            same = np.all(block[:, :16] == block[0, :16], axis=1)
            k = int(m if same.all() else np.argmin(same))
            objs.run(block[:k], version)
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
    bad = bad_rows(part.t, part.id, part.extended, part.error, part.remote, part.fd, part.dlc)
    if not bad.any():
        return part, None
    k = int(np.argmax(bad))
    what = _message_problem(next(part.take(slice(k, k + 1)).messages()).msg)
    return part.take(slice(0, k)), what or "invalid frame"


def _blf_array(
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
    """The body of :func:`_blf_array` on the open file ``f``."""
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
        part, invalid = _checked_part(objs.result())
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


# --------------------------------------------------------------------------- python-can text


def _message_problem(msg: can.Message) -> str | None:
    """Why a python-can message may not be emitted (replay.log_checks), or ``None``."""
    n = 0 if msg.data is None else len(msg.data)
    return frame_problem(
        float(msg.timestamp), msg.arbitration_id, msg.is_extended_id, msg.is_error_frame,
        msg.is_remote_frame, msg.is_fd, msg.dlc, n,
    )  # fmt: skip


class _Lines:
    """Lines of a text log for python-can's readers, read only as they are asked for.

    Counts lines, refuses one longer than MAX_LINE_BYTES, stops at a last line without a
    newline (``truncated``), and keeps the lines handed out that ``ignored`` does not
    accept (``suspect``) until the caller accounts for them: a frame line must give a
    frame. ``prefix`` (the header lines) is handed out first, uncounted.
    """

    def __init__(
        self,
        f: TextIO,
        path: Path,
        ignored: Callable[[int, str], bool],
        line: int = 0,
        prefix: list[str] | None = None,
    ) -> None:
        self.f = f
        self.path = path
        self.ignored = ignored
        self.prefix = list(prefix or [])
        self.current = line  # line number (1-based) of the line handed out last
        self.truncated = False
        self.suspect: list[tuple[int, str]] = []
        self.header: list[str] = []  # the first lines, for a restarted reader
        self.last = ""  # the last line that is not blank

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        if self.prefix:
            return self.prefix.pop(0)
        line = self.f.readline(MAX_LINE_BYTES + 1)
        if not line:
            raise StopIteration
        self.current += 1
        if len(line) > MAX_LINE_BYTES:
            raise LogError(
                self.path, f"line longer than {MAX_LINE_BYTES} characters (MAX_LINE_BYTES)",
                f"line {self.current}",
            )  # fmt: skip
        if line.endswith("\r\n"):
            line = line[:-2] + "\n"
        elif line.endswith("\r"):
            line = line[:-1] + "\n"  # a CR line end
        if not line.endswith("\n"):
            if line.strip():
                self.truncated = True
                raise StopIteration
            line += "\n"
        if line.strip():
            self.last = line
        if len(self.header) < _HEADER_LINES:
            self.header.append(line)
        if not self.ignored(self.current, line):
            self.suspect.append((self.current, line))
        return line

    def readline(self) -> str:
        return next(self, "")

    def close(self) -> None:
        pass


_HEADER_LINES: Final = 64  # header lines handed again to a reader restarted after damage
_ASC_KEYWORDS: Final = (
    "//", "date", "base", "internal events", "no internal events", "begin triggerblock",
    "end triggerblock",
)  # fmt: skip
_ASC_TIME: Final = re.compile(r"\d+\.\d+\s")
# a frame line: "CANFD" or "ErrorFrame" after the time, or any channel and ID then Rx/Tx
# (so "1x 101 Rx" is one python-can would pass over; "1 J1939TP FEEBp 6 0 0 - Rx" is not)
_ASC_FRAME: Final = re.compile(
    r"\d+\.\d+\s+(CANFD\s|\S+\s+ErrorFrame\b|\S+\s+\S+\s+(Rx|Tx)(\s|$))", re.I
)


def _asc_ignored(number: int, line: str) -> bool:
    """True for lines python-can's ASC reader may skip (events, comments, headers)."""
    del number
    s = line.strip()
    if not s or s.lower().startswith(_ASC_KEYWORDS):
        return True
    return bool(_ASC_TIME.match(s)) and not _ASC_FRAME.match(s)


def _trc_ignored(number: int, line: str) -> bool:
    del number
    s = line.strip()
    return not s or s.startswith(";")


def _csv_ignored(number: int, line: str) -> bool:
    return number == 1 or not line.strip()  # line 1: the column names


_IGNORED: Final[dict[str, Callable[[int, str], bool]]] = {
    ".asc": _asc_ignored,
    ".trc": _trc_ignored,
    ".csv": _csv_ignored,
}


def _text_frames(
    path: Path, reader_cls: Any, tolerant: bool, stats: ReadStats
) -> Iterator[LogFrame]:
    """Frames from a python-can text reader, read line by line (bounded memory).

    Every frame is checked (:func:`replay.log_checks.frame_problem`); a line that is
    neither ignorable nor gave a frame is damage; an ASC file must end with its
    "End TriggerBlock" line.
    """
    try:
        f = open(path, encoding="utf-8", errors="replace", newline="")  # noqa: SIM115
    except OSError as exc:
        raise LogError(path, f"cannot open: {exc.strerror}", "line 1") from None
    kind = path.suffix[1:].upper()
    asc = path.suffix.lower() == ".asc"
    ignored = _IGNORED[path.suffix.lower()]

    def damage(number: int, what: str) -> None:
        if not tolerant:
            raise LogError(path, what, f"line {number}")
        stats.problem(f"line {number}: {what}")

    def unread(lines: list[tuple[int, str]]) -> None:
        for number, text in lines:
            damage(number, f"unreadable {kind} line {text.strip()[:60]!r}")
        lines.clear()

    with f:
        feed = _Lines(f, path, ignored)
        header: list[str] = []
        restarted_at = -1
        while True:
            try:
                for msg in reader_cls(feed):
                    if not header:
                        header = feed.header[: feed.current - 1] or [""]
                    own = feed.suspect
                    if own and own[-1][0] == feed.current:
                        own.pop()
                    unread(own)
                    problem = _message_problem(msg)
                    if problem is not None:
                        damage(feed.current, f"bad {kind} frame: {problem}")
                        continue
                    stats.frames += 1
                    ch = None if msg.channel is None else str(msg.channel)
                    yield LogFrame(float(msg.timestamp), ch, msg)
            except LogError:
                raise
            except Exception as exc:
                where = max(feed.current, 1)
                what = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                if not tolerant or feed.current == restarted_at:  # no progress: give up
                    raise LogError(
                        path, f"unreadable {kind} line ({what})", f"line {where}"
                    ) from None
                own = feed.suspect
                if own and own[-1][0] == feed.current:
                    own.pop()
                unread(own)
                stats.problem(f"line {where}: unreadable {kind} line ({what})")
                restarted_at = feed.current
                feed = _Lines(f, path, ignored, feed.current, header or feed.header[:-1])
                continue
            unread(feed.suspect)
            if feed.truncated:
                damage(feed.current, "truncated (last line has no newline)")
            elif asc and not feed.last.strip().lower().startswith("end triggerblock"):
                damage(feed.current, "truncated ASC file (no End TriggerBlock line)")
            return


# --------------------------------------------------------------------------- MF4, MCAP


def _mf4_frames(path: Path, tolerant: bool, stats: ReadStats) -> Iterator[LogFrame]:
    if importlib.util.find_spec("asammdf") is None:
        raise LogError(path, "reading MF4 needs asammdf (pip install 'tiremu[mf4]')", "frame 0")
    from can.io.mf4 import MF4Reader

    with _quiet_asammdf():
        yield from _mf4_messages(MF4Reader, path, tolerant, stats)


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
            problem = _message_problem(msg)
            if problem is not None:
                if not tolerant:
                    raise LogError(path, f"bad MF4 frame: {problem}", f"frame {n}")
                stats.problem(f"frame {n}: bad MF4 frame: {problem}")
                continue
            stats.frames += 1
            ch = None if msg.channel is None else str(msg.channel)
            yield LogFrame(float(msg.timestamp), ch, msg)
    except LogError:
        raise
    except Exception as exc:
        failure = f"unreadable MF4 file ({type(exc).__name__}: {exc})"
    if failure is not None:
        gc.collect()
        if not tolerant:
            raise LogError(path, failure, f"frame {n + 1}")
        stats.problem(f"frame {n + 1}: {failure}")


_MCAP_OFFSET: Final = re.compile(r" at byte offset (\d+)")


def _mcap_frames(
    path: Path, tolerant: bool, stats: ReadStats, include_tx: bool
) -> Iterator[LogFrame]:
    from daemon import mcap_format as fmt
    from replay.mcap_reader import RecordingError, read_records

    reader = read_records(path, tolerant=tolerant)
    n = 0
    try:
        for record in reader:
            n += 1
            parsed = fmt.parse_can_topic(record.topic)
            if parsed is None or (parsed[1] and not include_tx):
                continue
            try:
                msg, t_mono = fmt.frame_from_record(record.data, record.log_time, tx=parsed[1])
                problem = _message_problem(msg)
                if problem is not None:
                    raise ValueError(problem)
            except ValueError as exc:
                what = f"bad frame on {record.topic} ({exc})"
                if not tolerant:
                    raise LogError(path, what, f"record {n}") from None
                stats.problem(f"record {n}: {what}")
                continue
            stats.frames += 1
            yield LogFrame(record.log_time / 1e9, parsed[0], msg, t_mono, record.sequence)
    except RecordingError as exc:
        text = str(exc)
        prefix = f"{os.fspath(path)}: "
        text = text[len(prefix) :] if text.startswith(prefix) else text
        found = _MCAP_OFFSET.search(text)
        if found:
            text = text.replace(found.group(0), f" (byte offset {found.group(1)})", 1)
        raise LogError(path, text, f"record {n + 1}") from None
    finally:
        rs = reader.stats
        lost = rs.skipped_chunks + rs.bad_messages + (rs.truncated_at is not None)
        if tolerant and lost:
            stats.skipped += lost
            stats.errors.extend(rs.problems[: max(0, _MAX_ERRORS - len(stats.errors))])


# --------------------------------------------------------------------------- public API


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


def _text_reader(suffix: str) -> Any:
    if suffix == ".asc":
        return lambda f: can.ASCReader(f, relative_timestamp=False)
    return {".trc": can.TRCReader, ".csv": can.CSVReader}[suffix]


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
    """The frames of a log in file order; see the module docstring for errors.

    ``include_tx`` adds the ``/can/<bus>/tx`` frames of an MCAP recording.
    """
    p = Path(path)
    suffix = _suffix(p, SUPPORTED)
    st = stats if stats is not None else ReadStats()
    if suffix in (".log", ".blf"):
        for part in _limited_arrays(p, _array_parts(p, suffix, tolerant, st, None)):
            yield from part.messages()
    elif suffix == ".mcap":
        yield from _limited_frames(p, _mcap_frames(p, tolerant, st, include_tx))
    elif suffix == ".mf4":
        yield from _limited_frames(p, _mf4_frames(p, tolerant, st))
    else:
        yield from _limited_frames(p, _text_frames(p, _text_reader(suffix), tolerant, st))


def _array_parts(
    path: Path,
    suffix: str,
    tolerant: bool,
    stats: ReadStats,
    progress: Callable[[int, int], None] | None,
) -> Iterator[FrameArray]:
    """The chunks (candump) or containers (BLF) of a log read as columns."""
    if suffix == ".log":
        return _candump_chunks(path, tolerant, stats, progress)
    return _blf_array(path, tolerant, stats, progress)


_BATCH_FRAMES: Final = 1 << 17
_MESSAGES: Final = 4096  # python-can messages held before they become columns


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
    if suffix == ".log":
        yield from _limited_arrays(p, _candump_chunks(p, tolerant, st, progress))
        return
    pending: list[FrameArray] = []
    size = 0
    try:
        if suffix == ".blf":
            for part in _limited_arrays(p, _blf_array(p, tolerant, st, progress)):
                pending.append(part)
                size += len(part)
                if size >= batch:
                    yield FrameArray.concat(pending)
                    pending, size = [], 0
        else:
            frames: list[LogFrame] = []  # python-can messages: columns every _MESSAGES
            try:
                for frame in read_log(p, tolerant=tolerant, stats=st, include_tx=include_tx):
                    frames.append(frame)
                    if len(frames) >= _MESSAGES:
                        pending.append(FrameArray.from_messages(frames))
                        size += len(frames)
                        frames = []
                    if size >= batch:
                        yield FrameArray.concat(pending)
                        pending, size = [], 0
            finally:
                if frames:
                    pending.append(FrameArray.from_messages(frames))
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
    """All frames of a log as columns (fast for candump and BLF).

    On damage (strict) the :class:`LogError` carries the frames before it as ``partial``.
    ``progress(done, total)`` is called with bytes read (candump, BLF) as reading goes.
    """
    p = Path(path)
    suffix = _suffix(p, SUPPORTED)
    st = stats if stats is not None else ReadStats()
    parts: list[FrameArray] = []
    frames: list[LogFrame] = []
    try:
        if suffix in (".log", ".blf"):
            for part in _limited_arrays(p, _array_parts(p, suffix, tolerant, st, progress)):
                parts.append(part)
        else:
            for frame in read_log(p, tolerant=tolerant, stats=st, include_tx=include_tx):
                frames.append(frame)
            parts.append(FrameArray.from_messages(frames))
    except LogError as exc:
        if frames:
            parts.append(FrameArray.from_messages(frames))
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
    suffix = _suffix(p, WRITABLE)
    if suffix == ".log":
        return write_candump(p, frames, channel)
    if suffix == ".mcap":
        return _write_mcap(p, frames, channel)
    writers: dict[str, Any] = {
        ".asc": can.ASCWriter,
        ".blf": can.BLFWriter,
        ".csv": can.CSVWriter,
        ".trc": can.TRCWriter,
    }
    n = 0
    writer = writers[suffix](str(p))
    try:
        for m in frames:
            writer.on_message_received(m)
            n += 1
    finally:
        writer.stop()
    return n


def _write_mcap(path: Path, frames: Iterable[can.Message], channel: str) -> int:
    from mcap.writer import Writer

    from daemon import mcap_format as fmt

    n = 0
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=256 << 10)
        w.start(profile="", library="tiremu replay.logs")
        schema = w.register_schema(
            fmt.CAN_FRAME_SCHEMA_NAME,
            fmt.SCHEMA_ENCODING,
            fmt.schema_bytes(fmt.CAN_FRAME_SCHEMA_NAME),
        )
        chans: dict[str, int] = {}
        for m in frames:
            bus = channel if m.channel is None else str(m.channel)
            if bus not in chans:
                chans[bus] = w.register_channel(fmt.can_topic(bus), fmt.MESSAGE_ENCODING, schema)
            t_ns = round((m.timestamp or 0.0) * 1e9)
            data = fmt.frame_json(
                bus, m.arbitration_id, m.is_extended_id, m.is_fd, m.is_remote_frame,
                m.is_error_frame, m.dlc, bytes(m.data), None,
            )  # fmt: skip
            w.add_message(chans[bus], log_time=t_ns, data=data, publish_time=t_ns, sequence=n)
            n += 1
        w.finish()  # type: ignore[no-untyped-call]
    return n
