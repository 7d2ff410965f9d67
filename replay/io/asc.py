"""Vector ASC files, read with python-can's reader line by line (events and comments are
passed over; any other line must give a frame) and written with its writer."""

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


_LAST_LINE: Final = ("end triggerblock", "truncated ASC file (no End TriggerBlock line)")


def _reader(f: TextIO) -> can.ASCReader:
    return can.ASCReader(f, relative_timestamp=False)


def _ignored(number: int, line: str) -> bool:
    """True for lines python-can's ASC reader may skip (events, comments, headers)."""
    del number
    s = line.strip()
    if not s or s.lower().startswith(_ASC_KEYWORDS):
        return True
    return bool(_ASC_TIME.match(s)) and not _ASC_FRAME.match(s)


def read_log_frames(path: Path, tolerant: bool, stats: ReadStats) -> Iterator[LogFrame]:
    """The checked frames of an ASC file, in file order."""
    return text_frames(path, _reader, _ignored, tolerant, stats, _LAST_LINE)


def write(path: str | os.PathLike[str], frames: Iterable[can.Message], channel: str) -> int:
    """Write an ASC file with python-can's writer; returns the frame count."""
    del channel  # the frames' own channels are written
    return write_messages(can.ASCWriter(str(path)), frames)
