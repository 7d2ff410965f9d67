"""Decoding an input frame (daemon/inputs.py): the axis map applied once, at decode time,
and reserved codes from dbc.quality.reserved_codes (docs/can-interface.md section 2)."""

from __future__ import annotations

import pytest

from tiremu.daemon.config import InputConfig
from tiremu.daemon.inputs import InputDecoder, Sample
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
