"""Progress of long commands on stderr (decode, estimate, feed -o, the sim sweeps): the
phase (reading, decoding, estimating, writing, ...), how far, the rate and the time left,
drawn by rich.

On only when stderr is a terminal and ``--quiet`` is not given (and rich is installed:
``pip install 'tiremu[monitor]'``); otherwise every call is a no-op, so piped output and
logs get only the command's summary. The bar is removed when the command ends, so the
summary lines stay as they were.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from types import TracebackType
from typing import Any, TypeVar

T = TypeVar("T")


def add_quiet_argument(parser: Any) -> None:
    """``--quiet``: no progress display (the summary is still printed)."""
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress display on stderr")


class Progress:
    """One task of a command, in phases; ``with Progress(...) as p: p.phase(...)``.

    ``unit``: what is counted (bytes of the input, frames, records, drives, ...; "" for a
    phase without a count); ``total`` None: unknown (no ETA). The display is drawn by the
    calls, not by a thread of its own, so a command may fork worker processes meanwhile
    (a thread holding stderr's lock at the fork would block the child's writes).
    """

    def __init__(self, enabled: bool) -> None:
        self._bar: Any = None
        self._task: Any = None
        self._last = 0.0
        self._started = 0.0
        if enabled and sys.stderr.isatty():
            try:
                from rich.console import Console
                from rich.progress import (
                    BarColumn,
                    MofNCompleteColumn,
                    TaskProgressColumn,
                    TextColumn,
                    TimeElapsedColumn,
                    TimeRemainingColumn,
                )
                from rich.progress import Progress as Bar
            except ImportError:
                return
            self._bar = Bar(
                TextColumn("{task.description}"),
                BarColumn(),
                TaskProgressColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[unit]}"),
                TextColumn("{task.fields[rate]}"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=Console(stderr=True),
                transient=True,
                auto_refresh=False,  # no refresh thread: drawn by phase() and update()
            )

    @property
    def enabled(self) -> bool:
        return self._bar is not None

    def __enter__(self) -> Progress:
        if self._bar is not None:
            self._bar.start()
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._bar is not None:
            self._bar.stop()

    def phase(self, name: str, total: int | None = None, unit: str = "frames") -> None:
        """Start a phase: a new line of progress (the previous one is finished)."""
        if self._bar is None:
            return
        if self._task is not None:
            self._bar.remove_task(self._task)
        self._task = self._bar.add_task(name, total=total, unit=unit, rate="")
        self._started = time.monotonic()
        self._bar.refresh()

    def update(self, done: int, total: int | None = None) -> None:
        """How far the phase is (``done`` of ``total`` units), at most 10 redraws a second."""
        if self._bar is None or self._task is None:
            return
        now = time.monotonic()
        if now - self._last < 0.1 and (total is None or done < total):
            return
        self._last = now
        elapsed = max(now - self._started, 1e-9)
        rate = f"{_si(done / elapsed)}/s"
        self._bar.update(self._task, completed=done, total=total, rate=rate)
        self._bar.refresh()

    def callback(self, done: int, total: int) -> None:
        """``update`` as a ``progress(done, total)`` callback of the log readers."""
        self.update(done, total)

    def count(self, items: Iterable[T], total: int | None = None) -> Iterator[T]:
        """``items``, counted into the phase as they pass."""
        if self._bar is None:
            yield from items
            return
        n = 0
        for item in items:
            yield item
            n += 1
            if not n & 1023:
                self.update(n, total)
        self.update(n, total if total is not None else n)


def _si(x: float) -> str:
    for factor, prefix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if x >= factor:
            return f"{x / factor:.1f} {prefix}"
    return f"{x:.0f} "
