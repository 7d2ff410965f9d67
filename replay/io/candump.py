"""candump ``.log`` files (``(sec.usec) iface ID#DATA``): a vectorised reader and the writer.

The reader parses 8 MiB chunks as numpy byte arrays: lines of a sampled plain layout go
through a fixed-column SWAR path, the rest through a general parser; both give the same
frames (checked in the tests). A malformed line, or one whose time is over
MAX_TIMESTAMP_S (replay/io/checks.py), is damage at its line number.
"""

from __future__ import annotations

import itertools
import os
import re
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import can
import numpy as np
from numpy.typing import NDArray

from tiremu.replay.io.checks import MAX_LINE_BYTES, MAX_TIMESTAMP_S, frame_problem
from tiremu.replay.io.frames import COLUMNS, FrameArray, LogError, ReadStats

__all__ = ["CANFD_BRS", "CANFD_ESI", "CAN_ERR_FLAG", "candump_line", "read_arrays", "write"]

CAN_ERR_FLAG: Final = 0x20000000  # the ID bit of an error frame (linux/can.h)
CANFD_BRS: Final = 0x01  # the flags digit after "##": bit-rate switch
CANFD_ESI: Final = 0x02  # error state indicator
_CHUNK_BYTES: Final = 8 << 20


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
) -> NDArray[np.int64]:
    """Value of right-aligned digits (the last ``count`` columns of ``chars``; at most 10
    decimal or 8 hex digits, exact in int64).

    Integer Horner steps, one per column: a matrix product would wake BLAS threads,
    which then spin for a while, costing more CPU than the product itself.
    """
    width = chars.shape[1]
    lo, hi = (int(count.min()), int(count.max())) if count.size else (0, 0)
    if lo == hi:  # the usual case: one width for the whole chunk, no masks
        vals = table[chars[:, width - lo :]]
        ok &= ~np.any(vals == 255, axis=1)
    else:
        vals = table[chars]
        mask = np.arange(width) >= (width - count)[:, None]
        ok &= ~np.any(mask & (vals == 255), axis=1)
        vals[~mask] = 0
    out = np.zeros(chars.shape[0], np.int64)
    for column in vals.T:
        out *= base
        out += column
    return out


@dataclass
class _Parsed:
    frames: FrameArray
    line: NDArray[np.int64]  # line number of every frame
    bad: NDArray[np.int64]  # line numbers of malformed lines
    lines: int = 0  # lines parsed


def _channel_codes(cbytes: NDArray[np.uint8]) -> tuple[NDArray[np.uint16], tuple[str, ...]]:
    """Codes of the (zero padded, at most 16-byte) channel names and the name table: in
    the order of first appearance, or sorted for more than 7 names."""
    m, k = cbytes.shape
    if not m:
        return np.zeros(0, np.uint16), ()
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
    codes = np.zeros(m, np.uint16)
    names: list[str] = []
    seen = np.zeros(m, np.bool_)
    first = 0
    while len(names) < 7:  # up to 7 channels: one pass each, no sort
        same = keys[0] == keys[0][first]
        for w in keys[1:]:
            same &= w == w[first]
        if names:
            codes[same] = len(names)
        seen |= same
        names.append(cbytes[first].tobytes().rstrip(b"\0").decode("ascii", "replace"))
        first = int(np.argmin(seen))
        if seen[first]:
            return codes, tuple(names)
    padded = np.zeros((m, 16), np.uint8)
    padded[:, :k] = cbytes
    table, inverse = np.unique(padded.view("S16").ravel(), return_inverse=True)
    return inverse.reshape(-1).astype(np.uint16), tuple(n.decode("ascii", "replace") for n in table)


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
    ok &= whole <= MAX_TIMESTAMP_S  # a later time is damage (replay/io/checks.py); below it
    # whole * 10**9 + frac fits int64 (9.2e18 < 2**63), above it the product would wrap
    t = (whole * scale + frac).astype(np.float64) / scale
    ok &= t <= MAX_TIMESTAMP_S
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
    raw_id = _digits(_gather(win, h - 8, 8), idlen, _HEX, 16, ok)
    extended = idlen > 3
    error = extended & (idlen == 8) & ((raw_id & CAN_ERR_FLAG) != 0)
    arb = np.where(error, raw_id & 0x1FFFFFFF, raw_id)
    ok &= (arb <= np.where(extended, 0x1FFFFFFF, 0x7FF)) & (raw_id >> 30 == 0)
    extended &= ~error
    # payload: "##F" marks FD (F: one flags digit, CANFD_BRS | CANFD_ESI), "R[dlc]" a remote frame
    after = _gather(win, h + 1, 3)
    fd = (h + 1 < tok_end) & (after[:, 0] == 35)
    flags = _HEX[after[:, 1]]
    ok &= ~fd | ((h + 2 < tok_end) & (flags != 255))
    brs = fd & ((flags & CANFD_BRS) != 0)
    esi = fd & ((flags & CANFD_ESI) != 0)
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
        brs=brs[ok],
        esi=esi[ok],
        channel=chan[ok],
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


