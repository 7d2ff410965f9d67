"""Decoding an input frame (daemon/inputs.py): the axis map applied once, at decode time,
and reserved codes from dbc.quality.reserved_codes (docs/can-interface.md section 2)."""

from __future__ import annotations

import math
from typing import Any

import cantools
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from tiremu.daemon.config import InputConfig
from tiremu.daemon.inputs import BusDecoder, InputDecoder, Sample
from tiremu.dbc import load_reference
from tiremu.dbc.quality import reserved_codes
from tiremu.estimator.axes import AxisMap

DB = load_reference()
FORCES = DB.get_message_by_name("WFT_F_FR")


def _decoder(axes: AxisMap) -> InputDecoder:
    config = InputConfig(
        name="forces",
        bus="meas",
        message=FORCES.name,
        frame_id=FORCES.frame_id,
        extended=FORCES.is_extended_frame,
        length=FORCES.length,
        fd=False,
        signals={"fx": "Fx", "fy": "Fy", "fz": "Fz"},
        rate_hz=500.0,
        timeout_s=0.02,
        axes=axes,
        required=True,
    )
    return InputDecoder(config, FORCES)


@pytest.mark.parametrize("convention", ["iso", "sae", "iso-mirrored"])
def test_the_axis_map_is_applied_at_decode_time(convention):
    sensor = {"Fx": 812.5, "Fy": -2345.125, "Fz": 4100.25}  # exact in the DBC's scaling
    status, values = _decoder(AxisMap.named(convention)).decode(FORCES.encode(sensor))
    assert status is Sample.OK
    negated = {"iso": set(), "sae": {"fy", "fz"}, "iso-mirrored": {"fy"}}[convention]
    expected = {
        q: (-1.0 if q in negated else 1.0) * sensor[q.capitalize()] for q in ("fx", "fy", "fz")
    }
    assert dict(zip(("fx", "fy", "fz"), values, strict=True)) == expected


@pytest.mark.parametrize("code", ["not_available", "error"])
def test_a_reserved_code_makes_the_sample_invalid(code):
    signal = FORCES.get_signal_by_name("Fy")
    raw = getattr(reserved_codes(signal.length), code)
    data = bytearray(FORCES.encode({"Fx": 0.0, "Fy": 0.0, "Fz": 4000.0}, scaling=True))
    payload = int.from_bytes(data, "little")
    mask = ((1 << signal.length) - 1) << signal.start
    frame = ((payload & ~mask) | (raw << signal.start)).to_bytes(len(data), "little")
    assert FORCES.decode(frame, scaling=False, decode_choices=False)["Fy"] == raw  # in Fy
    status, _ = _decoder(AxisMap.named("iso")).decode(frame)
    assert status is Sample.INVALID


# Every kind of field decode_array takes: little- and big-endian, signed and unsigned,
# ranges narrower than the raw codes, an IEEE float, roles inside and outside the axis map.
MIXED_DBC = """VERSION ""
NS_ :
BS_:
BU_: A
BO_ 100 MIXED: 8 A
 SG_ Fx : 0|12@1- (0.5,0) [-1000|1000] "N" A
 SG_ Fy : 23|14@0+ (0.125,-1000) [-1000|1000] "N" A
 SG_ Fz : 39|10@0- (2,100) [-900|1200] "N" A
 SG_ SlipAngle : 40|6@1- (0.25,0) [-7|7] "deg" A
 SG_ Speed : 48|16@1+ (0.01,0) [0|600] "m/s" A
 SG_ Flag : 12|1@1+ (1,0) [0|1] "" A
BO_ 101 FLOATS: 8 A
 SG_ Mz : 0|32@1- (1,0) [-1000|1000] "Nm" A
 SG_ My : 32|16@1+ (0.1,-3276.8) [-3276.8|3276.5] "Nm" A
BO_ 102 WIDE: 8 A
 SG_ Fz : 0|64@1- (1,0) [-1e19|1e19] "N" A
BO_ 103 WIDEU: 8 A
 SG_ Speed : 7|64@0+ (1,0) [0|1.9e19] "m/s" A
SIG_VALTYPE_ 101 Mz : 1;
"""
MIXED_ROLES = {
    "MIXED": {
        "fx": "Fx",
        "speed": "Speed",
        "fy": "Fy",
        "fz": "Fz",
        "alpha": "SlipAngle",
        "camber": "Flag",  # 1 bit: no reserved codes
    },
    "FLOATS": {"mz": "Mz", "my": "My"},
    "WIDE": {"fz": "Fz"},
    "WIDEU": {"speed": "Speed"},
}


