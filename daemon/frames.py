"""Building the output frames: the estimate frame (docs/can-interface.md section 3) and the status
frame (section 4), each built once with its E2E protection (section 5); no byte is patched
after the CRC. Saturation happens before encoding, so no value can become a reserved code.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any, Final, NamedTuple

import numpy as np
from numpy.typing import NDArray

from tiremu.dbc.e2e import E2EMode, protect_rows
from tiremu.dbc.quality import BusState, Gate, Quality, RecordingState, ServiceState, reserved_codes


class Code(Enum):
    """A reserved raw code in place of a value (docs/can-interface.md section 2)."""

    NOT_AVAILABLE = "not_available"
    ERROR = "error"


Field = float | Code


class EstimateFields(NamedTuple):
    """The content of one estimate frame, in physical units (a named tuple: built at
    every tick of every wheel)."""

    mu: Field
    quality: Quality
    mu_std: Field
    age_s: Field
    slip_deg: Field
    lower_bound: bool


class _Scaling(NamedTuple):
    """The value fields' scalings (section 3 table), one row per field."""

    lsb: NDArray[np.float64]
    offset: NDArray[np.float64]
    top: NDArray[np.float64]  # the largest raw value
    up: NDArray[np.bool_]  # rounded up, to at least 1: never understated (docs/mu-std.md)
    not_available: NDArray[np.uint64]  # the reserved codes (dbc.quality.reserved_codes)
    error: NDArray[np.uint64]


def _scaling(*fields: tuple[float, float, int, int, bool]) -> _Scaling:
    """Rows of (lsb, offset, top, bits, up) as columns of arrays, broadcast over frames."""
    lsb, offset, top, bits, up = zip(*fields, strict=True)
    codes = [reserved_codes(b) for b in bits]

    def column(values: Sequence[object], dtype: type) -> NDArray[Any]:
        return np.array(values, dtype=dtype)[:, None]

    return _Scaling(
        column(lsb, np.float64),
        column(offset, np.float64),
        column(top, np.float64),
        column(up, np.bool_),
        column([c.not_available for c in codes], np.uint64),
        column([c.error for c in codes], np.uint64),
    )


# mu, mu_std, age, slip angle: lsb, offset, top, bits, rounded up
_VALUES = _scaling(
    (0.001, 0.0, 2000, 11, False),
    (0.002, 0.0, 253, 8, True),
    (0.01, 0.0, 253, 8, False),
    (0.02, -20.46, 2045, 11, False),
)


# where mu, mu_std, age and the slip angle start, and the quality and the lower-bound flag
_SHIFTS = np.array([16, 31, 39, 47], dtype=np.uint64)[:, None]
_FLAG_SHIFTS = np.array([27, 58], dtype=np.uint64)[:, None]


_FIELD_TYPES: Final = frozenset({float, int, np.float64, Code})


def _raw(values: Sequence[Field], n: int, s: _Scaling) -> NDArray[np.uint64]:
    """Physical values (the fields' rows of ``n`` frames, flattened) -> raw, saturated to
    0..top, a reserved code in place of a Code and of a value that is not a number (an
    error, never a wrap). Rounded half to even (numpy's rint, as Python's round)."""
    if not set(map(type, values)) <= _FIELD_TYPES:  # a bug upstream: fails loudly, as before
        odd = next(v for v in values if type(v) not in _FIELD_TYPES)
        raise TypeError(f"an estimate field is {odd!r}, not a number or a Code")
    na = np.array([v is Code.NOT_AVAILABLE for v in values], dtype=np.bool_).reshape(-1, n)
    x = np.array([math.nan if v.__class__ is Code else v for v in values], dtype=np.float64)
    x = x.reshape(-1, n)
    finite = np.isfinite(x)
    # a huge value saturates like any large one (clipped first, so that it stays finite)
    scaled = (np.minimum(np.maximum(x, -1e300), 1e300) - s.offset) / s.lsb
    # up: 1e-9 bit of slack, so that an exact multiple of the bit is not pushed up
    rounded = np.where(s.up, np.maximum(np.ceil(scaled - 1e-9), 1.0), np.rint(scaled))
    raw = np.minimum(np.maximum(rounded, 0.0), s.top, where=finite, out=np.zeros_like(x))
    return np.where(finite, raw.astype(np.uint64), np.where(na, s.not_available, s.error))


def estimate_payloads(fields: Sequence[EstimateFields]) -> NDArray[np.uint64]:
    """Bits 16-63 of each estimate frame (section 3 table), as integers."""
    mu, quality, mu_std, age, slip, lower = zip(*fields, strict=True)
    raw = _raw(mu + mu_std + age + slip, len(fields), _VALUES) << _SHIFTS
    flags = np.array([quality, lower], dtype=np.uint64) << _FLAG_SHIFTS
    return np.asarray(np.bitwise_or.reduce(np.concatenate([raw, flags]), axis=0))


def encode_estimates(
    fields: Sequence[EstimateFields], counters: Sequence[int], data_ids: Sequence[int]
) -> list[bytes]:
    """The 8 protected bytes of each estimate frame (profile 11, nibble mode), in one
    array call over the frames."""
    if not fields:
        return []
    payload = estimate_payloads(fields).astype("<u8").view(np.uint8).reshape(-1, 8)
    return _protected(payload, np.asarray(data_ids), np.asarray(counters))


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


def encode_statuses(pages: Sequence[tuple[StatusFields, int, int]], data_id: int) -> list[bytes]:
    """The 8 protected bytes of each status page, (fields, page, counter), in one call."""
    if not pages:
        return []
    payload = np.array([status_payload(f, page) for f, page, _ in pages], dtype="<u8")
    counters = np.array([counter for *_, counter in pages])
    return _protected(payload.view(np.uint8).reshape(-1, 8), np.full(len(pages), data_id), counters)


def _protected(
    payload: NDArray[np.uint8], data_ids: NDArray[np.int64], counters: NDArray[np.int64]
) -> list[bytes]:
    """Each row of ``payload`` (frames by 8 bytes) protected (profile 11, nibble mode)."""
    data = protect_rows(payload, data_ids, counters, E2EMode.NIBBLE).tobytes()
    return [data[k : k + 8] for k in range(0, len(data), 8)]