def _layout_of(line: bytes | bytearray) -> _Layout | None:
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


def _bytes(value: int) -> np.uint64:
    """A word with ``value`` in each of its 8 bytes."""
    return _BYTES_01 * _u64(value)


_B80: Final = _bytes(0x80)
_ZEROS: Final = _bytes(0x30)  # eight "0" characters


def _swar_decimal(words: NDArray[np.uint64]) -> tuple[NDArray[np.uint64], NDArray[np.uint64]]:
    """Values of 8 ASCII decimal digits per little-endian word (first digit in the low byte),
    and a word that is non-zero where one of the 8 is not a digit (in place where it can:
    each temporary is a pass over memory)."""
    x = words ^ _bytes(0x30)
    bad = x + _bytes(0x76)
    bad |= x
    bad &= _B80
    t = x >> _u64(8)
    for shift, factor, lane in ((8, 10, _LANE8), (16, 100, _LANE16), (32, 10000, _LANE32)):
        np.right_shift(x, _u64(shift), out=t)
        x *= _u64(factor)
        x += t
        x &= lane
    return x, bad


def _pair_table() -> NDArray[np.uint16]:
    """Byte value of every two-character pair (a little-endian 16-bit word: the first
    character in the low byte); 256 where the pair is not two hex digits."""
    pair = np.arange(65536)
    first, second = _HEX[pair & 255].astype(np.uint16), _HEX[pair >> 8].astype(np.uint16)
    ok = (first < 16) & (second < 16)
    return np.where(ok, (first << 4) | second, 256).astype(np.uint16)


_PAIRS: Final = _pair_table()
_PAIR_BAD: Final = _u64(0x0100010001000100)  # the 256 bit of four pair values in a word


def _words_at(rows: NDArray[np.uint8], column: int) -> NDArray[np.uint64]:
    """View: the 8 bytes from ``column`` of every row as a little-endian word (``rows``
    C-contiguous, ``column + 8`` at most its width); one strided load, no byte copies."""
    m, width = rows.shape
    if not m:
        return np.empty(0, np.uint64)
    return np.ndarray((m,), "<u8", rows, column, (width,))


def _field(rows: NDArray[np.uint8], end: int, length: int, out: NDArray[np.uint64]) -> None:
    """Into ``out``: the characters ``[end - length, end)`` of every row (length <= 8) right
    aligned in a word, "0" characters before them."""
    at = max(end - 8, 0)
    np.left_shift(_words_at(rows, at), _u64(8 * (at + 8 - end)), out=out)
    if length < 8:
        low = _u64((1 << (8 * (8 - length))) - 1)
        out &= ~low
        out |= _ZEROS & low


