"""The frames of tiremu's MCAP recordings (raw-frame topics ``/can/<bus>``, read through
:mod:`replay.mcap_reader`) and a writer of the raw-frame schema."""

from __future__ import annotations

import operator
import os
from collections.abc import Iterable, Iterator
from itertools import compress
from pathlib import Path
from typing import TYPE_CHECKING, Final, NamedTuple, cast

import can
import numpy as np
from numpy.typing import NDArray

from tiremu.replay.io.checks import bad_rows, message_problem
from tiremu.replay.io.frames import (
    MAX_ERRORS,
    MESSAGES_PER_ARRAY,
    FrameArray,
    LogError,
    LogFrame,
    ReadStats,
)

if TYPE_CHECKING:
    from tiremu.replay.mcap_reader import ReadStats as RecordStats
    from tiremu.replay.mcap_reader import Record, RecordRun

__all__ = ["Frame", "read_arrays", "read_frames", "read_log_frames", "write"]


class Frame(NamedTuple):
    """One CAN frame of a ``/can/<bus>`` topic with both its times."""

    bus: str
    tx: bool
    msg: can.Message  # msg.timestamp = t_wall_ns / 1e9, msg.channel = bus
    t_mono_ns: int | None  # None in logs converted from other formats
    t_wall_ns: int
    sequence: int


class _FrameTopics:
    """The frames of a file's records: its topics parsed once each."""

    def __init__(self, include_tx: bool) -> None:
        from tiremu.daemon import mcap_format as fmt

        self.include_tx = include_tx
        self.parse = fmt.parse_can_topic
        self.frame_from_record = fmt.frame_from_record
        self.topics: dict[str, tuple[str, bool] | None] = {}

    def topic(self, topic: str) -> tuple[str, bool] | None:
        """``(bus, tx)`` of a topic whose frames are read, else ``None``."""
        if topic not in self.topics:
            parsed = self.parse(topic)
            self.topics[topic] = (
                None if parsed is None or (parsed[1] and not self.include_tx) else parsed
            )
        return self.topics[topic]

    def frame(self, record: Record) -> Frame | str | None:
        """The checked frame of a record of a ``/can/<bus>`` topic (``/tx`` too if asked),
        or why it holds no valid frame; ``None`` for a record of any other topic."""
        parsed = self.topic(record.topic)
        if parsed is None:
            return None
        try:
            msg, t_mono = self.frame_from_record(record.data, record.log_time, tx=parsed[1])
        except ValueError as exc:
            return str(exc)
        if msg.is_error_frame:  # the error class is the ID's low bits; drop CAN_ERR_FLAG
            msg.arbitration_id &= _ID_MASK  # as the candump reader does
        problem = message_problem(msg)
        if problem is not None:
            return problem
        return Frame(parsed[0], parsed[1], msg, t_mono, record.log_time, record.sequence)


def _frames(records: Iterable[Record], include_tx: bool) -> Iterator[tuple[Record, Frame | str]]:
    """Every record of a ``/can/<bus>`` topic (``/tx`` too if asked) with its checked frame,
    or why it holds no valid frame."""
    topics = _FrameTopics(include_tx)
    for record in records:
        frame = topics.frame(record)
        if frame is not None:
            yield record, frame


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
                _bad_frame(path, tolerant, stats, record, frame, reader.stats.messages)
                continue
            stats.frames += 1
            yield _log_frame(frame)
    except RecordingError as exc:
        raise LogError(path, exc.detail, f"record {reader.stats.messages + 1}") from None
    finally:
        _count_damage(reader.stats, tolerant, stats)


def read_arrays(
    path: Path,
    tolerant: bool,
    stats: ReadStats,
    include_tx: bool,
    size: int = MESSAGES_PER_ARRAY,
) -> Iterator[FrameArray]:
    """:func:`read_log_frames` as columns, ``size`` frames an array, the arrays that
    ``message_arrays(read_log_frames(...), size)`` gives: a chunk of usual records
    becomes columns in one pass (:func:`_run_columns`), any other record goes frame by
    frame, so damage gives the same error or count at the same record. The frames
    before damage come out first."""
    from tiremu.replay.mcap_reader import RecordingError, RecordRun, read_records

    reader = read_records(path, tolerant=tolerant)
    topics = _FrameTopics(include_tx)
    out = _Arrays(size)
    damage: LogError | None = None
    try:
        for item in reader.runs():
            if isinstance(item, RecordRun):
                columns = _run_columns(item, topics)
                if columns is not None:
                    stats.frames += len(columns)
                    yield from out.columns(columns)
                    continue
                first = reader.stats.messages - len(item.topics) + 1
                records: Iterable[tuple[int, Record]] = enumerate(item.records(), first)
            else:
                records = ((reader.stats.messages, item),)
            for n, record in records:
                frame = topics.frame(record)
                if isinstance(frame, str):
                    _bad_frame(path, tolerant, stats, record, frame, n)
                elif frame is not None:
                    stats.frames += 1
                    yield from out.frame(_log_frame(frame))
    except RecordingError as exc:
        damage = LogError(path, exc.detail, f"record {reader.stats.messages + 1}")
    except LogError as exc:
        damage = exc
    finally:
        _count_damage(reader.stats, tolerant, stats)
    yield from out.flush()
    if damage is not None:
        raise damage


