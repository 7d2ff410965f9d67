"""Alignment of inputs that arrive at different rates to the estimate instant.

At a tick time t each input contributes its latest sample with receive time <= t (a tick
uses exactly the frames received up to it; docs/can-interface.md section 3), provided that
sample is at most ``max_age`` old. The age of the estimate counts from the oldest sample used.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True)
class Aligned:
    """Values at the tick, the time of the oldest sample used, and the inputs left out."""

    values: dict[str, float]
    t_oldest: float | None
    missing: tuple[str, ...]

    @property
    def complete(self) -> bool:
        return not self.missing


def align_latest(
    t_tick: float,
    series: Mapping[str, tuple[ArrayLike, ArrayLike]],
    max_age: float,
) -> Aligned:
    """Sample-and-hold each (times, values) series at ``t_tick`` within ``max_age``.

    Times must be non-decreasing per series. An input with no sample at or before t_tick,
    or whose latest one is older than max_age, is reported in ``missing`` (never held).
    """
    values: dict[str, float] = {}
    missing: list[str] = []
    t_oldest: float | None = None
    for name, (times, samples) in series.items():
        t = np.asarray(times, dtype=np.float64)
        i = int(np.searchsorted(t, t_tick, side="right")) - 1
        if i < 0 or t_tick - t[i] > max_age:
            missing.append(name)
            continue
        values[name] = float(np.asarray(samples, dtype=np.float64)[i])
        t_oldest = float(t[i]) if t_oldest is None else min(t_oldest, float(t[i]))
    return Aligned(values, t_oldest, tuple(missing))
