"""Streaming low-pass filters with explicit state (scipy.signal second-order sections).

One :class:`StreamingLowPass` per signal, fed once per output tick with the block of samples
that arrived since the last tick (a ``sosfilt`` call costs tens of microseconds whatever
its length; docs/can-interface.md section 6). The state starts at the filter's steady state for
the first sample (``sosfilt_zi`` times that sample; docs/can-interface.md section 3), so the
output does not depend on how the samples are split into blocks.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

FloatArray = NDArray[np.float64]


def butterworth_sos(cutoff_hz: float, sample_rate_hz: float, order: int = 2) -> FloatArray:
    """Low-pass Butterworth second-order sections; rejects a cutoff at or above Nyquist."""
    if not (order >= 1 and sample_rate_hz > 0 and 0 < cutoff_hz < sample_rate_hz / 2):
        raise ValueError(
            f"low-pass needs order >= 1 and 0 < cutoff < fs/2; got order {order}, "
            f"cutoff {cutoff_hz} Hz, fs {sample_rate_hz} Hz"
        )
    return np.asarray(signal.butter(order, cutoff_hz, fs=sample_rate_hz, output="sos"))


def group_delay_at_dc(sos: ArrayLike, sample_rate_hz: float) -> float:
    """Group delay [s] of a cascade of sections as the frequency goes to zero.

    For a polynomial P(z^-1) = sum p_k z^-k the delay at w = 0 is sum(k p_k)/sum(p_k);
    a section b/a delays by tau_b - tau_a, and the cascade adds the sections' delays.
    """
    sections = np.atleast_2d(np.asarray(sos, dtype=np.float64))
    k = np.arange(3.0)
    b, a = sections[:, :3], sections[:, 3:]
    samples = (b @ k) / b.sum(axis=1) - (a @ k) / a.sum(axis=1)
    return float(samples.sum() / sample_rate_hz)


class StreamingLowPass:
    """A low-pass filter fed a block at a time; state carried between calls.

    A block is 1-D (one signal) or 2-D with samples along axis 0 and one column per signal
    (several signals of one input at the same rate, filtered in one ``sosfilt`` call).
    """

    def __init__(self, cutoff_hz: float, sample_rate_hz: float, order: int = 2) -> None:
        self.sos = butterworth_sos(cutoff_hz, sample_rate_hz, order)
        self.group_delay_s = group_delay_at_dc(self.sos, sample_rate_hz)
        self._zi_unit = signal.sosfilt_zi(self.sos)
        self._zi: FloatArray | None = None

    @property
    def started(self) -> bool:
        """True once a sample has been filtered since construction or the last reset."""
        return self._zi is not None

    def reset(self) -> None:
        """Forget the state: the next sample starts the filter at its steady state again."""
        self._zi = None

    def process(self, block: ArrayLike) -> FloatArray:
        """Filter the samples that arrived since the last call; returns as many outputs."""
        x = np.asarray(block, dtype=np.float64)
        if x.ndim not in (1, 2):
            raise ValueError(f"a block is 1-D or 2-D (samples, signals), got shape {x.shape}")
        if x.shape[0] == 0:
            return x
        if self._zi is None:
            unit = self._zi_unit if x.ndim == 1 else self._zi_unit[:, :, np.newaxis]
            self._zi = unit * x[0]
        y, self._zi = signal.sosfilt(self.sos, x, axis=0, zi=self._zi)
        return np.asarray(y)


def zero_phase_low_pass(
    x: ArrayLike, cutoff_hz: float, sample_rate_hz: float, order: int = 2
) -> FloatArray:
    """Forward-backward filtering for offline analysis only (non-causal, no delay)."""
    sos = butterworth_sos(cutoff_hz, sample_rate_hz, order)
    return np.asarray(signal.sosfiltfilt(sos, np.asarray(x, dtype=np.float64)))
