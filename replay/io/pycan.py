"""Adapters of python-can's readers and writers: a text reader fed line by line, with every
frame checked and every line accounted for, and the writer loop."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, Final, TextIO

import can

from tiremu.replay.io.checks import MAX_LINE_BYTES, message_problem
from tiremu.replay.io.frames import LogError, LogFrame, ReadStats

__all__ = ["checked_frame", "text_frames", "write_messages"]


def checked_frame(msg: can.Message, stats: ReadStats) -> LogFrame | str:
    """The frame of a python-can message, counted in ``stats``; or why it is not valid."""
    problem = message_problem(msg)
    if problem is not None:
        return problem
    stats.frames += 1
    ch = None if msg.channel is None else str(msg.channel)
    return LogFrame(float(msg.timestamp), ch, msg)


class _Lines:
    """Lines of a text log for python-can's readers, read only as they are asked for.

    Counts lines, refuses one longer than MAX_LINE_BYTES, stops at a last line without a
    newline (``truncated``), and keeps the lines handed out that ``ignored`` does not
    accept (``suspect``) until the caller accounts for them: a frame line must give a
    frame. ``prefix`` (the header lines) is handed out first, uncounted.
    """

    def __init__(
        self,
        f: TextIO,
        path: Path,
        ignored: Callable[[int, str], bool],
        line: int = 0,
        prefix: list[str] | None = None,
    ) -> None:
        self.f = f
        self.path = path
        self.ignored = ignored
        self.prefix = list(prefix or [])
        self.current = line  # line number (1-based) of the line handed out last
        self.truncated = False
        self.suspect: list[tuple[int, str]] = []
        self.header: list[str] = []  # the first lines, for a restarted reader
        self.last = ""  # the last line that is not blank

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        if self.prefix:
            return self.prefix.pop(0)
        line = self.f.readline(MAX_LINE_BYTES + 1)
        if not line:
            raise StopIteration
        self.current += 1
        if len(line) > MAX_LINE_BYTES:
            raise LogError(
                self.path, f"line longer than {MAX_LINE_BYTES} characters (MAX_LINE_BYTES)",
                f"line {self.current}",
            )  # fmt: skip
        if line.endswith("\r\n"):
            line = line[:-2] + "\n"
        elif line.endswith("\r"):
            line = line[:-1] + "\n"  # a CR line end
        if not line.endswith("\n"):
            if line.strip():
                self.truncated = True
                raise StopIteration
            line += "\n"
        if line.strip():
            self.last = line
        if len(self.header) < _HEADER_LINES:
            self.header.append(line)
        if not self.ignored(self.current, line):
            self.suspect.append((self.current, line))
        return line

    def readline(self) -> str:
        return next(self, "")

    def close(self) -> None:
        pass


_HEADER_LINES: Final = 64  # header lines handed again to a reader restarted after damage


def text_frames(
    path: Path,
    reader_cls: Callable[[Any], Iterable[can.Message]],
    ignored: Callable[[int, str], bool],
    tolerant: bool,
    stats: ReadStats,
    last_line: tuple[str, str] | None = None,
) -> Iterator[LogFrame]:
    """Frames from a python-can text reader, read line by line (bounded memory).

    Every frame is checked (:func:`replay.io.checks.frame_problem`); a line that is
    neither ``ignored`` nor gave a frame is damage. ``last_line``: the start of the line
    the file must end with (lower case) and the damage text if it does not.
    """
    try:
        f = open(path, encoding="utf-8", errors="replace", newline="")  # noqa: SIM115
    except OSError as exc:
        raise LogError(path, f"cannot open: {exc.strerror}", "line 1") from None
    kind = path.suffix[1:].upper()

    def damage(number: int, what: str) -> None:
        if not tolerant:
            raise LogError(path, what, f"line {number}")
        stats.problem(f"line {number}: {what}")

    def unread(lines: list[tuple[int, str]]) -> None:
        for number, text in lines:
            damage(number, f"unreadable {kind} line {text.strip()[:60]!r}")
        lines.clear()

    with f:
        feed = _Lines(f, path, ignored)
        header: list[str] = []
        restarted_at = -1
        while True:
            try:
                for msg in reader_cls(feed):
                    if not header:
                        header = feed.header[: feed.current - 1] or [""]
                    own = feed.suspect
                    if own and own[-1][0] == feed.current:
                        own.pop()
                    unread(own)
                    frame = checked_frame(msg, stats)
                    if isinstance(frame, str):
                        damage(feed.current, f"bad {kind} frame: {frame}")
                        continue
                    yield frame
            except LogError:
                raise
            except Exception as exc:
                where = max(feed.current, 1)
                what = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                if not tolerant or feed.current == restarted_at:  # no progress: give up
                    raise LogError(
                        path, f"unreadable {kind} line ({what})", f"line {where}"
                    ) from None
                own = feed.suspect
                if own and own[-1][0] == feed.current:
                    own.pop()
                unread(own)
                stats.problem(f"line {where}: unreadable {kind} line ({what})")
                restarted_at = feed.current
                feed = _Lines(f, path, ignored, feed.current, header or feed.header[:-1])
                continue
            unread(feed.suspect)
            if feed.truncated:
                damage(feed.current, "truncated (last line has no newline)")
            elif last_line and not feed.last.strip().lower().startswith(last_line[0]):
                damage(feed.current, last_line[1])
            return


def write_messages(writer: Any, frames: Iterable[can.Message]) -> int:
    """Hand ``frames`` to a python-can writer and stop it; returns the frame count."""
    n = 0
    try:
        for m in frames:
            writer.on_message_received(m)
            n += 1
    finally:
        writer.stop()
    return n
