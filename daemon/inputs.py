"""Input frames: screening before decoding, decoding by role, and the bus state from error
frames (docs/can-interface.md sections 2, 3 and 6).

A frame is dropped before decoding, and counted by reason, when it is an error frame (it
updates the bus state instead), a remote frame, of the wrong ID type, CAN FD where classic
is expected (or the reverse), of the wrong length, or of an ID no input uses. Decoding uses
raw values (no named choices): the two highest raw codes of an unsigned field are "not
available" and "error" (section 2) and, like values outside the DBC range, make the sample
invalid; invalid samples never enter the filters. Screening (:meth:`Screen.reasons`) and
decoding (:meth:`InputDecoder.decode_array`) work on arrays of frames: the service calls
them with the frames of one tick, ``tiremu estimate`` with chunks of a log
(daemon.samples), so one rule serves both.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from tiremu.daemon.config import InputConfig
from tiremu.dbc.quality import BusState, reserved_codes
from tiremu.dbc.signals import SignalSpec, signed_raw
from tiremu.estimator.axes import QUANTITIES

FloatArray = NDArray[np.float64]

if TYPE_CHECKING:
    from cantools.database.can import Message


class Frame(Protocol):
    """What the core needs of a received frame (python-can's Message has all of it).

    The members are read-only properties: the core never writes a frame, and a read-only
    `data` lets a `bytearray` (python-can) and `bytes` (log readers) both satisfy it.
    """

    @property
    def arbitration_id(self) -> int: ...
    @property
    def is_extended_id(self) -> bool: ...
    @property
    def is_error_frame(self) -> bool: ...
    @property
    def is_remote_frame(self) -> bool: ...
    @property
    def is_fd(self) -> bool: ...
    @property
    def dlc(self) -> int: ...
    @property
    def data(self) -> bytes | bytearray: ...


class Reject(Enum):
    """Why a frame was dropped before decoding."""

    REMOTE = "remote"
    ID_TYPE = "id_type"
    FD = "fd"
    LENGTH = "length"
    UNKNOWN_ID = "unknown_id"
    UNDECODABLE = "undecodable"  # the decoder failed on it (daemon.samples.split)


# Linux SocketCAN error frames (linux/can/error.h): class bits in the ID, details in data[1].
CAN_ERR_CRTL = 0x004
CAN_ERR_BUSOFF = 0x040
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40


def bus_state_from_error_frame(
    error_class: int, data: bytes | bytearray, current: BusState
) -> BusState:
    """The bus state an error frame (its ID: the error class, its payload) reports
    (bus-off, error passive, back to active)."""
    if error_class & CAN_ERR_BUSOFF:
        return BusState.BUS_OFF
    if error_class & CAN_ERR_RESTARTED:
        return BusState.ERROR_ACTIVE
    if error_class & CAN_ERR_CRTL and len(data) > 1:
        detail = data[1]
        if detail & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
            return BusState.ERROR_PASSIVE
        if detail & CAN_ERR_CRTL_ACTIVE:
            return BusState.ERROR_ACTIVE
    return current


@dataclass(frozen=True)
class _SignalSpec:
    role: str
    layout: SignalSpec  # bit layout and scaling (dbc/signals.py, as tiremu decode uses it)
    reserved_from: int | None  # the lowest reserved raw code (unsigned fields only)
    low: float  # the DBC range, widened by 1e-9 of its bounds (rounding)
    high: float
    in_range: bool  # every raw value that is no reserved code lies in the range
    word: tuple[bool, np.uint64, np.uint64] | None  # (big endian, shift, mask) in 8 bytes


def _layout_spec(role: str, sig: Any, length: int) -> _SignalSpec:
    """What decoding one signal needs, precomputed (DBC range, reserved codes, bit window)."""
    lay = SignalSpec.from_cantools(sig)
    n = lay.length
    reserved = None
    if not lay.signed and not lay.is_float and n >= 2:
        reserved = min(reserved_codes(n))  # the two highest codes
    lo, hi = sig.minimum, sig.maximum
    low = -math.inf if lo is None else lo - 1e-9 * abs(lo)
    high = math.inf if hi is None else hi + 1e-9 * abs(hi)
    in_range = False
    if not lay.is_float and n <= 53:
        top = (reserved if reserved is not None else 1 << n) - 1
        raw = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if lay.signed else (0, top)
        ends = [float(r) * lay.scale + lay.offset for r in raw]
        in_range = low <= min(ends) and max(ends) <= high
    word = None
    mask = np.uint64((1 << n) - 1) if n < 64 else np.uint64(0xFFFFFFFFFFFFFFFF)
    if length <= 8 and lay.big_endian and lay.first_bit() + n <= 64:
        word = (True, np.uint64(64 - lay.first_bit() - n), mask)
    elif length <= 8 and not lay.big_endian and lay.start + n <= 64:
        word = (False, np.uint64(lay.start), mask)
    return _SignalSpec(role, lay, reserved, low, high, in_range, word)


class Sample(Enum):
    """Outcome of decoding one input frame."""

    OK = "ok"
    INVALID = "invalid"


class InputDecoder:
    """Decodes one input message into internal-convention role values (axis map applied),
    a whole block of payloads at a time (:meth:`decode_array`): one frame, the frames of a
    tick or a chunk of a log give the same values row by row.

    The integer fields that lie in the first 8 bytes (the usual case) are decoded together,
    as columns of one array (:class:`_WordFields`), so that a block of a few frames (the
    service's tick) costs a few numpy calls, not a few per field; the others (IEEE floats,
    longer windows) one by one. Both do the same arithmetic element by element."""

    def __init__(self, config: InputConfig, message: Message) -> None:
        self.config = config
        self._specs = tuple(
            _layout_spec(role, message.get_signal_by_name(name), config.length)
            for role, name in config.signals.items()
        )
        self._width = max(config.length, 8) + 8  # the payload columns the bit windows read
        together = [k for k, s in enumerate(self._specs) if _WordFields.takes(s)]
        self._together = _WordFields([[self._specs[k] for k in together]]) if together else None
        # every field decoded together (a BusDecoder may take it with the bus's others)
        self.whole_word = len(together) == len(self._specs) and config.length <= 8
        self._together_at = np.array(together, np.intp)
        self._alone = [(k, s) for k, s in enumerate(self._specs) if not _WordFields.takes(s)]
        # the internal quantities whose source is in this input (axis map, section 2), then
        # the roles outside the map (speed, pressure, camber): their columns among the fields
        fields = tuple(config.signals)
        self._mapped, source, sign = config.axes.columns(fields)
        self._unmapped = tuple(r for r in fields if r not in QUANTITIES)
        self.roles = self._mapped + self._unmapped
        self._source = np.array(source + [fields.index(r) for r in self._unmapped], np.intp)
        self._sign = np.array(sign + [1] * len(self._unmapped), np.float64)

    def decode(self, data: bytes | bytearray) -> tuple[Sample, tuple[float, ...]]:
        """One payload: role values in ``self.roles`` order, or INVALID."""
        row = np.frombuffer(bytes(data), np.uint8).reshape(1, -1)
        ok, values = self.decode_array(row)
        return (Sample.OK, tuple(values[0].tolist())) if ok[0] else (Sample.INVALID, ())

    def decode_array(self, data: NDArray[np.uint8]) -> tuple[NDArray[np.bool_], FloatArray]:
        """Payloads (rows, zero padded, at least the message's length) -> (valid, values):
        a row is invalid when a field holds a reserved code or a value outside the DBC range
        or not finite; ``values`` has one column per role (``self.roles``), the axis map
        applied. The arithmetic is cantools' ``decode(scaling=False)`` then ``raw * scale +
        offset``, element by element, so a row's values do not depend on the block."""
        n = data.shape[0]
        if n == 0:
            return np.ones(0, np.bool_), np.empty((0, len(self.roles)), np.float64)
        if self.config.length <= 8:  # the fields lie in the first 8 bytes
            word = np.ascontiguousarray(data[:, :8])
            padded = word
        else:
            padded = np.zeros((n, self._width), np.uint8)
            cols = min(data.shape[1], self._width)
            padded[:, :cols] = data[:, :cols]
            word = np.ascontiguousarray(padded[:, :8])
        le, be = _words(word)
        ok = np.ones(n, np.bool_)
        sensor = np.empty((n, len(self._specs)), np.float64)  # the fields, in config order
        with np.errstate(invalid="ignore", over="ignore"):  # a huge scale overflows: invalid
            if self._together is not None:
                sensor[:, self._together_at] = self._together.decode(le, be, ok)
            for k, spec in self._alone:
                sensor[:, k] = _decode_alone(spec, padded, le, be, ok)
        # the axis map (section 2), once, at decode time: a sign of +-1 is exact
        return ok, sensor[:, self._source] * self._sign


def _words(word: NDArray[np.uint8]) -> tuple[NDArray[np.uint64], NDArray[np.uint64]]:
    """The first 8 payload bytes of each row (contiguous, (rows, 8)) as one little- and one
    big-endian word, the bit windows of the fields in them."""
    return word.view("<u8").ravel().astype(np.uint64), word.view(">u8").ravel().astype(np.uint64)


class _WordFields:
    """The integer fields that lie in the first 8 bytes of one or more inputs (one: an
    :class:`InputDecoder`'s; several: a bus's, :class:`BusDecoder`), as columns (rows of the
    tables: the inputs; an input with fewer fields is padded with fields that decode to 0
    and pass): each one's bits shifted and masked out of the payload word of its byte
    order, the reserved codes and the DBC range checked, ``float(raw) * scale + offset``
    (cantools' scaling), element by element."""

    @staticmethod
    def takes(spec: _SignalSpec) -> bool:
        return spec.word is not None and not spec.layout.is_float

    def __init__(self, inputs: list[list[_SignalSpec]]) -> None:
        shape = (len(inputs), max(len(specs) for specs in inputs))
        self.big = np.zeros(shape, np.bool_)
        self.shift, self.mask = np.zeros(shape, np.uint64), np.zeros(shape, np.uint64)
        self.has_reserved = np.zeros(shape, np.bool_)
        self.reserved = np.zeros(shape, np.uint64)  # the lowest reserved code (>= 2 bits)
        self.signed, self.length = np.zeros(shape, np.bool_), np.full(shape, 64, np.int64)
        self.scale, self.offset = np.ones(shape), np.zeros(shape)
        self.low, self.high = np.full(shape, -np.inf), np.full(shape, np.inf)
        for k, specs in enumerate(inputs):
            for f, s in enumerate(specs):
                assert s.word is not None
                self.big[k, f], self.shift[k, f], self.mask[k, f] = s.word
                if s.reserved_from is not None:
                    self.has_reserved[k, f], self.reserved[k, f] = True, s.reserved_from
                self.signed[k, f], self.length[k, f] = s.layout.signed, s.layout.length
                self.scale[k, f], self.offset[k, f] = s.layout.scale, s.layout.offset
                if not s.in_range:
                    self.low[k, f], self.high[k, f] = s.low, s.high
        # the payload word per field: all of one byte order (the usual case) or chosen
        self.order = "big" if self.big.all() else "little" if not self.big.any() else ""
        self.all_reserved = bool(self.has_reserved.all())
        self.any_reserved = bool(self.has_reserved.any())
        self.any_signed = bool(self.signed.any())
        self.checks_range = bool(np.isfinite(self.low).any() or np.isfinite(self.high).any())

    def decode(
        self,
        le: NDArray[np.uint64],
        be: NDArray[np.uint64],
        ok: NDArray[np.bool_],
        which: NDArray[np.intp] | int = 0,
    ) -> FloatArray:
        """The fields' values (rows, fields) of the rows' inputs (``which``: per row, its
        row of the tables; one for all); ``ok`` cleared where a row is invalid."""
        if self.order:
            words = (be if self.order == "big" else le)[:, None]
        else:
            words = np.where(self.big[which], be[:, None], le[:, None])
        raw = (words >> self.shift[which]) & self.mask[which]
        if self.any_reserved:
            over = raw >= self.reserved[which]
            ok &= ~(over if self.all_reserved else over & self.has_reserved[which]).any(axis=1)
        value = raw.astype(np.float64)
        if self.any_signed:
            signed = signed_raw(raw, self.length[which]).astype(np.float64)
            value = np.where(self.signed[which], signed, value)
        value *= self.scale[which]
        value += self.offset[which]
        if self.checks_range:
            ok &= ((value >= self.low[which]) & (value <= self.high[which])).all(axis=1)
        return value


class BusDecoder:
    """The inputs of one bus decoded together (daemon.samples.split): those whose fields
    are all integers in their first 8 bytes (the usual case) in one :class:`_WordFields`
    for all of them, so a tick's frames cost a few numpy calls whatever the number of
    inputs; row by row the same values as each one's :meth:`InputDecoder.decode_array`
    (the same element-wise arithmetic, the same axis map)."""

    def __init__(self, decoders: Sequence[InputDecoder]) -> None:
        self.decoders = list(decoders)
        self.together = np.array([d.whole_word for d in decoders] + [False], np.bool_)
        members = [d for d in decoders if d.whole_word]
        self._slot = np.cumsum(self.together) - 1  # a decoder's row in the tables
        self._fields = _WordFields([list(d._specs) for d in members]) if members else None
        shape = (len(members), max([len(d.roles) for d in members], default=0))
        self.width = shape[1]  # the values' columns: the most roles of an input
        self._source, self._sign = np.zeros(shape, np.intp), np.ones(shape)
        for k, d in enumerate(members):
            self._source[k, : len(d.roles)], self._sign[k, : len(d.roles)] = d._source, d._sign

    def decode(
        self, data: NDArray[np.uint8], which: NDArray[np.intp]
    ) -> tuple[NDArray[np.bool_], FloatArray]:
        """Payloads of inputs decoded together (``which``: each row's index in the bus's
        decoders, all ``together``) -> (valid, values): a row's input's roles in its first
        columns (:meth:`InputDecoder.decode_array`)."""
        assert self._fields is not None
        le, be = _words(np.ascontiguousarray(data[:, :8]))
        ok = np.ones(data.shape[0], np.bool_)
        slot = self._slot[which]
        with np.errstate(invalid="ignore", over="ignore"):  # a huge scale overflows: invalid
            sensor = self._fields.decode(le, be, ok, slot)
        rows = np.arange(data.shape[0])[:, None]
        return ok, sensor[rows, self._source[slot]] * self._sign[slot]


def _decode_alone(
    spec: _SignalSpec,
    padded: NDArray[np.uint8],
    le: NDArray[np.uint64],
    be: NDArray[np.uint64],
    ok: NDArray[np.bool_],
) -> FloatArray:
    """One field that :class:`_WordFields` does not take (an IEEE float, a window beyond
    the first 8 bytes); ``ok`` cleared where a row is invalid."""
    lay = spec.layout
    if spec.word is not None:
        big, shift, mask = spec.word
        raw = ((be if big else le) >> shift) & mask
    else:
        raw = lay.extract(padded, le, be)
    if spec.reserved_from is not None:
        ok &= raw < np.uint64(spec.reserved_from)
    if lay.is_float:
        value = lay.physical(raw)
        ok &= np.isfinite(value)
    else:  # float(raw) * scale + offset, as cantools' raw value is scaled
        value = _as_float(raw, lay.signed, lay.length) * lay.scale + lay.offset
    if not spec.in_range:
        ok &= (value >= spec.low) & (value <= spec.high)
    return np.asarray(value, np.float64)


def _as_float(raw: NDArray[np.uint64], signed: bool, length: int) -> FloatArray:
    """Raw bits of an integer field as the nearest float64 (exact up to 53 bits)."""
    return (signed_raw(raw, length) if signed else raw).astype(np.float64)


REJECTS: tuple[Reject, ...] = tuple(Reject)  # a reason's code in Screen.reasons: its index


class Screen:
    """Drops frames that must never reach a decoder, counting them by reason."""

    def __init__(self, inputs: dict[tuple[int, bool], InputConfig], bus_fd: bool) -> None:
        self._inputs = inputs
        self.keys = tuple(inputs)
        self._bus_fd = bus_fd
        codes = np.array([fid | int(ext) << 32 for fid, ext in self.keys], np.int64)
        self._order = np.argsort(codes)
        self._sorted = codes[self._order] if codes.size else np.array([-1], np.int64)
        self._fd = np.array([c.fd for c in inputs.values()] or [False], np.bool_)
        self._length = np.array([c.length for c in inputs.values()] or [0], np.int64)
        self.rejected: Counter[Reject] = Counter()

    def admit(self, frame: Frame) -> InputConfig | None:
        """The input a data frame belongs to, or None (counted) when it must be dropped."""
        reason, which = self.reasons(
            np.array([frame.arbitration_id], np.int64),
            np.array([frame.is_extended_id]),
            np.array([frame.is_remote_frame]),
            np.array([frame.is_fd]),
            np.array([len(frame.data)]),
        )
        if reason[0] >= 0:
            self.rejected[REJECTS[reason[0]]] += 1
            return None
        return self._inputs[self.keys[which[0]]]

    def reasons(
        self,
        ids: NDArray[np.integer[Any]],
        extended: NDArray[np.bool_],
        remote: NDArray[np.bool_],
        fd: NDArray[np.bool_],
        length: NDArray[np.integer[Any]],
    ) -> tuple[NDArray[np.int8], NDArray[np.intp]]:
        """Per data frame (not error frames): the reason it is dropped (an index in REJECTS,
        -1: admitted, the first that applies of remote, ID type or unknown ID, FD, length)
        and the input it belongs to (an index in ``keys``, -1: none). Counts nothing."""
        n = ids.shape[0]
        code = ids.astype(np.int64) | extended.astype(np.int64) << 32
        which, known = self._lookup(code)
        _, other = self._lookup(code ^ (1 << 32))  # an input has the ID with the other type
        reason = np.full(n, -1, np.int8)
        safe = np.where(known, which, 0)
        bad_fd = (fd != self._fd[safe]) | (fd & (not self._bus_fd))
        checks = (
            (Reject.LENGTH, known & (length != self._length[safe])),
            (Reject.FD, known & bad_fd),
            (Reject.UNKNOWN_ID, ~known & ~other),
            (Reject.ID_TYPE, ~known & other),
            (Reject.REMOTE, remote),
        )  # the last that applies wins: the reverse of the order of the rule
        for r, mask in checks:
            reason[mask] = REJECTS.index(r)
        which[reason >= 0] = -1
        return reason, which

    def _lookup(self, code: NDArray[np.int64]) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
        """Per ID code (ID | extended << 32): the index of its input in ``keys`` (-1: none)
        and whether there is one."""
        pos = np.minimum(np.searchsorted(self._sorted, code), self._sorted.size - 1)
        hit = self._sorted[pos] == code
        if not self.keys:
            return np.full(code.shape, -1, np.intp), hit & False
        return np.where(hit, self._order[pos], -1), hit