def _mixed_decoder(name: str, axes: AxisMap) -> tuple[InputDecoder, Any]:
    message = cantools.database.load_string(MIXED_DBC, "dbc").get_message_by_name(name)
    config = InputConfig(
        name=name.lower(),
        bus="meas",
        message=name,
        frame_id=message.frame_id,
        extended=False,
        length=8,
        fd=False,
        signals=MIXED_ROLES[name],
        rate_hz=500.0,
        timeout_s=0.02,
        axes=axes,
        required=True,
    )
    return InputDecoder(config, message), message


def _cantools_reference(message: Any, roles: dict[str, str], axes: AxisMap, payload: bytes):
    """(valid, role values) as cantools decodes the payload: raw * scale + offset, invalid
    for a reserved code of an unsigned field or a value outside the DBC range."""
    raw = message.decode(payload, scaling=False, decode_choices=False)
    ok, sensor = True, {}
    for role, name in roles.items():
        sig = message.get_signal_by_name(name)
        value = raw[name] * sig.scale + sig.offset
        reserved = not sig.is_signed and not sig.is_float and sig.length >= 2
        if reserved and raw[name] >= (1 << sig.length) - 2:
            ok = False
        low = sig.minimum - 1e-9 * abs(sig.minimum)
        high = sig.maximum + 1e-9 * abs(sig.maximum)
        ok = ok and math.isfinite(value) and low <= value <= high
        sensor[role] = value
    internal = axes.apply(sensor)
    return ok, internal, sensor


@settings(max_examples=60, deadline=None)
@given(
    name=st.sampled_from(sorted(MIXED_ROLES)),
    convention=st.sampled_from(["iso", "sae", "iso-mirrored"]),
    payloads=st.lists(st.binary(min_size=8, max_size=8), min_size=1, max_size=40),
)
def test_decode_array_is_cantools_row_by_row_in_any_block(name, convention, payloads):
    axes = AxisMap.named(convention)
    decoder, message = _mixed_decoder(name, axes)
    block = np.frombuffer(b"".join(payloads), np.uint8).reshape(len(payloads), 8)
    ok, values = decoder.decode_array(block)
    for k, payload in enumerate(payloads):
        ref_ok, internal, sensor = _cantools_reference(message, MIXED_ROLES[name], axes, payload)
        assert bool(ok[k]) == ref_ok
        expected = [internal[r] if r in internal else sensor[r] for r in decoder.roles]
        _assert_same_bits(values[k], np.array(expected, np.float64))
        one_ok, one = decoder.decode_array(block[k : k + 1])  # the same alone
        assert bool(one_ok[0]) == ref_ok
        _assert_same_bits(one[0], values[k])


def _assert_same_bits(got: np.ndarray, expected: np.ndarray) -> None:
    """Equal bit for bit (-0.0 is not 0.0), NaN where the other has NaN (of any payload)."""
    nan = np.isnan(expected)
    np.testing.assert_array_equal(np.isnan(got), nan)
    np.testing.assert_array_equal(got[~nan].view(np.uint64), expected[~nan].view(np.uint64))


@settings(max_examples=60, deadline=None)
@given(
    convention=st.sampled_from(["iso", "sae", "iso-mirrored"]),
    frames=st.lists(
        st.tuples(st.sampled_from(["MIXED", "WIDE", "WIDEU"]), st.binary(min_size=8, max_size=8)),
        min_size=1,
        max_size=40,
    ),
)
@example("iso", [("WIDEU", b"\xff" * 8), ("MIXED", bytes(8)), ("WIDE", b"\x80" + bytes(7))])
def test_a_bus_decodes_its_inputs_together_as_cantools_row_by_row(convention, frames):
    """BusDecoder: the integer-only inputs of a bus in one table, any mix of rows; the
    float input is left to decode alone."""
    axes = AxisMap.named(convention)
    names = ["MIXED", "FLOATS", "WIDE", "WIDEU"]
    pairs = [_mixed_decoder(name, axes) for name in names]
    bus = BusDecoder([d for d, _ in pairs])
    assert bus.together.tolist() == [True, False, True, True, False]
    which = np.array([names.index(name) for name, _ in frames], np.intp)
    block = np.frombuffer(b"".join(p for _, p in frames), np.uint8).reshape(len(frames), 8)
    ok, values = bus.decode(block, which)
    for k, (name, payload) in enumerate(frames):
        decoder, message = pairs[names.index(name)]
        ref_ok, internal, sensor = _cantools_reference(message, MIXED_ROLES[name], axes, payload)
        assert bool(ok[k]) == ref_ok
        expected = [internal[r] if r in internal else sensor[r] for r in decoder.roles]
        _assert_same_bits(values[k, : len(decoder.roles)], np.array(expected, np.float64))
