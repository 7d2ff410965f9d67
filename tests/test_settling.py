"""The transient test (estimator/settling.py) against a real streaming filter."""

from __future__ import annotations

from statistics import NormalDist

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tiremu.estimator.filters import StreamingLowPass
from tiremu.estimator.settling import SettlingGroup

RATE = 500.0
TICK = 5  # samples per 10 ms tick


def tick(test: SettlingGroup, m: int, raw: np.ndarray, y_last: np.ndarray) -> bool:
    """One tick of one member: its samples and the filter's output at the last."""
    flags = test.update({m: (raw, np.array([raw.shape[0]]), y_last[None, :])})[m]
    assert flags.shape == (1, raw.shape[1])
    return bool(flags[0].all())


def run(signal: np.ndarray) -> np.ndarray:
    """Settled-or-not per tick for a 1-signal input filtered as the daemon filters it."""
    lp = StreamingLowPass(10.0, RATE, 2)
    test = SettlingGroup(RATE, lp.group_delay_s)
    member = test.add([0.0])
    out = []
    for start in range(0, signal.size, TICK):
        block = signal[start : start + TICK, None]
        y = lp.process(block)
        out.append(tick(test, member, block, y[-1]))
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
    assert tick(test, m, block, lp.process(block)[-1])  # steady at once
    step = np.full((TICK, 1), 9.0)
    assert not tick(test, m, step, lp.process(step)[-1])
    test.reset(m)
    lp.reset()
    assert tick(test, m, step, lp.process(step)[-1])  # a new start at the new value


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
            y = raw[-1] + 0.5 * rng.normal(size=widths[k])
            blocks[k] = (raw, np.array([raw.shape[0]]), y[None, :])
        if not blocks:
            continue
        together = joint.update({members[k]: b for k, b in blocks.items()})
        for k, b in blocks.items():
            np.testing.assert_array_equal(
                together[members[k]], alone[k].update({singles[k]: b})[singles[k]]
            )


def reference(
    test: SettlingGroup, floor: float, ticks: list[np.ndarray], ys: list[float]
) -> tuple[list[bool], float]:
    """The rule of the module docstring for one signal, written out sample by sample: the
    window's mean of the last W samples (the first sample before the start), the robust
    scale of the past residuals (a Gaussian's sigma from their MAD; at the 8th to the 40th,
    then every 20th), samples since the last failure. Returns the flags and the last scale."""
    samples: list[float] = []
    residuals: list[float] = []
    scale, passed, out = 0.0, test.hold, []
    for raw, y in zip(ticks, ys, strict=True):
        samples += raw.tolist()
        window = ([samples[0]] * test.window + samples)[-test.window :]
        n = len(residuals)
        if n >= 8 and (n < 40 or n % 20 == 0):
            past = np.array(residuals[-200:])
            scale = float(np.median(np.abs(past - np.median(past)))) / NormalDist().inv_cdf(0.75)
        r = y - sum(window) / len(window)
        residuals.append(r)
        limit = max(test.k * scale, test.rel * abs(y), floor, 1e-9 * (1 + abs(y)))
        passed = passed + raw.size if abs(r) <= limit else 0
        out.append(passed >= test.hold)
    return out, scale


@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.integers(1, 9), min_size=60, max_size=400),
    st.lists(st.integers(1, 300), min_size=1, max_size=10),
    st.floats(0.0, 3.0),
)
def test_runs_of_ticks_give_the_tick_by_tick_flags_and_the_rule(sizes, cuts, noise):
    """The same samples as one tick per call, as runs of ticks cut anywhere, and as the rule
    written out (reference): the same flags."""
    rng = np.random.default_rng(len(sizes))
    lp = StreamingLowPass(10.0, RATE, 2)
    x = np.concatenate(
        [rng.normal(10.0 * (k // 60 % 2), noise + 0.01, n) for k, n in enumerate(sizes)]
    )
    y = lp.process(x[:, None])[:, 0]
    ends = np.cumsum(sizes)
    ticks = np.split(x, ends[:-1])
    one, runs = SettlingGroup(RATE, lp.group_delay_s), SettlingGroup(RATE, lp.group_delay_s)
    m, m2 = one.add([0.05]), runs.add([0.05])
    by_tick = [tick(one, m, t[:, None], y[e - 1 : e]) for t, e in zip(ticks, ends, strict=True)]
    got: list[bool] = []
    start = 0
    for cut in [*cuts, len(sizes)]:
        stop = min(start + cut, len(sizes))
        if stop <= start:
            continue
        base = 0 if start == 0 else ends[start - 1]
        block = (
            x[base : ends[stop - 1], None],
            ends[start:stop] - base,
            y[ends[start:stop] - 1, None],
        )
        got += runs.update({m2: block})[m2][:, 0].tolist()
        start = stop
    assert got == by_tick
    flags, scale = reference(one, 0.05, ticks, y[ends - 1].tolist())
    assert by_tick == flags
    # the scale carried to the next tick (a median of the same residuals, however summed;
    # the only member: column 0)
    assert one._scale[0] == runs._scale[0] == pytest.approx(scale, rel=1e-12)
