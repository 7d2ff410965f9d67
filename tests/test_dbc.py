"""The reference CAN matrix (dbc/tiremu.dbc) against docs/can-interface.md sections 2-5."""

from __future__ import annotations

import subprocess
import sys
from enum import IntEnum
from pathlib import Path
from typing import Any

import canmatrix.formats
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tiremu import dbc
from tiremu.dbc.e2e import check, protect
from tiremu.dbc.quality import (
    BusState,
    Gate,
    Quality,
    RecordingState,
    ReservedCodes,
    ServiceState,
    reserved_codes,
)

DB = dbc.load_reference()
SIGNALS = [(m, s) for m in DB.messages for s in m.signals]

# (name, start, length, scale, offset, unit) of every input frame kind, from the brief.
INPUT_LAYOUT: dict[str, list[tuple[str, int, int, float, float, str]]] = {
    "WFT_F": [
        ("Fx", 0, 16, 0.5, -16384, "N"),
        ("Fy", 16, 18, 0.125, -16384, "N"),
        ("Fz", 34, 17, 0.25, -2048, "N"),
    ],
    "WFT_M": [
        ("Mx", 0, 16, 0.1, -3276.8, "Nm"),
        ("My", 16, 16, 0.1, -3276.8, "Nm"),
        ("Mz", 32, 18, 0.005, -655.36, "Nm"),
    ],
    "WFT_S": [
        ("WheelSpeed", 0, 16, 0.01, -327.68, "rad/s"),
        ("WheelAngle", 16, 16, 0.0001, 0, "rad"),
    ],
    "SLIP": [
        ("Speed", 0, 16, 0.01, 0, "m/s"),
        ("Vx", 16, 16, 0.01, -327.68, "m/s"),
        ("Vy", 32, 16, 0.01, -327.68, "m/s"),
        ("SlipAngle", 48, 16, 0.001, -32.768, "deg"),
    ],
    "PRES": [("Pressure", 0, 16, 0.001, 0, "bar")],
}
BASE_IDS = {"WFT_F": 0x100, "WFT_M": 0x108, "WFT_S": 0x110, "SLIP": 0x120, "PRES": 0x130}
SENDERS = {
    "WFT_F": "WFT_{w}",
    "WFT_M": "WFT_{w}",
    "WFT_S": "WFT_{w}",
    "SLIP": "SLIP_{w}",
    "PRES": "TPMS",
}
CYCLES_MS = {"WFT_F": 2, "WFT_M": 2, "WFT_S": 2, "SLIP": 4, "PRES": 100, "EST": 10, "STATUS": 100}

# Section 3: (start, length) of every EST field; bits 59-63 are reserved.
EST_LAYOUT = {
    "E2E_CRC": (0, 8),
    "E2E_Counter": (8, 4),
    "E2E_DataIDNibble": (12, 4),
    "Mu": (16, 11),
    "Quality": (27, 4),
    "MuStd": (31, 8),
    "Age": (39, 8),
    "SlipAngle": (47, 11),
    "MuLowerBound": (58, 1),
}
# (scale, offset, min, max) of the EST physical fields.
EST_SCALING = {
    "Mu": (0.001, 0.0, 0.0, 2.0),
    "MuStd": (0.002, 0.0, 0.0, 0.506),
    "Age": (0.01, 0.0, 0.0, 2.53),
    "SlipAngle": (0.02, -20.46, -20.46, 20.44),
}

# (start, length, page or None) of the STATUS fields.
STATUS_LAYOUT: dict[str, tuple[int, int, int | None]] = {
    "E2E_CRC": (0, 8, None),
    "E2E_Counter": (8, 4, None),
    "E2E_DataIDNibble": (12, 4, None),
    "Page": (16, 4, None),
    "ServiceState": (20, 2, 0),
    "RecordingState": (22, 3, 0),
    **{f"BusState{b}": (25 + 2 * b, 2, 0) for b in range(4)},
    **{
        f"Healthy_{kind}_{w}": (33 + 2 * i + k, 1, 0)
        for i, w in enumerate(dbc.WHEELS)
        for k, kind in enumerate(("WFT", "SLIP"))
    },
    **{f"Nominal_Pressure_{w}": (41 + i, 1, 0) for i, w in enumerate(dbc.WHEELS)},
    **{f"Nominal_Camber_{w}": (45 + i, 1, 0) for i, w in enumerate(dbc.WHEELS)},
    "SwVersionMajor": (49, 5, 0),
    "SwVersionMinor": (54, 5, 0),
    "SwVersionPatch": (59, 5, 0),
    **{f"FirstFailingGate_{w}": (20 + 4 * i, 4, 1) for i, w in enumerate(dbc.WHEELS)},
    "RejectedFrames": (36, 16, 1),
    "MissedTicks": (52, 12, 1),
}

