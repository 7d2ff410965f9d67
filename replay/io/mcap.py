"""The frames of tiremu's MCAP recordings (raw-frame topics ``/can/<bus>``, read through
:mod:`replay.mcap_reader`) and a writer of the raw-frame schema."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import can

from tiremu.replay.io.checks import message_problem
from tiremu.replay.io.frames import MAX_ERRORS, LogError, LogFrame, ReadStats

if TYPE_CHECKING:
    from tiremu.replay.mcap_reader import Record

__all__ = ["Frame", "read_frames", "read_log_frames", "write"]


class Frame(NamedTuple):
    """One CAN frame of a ``/can/<bus>`` topic with both its times."""

    bus: str
    tx: bool
    msg: can.Message  # msg.timestamp = t_wall_ns / 1e9, msg.channel = bus
    t_mono_ns: int | None  # None in logs converted from other formats
    t_wall_ns: int
    sequence: int


def _frames(records: Iterable[Record], include_tx: bool) -> Iterator[tuple[Record, Frame | str]]:
    """Every record of a ``/can/<bus>`` topic (``/tx`` too if asked) with its checked frame,
    or why it holds no valid frame."""
    from tiremu.daemon import mcap_format as fmt

    topics: dict[str, tuple[str, bool] | None] = {}  # a file's channels: parsed once each
    for record in records:
        if record.topic not in topics:
            topics[record.topic] = fmt.parse_can_topic(record.topic)
        parsed = topics[record.topic]
        if parsed is None or (parsed[1] and not include_tx):
            continue
        try:
            msg, t_mono = fmt.frame_from_record(record.data, record.log_time, tx=parsed[1])
        except ValueError as exc:
            yield record, str(exc)
            continue
        if msg.is_error_frame:  # the error class is the ID's low bits; drop CAN_ERR_FLAG
            msg.arbitration_id &= 0x1FFFFFFF  # as the candump reader does
        problem = message_problem(msg)
        if problem is not None:
            yield record, problem
            continue
        yield record, Frame(parsed[0], parsed[1], msg, t_mono, record.log_time, record.sequence)


def read_frames(
    path: str | os.PathLike[str], *, include_tx: bool = False, tolerant: bool = False
) -> Iterator[Frame]:
    """The CAN frames of the ``/can/<bus>`` topics (and ``/can/<bus>/tx`` if asked).

    Damage raises :class:`~replay.mcap_reader.RecordingError`; ``tolerant`` skips it.
    """
    from tiremu.replay.mcap_reader import RecordingError, read_records

    for record, frame in _frames(read_records(path, tolerant=tolerant), include_tx):
        if isinstance(frame, str):
            if tolerant:
                continue
            raise RecordingError(path, None, f"record {record.sequence} on {record.topic}: {frame}")
        yield frame


def read_log_frames(
    path: Path, tolerant: bool, stats: ReadStats, include_tx: bool
) -> Iterator[LogFrame]:
    """:func:`read_frames` as a log reader: :class:`LogError` at ``record N`` (records of
    every topic counted), damage counted in ``stats``."""
    from tiremu.replay.mcap_reader import RecordingError, read_records

    reader = read_records(path, tolerant=tolerant)
    try:
        for record, frame in _frames(reader, include_tx):
            if isinstance(frame, str):
                what = f"bad frame on {record.topic} ({frame})"
                if not tolerant:
                    raise LogError(path, what, f"record {reader.stats.messages}")
                stats.problem(f"record {reader.stats.messages}: {what}")
                continue
            stats.frames += 1
            yield LogFrame(
                frame.t_wall_ns / 1e9, frame.bus, frame.msg, frame.t_mono_ns, frame.sequence
            )
    except RecordingError as exc:
        raise LogError(path, exc.detail, f"record {reader.stats.messages + 1}") from None
    finally:
        rs = reader.stats
        lost = rs.skipped_chunks + rs.bad_messages + (rs.truncated_at is not None)
        if tolerant and lost:
            stats.skipped += lost
            stats.errors.extend(rs.problems[: max(0, MAX_ERRORS - len(stats.errors))])


def write(path: str | os.PathLike[str], frames: Iterable[can.Message], channel: str) -> int:
    """Write tiremu's raw-frame schema (topic ``/can/<channel>``, no monotonic times);
    returns the frame count. ``channel`` is used for frames without one."""
    from tiremu.daemon import mcap_format as fmt
    from tiremu.daemon.mcap_writer import McapWriter

    n = 0
    with open(path, "wb") as f:
        w = McapWriter(f, header=fmt.header_metadata())
        for m in frames:
            bus = channel if m.channel is None else str(m.channel)
            t_ns = round((m.timestamp or 0.0) * 1e9)
            data = fmt.frame_json(*fmt.frame_fields(bus, m, None))
            w.message(fmt.can_topic(bus), log_time=t_ns, data=data, sequence=n)
            n += 1
        w.finish()
    return n
