"""A recording's wall clock (replay/timebase.py): monotonic instants to wall time through
the (t_mono_ns, log_time) pairs of its ticks, or of its events without ticks."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tiremu.daemon import mcap_format as fmt
from tiremu.replay.timebase import ClockPairs


class _Record(NamedTuple):
    topic: str
    log_time: int
    data: dict[str, Any]


def _reference(pairs: list[tuple[int, int]], instants: list[int]) -> list[int]:
    """The rule written out: the last pair per instant; an instant takes the offset of the
    latest pair at or before it, the first pair's before all of them."""
    last = dict(pairs)
    ordered = sorted(last)
    out = []
    for t in instants:
        before = [m for m in ordered if m <= t]
        m = before[-1] if before else ordered[0]
        out.append(t + last[m] - m)
    return out


INSTANT = st.integers(0, 60)  # few instants: pairs at one instant, instants between pairs
PAIR = st.tuples(INSTANT, st.integers(1_700_000_000 * 10**9, 1_700_000_001 * 10**9))


@settings(max_examples=200, deadline=None)
@given(
    st.lists(PAIR, max_size=30),
    st.lists(PAIR, max_size=10),
    st.lists(INSTANT, min_size=1, max_size=20),
)
def test_ticks_pairs_map_the_instants_events_only_without_ticks(ticks, events, instants):
    records = [_Record(fmt.TICK_TOPIC, w, {"t_mono_ns": m, "missed": 0}) for m, w in ticks]
    records += [_Record(fmt.EVENTS_TOPIC, w, {"kind": "x", "t_mono_ns": m}) for m, w in events]
    records.append(_Record("/can/meas", 5, {"id": 1}))  # a frame: no pair
    rng = np.random.default_rng(len(records))
    order = rng.permutation(len(records)).tolist()
    shuffled = [records[k] for k in order]
    pairs = ClockPairs()
    for r in shuffled:
        pairs.add(r)
    clock = pairs.clock()
    used = [(r.data["t_mono_ns"], r.log_time) for r in shuffled if r.topic == fmt.TICK_TOPIC]
    if not used:
        used = [(r.data["t_mono_ns"], r.log_time) for r in shuffled if r.topic == fmt.EVENTS_TOPIC]
    got = clock.wall_ns(np.array(instants, np.int64)).tolist()
    assert bool(clock) == bool(used)
    assert got == (_reference(used, instants) if used else instants)


def test_a_record_without_a_monotonic_time_gives_no_pair():
    pairs = ClockPairs()
    pairs.add(_Record(fmt.EVENTS_TOPIC, 2_000, {"kind": "start", "t_mono_ns": 1_000}))
    pairs.add(_Record(fmt.TICK_TOPIC, 9_000, {"missed": 0}))  # malformed: no t_mono_ns
    assert pairs.clock().wall_ns(np.array([1_500])).tolist() == [2_500]
