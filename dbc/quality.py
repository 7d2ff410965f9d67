"""The enumerations carried in tiremu's frames, and the reserved raw codes (docs/can-interface.md
2-4).

These are the one list of codes: the DBC's ``VAL_`` tables are tested against them.
"""

from __future__ import annotations

import functools
from enum import IntEnum
from typing import NamedTuple


class Quality(IntEnum):
    """State of a wheel's estimate (EST frame, bits 27-30; codes 8-14 are reserved)."""

    NOT_AVAILABLE = 0
    INITIALISING = 1
    VALID = 2
    FULL_SLIDING = 3
    HELD_LOW_EXCITATION = 4
    HELD_INPUT_TIMEOUT = 5
    HELD_INPUT_INVALID = 6
    BUS_FAULT = 7
    ERROR = 15


class Gate(IntEnum):
    """First failing gate of a wheel (STATUS page 1). The codes are not the check order:
    the gates are checked SPEED, FZ, FX, FY, SLIP_ANGLE, TRANSIENT, CONDITIONING, MU_STD,
    MU_MAX, PLAUSIBILITY (docs/can-interface.md section 3, "Gates")."""

    NONE = 0
    SPEED = 1
    FZ = 2
    FX = 3
    FY = 4
    SLIP_ANGLE = 5
    CONDITIONING = 6
    MU_STD = 7
    MU_MAX = 8
    PLAUSIBILITY = 9  # contradictory input signs (docs/plausibility.md)
    TRANSIENT = 10  # an input not yet settled after a change (docs/excitation.md)


class ServiceState(IntEnum):
    """State of the service (STATUS page 0)."""

    RUNNING = 0
    DEGRADED = 1
    WAITING_FOR_BUS = 2


class RecordingState(IntEnum):
    """State of the raw-frame recording (STATUS page 0)."""

    OFF = 0
    ON = 1
    STOPPED_DISK_FULL = 2
    STOPPED_ERROR = 3


class BusState(IntEnum):
    """Last state seen of a configured bus (STATUS page 0)."""

    ERROR_ACTIVE = 0
    ERROR_PASSIVE = 1
    BUS_OFF = 2
    NOT_OPEN = 3


class ReservedCodes(NamedTuple):
    """The raw codes a physical signal reserves above its physical range."""

    not_available: int
    error: int


@functools.cache  # called per encoded field: the codes of a length never change
def reserved_codes(length: int) -> ReservedCodes:
    """Raw codes of an unsigned field of ``length`` bits: all ones = NA, all ones - 1 = error."""
    if length < 2:
        raise ValueError(f"a physical field needs at least 2 bits, got {length}")
    all_ones = (1 << length) - 1
    return ReservedCodes(not_available=all_ones, error=all_ones - 1)
