"""The transient test (estimator/settling.py) against a real streaming filter."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tiremu.estimator.filters import StreamingLowPass
from tiremu.estimator.settling import SettlingGroup

RATE = 500.0
TICK = 5  # samples per 10 ms tick


def run(signal: np.ndarray) -> np.ndarray:
    """Settled-or-not per tick for a 1-signal input filtered as the daemon filters it."""
    lp = StreamingLowPass(10.0, RATE, 2)
    test = SettlingGroup(RATE, lp.group_delay_s)
    member = test.add([0.0])
    out = []
    for start in range(0, signal.size, TICK):
        block = signal[start : start + TICK, None]
        y = lp.process(block)
        out.append(bool(test.update({member: (block, y[-1])})[member][0]))
    return np.asarray(out)


def test_the_window_is_centred_on_the_filter_delay():
    lp = StreamingLowPass(10.0, RATE, 2)
    test = SettlingGroup(RATE, lp.group_delay_s)
    assert (test.window - 1) / 2 / RATE == pytest.approx(lp.group_delay_s, abs=1 / RATE)


@pytest.mark.parametrize("noise", [0.0, 0.5])
def test_a_ramp_is_settled(noise):
    rng = np.random.default_rng(3)
    t = np.arange(0, 6.0, 1 / RATE)
    x = 20.0 * t + noise * rng.standard_normal(t.size)  # Mz growing 20 Nm/s
    settled = run(x)[20:]
    assert settled.mean() >= 0.97


@pytest.mark.parametrize("noise", [0.0, 0.5])
def test_a_step_is_a_transient_until_the_filter_settles(noise):
    rng = np.random.default_rng(4)
    t = np.arange(0, 4.0, 1 / RATE)
    x = np.where(t < 2.0, 20.0, 15.0) + noise * rng.standard_normal(t.size)  # 5 Nm step
    settled = run(x)
    step_tick = 200
    assert settled[150:step_tick].mean() >= 0.95  # steady before the step
    after = np.flatnonzero(settled[step_tick:])[0]
    assert 9 <= after <= 20  # settled again after the filter's settling time (4 tau_g)
    assert not settled[step_tick : step_tick + 9].any()
    assert settled[step_tick + 20 :].mean() >= 0.97


def test_a_steady_start_is_settled_and_a_restart_forgets_the_past():
    lp = StreamingLowPass(10.0, RATE, 2)
    test = SettlingGroup(RATE, lp.group_delay_s)
    m = test.add([0.0])
    block = np.full((TICK, 1), 3.0)
    assert test.update({m: (block, lp.process(block)[-1])})[m][0]  # steady at once
    step = np.full((TICK, 1), 9.0)
    assert not test.update({m: (step, lp.process(step)[-1])})[m][0]
    test.reset(m)
    lp.reset()
    assert test.update({m: (step, lp.process(step)[-1])})[m][0]  # a new start at the new value


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2), st.integers(1, 8)), min_size=1, max_size=120))
def test_a_member_does_not_depend_on_the_other_members(schedule):
    """Members updated together in one group give what each gives alone: per member the
    same samples, whoever else is updated, restarted or idle at that tick."""
    rng = np.random.default_rng(len(schedule))
    lp = StreamingLowPass(10.0, RATE, 2)
    joint = SettlingGroup(RATE, lp.group_delay_s)
    alone = [SettlingGroup(RATE, lp.group_delay_s) for _ in range(3)]
    widths = (3, 3, 4)
    floors = [np.full(w, 0.01 * (k + 1)) for k, w in enumerate(widths)]
    members = [joint.add(f) for f in floors]
    singles = [a.add(f) for a, f in zip(alone, floors, strict=True)]
    level = np.array([20.0, -300.0, 4000.0, 1.0])
    for tick, (who, n) in enumerate(schedule):
        blocks = {}
        for k in range(3):
            if k == who and tick % 7 == 3:  # a restart of one member
                joint.reset(members[k])
                alone[k].reset(singles[k])
            if (k + tick) % 4 == 0:
                continue  # idle this tick
            raw = level[: widths[k]] + rng.normal(size=(n if k == who else 5, widths[k]))
            blocks[k] = (raw, raw[-1] + 0.5 * rng.normal(size=widths[k]))
        if not blocks:
            continue
        together = joint.update({members[k]: b for k, b in blocks.items()})
        for k, b in blocks.items():
            np.testing.assert_array_equal(
                together[members[k]], alone[k].update({singles[k]: b})[singles[k]]
            )
