"""PEAK TRC files, read with python-can's reader line by line and written with its writer."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from pathlib import Path

import can

from tiremu.replay.io.frames import LogFrame, ReadStats
from tiremu.replay.io.pycan import text_frames, write_messages

__all__ = ["read_log_frames", "write"]


def _ignored(number: int, line: str) -> bool:
    del number
    s = line.strip()
    return not s or s.startswith(";")


def read_log_frames(path: Path, tolerant: bool, stats: ReadStats) -> Iterator[LogFrame]:
    """The checked frames of a TRC file, in file order."""
    return text_frames(path, can.TRCReader, _ignored, tolerant, stats)


def write(path: str | os.PathLike[str], frames: Iterable[can.Message], channel: str) -> int:
    """Write a TRC file with python-can's writer; returns the frame count."""
    del channel  # the frames' own channels are written
    return write_messages(can.TRCWriter(str(path)), frames)
