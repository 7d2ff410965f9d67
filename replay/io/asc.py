"""Vector ASC files, read with python-can's reader line by line (events and comments are
passed over; any other line must give a frame) and written with its writer.

A classic CAN frame line (time, decimal channel, something like an ID) must be whole:
``Rx``/``Tx``, then ``d DLC`` and exactly that many two-digit bytes (or ``r``), and
nothing after them but the optional ``Length = ...`` fields. python-can would read a
damaged one as another frame or pass over it; here it is damage at its line."""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Final, TextIO

import can

from tiremu.replay.io.frames import LogFrame, ReadStats
from tiremu.replay.io.pycan import text_frames, write_messages

__all__ = ["read_log_frames", "write"]

_ASC_KEYWORDS: Final = (
    "//", "date", "base", "internal events", "no internal events", "begin triggerblock",
    "end triggerblock",
)  # fmt: skip
_ASC_TIME: Final = re.compile(r"\d+\.\d+\s")
# a frame line: "CANFD" or "ErrorFrame" after the time, or any channel and ID then Rx/Tx
# (so "1x 101 Rx" is one python-can would pass over; "1 J1939TP FEEBp 6 0 0 - Rx" is not)
_ASC_FRAME: Final = re.compile(
    r"\d+\.\d+\s+(CANFD\s|\S+\s+ErrorFrame\b|\S+\s+\S+\s+(Rx|Tx)(\s|$))", re.I
)


# time, decimal channel, then a hexadecimal ID (an extended one ends in x), anything
# starting with a digit, or Rx/Tx: a classic frame line (events say Statistic:, J1939TP...)
_ASC_CLASSIC_START: Final = re.compile(
    r"\d+\.\d+\s+\d+\s+([0-9A-F]+x?\s|[0-9]|(Rx|Tx)(\s|$))", re.I
)
_ASC_CLASSIC: Final = re.compile(
    r"\d+\.\d+\s+\d+\s+[0-9A-F]{1,8}x?\s+(Rx|Tx)\s+"
    r"(r(\s+[0-9A-F])?|d\s+(?P<dlc>[0-9A-F])(?P<data>(\s+[0-9A-F]{2})*))"
    r"(\s+Length\s*=.*)?",
    re.I,
)


def _whole_classic_line(s: str) -> bool:
    """Whether a stripped classic frame line is whole (see the module docstring)."""
    m = _ASC_CLASSIC.fullmatch(s)
    if m is None:
        return False
    return m["dlc"] is None or len(m["data"].split()) == min(8, int(m["dlc"], 16))


class _WholeLines:
    """The lines for python-can, a damaged classic frame line as an empty one: it gives
    no frame, so the line is reported as unreadable (replay.io.pycan.text_frames)."""

    def __init__(self, lines: TextIO) -> None:
        self.lines = lines

    def __iter__(self) -> _WholeLines:
        return self

    def __next__(self) -> str:
        line = next(self.lines)
        s = line.strip()
        return "\n" if _ASC_CLASSIC_START.match(s) and not _whole_classic_line(s) else line

    def readline(self) -> str:
        return next(self, "")

    def close(self) -> None:
        pass  # the file is text_frames'


_LAST_LINE: Final = ("end triggerblock", "truncated ASC file (no End TriggerBlock line)")


def _reader(f: TextIO) -> can.ASCReader:
    return can.ASCReader(_WholeLines(f), relative_timestamp=False)  # type: ignore[arg-type]


def _ignored(number: int, line: str) -> bool:
    """True for lines python-can's ASC reader may skip (events, comments, headers)."""
    del number
    s = line.strip()
    if not s or s.lower().startswith(_ASC_KEYWORDS):
        return True
    frame = _ASC_FRAME.match(s) or _ASC_CLASSIC_START.match(s)
    return bool(_ASC_TIME.match(s)) and not frame


def read_log_frames(path: Path, tolerant: bool, stats: ReadStats) -> Iterator[LogFrame]:
    """The checked frames of an ASC file, in file order."""
    return text_frames(path, _reader, _ignored, tolerant, stats, _LAST_LINE)


def write(path: str | os.PathLike[str], frames: Iterable[can.Message], channel: str) -> int:
    """Write an ASC file with python-can's writer; returns the frame count."""
    del channel  # the frames' own channels are written
    return write_messages(can.ASCWriter(str(path)), frames)
