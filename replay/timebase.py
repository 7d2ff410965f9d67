"""The time base of outputs for people (docs/can-interface.md section 1, "People see wall
time"): wall-clock time, with the monotonic time alongside as ``t_mono_ns``.

A tiremu recording holds both clocks for its records: :class:`WallClock` maps its
monotonic instants to wall time through the (t_mono_ns, log_time) pairs of its ticks and
events. Any other log has one clock: its timestamps are both the wall time and (for
offline estimation) the monotonic time base. Timestamps before 2000 are relative (seconds
from some start, not the epoch).
"""

from __future__ import annotations

from array import array
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

EPOCH_MIN_S: Final = 946_684_800.0  # 2000-01-01: earlier log times are relative


def is_relative(t_s: float) -> bool:
    """Whether a log timestamp is relative (before 2000), not wall-clock time."""
    return t_s < EPOCH_MIN_S


def relative_note(command: str, log: object, t_s: float) -> str:
    """The one-line note for a log whose timestamps are relative."""
    return (
        f"tiremu {command}: note: {log}: the timestamps are relative (the first is "
        f"{t_s:.6f} s), not wall-clock time: the output's times are the log's"
    )


class WallClock:
    """Monotonic -> wall time of a recording, from (t_mono_ns, wall ns) pairs (at most one
    per instant: the last given).

    An instant takes the offset (wall - monotonic) of the latest pair at or before it (the
    first pair's before all of them), in integer nanoseconds, so a pair's own instant maps
    exactly to its wall time and a wall-clock step takes effect where it was recorded.
    """

    def __init__(self, mono_ns: ArrayLike, wall_ns: ArrayLike) -> None:
        mono = np.asarray(mono_ns, np.int64)[::-1]  # reversed: the last pair per instant first
        wall = np.asarray(wall_ns, np.int64)[::-1]
        self._mono, first = np.unique(mono, return_index=True)
        self._offset = wall[first] - self._mono

    def __bool__(self) -> bool:
        return bool(self._mono.size)

    def wall_ns(self, mono_ns: NDArray[np.int64]) -> NDArray[np.int64]:
        """Wall time [ns since the epoch] of monotonic instants; unchanged without pairs."""
        mono = np.asarray(mono_ns, np.int64)
        if not self._mono.size:
            return mono.copy()
        k = np.clip(np.searchsorted(self._mono, mono, side="right") - 1, 0, None)
        return mono + self._offset[k]


class ClockPairs:
    """A recording's (t_mono_ns, log_time) pairs gathered record by record as it is read
    (only the pairs are kept, 16 bytes each): its ticks', and its events' for a recording
    without ticks (the estimates' instants are the ticks)."""

    def __init__(self) -> None:
        from tiremu.daemon import mcap_format as fmt

        self._tick_topic, self._events_topic = fmt.TICK_TOPIC, fmt.EVENTS_TOPIC
        self._ticks: tuple[array[int], array[int]] = (array("q"), array("q"))
        self._events: tuple[array[int], array[int]] = (array("q"), array("q"))

    def add(self, record: Any) -> None:
        """A record (``replay.mcap_reader.Record``); only ticks and events count, events
        only until the first tick."""
        topic = record.topic
        if topic == self._tick_topic:
            pairs = self._ticks
        elif topic == self._events_topic and not self._ticks[0]:
            pairs = self._events
        else:
            return
        if "t_mono_ns" not in record.data:
            return
        if pairs is self._ticks and not pairs[0]:
            self._events = (array("q"), array("q"))  # a tick: the events' pairs are not used
        pairs[0].append(int(record.data["t_mono_ns"]))
        pairs[1].append(int(record.log_time))

    def clock(self) -> WallClock:
        """The recording's wall clock from the pairs gathered so far."""
        return WallClock(*(self._ticks if self._ticks[0] else self._events))
