"""Streaming low-pass filters with explicit state (docs/can-interface.md sections 3 and 6)."""

import importlib.machinery
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from tiremu.estimator import sos_kernel
from tiremu.estimator.filters import (
    FilterGroup,
    StreamingLowPass,
    butterworth_sos,
    group_delay_at_dc,
    steady_state,
)
from tiremu.estimator.sos_kernel import sosfilt

FS = 500.0


@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(0, 40), min_size=1, max_size=30))
def test_output_does_not_depend_on_block_sizes(sizes):
    x = np.random.default_rng(0).normal(size=sum(sizes) + 1) + 5.0
    whole = StreamingLowPass(10.0, FS).process(x)
    f = StreamingLowPass(10.0, FS)
    parts, start = [], 0
    for n in [*sizes, 1]:
        parts.append(f.process(x[start : start + n]))
        start += n
    np.testing.assert_array_equal(np.concatenate(parts), whole)


def test_starts_at_steady_state_for_the_first_sample():
    y = StreamingLowPass(5.0, FS, order=4).process(np.full(200, 4000.0))
    np.testing.assert_allclose(y, 4000.0, rtol=1e-12)


def test_reset_restarts_from_the_next_sample():
    f = StreamingLowPass(5.0, FS)
    f.process(np.zeros(50))
    f.reset()
    assert not f.started
    np.testing.assert_allclose(f.process(np.full(10, 3.0)), 3.0, rtol=1e-12)


def test_matches_scipy_lfilter_reference():
    x = np.random.default_rng(1).normal(size=300)
    sos = butterworth_sos(20.0, FS, order=3)
    b, a = signal.sos2tf(sos)
    ref = signal.lfilter(b, a, x, zi=signal.lfilter_zi(b, a) * x[0])[0]
    np.testing.assert_allclose(StreamingLowPass(20.0, FS, order=3).process(x), ref, atol=1e-10)


@pytest.mark.parametrize(("order", "cutoff"), [(1, 10.0), (2, 10.0), (4, 20.0)])
def test_group_delay_at_dc_against_scipy(order, cutoff):
    sos = butterworth_sos(cutoff, FS, order)
    _, gd = signal.group_delay(signal.sos2tf(sos), w=[1e-5], fs=FS)
    assert group_delay_at_dc(sos, FS) == pytest.approx(gd[0] / FS, rel=1e-6)


def test_group_delay_is_the_lag_of_a_slow_ramp():
    f = StreamingLowPass(10.0, FS)
    t = np.arange(4000) / FS
    y = f.process(t)  # a ramp: the output lags by the group delay once settled
    assert t[-1] - y[-1] == pytest.approx(f.group_delay_s, rel=1e-6)


def test_bad_settings_are_rejected():
    with pytest.raises(ValueError, match="cutoff"):
        StreamingLowPass(300.0, FS)


def test_several_signals_in_one_call_equal_separate_filters():
    x = np.random.default_rng(2).normal(size=(120, 3)) + np.array([1.0, -4000.0, 20.0])
    joint = StreamingLowPass(15.0, FS)
    y = np.concatenate([joint.process(x[:50]), joint.process(x[50:])])
    for k in range(3):
        np.testing.assert_allclose(y[:, k], StreamingLowPass(15.0, FS).process(x[:, k]), rtol=1e-14)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.lists(st.integers(0, 7), min_size=3, max_size=3), min_size=1, max_size=40))
def test_a_group_filters_each_member_as_it_would_alone(counts):
    """Members of one FilterGroup (one sosfilt call per block length) give, bit for bit,
    what a filter of their own gives, whatever the others' block lengths and restarts."""
    rng = np.random.default_rng(len(counts))
    group = FilterGroup(10.0, FS)
    widths = (3, 1, 4)
    members = [group.add(w) for w in widths]
    alone = [StreamingLowPass(10.0, FS) for _ in widths]
    for tick, row in enumerate(counts):
        blocks = {}
        for k, n in enumerate(row):
            if tick % 5 == 4 and k == tick % 3:
                group.reset(members[k])
                alone[k].reset()
            if n:
                blocks[members[k]] = rng.normal(size=(n, widths[k])) * 100.0 + 4000.0
        if not blocks:
            continue
        out = group.process(blocks)
        for k, m in enumerate(members):
            if m in blocks:
                np.testing.assert_array_equal(out[m], alone[k].process(blocks[m]))


DESIGNS = [
    (order, fs, ratio)
    for order in range(1, 9)
    for fs in (100.0, 500.0, 1000.0)
    for ratio in (0.005, 0.02, 0.1, 0.24, 0.25, 0.3, 0.45)
]