ENUM_SIGNALS: dict[str, type[IntEnum]] = {
    "Quality": Quality,
    "ServiceState": ServiceState,
    "RecordingState": RecordingState,
    **{f"BusState{b}": BusState for b in range(4)},
    **{f"FirstFailingGate_{w}": Gate for w in dbc.WHEELS},
}
# Signals that are not physical quantities: E2E fields, enumerations, bits, counters.
NON_PHYSICAL = set(EST_LAYOUT) - set(EST_SCALING) | set(STATUS_LAYOUT)
PHYSICAL = [(m, s) for m, s in SIGNALS if s.name not in NON_PHYSICAL]


def _raw(signal: Any, value: float) -> int:
    """Raw value of a physical value of ``signal``."""
    return round((value - signal.offset) / signal.scale)


def _encode_one(message: Any, signal: Any, value: float) -> bytes:
    """Encode ``message`` with ``signal`` = ``value``, the others at their minimum.

    The page of a multiplexed message is the signal's own; the multiplexer itself gets
    ``value`` rounded, since cantools selects the page by ``int(value)``.
    """
    page = round(value) if signal.is_multiplexer else (signal.multiplexer_ids or [0])[0]
    in_page = [s for s in message.signals if s.multiplexer_ids is None or page in s.multiplexer_ids]
    data = {s.name: s.minimum for s in in_page} | {signal.name: value}
    data |= {s.name: page for s in in_page if s.is_multiplexer}
    return bytes(message.encode(data, strict=True))


def _ids(pairs: list[tuple[Any, Any]]) -> list[str]:
    return [f"{m.name}.{s.name}" for m, s in pairs]


# --- the file and the package ---------------------------------------------------------


def test_reference_dbc_path_is_the_shipped_file() -> None:
    path = dbc.reference_dbc_path()
    assert path.is_file()
    assert path == Path(dbc.__file__).parent / "tiremu.dbc"


def test_frames_and_ids_match_constants() -> None:
    assert {m.name: m.frame_id for m in DB.messages} == dict(dbc.FRAME_IDS)
    assert dict(dbc.EST_FRAME_IDS) == {w: 0x300 + i for i, w in enumerate(dbc.WHEELS)}
    assert dict(dbc.EST_DATA_IDS) == dict(dbc.EST_FRAME_IDS)
    assert dbc.STATUS_FRAME_ID == dbc.STATUS_DATA_ID == 0x310


def test_importing_the_package_does_not_import_cantools() -> None:
    code = "import sys, dbc, dbc.e2e, dbc.quality; sys.exit('cantools' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_every_frame_is_classic_8_byte_intel_unsigned() -> None:
    for message in DB.messages:
        assert message.length == 8
        assert not message.is_extended_frame
        assert not message.is_fd
        for s in message.signals:
            assert s.byte_order == "little_endian"
            assert not s.is_signed
            assert not s.is_float


@pytest.mark.parametrize("wheel", dbc.WHEELS)
def test_input_frames(wheel: str) -> None:
    index = dbc.WHEELS.index(wheel)
    for kind, layout in INPUT_LAYOUT.items():
        message = DB.get_message_by_name(f"{kind}_{wheel}")
        assert message.frame_id == BASE_IDS[kind] + index
        assert message.cycle_time == CYCLES_MS[kind]
        assert message.senders == [SENDERS[kind].format(w=wheel)]
        assert message.receivers == {"TIREMU"}
        got = [(s.name, s.start, s.length, s.scale, s.offset, s.unit) for s in message.signals]
        assert got == layout


