"""Hypothesis profiles: ``ci`` (derandomised, the default of ``make test``) and ``random``.

``make test`` selects ``ci``, so a commit that passed once passes again; ``make test-random``
explores with fresh random examples (the seed is printed on failure), and what it finds
goes in as an ``@example`` on the test.
"""

from __future__ import annotations

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("random", deadline=None, print_blob=True)
