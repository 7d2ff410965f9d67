"""Building the output frames: the estimate frame (docs/can-interface.md section 3) and the status
frame (section 4), each built once with its E2E protection (section 5); no byte is patched
after the CRC. Saturation happens before encoding, so no value can become a reserved code.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple

from tiremu.dbc.e2e import E2EMode, protect
from tiremu.dbc.quality import BusState, Gate, Quality, RecordingState, ServiceState, reserved_codes


class Code(Enum):
    """A reserved raw code in place of a value (docs/can-interface.md section 2)."""

    NOT_AVAILABLE = "not_available"
    ERROR = "error"


Field = float | Code


class EstimateFields(NamedTuple):
    """The content of one estimate frame, in physical units (a named tuple: built and
    hashed, for :func:`estimate_payload`'s cache, at every tick of every wheel)."""

    mu: Field
    quality: Quality
    mu_std: Field
    age_s: Field
    slip_deg: Field
    lower_bound: bool


def _raw(value: Field, lsb: float, offset: float, top: int, bits: int, *, up: bool = False) -> int:
    """Physical value -> raw, saturated to 0..top; reserved codes from dbc.quality.reserved_codes.

    ``up``: rounded up, to at least 1 (a standard deviation is never understated, never 0).
    """
    codes = reserved_codes(bits)
    if value is Code.NOT_AVAILABLE:
        return codes.not_available
    if value is Code.ERROR:
        return codes.error
    if not math.isfinite(value):
        return codes.error  # a value that is not a number is an error, never a wrap
    # a huge value saturates like any large one (clipped first, so that it stays finite)
    scaled = (min(max(value, -1e300), 1e300) - offset) / lsb
    # up: 1e-9 bit of slack, so that an exact multiple of the bit is not pushed up by rounding
    raw = max(math.ceil(scaled - 1e-9), 1) if up else round(scaled)
    return min(max(raw, 0), top)


@functools.lru_cache(maxsize=4096)
def estimate_payload(fields: EstimateFields) -> int:
    """Bits 16-63 of the estimate frame as an integer (section 3 table)."""
    mu = _raw(fields.mu, 0.001, 0.0, 2000, 11)
    std = _raw(fields.mu_std, 0.002, 0.0, 253, 8, up=True)  # never understated: docs/mu-std.md
    age = _raw(fields.age_s, 0.01, 0.0, 253, 8)
    slip = _raw(fields.slip_deg, 0.02, -20.46, 2045, 11)
    return (
        mu << 16
        | int(fields.quality) << 27
        | std << 31
        | age << 39
        | slip << 47
        | int(fields.lower_bound) << 58
    )


def encode_estimate(fields: EstimateFields, counter: int, data_id: int) -> bytes:
    """The 8 protected bytes of an estimate frame (profile 11, nibble mode)."""
    return _protected(estimate_payload(fields), data_id, counter)


@functools.lru_cache(maxsize=4096)
def _protected(payload: int, data_id: int, counter: int) -> bytes:
    """The payload's bytes protected; cached, like :func:`estimate_payload`: a held or
    unavailable estimate repeats its frame every counter cycle."""
    return protect(payload.to_bytes(8, "little"), data_id, counter, E2EMode.NIBBLE)


@dataclass(frozen=True)
class StatusFields:
    """The content of the status frame (section 4), both pages."""

    service: ServiceState
    recording: RecordingState
    bus_states: tuple[BusState, ...]  # in config order, at most 4
    healthy_wft: tuple[bool, bool, bool, bool]  # FL, FR, RL, RR
    healthy_slip: tuple[bool, bool, bool, bool]
    nominal_pressure: tuple[bool, bool, bool, bool]
    nominal_camber: tuple[bool, bool, bool, bool]
    version: tuple[int, int, int]
    first_failing_gate: tuple[Gate, Gate, Gate, Gate]
    rejected_frames: int
    missed_ticks: int


def _bits(flags: tuple[bool, ...], start: int) -> int:
    return sum(int(f) << (start + i) for i, f in enumerate(flags))


def status_payload(fields: StatusFields, page: int) -> int:
    """Bits 16-63 of the status frame for ``page`` 0 or 1 (dbc/README.md)."""
    if page == 0:
        buses = list(fields.bus_states[:4]) + [BusState.NOT_OPEN] * (4 - len(fields.bus_states[:4]))
        interleaved = tuple(
            x for pair in zip(fields.healthy_wft, fields.healthy_slip, strict=True) for x in pair
        )
        major, minor, patch = (min(v, 31) for v in fields.version)
        return (
            int(fields.service) << 20
            | int(fields.recording) << 22
            | sum(int(b) << (25 + 2 * i) for i, b in enumerate(buses))
            | _bits(interleaved, 33)
            | _bits(fields.nominal_pressure, 41)
            | _bits(fields.nominal_camber, 45)
            | major << 49
            | minor << 54
            | patch << 59
        )
    gates = sum(int(g) << (20 + 4 * i) for i, g in enumerate(fields.first_failing_gate))
    return (
        1 << 16
        | gates
        | (fields.rejected_frames & 0xFFFF) << 36
        | (fields.missed_ticks & 0xFFF) << 52
    )


def encode_status(fields: StatusFields, page: int, counter: int, data_id: int) -> bytes:
    """The 8 protected bytes of one status page."""
    payload = status_payload(fields, page).to_bytes(8, "little")
    return protect(payload, data_id, counter, E2EMode.NIBBLE)