def _log_frame(frame: Frame) -> LogFrame:
    return LogFrame(frame.t_wall_ns / 1e9, frame.bus, frame.msg, frame.t_mono_ns, frame.sequence)


def _bad_frame(
    path: Path, tolerant: bool, stats: ReadStats, record: Record, problem: str, n: int
) -> None:
    """A record ``n`` (of every topic) without a valid frame: LogError, or counted."""
    what = f"bad frame on {record.topic} ({problem})"
    if not tolerant:
        raise LogError(path, what, f"record {n}")
    stats.problem(f"record {n}: {what}")


def _count_damage(rs: RecordStats, tolerant: bool, stats: ReadStats) -> None:
    """What the record reader skipped (tolerant), counted in ``stats``."""
    lost = rs.skipped_chunks + rs.bad_messages + (rs.truncated_at is not None)
    if tolerant and lost:
        stats.skipped += lost
        stats.errors.extend(rs.problems[: max(0, MAX_ERRORS - len(stats.errors))])


_ID_MASK: Final = 0x1FFFFFFF


def _only(values: Iterable[object], kind: type) -> bool:
    return set(map(type, values)) == {kind}


def _run_columns(run: RecordRun, topics: _FrameTopics) -> FrameArray | None:
    """The frames of a run's records as columns, the same as :meth:`_FrameTopics.frame` and
    ``FrameArray.from_messages`` give them, if every one of them is a usual valid frame
    (exact JSON types as frame_from_record checks them, hex data, the optional fields
    all absent or all present, no frame that message_problem rejects); else ``None``."""
    distinct = set(run.topics)
    kept = {t: parsed[0] for t in distinct if (parsed := topics.topic(t)) is not None}
    names, records, log_times = run.topics, run.data, run.log_times
    if len(kept) < len(distinct):  # records of other topics: passed over
        keep = [t in kept for t in names]
        names = list(compress(names, keep))
        records = list(compress(records, keep))
        log_times = list(compress(log_times, keep))
    n = len(records)
    if not n:
        return FrameArray.empty()
    from tiremu.daemon.mcap_format import FRAME_FIELDS  # the required fields, their kinds

    keys = [key for key, _ in FRAME_FIELDS]
    try:
        values = zip(*map(operator.itemgetter(*keys), records), strict=True)
        field = dict(zip(keys, values, strict=True))
    except KeyError:
        return None
    if sum(map(len, records)) == n * len(keys):  # the required fields alone, every record
        brs = esi = [False]  # (broadcast over the frames below)
        mono: list[object] = [None]
    else:
        brs = [r.get("brs", False) for r in records]
        esi = [r.get("esi", False) for r in records]
        mono = [r.get("t_mono_ns") for r in records]
    if not (
        all(_only(field[key], kind) for key, kind in FRAME_FIELDS)
        and _only(brs, bool) and _only(esi, bool)
    ):  # fmt: skip
        return None
    ids, extended, fd, remote = field["id"], field["extended"], field["fd"], field["remote"]
    error, dlc, hexes = field["error"], field["dlc"], field["data"]
    t_mono: NDArray[np.int64] | None = None
    kinds = set(map(type, mono))
    if kinds == {int}:
        times = cast(list[int], mono)
        if min(times) < -(1 << 63) or max(times) >= 1 << 63:
            return None
        t_mono = np.array(times, np.int64)
    elif kinds != {type(None)}:
        return None
    err = np.array(error, np.bool_)
    if err.any():
        ids = tuple(i & _ID_MASK if e else i for i, e in zip(ids, error, strict=True))
    if min(ids) < 0 or max(ids) > _ID_MASK or min(dlc) < 0 or max(dlc) > 64:
        return None
    lengths = np.fromiter(map(len, hexes), np.int64, n)
    joined = "".join(hexes)
    try:
        payload = bytes.fromhex(joined)
    except ValueError:
        return None
    if (lengths & 1).any() or 2 * len(payload) != len(joined):  # no odd digit, no space
        return None
    size = lengths // 2
    rtr = np.array(remote, np.bool_)
    is_fd = np.array(fd, np.bool_)
    dlc_field = np.array(dlc, np.int64)
    if (~rtr & (dlc_field != size)).any():  # a remote frame's data is dropped (python-can)
        return None
    width = 64 if (size[~rtr] > 8).any() else 8
    data = np.zeros((n, width), np.uint8)
    if payload:
        row = np.repeat(np.arange(n), size)
        col = np.arange(len(payload)) - np.repeat(np.cumsum(size) - size, size)
        used = ~rtr[row]
        data[row[used], col[used]] = np.frombuffer(payload, np.uint8)[used]
    table: dict[str, int] = {}
    if len(kept) == 1:
        table[kept[names[0]]] = 0
        channel = np.zeros(n, np.uint16)
    else:
        channel = np.array([table.setdefault(kept[t], len(table)) for t in names], np.uint16)
    frames = FrameArray(
        t=np.array(log_times, np.uint64) / 1e9,
        id=np.array(ids, np.uint32),
        extended=np.array(extended, np.bool_),
        dlc=np.where(rtr, dlc_field, size).astype(np.uint8),
        data=data,
        error=err,
        remote=rtr,
        fd=is_fd,
        brs=is_fd & np.array(brs, np.bool_),
        esi=is_fd & np.array(esi, np.bool_),
        channel=channel,
        channels=tuple(table),
        t_mono=t_mono,
    )
    return None if bad_rows(frames).any() else frames


