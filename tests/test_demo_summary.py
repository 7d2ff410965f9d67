"""The demo's error per surface and per change (tiremu.demo_summary), on constructed ticks."""

from __future__ import annotations

import numpy as np
import pytest

from tiremu.demo_command import timing_note
from tiremu.demo_summary import SETTLE_S, TRUTH_STEP_S, surface_stats
from tiremu.sim.scenarios import Surface

SURFACES = (
    Surface("dry", 1.0, 7.8, 0.0, 2.0),
    Surface("wet", 0.6, 4.7, 2.0, 4.0),
    Surface("icy", 0.3, 2.35, 4.0, 6.0),
)


def _ticks() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t = np.round(np.arange(0.0, 6.0, 0.01), 6)
    truth = np.select([t < 2.0, t < 4.0], [1.0, 0.6], 0.3)
    mu = truth - 0.01  # dry: a constant error of +0.01
    wet = (t >= 2.0) & (t < 4.0)
    mu[wet] = truth[wet] + np.where(np.arange(wet.sum()) % 2, 0.02, -0.02)  # rms 0.02
    lag = (t >= 2.0) & (t < 2.03)
    mu[lag] = 1.0  # the first three ticks on the wet surface still show the dry value
    valid = np.ones(t.size, dtype=bool)
    valid[(t >= 4.0) & (np.arange(t.size) % 2 == 1)] = False  # half the icy ticks held
    mu[t >= 4.0] = 0.3 + 0.005
    mu[~valid] = np.nan
    return t, mu, valid, truth


def test_error_per_surface_after_its_transition() -> None:
    t, mu, valid, truth = _ticks()
    rows, _ = surface_stats(t, mu, valid, truth, SURFACES)
    dry, wet, icy = rows
    assert [r.surface.name for r in rows] == ["dry", "wet", "icy"]
    # dry from 0 to the last base step before the change; the others from SETTLE_S after it
    assert dry.ticks == round((2.0 - TRUTH_STEP_S) / 0.01)
    assert wet.ticks == round((2.0 - SETTLE_S - TRUTH_STEP_S) / 0.01)
    assert icy.ticks == round((2.0 - SETTLE_S) / 0.01)
    assert (dry.rms, dry.max_abs) == (pytest.approx(0.01), pytest.approx(0.01))
    assert (wet.rms, wet.max_abs) == (pytest.approx(0.02), pytest.approx(0.02))
    assert icy.valid == pytest.approx(icy.ticks / 2, abs=1)
    assert icy.rms == pytest.approx(0.005)
    assert (dry.mu_true, wet.mu_true) == (pytest.approx(1.0), pytest.approx(0.6))
    assert "dry" in dry.line() and "100.0 %" in dry.line() and " 50.0 %" in icy.line()


def test_each_change_reports_when_the_estimate_followed() -> None:
    t, mu, valid, truth = _ticks()
    _, (to_wet, to_icy) = surface_stats(t, mu, valid, truth, SURFACES)
    assert to_wet.follow_s == pytest.approx(0.03)  # the first tick within 0.05 of 0.6
    assert to_wet.valid == round(SETTLE_S / 0.01)
    assert to_wet.max_abs == pytest.approx(0.4)  # the lagging dry value against 0.6
    assert to_icy.follow_s == pytest.approx(0.0)
    assert "dry -> wet at 2.0 s" in to_wet.line() and "0.03 s after" in to_wet.line()
    assert "mixes both surfaces" in to_wet.line()
    assert "mixes" not in to_icy.line()  # its errors stay within 0.05


def test_no_valid_estimate_is_said_so() -> None:
    t, mu, _, truth = _ticks()
    none = np.zeros(t.size, dtype=bool)
    rows, changes = surface_stats(t, mu, none, truth, SURFACES)
    assert all(r.valid == 0 and np.isnan(r.rms) for r in rows)
    assert "no VALID estimate" in rows[0].line()
    assert changes[0].follow_s is None and "no VALID estimate" in changes[0].line()


def test_timing_note_explains_skipped_ticks_without_alarm() -> None:
    assert timing_note(0, 2400, 0) == ""
    note = timing_note(24, 2376, 5)
    assert "24 of 2400 ticks (1.0 %) were skipped" in note
    assert "5 estimate frames say HELD_INPUT_TIMEOUT" in note
    assert "normal" in note and "not accuracy" in note
