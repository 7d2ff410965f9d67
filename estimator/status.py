"""The per-sample status that travels next to every estimate (docs/model.md 1.4)."""

from __future__ import annotations

from enum import IntEnum


class Status(IntEnum):
    """Why an estimate is (or is not) usable.

    VALID           0 < x_pa <= x_max and mu_std <= std_max: mu is the estimate.
    LOW_EXCITATION  small slip: x_pa > x_max (ill-conditioned, docs/model.md 1.5), x_pa >= 1/3
                    (no root in the physical domain), Fy = 0, or mu_std > std_max.
    FULL_SLIDING    x_pa <= 0: the whole patch slides; mu = |Fy|/Fz is a lower bound.
    INVALID_INPUT   NaN or infinite input, Fz <= 0 or a <= 0, or magnitudes so absurd
                    that mu or mu_std overflow.
    """

    VALID = 0
    LOW_EXCITATION = 1
    FULL_SLIDING = 2
    INVALID_INPUT = 3

    @property
    def word(self) -> str:
        """Lower-case name for files and terminals (``valid``, ``full_sliding``, ...)."""
        return self.name.lower()


STATUS_WORDS: tuple[str, ...] = tuple(s.word for s in Status)