class _Arrays:
    """Frames cut into arrays of ``size`` frames, each as
    ``FrameArray.from_messages`` makes it of its frames (channel table in order of first
    appearance, 8 data columns unless a frame is longer, ``t_mono`` only if every frame
    has one): each piece is cut at the arrays' bounds, so that an array joins only the
    pieces of its own frames, then normalised."""

    def __init__(self, size: int) -> None:
        self.limit = size
        self.pieces: list[FrameArray] = []
        self.size = 0
        self.held: list[LogFrame] = []  # frames one by one, not yet a piece

    def frame(self, frame: LogFrame) -> Iterator[FrameArray]:
        """Add one frame; the arrays it completes."""
        self.held.append(frame)
        if self.size + len(self.held) >= self.limit:
            yield from self._add(self._take_held())

    def columns(self, frames: FrameArray) -> Iterator[FrameArray]:
        """Add frames as columns; the arrays they complete."""
        if self.held:
            yield from self._add(self._take_held())
        yield from self._add(frames)

    def flush(self) -> Iterator[FrameArray]:
        """The last, shorter array, if any frames are left."""
        if self.held:
            yield from self._add(self._take_held())
        if self.size:
            yield _normal(FrameArray.concat(self.pieces))
            self.pieces, self.size = [], 0

    def _take_held(self) -> FrameArray:
        piece = FrameArray.from_messages(self.held)
        self.held = []
        return piece

    def _add(self, piece: FrameArray) -> Iterator[FrameArray]:
        while len(piece):
            k = min(len(piece), self.limit - self.size)
            self.pieces.append(piece if k == len(piece) else piece.take(slice(0, k)))
            self.size += k
            piece = piece.take(slice(k, None))
            if self.size == self.limit:
                yield _normal(FrameArray.concat(self.pieces))
                self.pieces, self.size = [], 0


def _normal(frames: FrameArray) -> FrameArray:
    """``frames`` with the channel table and data width ``from_messages`` gives them."""
    codes, first = np.unique(frames.channel, return_index=True)
    used = codes[np.argsort(first)]
    if len(used) != len(frames.channels) or (used != np.arange(len(used))).any():
        lookup = np.zeros(len(frames.channels), np.uint16)
        lookup[used] = np.arange(len(used))
        frames.channel = lookup[frames.channel]
        frames.channels = tuple(frames.channels[c] for c in used)
    if frames.data.shape[1] > 8 and not (frames.dlc[~frames.remote] > 8).any():
        frames.data = np.ascontiguousarray(frames.data[:, :8])
    return frames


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
