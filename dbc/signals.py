"""Bit layout and scaling of a DBC signal, applied to many frames at once.

:class:`SignalSpec` is the one vectorised counterpart of cantools' signal decoding: the
payloads of many frames (rows of a ``uint8`` array) are viewed as little- and big-endian
64-bit words, and a signal is one shift and mask (a window of nine bytes for signals of
longer frames), two's complement sign extension or an IEEE float view, then ``raw * scale
+ offset``, as cantools' ``decode(..., decode_choices=False)`` computes it. Used by
``tiremu decode`` (replay/decode.py) and by the service's input decoding (daemon/inputs.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiremu.dbc.quality import reserved_codes

__all__ = ["SignalSpec"]


@dataclass(frozen=True)
class SignalSpec:
    """Bit layout and scaling of one signal, taken from cantools."""

    name: str
    start: int  # cantools start bit (LSB for Intel, MSB in DBC numbering for Motorola)
    length: int
    big_endian: bool
    signed: bool
    is_float: bool
    scale: float
    offset: float
    multiplexer_signal: str | None = None
    multiplexer_ids: tuple[int, ...] = ()
    unit: str = ""
    choices: tuple[tuple[int, str], ...] = ()  # the VAL_ table: (raw code, text)
    reserved: tuple[int, ...] = ()  # raw codes with no number (see the module docstring)
    comment: str = ""

    @classmethod
    def from_cantools(cls, s: Any) -> SignalSpec:
        """The spec of a cantools signal."""
        choices = tuple((int(k), str(v)) for k, v in (s.choices or {}).items())
        reserved: tuple[int, ...] = ()
        if choices and not s.is_signed and not s.is_float and s.length >= 2:
            codes = set(reserved_codes(int(s.length)))
            if {k for k, _ in choices} <= codes:
                reserved = tuple(sorted(k for k, _ in choices))
        return cls(
            name=s.name,
            start=int(s.start),
            length=int(s.length),
            big_endian=s.byte_order == "big_endian",
            signed=bool(s.is_signed),
            is_float=bool(s.is_float),
            scale=s.scale,
            offset=s.offset,
            multiplexer_signal=s.multiplexer_signal,
            multiplexer_ids=tuple(s.multiplexer_ids or ()),
            unit=s.unit or "",
            choices=choices,
            reserved=reserved,
            comment=s.comment or "",
        )

    def first_bit(self) -> int:
        """Position of the signal's first bit in MSB-first numbering (big endian only)."""
        return 8 * (self.start // 8) + 7 - self.start % 8

    def extract(self, data: NDArray[np.uint8], le: NDArray[np.uint64] | None,
                be: NDArray[np.uint64] | None) -> NDArray[np.uint64]:  # fmt: skip
        """Raw unsigned bits of every row (``le``/``be``: the 8-byte words, if length <= 8)."""
        n = self.length
        mask = np.uint64((1 << n) - 1) if n < 64 else np.uint64(0xFFFFFFFFFFFFFFFF)
        if self.big_endian:
            j = self.first_bit()
            if be is not None and j + n <= 64:
                return (be >> np.uint64(64 - j - n)) & mask
            b0, r = divmod(j, 8)
            word = _window(data, b0, big=True)
            if r + n <= 64:
                return (word >> np.uint64(64 - r - n)) & mask
            extra = data[:, b0 + 8].astype(np.uint64)
            hi = word << np.uint64(r + n - 64)
            return (hi | (extra >> np.uint64(72 - r - n))) & mask
        s = self.start
        if le is not None and s + n <= 64:
            return (le >> np.uint64(s)) & mask
        b0, r = divmod(s, 8)
        word = _window(data, b0, big=False) >> np.uint64(r)
        if r + n > 64:
            extra = data[:, b0 + 8].astype(np.uint64)
            word |= extra << np.uint64(64 - r)
        return word & mask

    def physical(self, raw: NDArray[np.uint64]) -> NDArray[np.float64]:
        """Scaled values of raw bits, as cantools computes them."""
        n = self.length
        if self.is_float:
            with np.errstate(invalid="ignore"):
                if n == 32:
                    val: NDArray[Any] = raw.astype(np.uint32).view(np.float32).astype(np.float64)
                else:
                    val = raw.view(np.float64)
        elif self.signed:
            val = signed_raw(raw, n)
        else:
            val = raw
        scale, offset = self.scale, self.offset
        # beyond float64's integers, cantools' int arithmetic is exact where numpy's rounds:
        # an int scale other than 1, or 1 with a non-zero int offset (with a float scale,
        # Python converts the raw value to float first, as numpy does)
        exact = isinstance(scale, int) and (scale != 1 or (isinstance(offset, int) and offset != 0))
        if n > 53 and not self.is_float and exact:
            return np.array([float(r * scale + offset) for r in val.tolist()], np.float64)
        out = val.astype(np.float64)
        with np.errstate(invalid="ignore", over="ignore"):
            if scale != 1:
                out *= float(scale)
            out += float(offset)  # also for 0: -0.0 becomes 0.0, as before
        return out


def signed_raw(raw: NDArray[np.uint64], length: int | NDArray[np.int64]) -> NDArray[np.int64]:
    """Raw bits of signed fields as integers (two's complement: the sign bit moved to bit
    63 and back); ``length`` per field (a column each) or one for all."""
    shift = np.asarray(64 - length, np.int64)
    return np.asarray((raw << shift.astype(np.uint64)).view(np.int64) >> shift)


def _window(data: NDArray[np.uint8], b0: int, big: bool) -> NDArray[np.uint64]:
    w = np.ascontiguousarray(data[:, b0 : b0 + 8]).view(">u8" if big else "<u8").ravel()
    return w.astype(np.uint64)