@pytest.mark.parametrize("wheel", dbc.WHEELS)
def test_estimate_frame_layout(wheel: str) -> None:
    message = DB.get_message_by_name(f"EST_{wheel}")
    assert message.frame_id == dbc.EST_FRAME_IDS[wheel]
    assert message.cycle_time == CYCLES_MS["EST"]
    assert message.senders == ["TIREMU"]
    assert {s.name: (s.start, s.length) for s in message.signals} == EST_LAYOUT
    for s in message.signals:
        # One field at its all-ones raw value sets exactly its own bits, LSB first.
        mask = ((1 << s.length) - 1) << EST_LAYOUT[s.name][0]
        frame = mask.to_bytes(8, "little")
        decoded = message.decode(frame, decode_choices=False, scaling=False)
        assert decoded == {n: (1 << s.length) - 1 if n == s.name else 0 for n in EST_LAYOUT}
        assert int.from_bytes(_encode_all_but(message, s.name), "little") & mask == 0
    covered = sum(((1 << ln) - 1) << st_ for st_, ln in EST_LAYOUT.values())
    assert covered == (1 << 59) - 1  # bits 59-63 reserved: no signal


def _encode_all_but(message: Any, name: str) -> bytes:
    """Raw encoding with every field all ones except ``name`` at 0."""
    data = {s.name: 0 if s.name == name else (1 << s.length) - 1 for s in message.signals}
    return bytes(message.encode(data, scaling=False, strict=False))


@pytest.mark.parametrize("wheel", dbc.WHEELS)
def test_estimate_frame_scaling(wheel: str) -> None:
    message = DB.get_message_by_name(f"EST_{wheel}")
    for name, (scale, offset, lo, hi) in EST_SCALING.items():
        s = message.get_signal_by_name(name)
        assert (s.scale, s.offset, s.minimum, s.maximum) == (scale, offset, lo, hi)
    assert _raw(message.get_signal_by_name("Mu"), 2.0) == 2000
    assert _raw(message.get_signal_by_name("MuStd"), 0.506) == 253
    assert _raw(message.get_signal_by_name("Age"), 2.53) == 253
    assert _raw(message.get_signal_by_name("SlipAngle"), 20.44) == 2045
    assert message.get_signal_by_name("E2E_Counter").maximum == 14


def test_status_frame_layout() -> None:
    message = DB.get_message_by_name("STATUS")
    assert message.frame_id == 0x310
    assert message.cycle_time == CYCLES_MS["STATUS"]
    assert message.senders == ["TIREMU"]
    got = {
        s.name: (s.start, s.length, s.multiplexer_ids[0] if s.multiplexer_ids else None)
        for s in message.signals
    }
    assert got == STATUS_LAYOUT
    assert [s.name for s in message.signals if s.is_multiplexer] == ["Page"]
    for page in (0, 1):
        used = [(st_, ln) for st_, ln, p in STATUS_LAYOUT.values() if p in (None, page)]
        assert sum(ln for _, ln in used) == 64
        assert sum(((1 << ln) - 1) << st_ for st_, ln in used) == (1 << 64) - 1


# --- an independent parser ------------------------------------------------------------


def test_canmatrix_agrees_with_cantools() -> None:
    matrix = canmatrix.formats.loadp_flat(str(dbc.reference_dbc_path()))
    assert sorted(f.name for f in matrix.frames) == sorted(m.name for m in DB.messages)
    for message in DB.messages:
        frame = matrix.frame_by_name(message.name)
        assert frame.arbitration_id.id == message.frame_id
        assert frame.size == message.length
        assert frame.cycle_time == message.cycle_time
        assert frame.transmitters == message.senders
        assert sorted(s.name for s in frame.signals) == sorted(s.name for s in message.signals)
        for s in message.signals:
            other = frame.signal_by_name(s.name)
            # Both number little-endian start bits as the DBC does (LSB); ours are all Intel.
            assert other.is_little_endian and s.byte_order == "little_endian"
            assert other.start_bit == s.start
            assert other.size == s.length
            assert other.is_signed == s.is_signed
            assert float(other.factor) == s.scale
            assert float(other.offset) == s.offset
            assert float(other.min) == s.minimum
            assert float(other.max) == s.maximum
            assert other.unit == (s.unit or "")
            assert other.values == {k: str(v) for k, v in (s.choices or {}).items()}
            assert other.is_multiplexer == s.is_multiplexer
            assert other.mux_val == (s.multiplexer_ids[0] if s.multiplexer_ids else None)


