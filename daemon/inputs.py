"""Input frames: screening before decoding, decoding by role, and the bus state from error
frames (docs/can-interface.md sections 2, 3 and 6).

A frame is dropped before decoding, and counted by reason, when it is an error frame (it
updates the bus state instead), a remote frame, of the wrong ID type, CAN FD where classic
is expected (or the reverse), of the wrong length, or of an ID no input uses. Decoding uses
raw values (no named choices): the two highest raw codes of an unsigned field are "not
available" and "error" (section 2) and, like values outside the DBC range, make the sample
invalid; invalid samples never enter the filters.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, Protocol, cast

from tiremu.daemon.config import InputConfig
from tiremu.dbc.quality import BusState, reserved_codes
from tiremu.estimator.axes import QUANTITIES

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
    UNDECODABLE = "undecodable"  # the DBC cannot decode it (e.g. a multiplexer page it lacks)


# Linux SocketCAN error frames (linux/can/error.h): class bits in the ID, details in data[1].
CAN_ERR_CRTL = 0x004
CAN_ERR_BUSOFF = 0x040
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40


def bus_state_from_error_frame(frame: Frame, current: BusState) -> BusState:
    """The bus state an error frame reports (bus-off, error passive, back to active)."""
    error_class = frame.arbitration_id
    if error_class & CAN_ERR_BUSOFF:
        return BusState.BUS_OFF
    if error_class & CAN_ERR_RESTARTED:
        return BusState.ERROR_ACTIVE
    if error_class & CAN_ERR_CRTL and len(frame.data) > 1:
        detail = frame.data[1]
        if detail & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
            return BusState.ERROR_PASSIVE
        if detail & CAN_ERR_CRTL_ACTIVE:
            return BusState.ERROR_ACTIVE
    return current


@dataclass(frozen=True)
class _SignalSpec:
    role: str
    signal: str
    reserved: tuple[int, ...] | None  # (not available, error) raw codes, unsigned fields only
    factor: float
    offset: float
    minimum: float | None
    maximum: float | None


class Sample(Enum):
    """Outcome of decoding one input frame."""

    OK = "ok"
    INVALID = "invalid"


class InputDecoder:
    """Decodes one input message into internal-convention role values (axis map applied)."""

    def __init__(self, config: InputConfig, message: Message) -> None:
        self.config = config
        self._message = message
        specs = []
        for role, name in config.signals.items():
            sig = message.get_signal_by_name(name)
            reserved = None
            if not sig.is_signed and not sig.is_float and sig.length >= 2:
                reserved = tuple(reserved_codes(sig.length))
            specs.append(
                _SignalSpec(
                    role,
                    name,
                    reserved,
                    float(sig.scale),
                    float(sig.offset),
                    sig.minimum,
                    sig.maximum,
                )
            )
        self._specs = tuple(specs)
        # the internal quantities whose source is in this input (axis map, section 2), then
        # the roles outside the map (speed, pressure, camber)
        self._mapped = tuple(
            q for q, (src, _) in config.axes.terms.items() if src in config.signals
        )
        self._unmapped = tuple(r for r in config.signals if r not in QUANTITIES)
        self.roles = self._mapped + self._unmapped

    def decode(self, data: bytes | bytearray) -> tuple[Sample, tuple[float, ...]]:
        """Role values in ``self.roles`` order, or INVALID (reserved code, out of range)."""
        raw = cast(
            "dict[str, int | float]",
            self._message.decode(bytes(data), decode_choices=False, scaling=False),
        )
        sensor: dict[str, float] = {}
        for spec in self._specs:
            r = raw[spec.signal]
            if spec.reserved is not None and int(r) in spec.reserved:
                return Sample.INVALID, ()
            value = float(r) * spec.factor + spec.offset  # IEEE float signals stay exact
            if not math.isfinite(value):
                return Sample.INVALID, ()
            if (spec.minimum is not None and value < spec.minimum - 1e-9 * abs(spec.minimum)) or (
                spec.maximum is not None and value > spec.maximum + 1e-9 * abs(spec.maximum)
            ):
                return Sample.INVALID, ()
            sensor[spec.role] = value
        internal = self.config.axes.apply(sensor)  # the axis map, once, at decode time
        return Sample.OK, tuple(
            [internal[q] for q in self._mapped] + [sensor[r] for r in self._unmapped]
        )


class Screen:
    """Drops frames that must never reach a decoder, counting them by reason."""

    def __init__(self, inputs: dict[tuple[int, bool], InputConfig], bus_fd: bool) -> None:
        self._inputs = inputs
        self._bus_fd = bus_fd
        self.rejected: Counter[Reject] = Counter()

    def admit(self, frame: Frame) -> InputConfig | None:
        """The input a data frame belongs to, or None (counted) when it must be dropped."""
        reason = self._reason(frame)
        if reason is not None:
            self.rejected[reason] += 1
            return None
        return self._inputs[(frame.arbitration_id, frame.is_extended_id)]

    def _reason(self, frame: Frame) -> Reject | None:
        if frame.is_remote_frame:
            return Reject.REMOTE
        cfg = self._inputs.get((frame.arbitration_id, frame.is_extended_id))
        if cfg is None:
            other = self._inputs.get((frame.arbitration_id, not frame.is_extended_id))
            return Reject.ID_TYPE if other is not None else Reject.UNKNOWN_ID
        if frame.is_fd != cfg.fd or (frame.is_fd and not self._bus_fd):
            return Reject.FD
        if len(frame.data) != cfg.length:
            return Reject.LENGTH
        return None
