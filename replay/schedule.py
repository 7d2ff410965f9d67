"""Absolute-deadline scheduling on the monotonic clock (replay and feeder share it).

:class:`DeadlineScheduler` turns a sequence of relative times (log seconds) into absolute
deadlines on ``time.monotonic_ns`` and waits for each: a coarse ``time.sleep`` up to about
``spin_s`` (0.1 ms) before the deadline (the sleep's usual overshoot, learnt as it goes, is
taken off), then a busy spin for the rest, so the spin covers about the last 0.1-0.2 ms.
The waiting thread's timer slack is lowered to 1 ns (Linux), which cuts the sleep's
overshoot from about 80 to about 25 us: at 5 kHz it can still sleep between frames, which
uses less CPU and holds up better on a loaded machine than spinning. Deadlines never
drift: each is ``anchor + (t - anchor_t) / speed``, never "previous send + period".

The anchor moves in two cases only, both counted:

- a **gap** in the times longer than ``max_gap_s`` (log seconds) is shortened to
  ``max_gap_s`` (:attr:`DeadlineScheduler.gaps`);
- a **stall**: when a deadline is found more than ``stall_s`` in the past (the process
  was stopped, the bus blocked), the schedule restarts from now instead of sending the
  missed stretch in a burst (:attr:`DeadlineScheduler.stalls`).

Times that go backwards are held at the previous time (order is kept, nothing is sent
early). :class:`Lateness` keeps a 1-microsecond histogram of actual minus scheduled time,
so its memory does not grow with the log.

Typical use::

    sched = DeadlineScheduler(speed=1.0, max_gap_s=1.0)
    for t, msg in frames:
        deadline = sched.wait(t)  # the first call anchors the schedule at "now"
        bus.send(msg)
        sched.lateness.add(time.monotonic_ns() - deadline)  # or sched.sent(deadline)
"""

from __future__ import annotations

import ctypes
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, Literal

__all__ = ["DeadlineScheduler", "Lateness", "LatenessSummary", "set_timer_slack"]

Clock = Callable[[], int]
Sleep = Callable[[float], None]

_PR_SET_TIMERSLACK: Final = 29
_HIST_US: Final = 100_000  # exact 1-us bins below 100 ms; larger values are kept as they are


@dataclass(frozen=True)
class LatenessSummary:
    """Lateness statistics in microseconds (``count`` samples; all 0.0 when none)."""

    count: int
    median_us: float
    p90_us: float
    p99_us: float
    max_us: float
    min_us: float

    def line(self) -> str:
        """One human line: ``median 12 us, p90 30 us, p99 80 us, max 950 us (N frames)``."""
        if self.count == 0:
            return "no frames"
        return (
            f"median {self.median_us:,.0f} us, p90 {self.p90_us:,.0f} us, "
            f"p99 {self.p99_us:,.0f} us, max {self.max_us:,.0f} us ({self.count:,} frames)"
        )


class Lateness:
    """Histogram of lateness samples (ns in, microsecond resolution, bounded memory).

    Negative samples (early) count in the 0 bin; :attr:`min_ns` keeps the true minimum.
    """

    def __init__(self) -> None:
        self._bins = [0] * _HIST_US
        self._large: list[int] = []  # samples >= 100 ms, in us
        self.count = 0
        self.max_ns = 0
        self.min_ns = 0

    def add(self, late_ns: int) -> None:
        """Add one sample: actual time minus scheduled time, in ns."""
        if self.count == 0:
            self.max_ns = self.min_ns = late_ns
        elif late_ns > self.max_ns:
            self.max_ns = late_ns
        elif late_ns < self.min_ns:
            self.min_ns = late_ns
        self.count += 1
        us = late_ns // 1000
        if us < _HIST_US:
            self._bins[us if us > 0 else 0] += 1
        else:
            self._large.append(us)

    def percentile(self, q: float) -> float:
        """The ``q``-quantile (0..1) in microseconds (lower bin edge; 0.0 when empty)."""
        if self.count == 0:
            return 0.0
        rank = min(self.count - 1, max(0, math.ceil(q * self.count) - 1))
        seen = 0
        for us, n in enumerate(self._bins):
            seen += n
            if seen > rank:
                return float(us)
        return float(sorted(self._large)[rank - seen])

    def summary(self) -> LatenessSummary:
        """Median, p90, p99, max and min in microseconds."""
        if self.count == 0:
            return LatenessSummary(0, 0.0, 0.0, 0.0, 0.0, 0.0)
        return LatenessSummary(
            count=self.count,
            median_us=self.percentile(0.5),
            p90_us=self.percentile(0.9),
            p99_us=self.percentile(0.99),
            max_us=self.max_ns / 1000,
            min_us=self.min_ns / 1000,
        )


