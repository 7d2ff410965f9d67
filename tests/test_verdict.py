"""The rule after the estimator over many rows at once (daemon.verdict, the vectorised
gate 9 finding, Plausibility.advance, common.first_true), each against a reference that
takes one row or one tick at a time, written here from docs/can-interface.md section 3
and docs/plausibility.md."""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import example, given
from hypothesis import strategies as st

from tiremu.common.first_true import first_true
from tiremu.daemon.config import GateConfig
from tiremu.daemon.verdict import _gates, _slip_angle
from tiremu.dbc.quality import Gate
from tiremu.estimator.plausibility import (
    ALPHA_MIN_DEG,
    FY_MIN,
    SLIDING_MARGIN,
    X_CONTRADICTION,
    Finding,
    Plausibility,
    PlausibilityConfig,
    TickRows,
    config_table,
    judge_rows,
)

MS = 1_000_000
SPECIAL = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0])


def _value(low: float, high: float) -> st.SearchStrategy[float]:
    return st.floats(low, high) | SPECIAL


def _reference_before(
    g: GateConfig, fx: float, fy: float, fz: float, speed: float, mu: float
) -> Gate:
    """The first failing gate of section 3 before the slip angle's, one row in Python
    floats (each check as "not ok", so that a NaN fails it)."""
    if not speed >= g.v_min:
        return Gate.SPEED
    if not fz >= g.fz_min:
        return Gate.FZ
    mu_hat = mu if math.isfinite(mu) else abs(fy) / fz if fz > 0.0 else math.inf
    if not (abs(fx) <= g.fx_max * fz and abs(fx) <= g.fx_rel * mu_hat * fz):
        return Gate.FX
    if not abs(fy) >= g.fy_min * fz:
        return Gate.FY
    return Gate.NONE


def _reference_after(  # the first failing after it
    g: GateConfig, x_pa: float, mu: float, mu_std: float, settled: bool
) -> Gate:
    if not settled:
        return Gate.TRANSIENT
    if not x_pa <= g.x_max:
        return Gate.CONDITIONING
    if not (math.isfinite(mu_std) and mu_std <= g.std_max):
        return Gate.MU_STD
    if not (math.isfinite(mu) and mu <= g.mu_max):
        return Gate.MU_MAX
    return Gate.NONE


GATE_ROWS = st.lists(
    st.tuples(
        _value(-2000.0, 2000.0),  # fx
        _value(-6000.0, 6000.0),  # fy
        _value(-100.0, 9000.0),  # fz
        _value(0.0, 40.0),  # speed
        _value(-0.2, 0.4),  # x_pa
        _value(0.0, 2.5),  # mu
        _value(0.0, 0.2),  # mu_std
        st.booleans(),  # settled
        _value(-5.0, 5.0),  # alpha
    ),
    min_size=1,
    max_size=30,
)


@given(GATE_ROWS)
@example([(0.0, -1000.0, 0.0, 10.0, 0.1, math.nan, 0.01, True, 1.0)])  # Fz 0, no mu
def test_the_gates_of_many_rows_are_each_rows_gates(rows: list[tuple[float | bool, ...]]) -> None:
    g = GateConfig()
    cols = [np.array([r[k] for r in rows], dtype=np.float64) for k in range(7)]
    settled = np.array([r[7] for r in rows], dtype=np.bool_)
    alpha = np.array([r[8] for r in rows], dtype=np.float64)
    before, after = _gates(g, *cols[:4], *cols[4:], settled)
    high, low = _slip_angle(g, alpha)
    gates = list(Gate)
    for k, r in enumerate(rows):
        floats = tuple(float(v) for v in r[:7])
        fx, fy, fz, speed, _, mu, _ = floats
        assert gates[before[k]] is _reference_before(g, fx, fy, fz, speed, mu)
        assert gates[after[k]] is _reference_after(g, *floats[4:], bool(r[7]))
        assert bool(high[k]) == (abs(r[8]) >= g.alpha_min_deg)
        assert bool(low[k]) == (abs(r[8]) >= g.alpha_min_deg - g.alpha_hysteresis_deg)


