"""Streaming low-pass filters with explicit state (Butterworth second-order sections).

A :class:`FilterGroup` holds the filters of every input at one sample rate (one design, one
``sos``). Once per output tick it is fed the block of samples each member received since the
last tick and filters them in one ``sosfilt`` call per distinct block length (usually one
call for the whole group: a call costs tens of microseconds whatever its size;
docs/can-interface.md section 6), each member's state (``zi`` columns) carried between calls.
A member's state starts at the filter's steady state for its first sample (``sosfilt_zi``
times that sample; docs/can-interface.md section 3), so the output depends neither on how
the samples are split into blocks nor on which members share a call.
:class:`StreamingLowPass` is a group of one member, for one signal or one input.

The design and the start state are computed here (docs/can-interface.md section 6: the
same sections as ``scipy.signal.butter``, to rounding); the recursion is scipy's compiled
kernel (estimator.sos_kernel), so that filtering does not import ``scipy.signal``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiremu.estimator.sos_kernel import sosfilt

FloatArray = NDArray[np.float64]


def butterworth_sos(cutoff_hz: float, sample_rate_hz: float, order: int = 2) -> FloatArray:
    """Low-pass Butterworth second-order sections; rejects a cutoff at or above Nyquist.

    The bilinear transform of the analog prototype with its cutoff prewarped
    (docs/can-interface.md section 6): with K = tan(pi fc / fs), the prototype poles
    s_j = exp(i pi (2j + 1 + N) / (2N)) map to z_j = (1 + K s_j) / (1 - K s_j), every zero
    to z = -1. One section per conjugate pair, and at odd orders one for the real pole;
    the section of the pole closest to the unit circle last, each pole with the zeros
    nearest to it; the gain that makes the DC gain 1 in the first section: the sections of
    ``scipy.signal.butter(..., output="sos")``, in its order, equal to rounding (relative
    to each section's largest coefficient; tests/test_filters.py).
    """
    if not (order >= 1 and sample_rate_hz > 0 and 0 < cutoff_hz < sample_rate_hz / 2):
        raise ValueError(
            f"low-pass needs order >= 1 and 0 < cutoff < fs/2; got order {order}, "
            f"cutoff {cutoff_hz} Hz, fs {sample_rate_hz} Hz"
        )
    k = math.tan(math.pi * cutoff_hz / sample_rate_hz)
    poles = []  # the upper half of each pair, and the real pole at odd orders
    for j in range(order // 2):
        angle = math.pi * (2 * j + 1 + order) / (2 * order)
        s = complex(math.cos(angle), abs(math.sin(angle)))
        poles.append((1 + k * s) / (1 - k * s))
    if order % 2:
        poles.append(complex((1 - k) / (1 + k)))  # the prototype's real pole s = -1
    # from the pole closest to the unit circle, each with the two zeros nearest to it; at
    # odd orders the real pole's section is padded with a pole at 0, and one of the zeros
    # is 0 (scipy's pairing): the first pole here nearer to 0 than to -1 takes it, else
    # the last
    sections = []
    origin_left = order % 2 == 1
    worst_first = sorted(poles, key=lambda z: abs(1 - abs(z)))
    for n, z in enumerate(worst_first):
        takes_origin = origin_left and (z.real > -0.5 or n == len(worst_first) - 1)
        origin_left = origin_left and not takes_origin
        b = [1.0, 1.0, 0.0] if takes_origin else [1.0, 2.0, 1.0]
        if z.imag == 0.0:
            sections.append([*b, 1.0, -z.real, 0.0])
        else:
            sections.append([*b, 1.0, -2.0 * z.real, z.real * z.real + z.imag * z.imag])
    sections.reverse()
    sos = np.array(sections)
    sos[0, :3] *= np.prod(sos[:, 3:].sum(axis=1) / sos[:, :3].sum(axis=1))
    return sos


def steady_state(sos: FloatArray) -> FloatArray:
    """(sections, 2): each section's state when a constant 1 has been filtered for ever
    (``scipy.signal.sosfilt_zi``, to rounding; docs/can-interface.md section 3: filters
    start in their steady state). A section (b, a) of the transposed direct form with
    input u and output y = g u, g = sum(b) / sum(a), holds z1 = y - b0 u and
    z2 = b2 u - a2 y; its input is the DC gain of the sections before it."""
    out = np.empty((sos.shape[0], 2))
    u = 1.0
    for s, (b0, b1, b2, a0, a1, a2) in enumerate(sos.tolist()):
        y = u * (b0 + b1 + b2) / (a0 + a1 + a2)
        out[s] = (y - b0 * u, b2 * u - a2 * y)
        u = y
    return out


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


def side_by_side(columns: Sequence[slice]) -> slice | NDArray[np.intp]:
    """Several members' columns (slices) side by side: one slice when each follows the one
    before, else their indexes."""
    if all(a.stop == b.start for a, b in itertools.pairwise(columns)):
        return slice(columns[0].start, columns[-1].stop)
    return np.concatenate([np.arange(c.start, c.stop) for c in columns])


class FilterGroup:
    """The low-pass filters of several members (inputs) at one rate; state carried per member.

    A member has a fixed number of signals (columns); :meth:`process` takes, per member, a
    block of shape (samples, signals) and returns the filtered block of the same shape.
    """

    def __init__(self, cutoff_hz: float, sample_rate_hz: float, order: int = 2) -> None:
        self.sos = butterworth_sos(cutoff_hz, sample_rate_hz, order)
        self.group_delay_s = group_delay_at_dc(self.sos, sample_rate_hz)
        self._zi_unit = steady_state(self.sos)[:, :, np.newaxis]  # (sections, 2, 1)
        self._zi = np.zeros((self.sos.shape[0], 2, 0))  # (sections, 2, columns of all members)
        self._columns: list[slice] = []
        self._side_by_side: dict[tuple[int, ...], slice | NDArray[np.intp]] = {}  # cached
        self._started: list[bool] = []

    def add(self, n_signals: int) -> int:
        """A new member with ``n_signals`` columns; returns its index."""
        start = self._zi.shape[2]
        self._zi = np.concatenate([self._zi, np.zeros((self._zi.shape[0], 2, n_signals))], axis=2)
        self._columns.append(slice(start, start + n_signals))
        self._side_by_side.clear()
        self._started.append(False)
        return len(self._columns) - 1

    def started(self, member: int) -> bool:
        """True once the member had a sample filtered since it was added or last reset."""
        return self._started[member]

    def reset(self, member: int) -> None:
        """Forget a member's state: its next sample starts it at its steady state again."""
        self._started[member] = False

    def process(self, blocks: dict[int, FloatArray]) -> dict[int, FloatArray]:
        """Filter each member's block of new samples (rows in time order, at least one)."""
        by_length: dict[int, list[int]] = {}
        for member, block in blocks.items():
            if not self._started[member]:
                self._zi[:, :, self._columns[member]] = self._zi_unit * block[0]
                self._started[member] = True
            by_length.setdefault(block.shape[0], []).append(member)
        out: dict[int, FloatArray] = {}
        for members in by_length.values():
            cols = self._side_by_side.get(tuple(members))
            if cols is None:  # the members filtered together repeat from tick to tick
                cols = self._side_by_side[tuple(members)] = side_by_side(
                    [self._columns[m] for m in members]
                )
            x = np.concatenate([blocks[m] for m in members], axis=1)
            y, self._zi[:, :, cols] = sosfilt(self.sos, x, self._zi[:, :, cols])
            start = 0
            for m in members:
                width = blocks[m].shape[1]
                out[m] = y[:, start : start + width]
                start += width
        return out


class StreamingLowPass:
    """One filter fed a block at a time (a :class:`FilterGroup` of one member).

    A block is 1-D (one signal) or 2-D with samples along axis 0 and one column per signal
    (several signals of one input at the same rate, filtered in one call).
    """

    def __init__(self, cutoff_hz: float, sample_rate_hz: float, order: int = 2) -> None:
        self._group = FilterGroup(cutoff_hz, sample_rate_hz, order)
        self.sos = self._group.sos
        self.group_delay_s = self._group.group_delay_s
        self._width: int | None = None

    @property
    def started(self) -> bool:
        """True once a sample has been filtered since construction or the last reset."""
        return self._width is not None and self._group.started(0)

    def reset(self) -> None:
        """Forget the state: the next sample starts the filter at its steady state again."""
        if self._width is not None:
            self._group.reset(0)

    def process(self, block: ArrayLike) -> FloatArray:
        """Filter the samples that arrived since the last call; returns as many outputs."""
        x = np.asarray(block, dtype=np.float64)
        if x.ndim not in (1, 2):
            raise ValueError(f"a block is 1-D or 2-D (samples, signals), got shape {x.shape}")
        if x.shape[0] == 0:
            return x
        columns = x.reshape(x.shape[0], -1)
        if self._width is None:
            self._width = columns.shape[1]
            self._group.add(self._width)
        elif columns.shape[1] != self._width:
            raise ValueError(f"a block has {self._width} signals, got shape {x.shape}")
        return self._group.process({0: columns})[0].reshape(x.shape)
