"""Alignment of inputs at different rates to the estimate instant."""

import numpy as np

from estimator.align import align_latest


def test_latest_sample_at_or_before_the_tick_and_oldest_time():
    series = {
        "fy": (np.array([0.000, 0.002, 0.004]), np.array([1.0, 2.0, 3.0])),
        "alpha": (np.array([0.001, 0.005]), np.array([10.0, 20.0])),
    }
    r = align_latest(0.004, series, max_age=0.01)
    assert r.values == {"fy": 3.0, "alpha": 10.0}
    assert r.t_oldest == 0.001
    assert r.complete


def test_a_sample_received_exactly_at_the_tick_is_used():
    r = align_latest(0.005, {"a": (np.array([0.005]), np.array([7.0]))}, max_age=0.0)
    assert r.values == {"a": 7.0}


def test_stale_and_future_inputs_are_missing_never_held():
    series = {
        "old": (np.array([0.0]), np.array([1.0])),
        "future": (np.array([0.2]), np.array([1.0])),
        "empty": (np.array([]), np.array([])),
    }
    r = align_latest(0.1, series, max_age=0.05)
    assert r.values == {}
    assert r.missing == ("old", "future", "empty")
    assert r.t_oldest is None and not r.complete
