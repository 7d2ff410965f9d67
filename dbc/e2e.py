"""AUTOSAR E2E profile 11 (CRC, counter, Data ID) for classic CAN frames (docs/can-interface.md 5).

Pure functions and a small receiver state machine; no I/O. Byte 0 holds the CRC, the low
nibble of byte 1 the counter (0..14) and, in nibble mode, the high nibble of byte 1 the
high nibble (bits 8-11) of the 12-bit Data ID.
"""

from __future__ import annotations

from enum import Enum, StrEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

COUNTER_MAX = 14
"""Highest counter value; 15 is invalid."""


def _crc8_table(poly: int) -> tuple[int, ...]:
    """Lookup table of an MSB-first CRC-8 with generator ``poly``."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_TABLE = _crc8_table(0x1D)
_TABLE_ARRAY = np.array(_TABLE, dtype=np.uint8)
_SHORT = 16  # protect_rows: up to this many rows, each row's CRC by crc8 (cheaper there)


def crc8(data: bytes | bytearray, init: int = 0x00, xor_out: int = 0x00) -> int:
    """CRC-8 with poly 0x1D, no reflection; init/xor_out 0xFF give the catalogue SAE-J1850."""
    crc = init
    for byte in data:
        crc = _TABLE[crc ^ byte]
    return crc ^ xor_out


class E2EMode(StrEnum):
    """How the 16-bit Data ID enters the frame and the CRC."""

    NIBBLE = "nibble"
    """CRC over the low byte and 0x00; bits 8-11 sent in the high nibble of byte 1."""
    BOTH_BYTES = "both_bytes"
    """CRC over both bytes; the high nibble of byte 1 is payload."""


def _crc_init(data_id: int | NDArray[np.int64], mode: E2EMode) -> Any:
    """The CRC after the Data ID: low byte, then the high byte (both_bytes) or 0 (nibble)."""
    high = 0 if mode is E2EMode.NIBBLE else data_id >> 8
    if isinstance(data_id, int):
        return _TABLE[_TABLE[data_id & 0xFF] ^ high]
    return _TABLE_ARRAY[_TABLE_ARRAY[data_id & 0xFF] ^ high]


def _crc(frame: bytes | bytearray, data_id: int, mode: E2EMode) -> int:
    """Effective profile-11 CRC: init 0, xorout 0, over Data ID low, high (or 0), bytes 1..n-1."""
    return crc8(frame[1:], init=_crc_init(data_id, mode))


def _check_args(frame: bytes | bytearray, data_id: int, mode: E2EMode) -> None:
    """Raise ValueError for a frame too short or too long, or a Data ID out of range."""
    _check_rows(len(frame), [data_id], [0], mode)


def _check_rows(length: int, ids: list[int], counters: list[int], mode: E2EMode) -> None:
    """Raise ValueError for frames too short or too long, or a Data ID or counter out of
    range (Python ints: as given, before any cast)."""
    if not 2 <= length <= 8:
        raise ValueError(f"profile 11 protects 2..8 byte frames, got {length} bytes")
    limit = 0xFFF if mode is E2EMode.NIBBLE else 0xFFFF
    if ids and not 0 <= min(ids) <= max(ids) <= limit:
        bad = next(i for i in ids if not 0 <= i <= limit)
        raise ValueError(f"Data ID {bad:#x} out of range 0..{limit:#x} for {mode} mode")
    if counters and not 0 <= min(counters) <= max(counters) <= COUNTER_MAX:
        bad = next(c for c in counters if not 0 <= c <= COUNTER_MAX)
        raise ValueError(f"counter {bad} out of range 0..{COUNTER_MAX}")


def protect(
    frame: bytes | bytearray, data_id: int, counter: int, mode: E2EMode = E2EMode.NIBBLE
) -> bytes:
    """Return ``frame`` with counter, Data ID nibble (nibble mode) and CRC written in
    (:func:`protect_rows` of one row)."""
    row = np.frombuffer(bytes(frame), dtype=np.uint8)[None]
    return protect_rows(row, np.array([data_id]), np.array([counter]), mode).tobytes()


def protect_rows(
    frames: NDArray[np.uint8],
    data_id: NDArray[np.integer[Any]],
    counter: NDArray[np.integer[Any]],
    mode: E2EMode = E2EMode.NIBBLE,
) -> NDArray[np.uint8]:
    """Frames (rows of ``frames``, n by length) with each row's counter, Data ID nibble
    (nibble mode) and CRC written in: a new array; the CRC runs over the rows at once,
    byte by byte."""
    _check_rows(frames.shape[1], data_id.tolist(), counter.tolist(), mode)
    ids, counters = data_id.astype(np.int64), counter.astype(np.int64)
    out = np.array(frames, dtype=np.uint8)
    high = (ids >> 4) & 0xF0 if mode is E2EMode.NIBBLE else out[:, 1] & 0xF0
    out[:, 1] = high | counters
    n, length = out.shape
    if n <= _SHORT:  # a few frames (the service's tick): row by row
        data = out.tobytes()
        inits = [_crc_init(i, mode) for i in ids.tolist()]
        out[:, 0] = [crc8(data[k * length + 1 : (k + 1) * length], inits[k]) for k in range(n)]
        return out
    columns = out.T  # byte by byte, over the rows
    crc = _crc_init(ids, mode)
    for byte in columns[1:]:
        crc = _TABLE_ARRAY[crc ^ byte]
    columns[0] = crc
    return out


def check(frame: bytes | bytearray, data_id: int, mode: E2EMode = E2EMode.NIBBLE) -> bool:
    """True when the CRC is right and, in nibble mode, the Data ID nibble is ``data_id``'s."""
    _check_args(frame, data_id, mode)
    if mode is E2EMode.NIBBLE and frame[1] >> 4 != (data_id >> 8) & 0xF:
        return False
    return frame[0] == _crc(frame, data_id, mode)