@pytest.mark.parametrize(("order", "fs", "ratio"), DESIGNS)
def test_the_design_is_the_butterworth_magnitude_and_scipys_sections(order, fs, ratio):
    """The independent reference: the digital Butterworth magnitude after the bilinear
    transform, |H|^2 = 1 / (1 + (tan(pi f/fs) / tan(pi fc/fs))^(2N)); and the sections of
    scipy.signal.butter, in its order, to rounding."""
    cutoff = ratio * fs
    sos = butterworth_sos(cutoff, fs, order)
    f = np.linspace(0.0, 0.49 * fs, 200)
    _, h = signal.sosfreqz(sos, worN=f, fs=fs)
    ref = 1.0 / np.sqrt(1.0 + (np.tan(np.pi * f / fs) / np.tan(np.pi * ratio)) ** (2 * order))
    np.testing.assert_allclose(np.abs(h), ref, rtol=1e-9, atol=1e-12)
    scipys = signal.butter(order, cutoff, fs=fs, output="sos")
    for half in (slice(0, 3), slice(3, 6)):  # relative to each section's largest b (a)
        ours, theirs = sos[:, half], scipys[:, half]
        scale = np.abs(theirs).max(axis=1, keepdims=True)
        assert (np.abs(ours - theirs) <= 1e-12 * scale).all()


@pytest.mark.parametrize(("order", "fs", "ratio"), DESIGNS)
def test_the_start_state_is_the_steady_state(order, fs, ratio):
    sos = butterworth_sos(ratio * fs, fs, order)
    zi = steady_state(sos)
    np.testing.assert_allclose(zi, signal.sosfilt_zi(sos), rtol=1e-9, atol=1e-12)
    y, zf = signal.sosfilt(sos, np.ones(50), zi=zi)  # a constant stays where it started
    np.testing.assert_allclose(y, 1.0, rtol=1e-9)
    np.testing.assert_allclose(zf, zi, rtol=1e-9, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    order=st.integers(1, 8),
    samples=st.integers(1, 300),
    columns=st.integers(1, 6),
    seed=st.integers(0, 2**16),
)
def test_the_kernel_filters_as_scipy_sosfilt_bit_for_bit(order, samples, columns, seed):
    rng = np.random.default_rng(seed)
    sos = butterworth_sos(rng.uniform(0.5, 200.0), 500.0, order)
    x = rng.normal(size=(samples, columns)) * 100.0 + 4000.0
    zi = rng.normal(size=(sos.shape[0], 2, columns))
    x_before, zi_before = x.copy(), zi.copy()
    y, zf = sosfilt(sos, x, zi)
    ref_y, ref_zf = signal.sosfilt(sos, x, axis=0, zi=zi)
    np.testing.assert_array_equal(y, ref_y)
    np.testing.assert_array_equal(zf, ref_zf)
    np.testing.assert_array_equal(x, x_before)  # the arguments are not filtered in place
    np.testing.assert_array_equal(zi, zi_before)


def test_without_the_kernel_it_is_scipy_sosfilt(monkeypatch):
    monkeypatch.setattr(sos_kernel, "load_kernel", lambda: None)
    sos = butterworth_sos(10.0, FS, 3)
    x = np.random.default_rng(3).normal(size=(40, 2))
    zi = np.zeros((sos.shape[0], 2, 2))
    y, zf = sosfilt(sos, x, zi)
    ref_y, ref_zf = signal.sosfilt(sos, x, axis=0, zi=zi)
    np.testing.assert_array_equal(y, ref_y)
    np.testing.assert_array_equal(zf, ref_zf)


def test_filtering_does_not_import_scipy_signal():
    """The installed scipy takes the fast path (estimator.sos_kernel): a fresh process that
    filters has not imported scipy.signal, and importing it afterwards uses that kernel."""
    code = (
        "import sys, numpy as np\n"
        "from tiremu.estimator.filters import StreamingLowPass\n"
        "StreamingLowPass(10.0, 500.0).process(np.arange(20.0))\n"
        "print('scipy.signal' in sys.modules)\n"
        "from scipy import signal\n"
        "from tiremu.estimator import sos_kernel\n"
        "print(signal.sosfilt(np.array([[1.0, 0, 0, 1, 0, 0]]), [2.0])[0] == 2.0)\n"
        "print(sos_kernel.load_kernel() is sys.modules['scipy.signal._sosfilt']._sosfilt)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True", "True"]


def test_the_kernel_refuses_a_state_of_another_shape():
    sos = butterworth_sos(10.0, FS, 4)
    with pytest.raises(ValueError, match="do not fit"):
        sosfilt(sos, np.ones((5, 2)), np.zeros((sos.shape[0], 2, 3)))


def test_a_kernel_file_that_does_not_load_falls_back(tmp_path, monkeypatch):
    """estimator.sos_kernel: a damaged extension file is no kernel (scipy.signal.sosfilt
    then), and leaves no module behind."""
    import scipy

    folder = tmp_path / "scipy" / "signal"
    folder.mkdir(parents=True)
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    (folder / f"_sosfilt{suffix}").write_bytes(b"not a shared object")
    monkeypatch.setattr(scipy, "__file__", str(tmp_path / "scipy" / "__init__.py"))
    monkeypatch.delitem(sys.modules, sos_kernel.KERNEL_MODULE, raising=False)
    assert sos_kernel._load_extension() is None
    assert sos_kernel.KERNEL_MODULE not in sys.modules