# --- values ---------------------------------------------------------------------------


@pytest.mark.parametrize(("message", "signal"), SIGNALS, ids=_ids(SIGNALS))
def test_range_ends_round_trip(message: Any, signal: Any) -> None:
    for value in (signal.minimum, signal.maximum):
        decoded = message.decode(_encode_one(message, signal, value), decode_choices=False)
        assert decoded[signal.name] == pytest.approx(value, abs=1e-9)


@given(st.sampled_from(SIGNALS), st.floats(0.0, 1.0))
def test_round_trip_within_half_lsb(pair: tuple[Any, Any], fraction: float) -> None:
    message, signal = pair
    value = signal.minimum + fraction * (signal.maximum - signal.minimum)
    decoded = message.decode(_encode_one(message, signal, value), decode_choices=False)
    assert abs(decoded[signal.name] - value) <= signal.scale / 2 * (1 + 1e-9)


@pytest.mark.parametrize(("message", "signal"), PHYSICAL, ids=_ids(PHYSICAL))
def test_physical_signal_reserves_two_highest_raw_codes(message: Any, signal: Any) -> None:
    codes = reserved_codes(signal.length)
    assert codes == ((1 << signal.length) - 1, (1 << signal.length) - 2)
    assert signal.choices == {codes.not_available: "NOT_AVAILABLE", codes.error: "ERROR"}
    assert _raw(signal, signal.minimum) == 0
    assert _raw(signal, signal.maximum) < codes.error
    if signal.name != "Mu":  # Mu ends at raw 2000 = 2.000 (section 3)
        assert _raw(signal, signal.maximum) == codes.error - 1
    decoded = message.decode((codes.error << signal.start).to_bytes(8, "little"))
    assert decoded[signal.name] == "ERROR"


def test_physical_signals_are_the_expected_ones() -> None:
    est = {s.name for m, s in PHYSICAL if m.name.startswith("EST_")}
    assert est == set(EST_SCALING)
    assert not [s for m, s in PHYSICAL if m.name == "STATUS"]
    inputs = {s.name for m, s in PHYSICAL if m.senders != ["TIREMU"]}
    assert inputs == {name for layout in INPUT_LAYOUT.values() for name, *_ in layout}


@pytest.mark.parametrize(("message", "signal"), SIGNALS, ids=_ids(SIGNALS))
def test_value_tables_equal_enums(message: Any, signal: Any) -> None:
    choices = {k: str(v) for k, v in (signal.choices or {}).items()}
    if signal.name in ENUM_SIGNALS:
        assert choices == {e.value: e.name for e in ENUM_SIGNALS[signal.name]}
        assert signal.maximum == max(ENUM_SIGNALS[signal.name])
    elif signal.name in NON_PHYSICAL:
        assert choices == {}


def test_reserved_codes() -> None:
    assert reserved_codes(8) == ReservedCodes(not_available=255, error=254)
    assert reserved_codes(11) == (0x7FF, 0x7FE)
    with pytest.raises(ValueError):
        reserved_codes(1)


@pytest.mark.parametrize("wheel", dbc.WHEELS)
def test_protected_estimate_decodes(wheel: str) -> None:
    message = DB.get_message_by_name(f"EST_{wheel}")
    values = {
        "E2E_CRC": 0,
        "E2E_Counter": 0,
        "E2E_DataIDNibble": 0,
        "Mu": 0.873,
        "Quality": Quality.VALID,
        "MuStd": 0.012,
        "Age": 0.05,
        "SlipAngle": -3.5,
        "MuLowerBound": 0,
    }
    data_id = dbc.EST_DATA_IDS[wheel]
    frame = protect(message.encode(values), data_id, 9)
    assert check(frame, data_id)
    decoded = message.decode(frame, decode_choices=False)
    assert decoded["E2E_CRC"] == frame[0]
    assert decoded["E2E_Counter"] == 9
    assert decoded["E2E_DataIDNibble"] == data_id >> 8
    for name in ("Mu", "MuStd", "Age", "SlipAngle"):
        assert decoded[name] == pytest.approx(values[name], abs=1e-9)
    assert decoded["Quality"] == Quality.VALID
