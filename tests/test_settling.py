"""The transient test (estimator/settling.py) against a real streaming filter."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.filters import StreamingLowPass
from estimator.settling import SettlingTest

RATE = 500.0
TICK = 5  # samples per 10 ms tick


def run(signal: np.ndarray) -> np.ndarray:
    """Settled-or-not per tick for a 1-signal input filtered as the daemon filters it."""
    lp = StreamingLowPass(10.0, RATE, 2)
    test = SettlingTest(1, RATE, lp.group_delay_s)
    out = []
    for start in range(0, signal.size, TICK):
        block = signal[start : start + TICK, None]
        y = lp.process(block)
        out.append(bool(test.update(block, y[-1])[0]))
    return np.asarray(out)


def test_the_window_is_centred_on_the_filter_delay():
    lp = StreamingLowPass(10.0, RATE, 2)
    test = SettlingTest(1, RATE, lp.group_delay_s)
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
    test = SettlingTest(1, RATE, lp.group_delay_s)
    block = np.full((TICK, 1), 3.0)
    assert test.update(block, lp.process(block)[-1])[0]  # like the filter: steady at once
    step = np.full((TICK, 1), 9.0)
    assert not test.update(step, lp.process(step)[-1])[0]
    test.reset()
    lp.reset()
    assert test.update(step, lp.process(step)[-1])[0]  # a new start at the new value
