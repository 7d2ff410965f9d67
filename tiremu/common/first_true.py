"""The first rule that applies, per row: numpy.select's result for integer choices, in
fewer array calls (what a run of one tick, the service's, pays for)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray


def first_true(
    conditions: Sequence[NDArray[np.bool_]], choices: Sequence[int], default: int
) -> NDArray[np.intp]:
    """Per row, ``choices[i]`` of the first ``conditions[i]`` that holds, else
    ``default`` (``np.select(conditions, choices, default)``): set from the last rule to
    the first, so that the first that holds is the one left."""
    out = np.full(conditions[0].shape, default, dtype=np.intp)
    for held, choice in zip(reversed(conditions), reversed(choices), strict=True):
        out[held] = choice
    return out
