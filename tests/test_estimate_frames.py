"""The estimate frame's encoding (docs/can-interface.md section 3), checked by decoding
with cantools and the DBC (an independent reader): every raw code as an independent
one-value reference computes it, within half a bit (a bit, rounded up, for mu_std) or
saturated, reserved codes where the fields say so, and E2E intact."""

from __future__ import annotations

import math
from typing import cast

from hypothesis import example, given
from hypothesis import strategies as st

from tests.brush_frames import DB
from tiremu.daemon.frames import Code, EstimateFields, encode_estimates
from tiremu.dbc.e2e import COUNTER_MAX, check
from tiremu.dbc.quality import Quality

MESSAGE = DB.get_message_by_name("EST_FR")
NUMBERS = st.floats(allow_nan=True, allow_infinity=True, width=64) | st.floats(-30.0, 30.0)
FIELD = st.sampled_from([Code.NOT_AVAILABLE, Code.ERROR]) | NUMBERS
# name in the DBC, (lsb, offset, top, bits), rounded up
SIGNALS = {
    "mu": ("Mu", 0.001, 0.0, 2000, 11, False),
    "mu_std": ("MuStd", 0.002, 0.0, 253, 8, True),
    "age_s": ("Age", 0.01, 0.0, 253, 8, False),
    "slip_deg": ("SlipAngle", 0.02, -20.46, 2045, 11, False),
}
FIELDS = st.builds(
    EstimateFields, FIELD, st.sampled_from(list(Quality)), FIELD, FIELD, FIELD, st.booleans()
)


def _expected_raw(
    value: float | Code, lsb: float, offset: float, top: int, bits: int, up: bool
) -> int:
    """The raw code by docs/can-interface.md sections 2 and 3, one value at a time in Python
    floats: reserved codes, saturation, round half to even (rounded up for mu_std)."""
    if value is Code.NOT_AVAILABLE:
        return (1 << bits) - 1
    if value is Code.ERROR or not math.isfinite(value):
        return (1 << bits) - 2
    if abs(value) > 1e300:  # beyond any bit: saturated
        return top if value > 0 else (1 if up else 0)
    scaled = (value - offset) / lsb
    raw = max(math.ceil(scaled - 1e-9), 1) if up else round(scaled)
    return min(max(raw, 0), top)


@given(st.lists(FIELDS, min_size=1, max_size=40), st.integers(0, COUNTER_MAX))
@example([EstimateFields(0.0005, Quality.VALID, 0.004, 2.535, -20.47, True)], 0)
@example([EstimateFields(1e308, Quality.VALID, -1e308, 1e306, -1e307, False)], 14)
def test_estimate_frames_decode_to_their_fields(fields: list[EstimateFields], first: int) -> None:
    """Encoded together (one array call) and one by one, each frame as its fields say."""
    data_id = MESSAGE.frame_id
    counters = [(first + k) % (COUNTER_MAX + 1) for k in range(len(fields))]
    together = encode_estimates(fields, counters, [data_id] * len(fields))
    for f, counter, frame in zip(fields, counters, together, strict=True):
        assert frame == encode_estimates([f], [counter], [data_id])[0]  # alone
        assert check(frame, data_id) and frame[1] & 0x0F == counter
        decoded = MESSAGE.decode(frame, decode_choices=False, scaling=False)
        raw = {name: int(value) for name, value in cast(dict[str, float], decoded).items()}
        assert raw["Quality"] == int(f.quality) and raw["MuLowerBound"] == int(f.lower_bound)
        for name, (signal, lsb, offset, top, bits, up) in SIGNALS.items():
            value = getattr(f, name)
            assert raw[signal] == _expected_raw(value, lsb, offset, top, bits, up), (name, value)
            if not isinstance(value, Code) and math.isfinite(value):  # within the bit
                physical = raw[signal] * lsb + offset
                target = min(max(value, offset + (lsb if up else 0.0)), offset + top * lsb)
                slack = lsb + 1e-9 if up else lsb / 2 + 1e-9
                assert -1e-9 <= (physical - target if up else abs(physical - target)) <= slack