def _reference_finding(row: tuple[float, ...], c: PlausibilityConfig) -> Finding:
    """docs/plausibility.md, "The rule", one row in Python floats."""
    fx, fy, fz, mz, alpha, a, sigma_mz = row
    if not all(math.isfinite(v) for v in row) or fz <= 0 or a <= 0:
        return Finding.NOT_EVALUABLE
    floor = 3 * sigma_mz + c.mz_offset_uncertainty_nm + c.lever_uncertainty_m * abs(fx)
    if abs(alpha) < ALPHA_MIN_DEG or abs(fy) < FY_MIN * fz or abs(mz) < floor:
        return Finding.NOT_EVALUABLE
    if a * fy == 0.0:  # Fy within FY_MIN Fz of 0 only when Fz underflows it
        return Finding.NOT_EVALUABLE
    x_pa = -mz / (a * fy)
    if not math.isfinite(x_pa):
        return Finding.NOT_EVALUABLE
    if (fy > 0) == (alpha > 0):
        return Finding.FY if x_pa < 0 else Finding.ALPHA
    if x_pa <= X_CONTRADICTION:
        return Finding.MZ
    if x_pa <= 0 and math.tan(math.radians(abs(alpha))) < SLIDING_MARGIN * abs(fy) / c.c_max:
        return Finding.MZ
    if x_pa >= -X_CONTRADICTION:
        return Finding.CONSISTENT
    return Finding.AGREES_NEAR_SLIDING if x_pa > 0 else Finding.NOT_EVALUABLE


FINDING_ROWS = st.lists(
    st.tuples(
        _value(-3000.0, 3000.0),  # fx
        _value(-6000.0, 6000.0),  # fy
        _value(-100.0, 9000.0),  # fz
        _value(-200.0, 200.0),  # mz
        _value(-8.0, 8.0),  # alpha
        _value(0.0, 0.1),  # a
        _value(0.0, 3.0),  # sigma_mz
        st.integers(0, 2),  # the row's config
    ),
    min_size=1,
    max_size=30,
)
CONFIGS = [
    PlausibilityConfig(),
    PlausibilityConfig(c_max=60_000.0, mz_offset_uncertainty_nm=0.5),
    PlausibilityConfig(c_max=300_000.0, lever_uncertainty_m=0.02),
]


@given(FINDING_ROWS)
@example(
    [
        (0.0, -2000.0, 4000.0, -5.0, 0.6, 0.05, 0.1, 0),
        (0.0, -2000.0, 4000.0, -5.0, 0.6, 0.05, 0.1, 2),
    ]
)
def test_the_findings_of_many_rows_are_each_rows_finding(rows: list[tuple[float, ...]]) -> None:
    """Each row judged with its own config (the wheels' c_max differ)."""
    cols = [np.array([r[k] for r in rows], dtype=np.float64) for k in range(7)]
    which = np.array([int(r[7]) for r in rows], dtype=np.intp)
    got = judge_rows(TickRows(*cols), config_table(CONFIGS), which)
    assert got == [_reference_finding(r[:7], CONFIGS[int(r[7])]) for r in rows]


TICK = 10 * MS
# runs of one finding (a run of several ticks is what clears or confirms)
FINDINGS = st.lists(
    st.tuples(st.sampled_from(list(Finding)), st.sampled_from([TICK, 5 * MS, 30 * MS])),
    max_size=40,
).flatmap(
    lambda runs: st.tuples(
        st.just(runs), st.lists(st.integers(1, 15), min_size=len(runs), max_size=len(runs))
    )
)


@given(FINDINGS, st.integers(1, 4))
def test_advancing_a_run_is_updating_tick_by_tick(
    runs: tuple[list[tuple[Finding, int]], list[int]], parts: int
) -> None:
    """Plausibility.advance, in runs cut anywhere, gives the states and confirmations of
    Plausibility.update at every tick (it skips the ticks that cannot change anything)."""
    config = PlausibilityConfig(detection_time_s=0.1)
    steps = [step for step, repeat in zip(*runs, strict=True) for step in [step] * repeat]
    times = np.cumsum([dt for _, dt in steps]).tolist()
    findings = [f for f, _ in steps]
    one, many = Plausibility(config, TICK), Plausibility(config, TICK)
    expected = []
    for k, (t, f) in enumerate(zip(times, findings, strict=True)):
        c = one.update(t, f)
        expected.append((one.state, c, k))
    got = []
    cuts = sorted({0, len(steps), *(len(steps) * j // parts for j in range(parts))})
    for a, b in itertools.pairwise(cuts):
        states, confirmations = many.advance(times[a:b], findings[a:b])
        confirmed = {k + a: c for k, c in confirmations}
        got.extend((s, confirmed.get(a + k), a + k) for k, s in enumerate(states))
    assert got == expected
    assert (many.state, many.suspected_since_ns) == (one.state, one.suspected_since_ns)


@given(
    st.integers(1, 20).flatmap(
        lambda n: st.lists(st.lists(st.booleans(), min_size=n, max_size=n), min_size=1, max_size=6)
    )
)
def test_first_true_is_numpys_select(conditions: list[list[bool]]) -> None:
    arrays = [np.array(c, dtype=np.bool_) for c in conditions]
    choices = list(range(10, 10 + len(arrays)))
    assert first_true(arrays, choices, -1).tolist() == np.select(arrays, choices, -1).tolist()