def _parse_fixed(
    rows: NDArray[np.uint8], nhex: NDArray[np.int64], lay: _Layout
) -> tuple[FrameArray, NDArray[np.bool_]]:
    """Frames of the lines (rows: their first bytes) that have layout ``lay``, and which
    rows do; ``nhex``: characters after the "#" of every line.

    The fields are loaded as 64-bit words at their fixed columns (digits right aligned,
    padded with "0") that SWAR arithmetic converts, 8 characters at a time.
    """
    m = rows.shape[0]
    ni, nf = lay.dot - 1, lay.close - lay.dot - 1
    idlen = lay.hash - lay.sp2 - 1
    clen = lay.sp2 - lay.close - 2
    ok = (rows[:, 0] == 40) & (rows[:, lay.dot] == 46) & (rows[:, lay.close] == 41)
    ok &= (rows[:, lay.close + 1] == 32) & (rows[:, lay.sp2] == 32) & (rows[:, lay.hash] == 35)
    avail = min(16, rows.shape[1] - lay.hash - 1)
    if avail < 16 or not rows.flags.c_contiguous:  # every word load stays inside a row
        wide = np.full((m, max(lay.hash + 17, rows.shape[1])), 48, np.uint8)
        wide[:, : rows.shape[1]] = rows
        rows = wide
    # the time: the integer whole * 10**nf + frac from words of at most 8 digits
    spans = [(lay.dot, ni), (lay.close, nf)]  # (end, length) of the whole and the fraction
    for i in (1, 0):  # a part of more than 8 digits in two words (the fraction first)
        end, size = spans[i]
        if size > 8:
            spans[i : i + 1] = [(end - 8, size - 8), (end, 8)]
    dec = np.empty((len(spans), m), np.uint64)
    for row, (end, size) in zip(dec, spans, strict=True):
        _field(rows, end, size, row)
    values, bad = _swar_decimal(dec)
    ok &= ~bad.any(axis=0)
    whole = values[0] * _u64(10**8) + values[1] if ni > 8 else values[0]
    frac = values[-2] * _u64(10**8) + values[-1] if nf > 8 else values[-1]
    ticks = whole * _u64(10**nf) + frac  # unsigned: up to 10**19 - 1 fits, never negative
    t = ticks.astype(np.float64) / float(10**nf)
    ok &= t <= MAX_TIMESTAMP_S  # a later time is damage (replay/io/checks.py)
    # the ID right aligned in 8 characters, then the payload's 16: 12 pairs, a byte each
    hexw = np.empty((m, 3), np.uint64)
    _field(rows, lay.hash, idlen, hexw[:, 0])
    hexw[:, 1] = _words_at(rows, lay.hash + 1)
    hexw[:, 2] = _words_at(rows, lay.hash + 9)
    ok &= (nhex >= 0) & (nhex <= avail) & (nhex % 2 == 0)
    n = np.clip(nhex, 0, 16)
    octets = np.take(_PAIRS, hexw.view("<u2"))
    bad = octets.view("<u8") & _PAIR_BAD  # an even n: the first n // 2 pairs are n bytes
    ok &= (bad[:, 0] | (bad[:, 1] & _KEEP[n + 8]) | (bad[:, 2] & _KEEP[n])) == 0
    octet = octets.astype(np.uint8)
    raw_id = octet[:, :4].view(">u4").ravel().astype(np.int64)
    payload = np.ascontiguousarray(octet[:, 4:]).view("<u8").ravel()
    payload &= _KEEP[n // 2 + 8]  # the bytes past the line's payload
    if clen <= 8:
        word = _words_at(rows, lay.close + 2) & _KEEP[clen + 8]  # zero padded
        chan = word.view(np.uint8).reshape(m, 8)
        spaced = word ^ (_BYTES_01 * _u64(0x20))  # a space becomes 0
        ok &= ((spaced - _BYTES_01) & ~spaced & (_BYTES_01 * _u64(0x80))) == 0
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
        brs=np.zeros(m, np.bool_),
        esi=np.zeros(m, np.bool_),
        channel=codes,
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


def _parse_candump(data: bytes | bytearray, line0: int, end: int | None = None) -> _Parsed:
    """Frames of the complete candump lines of ``data[:end]`` (all of it by default; it
    ends with a newline); line0 = lines before.

    Lines with the layout of a sampled plain data-frame line (up to three layouts) go
    through the fixed-layout path; the rest (and lines that do not fit) through
    :func:`_parse_general`.
    """
    buf = np.frombuffer(data, np.uint8, len(data) if end is None else end)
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
            everything = todo.size == count  # no gathers of every line
            ln, at = (lens, starts) if everything else (lens[todo], starts[todo])
            fits = (ln > lay.hash) & (ln <= width) & (at + width <= buf.size)
            sel = np.flatnonzero(fits) if everything else todo[fits]
            # not tried: lines with separators elsewhere, remote and FD frames
            at, data0 = starts[sel], lens[sel] == lay.hash + 1  # data0: no payload
            hexed = data0 | (_HEX[buf[at + lay.hash + 1]] != 255)  # at most the newline
            sel = sel[(buf[at + lay.hash] == 35) & (buf[at + lay.sp2] == 32) & hexed]
            rows = np.lib.stride_tricks.sliding_window_view(buf, width)[starts[sel]]
        nhex = lens[sel] - lay.hash - 1
        for b in range(0, sel.shape[0], _BLOCK_ROWS):
            part = slice(b, b + _BLOCK_ROWS)
            frames, ok = _parse_fixed(rows[part], nhex[part], lay)
            lines = sel[part]
            if not ok.all():
                frames, lines = frames.take(ok), lines[ok]
            fast.append((frames, lines))
            done[lines] = True
    if not fast:
        parsed = _parse_general(buf, numbers)
        parsed.lines = count
        return parsed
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
        return _Parsed(parts[0], numbers[where[0]], bad, count)
    nonempty = [w for w in where if w.size]
    if not rest.size and all(a[-1] < b[0] for a, b in itertools.pairwise(nonempty)):
        return _Parsed(FrameArray.concat(parts), numbers[np.concatenate(where)], bad, count)
    codes, channels = _merge_channels(parts)
    n = count - dropped.shape[0]
    out = FrameArray.empty(max(p.data.shape[1] for p in parts))
    cols = {
        name: np.zeros((n, *getattr(out, name).shape[1:]), getattr(out, name).dtype)
        for name in COLUMNS
    }
    line = np.empty(n, np.int64)
    for p, w, c in zip(parts, where, codes, strict=True):
        pos = w - np.searchsorted(dropped, w)
        line[pos] = numbers[w]
        for name, col in cols.items():
            src = c if name == "channel" else getattr(p, name)
            if src.dtype == np.bool_ and not src.any():  # the column is zeros already
                continue
            if name == "data" and col.shape[1] == 8:  # rows as words: one gather
                col.view("<u8")[pos, 0] = np.ascontiguousarray(src).view("<u8")[:, 0]
            elif name == "data":
                col[pos, : src.shape[1]] = src
            else:
                col[pos] = src
    return _Parsed(FrameArray(**cols, channels=channels), line, bad, count)


def _damage(line: bytes) -> str:
    """Why a line the parsers refused is damage: a time over MAX_TIMESTAMP_S, or malformed."""
    stamp = re.match(rb"\((\d+\.\d+)\) ", line)
    if stamp is not None and float(stamp[1]) > MAX_TIMESTAMP_S:
        problem = frame_problem(float(stamp[1]), 0, False, False, False, False, 0, 0)
        if problem:
            return problem
    return f"malformed candump line {line[:60]!r}"


def read_arrays(
    path: Path, tolerant: bool, stats: ReadStats, progress: Callable[[int, int], None] | None
) -> Iterator[FrameArray]:
    """Parsed chunks of a candump log; raises LogError (strict) after the good part."""
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise LogError(path, f"cannot open: {exc.strerror}", "byte offset 0") from None
    with f:
        size = os.fstat(f.fileno()).st_size
        buf = bytearray(MAX_LINE_BYTES + _CHUNK_BYTES)  # an unfinished line, then a chunk
        view = memoryview(buf)
        kept = 0  # bytes of the unfinished last line, at the front of buf
        lines_before = 0
        done = 0
        while True:
            got = f.readinto(view[kept : kept + _CHUNK_BYTES])
            if not got:
                rest = bytes(view[:kept])
                if rest.strip():
                    where = f"line {lines_before + 1}"
                    text = f"truncated (last line has no newline: {rest[:60]!r})"
                    if not tolerant:
                        raise LogError(path, text, where)
                    stats.problem(f"{where}: {text}")
                return
            filled = kept + got
            cut = buf.rfind(b"\n", 0, filled) + 1
            if filled - cut > MAX_LINE_BYTES:
                long_line = lines_before + buf.count(b"\n", 0, cut) + 1
                what = f"line longer than {MAX_LINE_BYTES} bytes (MAX_LINE_BYTES)"
                raise LogError(path, what, f"line {long_line}")
            if cut:
                parsed = _parse_candump(buf, lines_before, cut)  # buf[:cut], not copied
                done += cut
                if parsed.bad.size:
                    first = int(parsed.bad[0])
                    # the lines' text only for the errors that quote it (the first 5)
                    quoted = not tolerant or len(stats.errors) < 5
                    lines = bytes(view[:cut]).split(b"\n") if quoted else []
                    if not tolerant:
                        good = parsed.frames.take(parsed.line < first)
                        stats.frames += len(good)
                        if len(good):
                            yield good
                        raise LogError(
                            path, _damage(lines[first - lines_before - 1]), f"line {first}"
                        )
                    for b in parsed.bad:
                        line = lines[int(b) - lines_before - 1] if len(stats.errors) < 5 else b""
                        stats.problem(f"line {int(b)}: {_damage(line)}")
                lines_before += parsed.lines
                stats.frames += len(parsed.frames)
                if progress is not None:
                    progress(done, size)
                yield parsed.frames  # owns its arrays: buf is reused below
            kept = filled - cut
            view[:kept] = bytes(view[cut:filled])


def candump_line(msg: can.Message, t_ns: int, channel: str) -> str:
    """One ``candump -L`` line, ``(sec.usec) channel ID#DATA`` (``ID##F...`` for CAN FD).

    The time is integer nanoseconds, written in candump's microseconds (truncated, as
    candump shows the kernel's time) with no float in between.
    """
    sec, ns = divmod(int(t_ns), 1_000_000_000)
    arb = int(msg.arbitration_id)
    if msg.is_error_frame:
        ident = f"{CAN_ERR_FLAG | (arb & 0x1FFFFFFF):08X}"
    elif msg.is_extended_id:
        ident = f"{arb:08X}"
    else:
        ident = f"{arb:03X}"
    data = bytes(msg.data or b"")
    if msg.is_remote_frame:
        body = "R" + (f"{msg.dlc:X}" if 0 < msg.dlc <= 8 else "")
    elif msg.is_fd:
        flags = (CANFD_BRS if msg.bitrate_switch else 0) | (
            CANFD_ESI if msg.error_state_indicator else 0
        )
        body = f"#{flags:X}{data.hex().upper()}"
    else:
        body = data.hex().upper()
    return f"({sec:010d}.{ns // 1000:06d}) {channel} {ident}#{body}\n"


def write(path: str | os.PathLike[str], frames: Iterable[can.Message], channel: str) -> int:
    """Write a candump ``.log`` of :func:`candump_line` lines; returns the frame count.

    ``channel`` names frames without one; a number channel ``N`` (BLF's) becomes ``canN``.
    A message's float timestamp is taken to the nearest microsecond.
    """
    n = 0
    out: list[str] = []
    with open(path, "w", encoding="ascii", newline="\n") as f:
        for m in frames:
            ch = channel if m.channel is None else str(m.channel)
            if ch.isdigit():
                ch = f"can{ch}"
            out.append(candump_line(m, round((m.timestamp or 0.0) * 1e6) * 1000, ch))
            n += 1
            if len(out) >= 65536:
                f.write("".join(out))
                out.clear()
        f.write("".join(out))
    return n
