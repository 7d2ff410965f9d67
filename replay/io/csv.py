"""python-can's CSV files, read with its reader line by line and written with its writer.

A frame line must be as python-can's writer writes it: a decimal time, a ``0x`` ID, the
flags ``0`` or ``1``, a decimal DLC and base64 data (docs/fuzzing.md). python-can reads
any flag but ``1`` as false and passes over characters base64 does not know, so two lines
run together by a deletion (``0,0,00,8,...``) would be a frame; here that is damage at
its line."""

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


_FRAME_LINE: Final = re.compile(
    r"([0-9.eE+-]+|-?inf|nan),0x[0-9a-fA-F]{1,8},[01],[01],[01],[0-9]{1,2},"
    r"[A-Za-z0-9+/]*={0,2}\n"
)  # a time that is not finite is refused with its own reason (replay.io.checks)


def _ignored(number: int, line: str) -> bool:
    return number == 1 or not line.strip()  # line 1: the column names


class _WholeLines:
    """The lines for python-can's reader: the first (the column names) as it is, then a
    line that is not a whole frame line as an error (reported at its line)."""

    def __init__(self, lines: TextIO) -> None:
        self.lines = lines
        self.header = True

    def __iter__(self) -> _WholeLines:
        return self

    def __next__(self) -> str:
        line = next(self.lines)
        if self.header:
            self.header = False
        elif _FRAME_LINE.fullmatch(line) is None:
            raise ValueError(f"not a whole frame line {line.strip()[:60]!r}")
        return line

    def close(self) -> None:
        pass  # the file is text_frames'


def _reader(f: TextIO) -> can.CSVReader:
    return can.CSVReader(_WholeLines(f))  # type: ignore[arg-type]


def read_log_frames(path: Path, tolerant: bool, stats: ReadStats) -> Iterator[LogFrame]:
    """The checked frames of a CSV file, in file order."""
    return text_frames(path, _reader, _ignored, tolerant, stats)


def write(path: str | os.PathLike[str], frames: Iterable[can.Message], channel: str) -> int:
    """Write a CSV file with python-can's writer; returns the frame count."""
    del channel  # the frames' own channels are written
    return write_messages(can.CSVWriter(str(path)), frames)