class E2EStatus(Enum):
    """Result of receiving one frame."""

    INITIAL = "initial"
    """First correct frame: ok, no sequence to compare with."""
    OK = "ok"
    REPEATED = "repeated"
    OK_SOME_LOST = "ok_some_lost"
    """Counter advanced by 2..max_delta: ok, frames in between were lost."""
    WRONG_SEQUENCE = "wrong_sequence"
    ERROR = "error"
    """CRC mismatch, wrong Data ID nibble or counter 15; the state is not touched."""


class E2EReceiver:
    """Counter check of one protected frame stream (one Data ID)."""

    def __init__(self, data_id: int, mode: E2EMode = E2EMode.NIBBLE, max_delta: int = 2) -> None:
        """Expect frames with ``data_id``; a counter jump beyond ``max_delta`` is wrong sequence."""
        if not 1 <= max_delta <= COUNTER_MAX:
            raise ValueError(f"max_delta {max_delta} out of range 1..{COUNTER_MAX}")
        _check_args(b"\0\0", data_id, mode)
        self.data_id = data_id
        self.mode = mode
        self.max_delta = max_delta
        self.last: int | None = None
        """Counter of the last frame that was not an error; None before the first."""

    def receive(self, frame: bytes | bytearray) -> E2EStatus:
        """Classify ``frame`` (a length outside 2..8 is an error); remember its counter if ok."""
        if not 2 <= len(frame) <= 8 or not check(frame, self.data_id, self.mode):
            return E2EStatus.ERROR
        counter = frame[1] & 0x0F
        if counter > COUNTER_MAX:
            return E2EStatus.ERROR
        last, self.last = self.last, counter
        if last is None:
            return E2EStatus.INITIAL
        delta = (counter - last) % (COUNTER_MAX + 1)
        if delta == 0:
            return E2EStatus.REPEATED
        if delta == 1:
            return E2EStatus.OK
        if delta <= self.max_delta:
            return E2EStatus.OK_SOME_LOST
        return E2EStatus.WRONG_SEQUENCE