def set_timer_slack(ns: int = 1) -> bool:
    """Set the calling thread's timer slack (Linux ``PR_SET_TIMERSLACK``; 0 = the default).

    The default slack of 50 us makes ``time.sleep`` overshoot by about 80 us here; with
    1 ns it overshoots by about 25 us, so the scheduler can sleep for most of an interval
    and spin only briefly. Returns whether it worked (``False`` elsewhere than on Linux).
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return bool(libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) == 0)
    except (OSError, AttributeError):
        return False


class DeadlineScheduler:
    """Absolute deadlines for relative times, with gap shortening, stall re-anchoring, speed.

    ``speed`` > 0 divides every interval (2.0 = twice as fast). ``max_gap_s`` (log
    seconds, ``None`` = never) shortens longer gaps; ``stall_s`` (real seconds, default
    ``max_gap_s``, ``None`` = never) re-anchors when a deadline is that far in the past.
    ``spin_s`` is the busy-wait margin before a deadline; ``low_timer_slack`` lowers the
    waiting thread's timer slack (see :func:`set_timer_slack`). ``clock`` (ns) and
    ``sleep`` (s) are injectable for tests.
    """

    def __init__(
        self,
        *,
        speed: float = 1.0,
        max_gap_s: float | None = 1.0,
        stall_s: float | Literal["max_gap"] | None = "max_gap",
        spin_s: float = 0.0001,
        low_timer_slack: bool = True,
        clock: Clock = time.monotonic_ns,
        sleep: Sleep = time.sleep,
    ) -> None:
        if not (speed > 0 and math.isfinite(speed)):
            raise ValueError(f"speed must be a positive number, got {speed}")
        if max_gap_s is not None and not max_gap_s > 0:
            raise ValueError(f"max_gap_s must be > 0, got {max_gap_s}")
        if stall_s == "max_gap":
            stall_s = max_gap_s
        if stall_s is not None and not stall_s >= 0:
            raise ValueError(f"stall_s must be >= 0, got {stall_s}")
        if not 0 <= spin_s < 1:
            raise ValueError(f"spin_s must be in [0, 1) s, got {spin_s}")
        self.speed = speed
        self.max_gap_s = max_gap_s
        self.stall_ns = None if stall_s is None else int(stall_s * 1e9)
        self.spin_ns = int(spin_s * 1e9)
        self.low_timer_slack = low_timer_slack and sleep is time.sleep
        self._slack_thread: int | None = None
        self.clock = clock
        self.sleep = sleep
        self.lateness = Lateness()
        self.gaps = 0  # gaps shortened to max_gap_s
        self.stalls = 0  # re-anchorings after a stall
        self._anchor_t: float | None = None  # log time of the anchor
        self._anchor_ns = 0  # monotonic time of the anchor
        self._last_t = 0.0
        self._last_deadline = 0
        self._overshoot_ns = 50_000  # learnt typical overshoot of sleep()

    @property
    def anchored(self) -> bool:
        """Whether the schedule has an anchor (the first time was scheduled)."""
        return self._anchor_t is not None

    def anchor(self, t_s: float, at_ns: int | None = None) -> None:
        """Map log time ``t_s`` to monotonic time ``at_ns`` (default: now)."""
        self._anchor_t = t_s
        self._anchor_ns = self.clock() if at_ns is None else at_ns
        self._last_t = t_s
        self._last_deadline = self._anchor_ns

    def reset(self) -> None:
        """Forget the anchor: the next :meth:`deadline` anchors at that moment (e.g. a loop)."""
        self._anchor_t = None

    def deadline(self, t_s: float) -> int:
        """The absolute deadline (monotonic ns) of log time ``t_s``; times go forward only."""
        if self._anchor_t is None:
            self.anchor(t_s)
            return self._anchor_ns
        t = t_s if t_s > self._last_t else self._last_t
        if self.max_gap_s is not None and t - self._last_t > self.max_gap_s:
            self.gaps += 1
            self._anchor_ns = self._last_deadline + round(self.max_gap_s / self.speed * 1e9)
            self._anchor_t = t
        self._last_t = t
        d = self._anchor_ns + round((t - self._anchor_t) / self.speed * 1e9)
        if d < self._last_deadline:  # rounding: never go back
            d = self._last_deadline
        self._last_deadline = d
        return d

    def wait_until(self, deadline_ns: int, idle: Callable[[], bool] | None = None) -> int:
        """Wait until ``deadline_ns`` (monotonic ns) and return it.

        ``idle()`` is called while more than 2 ms remain, for useful work such as reading
        ahead; it returns ``False`` when it has nothing to do. A deadline more than
        ``stall_s`` in the past shifts the later deadlines by the delay (a stall).
        """
        clock = self.clock
        now = clock()
        remaining = deadline_ns - now
        if remaining <= 0:
            if self.stall_ns is not None and -remaining > self.stall_ns:
                self.stalls += 1
                self._anchor_ns += now - deadline_ns
                self._last_deadline = now
            return deadline_ns
        while idle is not None and remaining > 2_000_000:
            if not idle():
                break
            remaining = deadline_ns - clock()
        coarse = remaining - self.spin_ns - self._overshoot_ns
        if coarse > 0:
            if self.low_timer_slack and self._slack_thread != threading.get_ident():
                self._slack_thread = threading.get_ident()
                set_timer_slack(1)
            before = clock()
            self.sleep(coarse / 1e9)
            after = clock()
            over = (after - before) - coarse
            # Learn the usual overshoot slowly; one long descheduling must not dominate.
            over = min(max(over, 0), 1_000_000)
            self._overshoot_ns += (over - self._overshoot_ns) // 16
        while clock() < deadline_ns:
            pass
        return deadline_ns

    def wait(self, t_s: float, idle: Callable[[], bool] | None = None) -> int:
        """Compute the deadline of ``t_s``, wait for it, return it (see :meth:`wait_until`)."""
        return self.wait_until(self.deadline(t_s), idle)

    def sent(self, deadline_ns: int, at_ns: int | None = None) -> int:
        """Record that the frame of ``deadline_ns`` went out at ``at_ns`` (default now)."""
        late = (self.clock() if at_ns is None else at_ns) - deadline_ns
        self.lateness.add(late)
        return late
