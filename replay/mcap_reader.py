"""Read tiremu's MCAP recordings (docs/can-interface.md section 7), also when damaged.

A finished file (with footer and summary) is read through its index: the summary is
found with :class:`mcap.reader.SeekingReader` and every chunk is read at its indexed
offset. A file without a valid footer (the ``.part`` file of a killed writer) is read
record by record from the start, as :class:`mcap.stream_reader.StreamReader` does, up to
its last complete record. Chunks are checked (decompression, CRC, sizes); records come
out in file order, which for tiremu's writer is sequence order (checked).

Damage stops the reading with one :class:`RecordingError` naming the file and the byte
offset, after everything before it was yielded; ``tolerant=True`` skips damaged chunks
and records instead, and counts them in :class:`ReadStats`. A read of some topics only
(``topic_prefix``) does not read the chunks whose index names none of them, so it does
not see their damage either. :func:`recover` rebuilds a valid, indexed file from what
survives.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import operator
import os
import re
import struct
import time
import zlib
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Final, NamedTuple, cast

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    ChunkIndex,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import breakup_chunk, get_chunk_data_stream

from tiremu.daemon import mcap_format as fmt
from tiremu.daemon.mcap_writer import McapWriter

__all__ = [
    "AttachmentRecord",
    "ReadStats",
    "Record",
    "RecordReader",
    "RecordRun",
    "RecordingError",
    "RecoverReport",
    "attachments",
    "metadata",
    "read_records",
    "recover",
]

MAGIC: Final = b"\x89MCAP0\r\n"
_FOOTER_LEN: Final = 9 + 20  # opcode, length, summary_start, summary_offset_start, crc
_KNOWN_OPCODES: Final = frozenset(int(op) for op in Opcode)
_MAX_UNCOMPRESSED: Final = 1 << 30
_SEQ_SPAN: Final = 1 << 32


class RecordingError(Exception):
    """A recording that cannot be read further; names the file and the byte offset."""

    def __init__(self, path: str | os.PathLike[str], offset: int | None, message: str) -> None:
        """``message`` may hold ``{where}``, replaced by " at byte offset N" (or nothing)."""
        where = f" at byte offset {offset}" if offset is not None else ""
        super().__init__(f"{os.fspath(path)}: {message.replace('{where}', where)}")
        self.path = Path(path)
        self.offset = offset
        # the message without the path, the offset in parentheses (a LogError's "what")
        self.detail = message.replace("{where}", f" (byte offset {offset})" if where else "")


class Record(NamedTuple):
    """One decoded message: topic, sequence (unwrapped), log_time (wall ns), JSON dict."""

    topic: str
    sequence: int
    log_time: int
    data: dict[str, Any]


class AttachmentRecord(NamedTuple):
    """An attachment with the SHA-256 of its data."""

    name: str
    media_type: str
    data: bytes
    sha256: str
    log_time: int
    create_time: int


@dataclass
class ReadStats:
    """What a reading saw; damage counts are non-zero only with ``tolerant=True``."""

    indexed: bool = False  # read through the footer's index (else sequentially)
    messages: int = 0  # messages yielded
    skipped_chunks: int = 0
    skipped_messages: int = 0  # in skipped chunks, as far as their message index tells
    bad_messages: int = 0  # undecodable JSON, unknown channel
    foreign_messages: int = 0  # channels not JSON-encoded: not tiremu records, passed over
    out_of_order: int = 0
    truncated_at: int | None = None  # offset of the incomplete last record, if any
    problems: list[str] = field(default_factory=list)


class _DamageError(Exception):
    """Internal: a damaged record at ``offset``; ``kind`` is 'chunk', 'record' or 'truncated'."""

    def __init__(self, kind: str, offset: int, reason: str) -> None:
        super().__init__(reason)
        self.kind = kind
        self.offset = offset
        self.reason = reason


@dataclass
class _Msg:
    message: Message
    chunk_offset: int | None


@dataclass
class _Run:
    """Consecutive complete message records of a chunk, their fields as unpacked
    (opcode, length, channel, sequence, log time, publish time) at ``offsets`` in ``data``;
    :meth:`messages` parses them."""

    data: bytes
    heads: list[tuple[int, int, int, int, int, int]]
    offsets: list[int]
    chunk_offset: int | None = None

    def spans(self) -> Iterator[tuple[int, int]]:
        """Where each message's data lies in ``data``."""
        head = _MESSAGE_HEAD.size
        return ((at + head, at + 9 + h[1]) for h, at in zip(self.heads, self.offsets, strict=True))

    def messages(self, skipped: frozenset[int] = frozenset()) -> list[Message]:
        """The messages, as mcap's ``breakup_chunk`` gives them, but none on the channels
        ``skipped``."""
        data = self.data
        return [
            Message(h[2], h[4], data[a:b], h[5], h[3])
            for h, (a, b) in zip(self.heads, self.spans(), strict=True)
            if h[2] not in skipped
        ]


@dataclass
class _ChunkLost:
    offset: int
    messages: int
    reason: str = ""


_Event = Schema | Channel | _Msg | _Run | Attachment | Metadata | _ChunkLost | _DamageError


def _parse(body: bytes, reader: Any) -> Any:
    return reader(ReadDataStream(io.BytesIO(body)))


def _decode_chunk(body: bytes, offset: int) -> list[Any]:
    """The records inside a chunk record's body; ``_DamageError`` if anything is wrong."""
    try:
        chunk: Chunk = _parse(body, Chunk.read)
        if chunk.compression not in ("", "zstd", "lz4"):
            raise ValueError(f"unsupported compression {chunk.compression!r}")
        if chunk.uncompressed_size > _MAX_UNCOMPRESSED:
            raise ValueError(f"implausible uncompressed size {chunk.uncompressed_size}")
        records = _chunk_records(chunk)
    except Exception as exc:
        raise _DamageError("chunk", offset, f"{type(exc).__name__}: {exc}") from None
    return records


_MESSAGE_HEAD: Final = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, 2 times
_MESSAGE_FIELDS: Final = 22  # the bytes of a message record before its data


def _chunk_records(chunk: Chunk) -> list[Any]:
    """The records of a chunk as mcap's ``breakup_chunk(chunk, validate_crc=True)`` gives
    them, but its leading complete message records (nearly every record of a recording)
    as one :class:`_Run`, unpacked here one struct each; from the first other record on
    (a channel, a schema, an unknown, short or truncated record) the rest goes to
    ``breakup_chunk`` itself, so what it accepts and how it fails stay mcap's."""
    stream, size = get_chunk_data_stream(chunk, validate_crc=True)
    data = stream.read(size)
    records: list[Any] = []
    heads: list[tuple[int, int, int, int, int, int]] = []
    offsets: list[int] = []
    at = 0
    head = _MESSAGE_HEAD.size
    unpack = _MESSAGE_HEAD.unpack_from
    message = int(Opcode.MESSAGE)
    while at + head <= size:
        fields = unpack(data, at)
        end = at + 9 + fields[1]
        if fields[0] != message or fields[1] < _MESSAGE_FIELDS or end > size:
            break
        heads.append(fields)
        offsets.append(at)
        at = end
    if heads:
        records.append(_Run(data, heads, offsets))
    if at < size:
        rest = Chunk("", data[at:], 0, 0, 0, size - at)
        records.extend(breakup_chunk(rest))
    return records


def _attachment(body: bytes, offset: int) -> Attachment:
    try:
        record: Attachment = _parse(body, Attachment.read)
        (crc,) = struct.unpack("<I", body[-4:])
        if crc != 0 and crc != zlib.crc32(body[:-4]):
            raise ValueError("CRC mismatch")
    except Exception as exc:
        raise _DamageError("record", offset, f"attachment: {type(exc).__name__}: {exc}") from None
    return record


def _count_index_entries(body: bytes) -> int:
    with contextlib.suppress(Exception):
        _channel, length = struct.unpack("<HI", body[:6])
        return int(length // 16)
    return 0


class _File:
    """Raw record access with byte offsets."""

    def __init__(self, path: Path, f: IO[bytes]) -> None:
        self.path = path
        self.f = f
        self.size = os.fstat(f.fileno()).st_size

    def record_at(self, offset: int, limit: int | None = None) -> tuple[int, bytes]:
        """Opcode and body of the record at ``offset``; ``_DamageError`` if incomplete/invalid."""
        end = self.size if limit is None else limit
        self.f.seek(offset)
        head = self.f.read(9)
        if len(head) < 9:
            raise _DamageError("truncated", offset, f"incomplete record header ({len(head)} bytes)")
        opcode, length = struct.unpack("<BQ", head)
        if opcode not in _KNOWN_OPCODES and opcode < 0x80:
            raise _DamageError("record", offset, f"invalid record opcode {opcode:#04x}")
        if offset + 9 + length > end:
            name = Opcode(opcode).name if opcode in _KNOWN_OPCODES else hex(opcode)
            kind = "truncated" if limit is None else "record"
            raise _DamageError(
                kind,
                offset,
                f"incomplete {name} record: {9 + length} bytes, {end - offset} left",
            )
        return opcode, self.f.read(length)

    def summary(self) -> Any | None:
        """The summary if the file ends with a valid footer and summary, else ``None``."""
        if self.size < len(MAGIC) * 2 + _FOOTER_LEN:
            return None
        self.f.seek(self.size - len(MAGIC) - _FOOTER_LEN)
        tail = self.f.read(len(MAGIC) + _FOOTER_LEN)
        if tail[-8:] != MAGIC or tail[0] != Opcode.FOOTER:
            return None
        length, start, _offsets, crc = struct.unpack("<QQQI", tail[1:29])
        footer_at = self.size - len(MAGIC) - _FOOTER_LEN
        if length != 20 or not len(MAGIC) < start <= footer_at:
            return None
        if crc != 0:
            self.f.seek(start)
            if zlib.crc32(tail[:25], zlib.crc32(self.f.read(footer_at - start))) != crc:
                return None
        try:
            self.f.seek(0)
            summary = SeekingReader(self.f).get_summary()
        except Exception:
            return None
        if summary is None or not summary.chunk_indexes:
            return None
        self.summary_start = start
        return summary


def _events(
    path: Path,
    f: IO[bytes],
    tolerant: bool,
    stats: ReadStats,
    skips: Callable[[Channel], bool] | None = None,
) -> Iterator[_Event]:
    """Schemas, channels, messages, attachments, metadata of a file, in file order; with
    ``skips``, not the chunks whose message index (summary) names only channels it
    skips: they are not read at all."""
    raw = _File(path, f)
    f.seek(0)
    if f.read(8) != MAGIC:
        raise RecordingError(path, 0, "not an MCAP file (bad magic){where}")
    summary = raw.summary()
    if summary is not None:
        stats.indexed = True
        yield from summary.schemas.values()
        yield from summary.channels.values()
        yield from _indexed_events(raw, summary, tolerant, stats, skips)
    else:
        yield from _sequential_events(raw, tolerant, stats)


def _chunk_events(records: list[Any], offset: int) -> Iterator[_Event]:
    for r in records:
        if isinstance(r, _Run):
            yield _Run(r.data, r.heads, r.offsets, offset)
        elif isinstance(r, Message):
            yield _Msg(r, offset)
        elif isinstance(r, Schema | Channel):
            yield r


def _indexed_events(
    raw: _File,
    summary: Any,
    tolerant: bool,
    stats: ReadStats,
    skips: Callable[[Channel], bool] | None,
) -> Iterator[_Event]:
    chunks = summary.chunk_indexes
    if skips is not None:
        chunks = [c for c in chunks if not _only_skipped(c, summary.channels, skips)]
    items: list[tuple[int, str, Any]] = [(c.chunk_start_offset, "chunk", c) for c in chunks]
    items += [(a.offset, "attachment", a) for a in summary.attachment_indexes]
    items += [(m.offset, "metadata", m) for m in summary.metadata_indexes]
    limit = raw.summary_start
    for offset, kind, index in sorted(items, key=lambda t: t[0]):
        try:
            opcode, body = raw.record_at(offset, limit)
            if kind == "chunk":
                if opcode != Opcode.CHUNK or 9 + len(body) != index.chunk_length:
                    raise _DamageError(
                        "chunk", offset, "the index points at no chunk of that length"
                    )
                try:
                    records = _decode_chunk(body, offset)
                except _DamageError:
                    lost = 0
                    end = offset + index.chunk_length
                    with contextlib.suppress(_DamageError):
                        pos = end
                        while pos < end + index.message_index_length:
                            op, ibody = raw.record_at(pos, limit)
                            if op == Opcode.MESSAGE_INDEX:
                                lost += _count_index_entries(ibody)
                            pos += 9 + len(ibody)
                    if not tolerant:
                        raise
                    yield _ChunkLost(offset, lost)
                    continue
                yield from _chunk_events(records, offset)
            elif kind == "attachment":
                if opcode != Opcode.ATTACHMENT:
                    raise _DamageError("record", offset, "the index points at no attachment")
                yield _attachment(body, offset)
            else:
                if opcode != Opcode.METADATA:
                    raise _DamageError("record", offset, "the index points at no metadata")
                try:
                    yield _parse(body, Metadata.read)
                except Exception as exc:
                    raise _DamageError("record", offset, f"metadata: {exc}") from None
        except _DamageError as damage:
            if not tolerant:
                raise
            yield damage


def _only_skipped(
    index: ChunkIndex, channels: dict[int, Channel], skips: Callable[[Channel], bool]
) -> bool:
    """Whether a chunk holds messages only on channels of the summary that are skipped,
    as its message index offsets name them (MCAP: one per channel with messages in the
    chunk; none named tells nothing)."""
    ids = index.message_index_offsets
    return bool(ids) and all(c in channels and skips(channels[c]) for c in ids)


def _record_events(opcode: int, body: bytes, offset: int) -> list[_Event] | _ChunkLost | None:
    """The events of the record at ``offset``: a list (empty for records passed over), a
    :class:`_ChunkLost` for a corrupt chunk, ``None`` at the end of the data section.

    Other damage raises :class:`_DamageError`.
    """
    try:
        if opcode == Opcode.CHUNK:
            try:
                records = _decode_chunk(body, offset)
            except _DamageError as damage:
                return _ChunkLost(offset, 0, damage.reason)
            return list(_chunk_events(records, offset))
        if opcode == Opcode.SCHEMA:
            return [_parse(body, Schema.read)]
        if opcode == Opcode.CHANNEL:
            return [_parse(body, Channel.read)]
        if opcode == Opcode.MESSAGE:
            return [_Msg(Message.read(ReadDataStream(io.BytesIO(body)), len(body)), None)]
        if opcode == Opcode.ATTACHMENT:
            return [_attachment(body, offset)]
        if opcode == Opcode.METADATA:
            return [_parse(body, Metadata.read)]
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            return None
    except _DamageError:
        raise
    except Exception as exc:
        raise _DamageError("record", offset, f"{Opcode(opcode).name}: {exc}") from None
    return []


@dataclass
class _Pending:
    """A corrupt chunk whose loss is yielded once its message indexes are counted."""

    lost: _ChunkLost | None = None


def _step(
    pending: _Pending, opcode: int, body: bytes, offset: int, strict: bool
) -> Generator[_Event, None, bool]:
    """The events of one record read in file order; ``False`` at the end of the data.

    A corrupt chunk is damage (``strict``) or waits in ``pending`` while the message
    index records after it count its messages.
    """
    if opcode == Opcode.MESSAGE_INDEX:
        if pending.lost is not None:
            pending.lost.messages += _count_index_entries(body)
        return True
    if pending.lost is not None:
        yield pending.lost
        pending.lost = None
    try:
        events = _record_events(opcode, body, offset)
    except _DamageError as damage:
        if strict:
            raise
        yield damage
        return True
    if events is None:
        return False
    if isinstance(events, _ChunkLost):
        if strict:
            raise _DamageError("chunk", offset, events.reason)
        pending.lost = events
        return True
    yield from events
    return True


def _sequential_events(raw: _File, tolerant: bool, stats: ReadStats) -> Iterator[_Event]:
    pos = len(MAGIC)
    pending = _Pending()
    while pos < raw.size:
        try:
            opcode, body = raw.record_at(pos)
        except _DamageError as damage:
            if pending.lost is not None:
                yield pending.lost
            if damage.kind == "truncated":
                stats.truncated_at = pos
            if not tolerant:
                raise
            yield damage
            return  # the record framing is lost: nothing after it can be found
        offset, pos = pos, pos + 9 + len(body)
        if not (yield from _step(pending, opcode, body, offset, not tolerant)):
            return
    if pending.lost is not None:
        yield pending.lost


class _Channels:
    """Channel and schema tables, from channel records and ``tiremu.channel`` metadata."""

    def __init__(self) -> None:
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}
        self.named: dict[int, str] = {}  # channel id -> topic from tiremu.channel metadata

    def add(self, event: Schema | Channel | Metadata) -> None:
        if isinstance(event, Schema):
            self.schemas[event.id] = event
        elif isinstance(event, Channel):
            self.channels[event.id] = event
        elif event.name == "tiremu.channel":
            with contextlib.suppress(KeyError, ValueError):
                self.named[int(event.metadata["id"])] = event.metadata["topic"]

    def lookup(self, channel_id: int) -> tuple[str, str] | None:
        """``(topic, message encoding)`` of a channel, if known."""
        ch = self.channels.get(channel_id)
        if ch is not None:
            return ch.topic, ch.message_encoding
        topic = self.named.get(channel_id)
        return (topic, fmt.MESSAGE_ENCODING) if topic is not None else None


def _error(path: Path, damage: _DamageError, before: int) -> RecordingError:
    what = {"chunk": "corrupt chunk", "record": "corrupt record", "truncated": "truncated"}
    hint = " (an unfinished file: recover() rebuilds it)" if damage.kind == "truncated" else ""
    return RecordingError(
        path,
        damage.offset,
        what[damage.kind]
        + "{where}: "
        + damage.reason
        + f"; {before} records were read before it"
        + hint,
    )


def _open(path: Path) -> IO[bytes]:
    """``path`` opened for reading (the caller closes it); RecordingError if it cannot be."""
    try:
        return open(path, "rb")
    except OSError as exc:
        raise RecordingError(path, None, f"cannot open: {exc.strerror}") from None


class RecordRun(NamedTuple):
    """Consecutive records of one chunk (:meth:`RecordReader.runs`): record ``i`` is field
    ``i`` of each list; each a JSON object of a known JSON channel, in sequence order."""

    topics: list[str]
    sequences: list[int]
    log_times: list[int]
    data: list[dict[str, Any]]

    def records(self) -> Iterator[Record]:
        """The records one by one."""
        return map(Record, self.topics, self.sequences, self.log_times, self.data)


_SCAN: Final[Callable[[str, int], tuple[Any, int]]] = (
    json.JSONDecoder().scan_once  # type: ignore[attr-defined]
)  # what json.loads parses a value with


def _json_objects(data: bytes, spans: list[tuple[int, int]]) -> list[dict[str, Any]] | None:
    """The JSON object of each span of ``data``, as ``json.loads`` gives them, when each
    is one ASCII JSON object without surrounding space (``None`` for anything else:
    ``json.loads`` then parses them one by one). The spans are decoded in one piece and
    each parsed where it starts; ending where the span ends makes it a whole document."""
    blob = b"".join([data[a:b] for a, b in spans])
    if not blob.isascii():
        return None
    text = blob.decode("ascii")
    objects: list[dict[str, Any]] = []
    at = 0
    try:
        for a, b in spans:
            obj, end = _SCAN(text, at)
            at += b - a
            if end != at or type(obj) is not dict:
                return None
            objects.append(obj)
    except (StopIteration, ValueError, RecursionError):
        return None
    return objects


class RecordReader:
    """Iterates the records of one recording; :attr:`stats` tells what it saw."""

    def __init__(
        self, path: str | os.PathLike[str], *, tolerant: bool = False, topic_prefix: str = ""
    ) -> None:
        self.path = Path(path)
        self.tolerant = tolerant
        self.topic_prefix = topic_prefix
        self.stats = ReadStats()
        self.metadata: dict[str, dict[str, str]] = {}
        self._last: int | None = None  # the highest sequence read so far

    def __iter__(self) -> Iterator[Record]:
        return cast(Iterator[Record], self._read(runs=False))

    def runs(self) -> Iterator[Record | RecordRun]:
        """The records as iterating gives them, but a chunk's records that are all usual
        (JSON objects of known JSON channels of the topics asked for, in sequence order,
        no 32-bit wrap) as one :class:`RecordRun`, parsed in one pass; ``stats.messages``
        counts a run's records once it is yielded. Anything else in a chunk: its records
        one by one, as iterating gives them (the same errors at the same records)."""
        return self._read(runs=True)

    def _read(self, runs: bool) -> Iterator[Record | RecordRun]:
        self.stats = ReadStats()  # each iteration reads the file anew
        self._last = None
        path, stats, tables = self.path, self.stats, _Channels()
        with _open(path) as f:  # closed also when the caller stops early
            try:
                skips = self._skips_channel if self.topic_prefix else None
                for event in _events(path, f, self.tolerant, stats, skips):
                    if isinstance(event, _Run):
                        run = self._run(event, tables) if runs else None
                        if run is not None:
                            stats.messages += len(run.topics)
                            yield run
                            continue
                        for m in event.messages(self._skipped_in(event, tables)):
                            record = self._record(_Msg(m, event.chunk_offset), tables)
                            if record is not None:
                                yield record
                    elif isinstance(event, _Msg):
                        record = self._record(event, tables)
                        if record is not None:
                            yield record
                    elif isinstance(event, Schema | Channel):
                        tables.add(event)
                    elif isinstance(event, Metadata):
                        tables.add(event)
                        self.metadata[event.name] = dict(event.metadata)
                        if event.name == "tiremu" and self._last is None:
                            with contextlib.suppress(KeyError, ValueError):
                                self._last = int(event.metadata["first_sequence"]) - 1
                    elif isinstance(event, _ChunkLost):
                        stats.skipped_chunks += 1
                        stats.skipped_messages += event.messages
                        stats.problems.append(
                            f"skipped corrupt chunk at byte offset {event.offset} "
                            f"({event.messages} messages)"
                        )
                    elif isinstance(event, _DamageError):
                        stats.problems.append(
                            f"{event.kind} at byte offset {event.offset}: {event.reason}"
                        )
            except _DamageError as damage:
                raise _error(path, damage, stats.messages) from None

    def _skips(self, topic: str, encoding: str) -> bool:
        """A channel whose messages are skipped, neither parsed nor counted: a JSON
        channel whose topic does not start with the prefix asked for."""
        return encoding == fmt.MESSAGE_ENCODING and not topic.startswith(self.topic_prefix)

    def _skips_channel(self, channel: Channel) -> bool:
        return self._skips(channel.topic, channel.message_encoding)

    def _skipped_in(self, run: _Run, tables: _Channels) -> frozenset[int]:
        """The channels of a run's messages that are skipped (:meth:`_skips`)."""
        if not self.topic_prefix:
            return frozenset()
        found = {c: tables.lookup(c) for c in {h[2] for h in run.heads}}
        return frozenset(c for c, f in found.items() if f is not None and self._skips(*f))

    def _record(self, event: _Msg, tables: _Channels) -> Record | None:
        """The record of one message, checked for sequence order and counted."""
        last = self._last
        record = self._decode(event, tables, last)
        if record is None:
            return None
        if last is not None and record.sequence < last:
            if not self.tolerant:
                raise RecordingError(
                    self.path,
                    event.chunk_offset,
                    f"record {record.sequence} on {record.topic} after record "
                    f"{last} (chunk{{where}}): not in sequence order",
                )
            self.stats.out_of_order += 1
        self._last = record.sequence if last is None else max(last, record.sequence)
        self.stats.messages += 1
        return record

    def _run(self, run: _Run, tables: _Channels) -> RecordRun | None:
        """The records of ``run`` if all are usual (see :meth:`runs`), else ``None``.

        With the highest sequence so far below 2**32 and the run's sequences not
        decreasing from it, :func:`_unwrap` keeps each as it is and none is out of order.
        """
        _opcodes, _lengths, channels, sequences, log_times, _published = zip(
            *run.heads, strict=True
        )
        topic_of: dict[int, str] = {}
        for channel in set(channels):
            found = tables.lookup(channel)
            if found is None or found[1] != fmt.MESSAGE_ENCODING or self._skips(*found):
                return None
            topic_of[channel] = found[0]
        last = self._last
        if last is not None and (last >= _SEQ_SPAN or sequences[0] < last):
            return None
        if not all(map(operator.le, sequences, sequences[1:])):
            return None
        data = _json_objects(run.data, list(run.spans()))
        if data is None:
            return None
        self._last = sequences[-1]
        if len(topic_of) == 1:
            topics = [topic_of[channels[0]]] * len(channels)
        else:
            topics = [topic_of[c] for c in channels]
        return RecordRun(topics, list(sequences), list(log_times), data)

    def _decode(self, event: _Msg, tables: _Channels, last: int | None) -> Record | None:
        m = event.message
        found = tables.lookup(m.channel_id)
        problem = None
        data: Any = None
        if found is None:
            problem = f"message on unknown channel {m.channel_id}"
        elif self._skips(*found):
            return None  # not asked for: not even parsed
        elif found[1] != fmt.MESSAGE_ENCODING:
            self.stats.foreign_messages += 1
            return None
        else:
            try:
                data = json.loads(m.data)
            except ValueError as exc:
                problem = f"message on {found[0]} is not JSON: {exc}"
            else:
                if not isinstance(data, dict):
                    problem = f"message on {found[0]} is not a JSON object"
        if problem is not None:
            if not self.tolerant:
                raise RecordingError(
                    self.path,
                    event.chunk_offset,
                    f"{problem} (chunk{{where}}, sequence {m.sequence})",
                )
            self.stats.bad_messages += 1
            self.stats.problems.append(f"{problem} (sequence {m.sequence})")
            return None
        assert found is not None
        return Record(found[0], _unwrap(m.sequence, last), m.log_time, data)


def _unwrap(raw: int, last: int | None) -> int:
    """The full sequence number of a 32-bit MCAP sequence, continuing from ``last``."""
    if last is None or last < 0:
        return raw
    candidate = (last & ~(_SEQ_SPAN - 1)) | raw
    if candidate < last - _SEQ_SPAN // 2:
        candidate += _SEQ_SPAN
    elif candidate > last + _SEQ_SPAN // 2 and candidate >= _SEQ_SPAN:
        candidate -= _SEQ_SPAN
    return candidate


def read_records(
    path: str | os.PathLike[str], *, tolerant: bool = False, topic_prefix: str = ""
) -> RecordReader:
    """The records of a recording in sequence order (iterate the result); ``topic_prefix``:
    only those of the topics that start with it (the others are not parsed, and a chunk
    whose message index names none of them is not read).

    Damage raises :class:`RecordingError` with the byte offset after the records before
    it were yielded; with ``tolerant=True`` damaged parts are skipped and counted in the
    result's ``stats``.
    """
    return RecordReader(path, tolerant=tolerant, topic_prefix=topic_prefix)


def _side_records(path: str | os.PathLike[str], tolerant: bool) -> Iterator[Attachment | Metadata]:
    p = Path(path)
    stats = ReadStats()
    with _open(p) as f:
        try:
            for event in _events(p, f, tolerant, stats):
                if isinstance(event, Attachment | Metadata):
                    yield event
        except _DamageError as damage:
            raise _error(p, damage, 0) from None


def attachments(path: str | os.PathLike[str], *, tolerant: bool = False) -> list[AttachmentRecord]:
    """The attachments of a recording, with the SHA-256 of each."""
    return [
        AttachmentRecord(
            a.name,
            a.media_type,
            a.data,
            hashlib.sha256(a.data).hexdigest(),
            a.log_time,
            a.create_time,
        )
        for a in _side_records(path, tolerant)
        if isinstance(a, Attachment)
    ]


def metadata(path: str | os.PathLike[str], *, tolerant: bool = False) -> dict[str, dict[str, str]]:
    """The metadata records of a recording by name (a later record of a name wins)."""
    return {
        m.name: dict(m.metadata) for m in _side_records(path, tolerant) if isinstance(m, Metadata)
    }


@dataclass
class RecoverReport:
    """What :func:`recover` kept and what it lost."""

    src: Path
    dst: Path
    indexed: bool  # the source had a valid footer and index
    kept: int  # messages written to dst
    dropped: int  # messages known lost (in corrupt chunks, undecodable)
    corrupt_chunks: int
    truncated_at: int | None
    sequence_gaps: int  # missing sequence numbers between the first and last kept message
    attachments: list[str]
    metadata: list[str]
    problems: list[str]
    damaged_ranges: int = 0  # byte ranges skipped to resynchronise on the next valid record
    skipped_bytes: int = 0
    expected: int | None = None  # messages in the source, when its summary says

    @property
    def lost_at_least(self) -> int:
        """Messages certainly lost: in corrupt chunks, or missing sequence numbers, or
        missing from the source's own count."""
        missing = 0 if self.expected is None else self.expected - self.kept
        return max(self.dropped, self.sequence_gaps, missing)


@dataclass
class _Salvage:
    """What :func:`_salvage_events` skipped, beyond :class:`ReadStats`."""

    damaged_ranges: int = 0
    skipped_bytes: int = 0
    expected: int | None = None


_RESYNC_WINDOW: Final = 1 << 20
_CANDIDATE: Final = re.compile(rb"[\x06\x09]")  # CHUNK, ATTACHMENT: the records with CRCs


def _intact_at(raw: _File, offset: int, end: int, head: bytes) -> bool:
    """Whether a whole CRC-checked chunk or attachment record starts at ``offset``.

    ``head`` holds the file's bytes from ``offset`` (at least 53 of them, if the file
    has them): the chunk's fixed fields are checked on it before anything is read.
    """
    if len(head) < 9:
        return False
    opcode, length = struct.unpack_from("<BQ", head)
    if offset + 9 + length > end:
        return False
    if opcode == Opcode.CHUNK:
        if len(head) < 9 + 32:
            return False
        (clen,) = struct.unpack_from("<I", head, 9 + 28)
        if clen > 4 or len(head) < 9 + 40 + clen:
            return False
        if head[9 + 32 : 9 + 32 + clen] not in (b"", b"zstd", b"lz4"):
            return False
        (records_len,) = struct.unpack_from("<Q", head, 9 + 32 + clen)
        if records_len != length - 40 - clen:
            return False
    try:
        _opcode, body = raw.record_at(offset, end)
        if opcode == Opcode.CHUNK:
            _decode_chunk(body, offset)
            return bool(struct.unpack_from("<I", body, 24)[0])  # a CRC was written
        _attachment(body, offset)
        return bool(struct.unpack("<I", body[-4:])[0])
    except (_DamageError, struct.error):
        return False


def _resync(raw: _File, start: int, end: int) -> int | None:
    """Offset of the first intact chunk or attachment at or after ``start``, else None."""
    pos = start
    while pos < end:
        raw.f.seek(pos)
        buf = raw.f.read(min(_RESYNC_WINDOW + 64, end - pos))
        for m in _CANDIDATE.finditer(buf, 0, _RESYNC_WINDOW):
            i = m.start()
            if _intact_at(raw, pos + i, end, buf[i : i + 64]):
                return pos + i
        pos += _RESYNC_WINDOW
    return None


def _salvage_events(raw: _File, stats: ReadStats, salvage: _Salvage) -> Iterator[_Event]:
    """Every intact record of a file, in file order, for :func:`recover`.

    The records are read one after another. Where the framing is lost (inserted or
    removed bytes, a damaged length), reading resynchronises on the next intact chunk
    or attachment: their lengths and CRCs make a false match practically impossible.
    A valid summary contributes its schemas, channels and message count; the index is
    not needed, so damage before the summary does not lose the chunks after it.
    """
    end = raw.size
    summary = raw.summary()
    if summary is not None:
        stats.indexed = True
        yield from summary.schemas.values()
        yield from summary.channels.values()
        end = raw.summary_start
        if summary.statistics is not None:
            salvage.expected = int(summary.statistics.message_count)
    raw.f.seek(0)
    pos = len(MAGIC)
    if raw.f.read(len(MAGIC)) != MAGIC:
        first = _skip(raw, stats, salvage, 0, end, "bad magic")
        if first is None:
            raise RecordingError(raw.path, 0, "not an MCAP file (bad magic){where}")
        pos = first
    pending = _Pending()
    while pos < end:
        try:
            opcode, body = raw.record_at(pos, end)
        except _DamageError as damage:
            nxt = _skip(raw, stats, salvage, pos, end, damage.reason)
            if nxt is None:
                if damage.kind == "truncated" or summary is None:
                    stats.truncated_at = pos
                break
            pos = nxt
            continue
        offset, pos = pos, pos + 9 + len(body)
        if not (yield from _step(pending, opcode, body, offset, False)):
            break
    if pending.lost is not None:
        yield pending.lost


def _skip(
    raw: _File, stats: ReadStats, salvage: _Salvage, pos: int, end: int, reason: str
) -> int | None:
    """Resynchronise after damage at ``pos``: the next intact record's offset, or None."""
    nxt = _resync(raw, pos + 1, end)
    if nxt is None:
        return None
    salvage.damaged_ranges += 1
    salvage.skipped_bytes += nxt - pos
    stats.problems.append(
        f"damage at byte offset {pos} ({reason}): skipped {nxt - pos} bytes to the next "
        f"intact record at {nxt}"
    )
    return nxt


def recover(
    src: str | os.PathLike[str], dst: str | os.PathLike[str], *, file_mode: int = 0o640
) -> RecoverReport:
    """Rebuild a valid, indexed MCAP file ``dst`` from a truncated or partly corrupt ``src``.

    Everything readable is copied as it was (times, sequence numbers, channels,
    attachments, metadata); metadata ``tiremu.recovered`` tells what was lost. ``dst`` must
    not exist; it is written as ``dst.part`` and renamed when complete.
    """
    s, d = Path(src), Path(dst)
    if d.exists():
        raise RecordingError(d, None, "exists already; recover() does not overwrite")
    if s.resolve() == d.resolve():
        raise RecordingError(d, None, "is the source itself")
    stats = ReadStats()
    part = d.with_name(d.name + ".part")
    if part.resolve() == s.resolve():  # recover("X.mcap.part", "X.mcap") must not eat X.mcap.part
        part = d.with_name(d.name + ".recovering")
    tables = _Channels()
    fin = _open(s)
    try:
        fd = os.open(part, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, file_mode)
        os.fchmod(fd, file_mode)
    except OSError as exc:
        fin.close()
        raise RecordingError(part, None, f"cannot create: {exc.strerror}") from None
    try:
        report = _copy(s, d, fin, fd, tables, stats)
    except BaseException:
        with contextlib.suppress(OSError):
            part.unlink()
        raise
    os.rename(part, d)
    return report


def _copy(
    s: Path, d: Path, fin: IO[bytes], fd: int, tables: _Channels, stats: ReadStats
) -> RecoverReport:
    """The body of :func:`recover`: copy what survives from ``fin`` into the file ``fd``."""
    kept = dropped = gaps = 0
    last_seq: int | None = None
    kept_attachments: list[str] = []
    kept_metadata: list[str] = []
    salvage = _Salvage()
    with fin, os.fdopen(fd, "wb") as fout:
        writer = McapWriter(fout, header=None, compression="zstd")
        topics: dict[int, str] = {}  # src channel id -> topic of its channel in dst

        def out_topic(channel_id: int) -> str | None:
            if channel_id in topics:
                return topics[channel_id]
            ch = tables.channels.get(channel_id)
            topic = ch.topic if ch is not None else tables.named.get(channel_id)
            if topic is None:
                return None
            src_schema = tables.schemas.get(ch.schema_id) if ch is not None else None
            writer.channel(
                topic,
                None if src_schema is None else (src_schema.name, src_schema.data),
                schema_encoding=fmt.SCHEMA_ENCODING if src_schema is None else src_schema.encoding,
                message_encoding=fmt.MESSAGE_ENCODING if ch is None else ch.message_encoding,
                metadata=None if ch is None else dict(ch.metadata),
            )
            topics[channel_id] = topic
            return topic

        for event in _salvage_events(_File(s, fin), stats, salvage):
            if isinstance(event, Schema | Channel):
                tables.add(event)
            elif isinstance(event, Metadata):
                tables.add(event)
                if event.name != "tiremu.channel":  # src's channel ids: rewritten for dst
                    writer.metadata(event.name, dict(event.metadata))
                    kept_metadata.append(event.name)
            elif isinstance(event, Attachment):
                writer.attach(
                    event.name, event.media_type, event.data, event.create_time, event.log_time
                )
                kept_attachments.append(event.name)
            elif isinstance(event, _ChunkLost):
                stats.problems.append(
                    f"corrupt chunk at byte offset {event.offset}: {event.messages} messages lost"
                )
                stats.skipped_chunks += 1
                dropped += event.messages
            elif isinstance(event, _DamageError):
                stats.problems.append(f"{event.kind} at byte offset {event.offset}: {event.reason}")
            elif isinstance(event, _Msg | _Run):
                for m in [event.message] if isinstance(event, _Msg) else event.messages():
                    topic = out_topic(m.channel_id)
                    if topic is None:
                        dropped += 1
                        stats.problems.append(
                            f"message {m.sequence} on unknown channel {m.channel_id}"
                        )
                        continue
                    seq = _unwrap(m.sequence, last_seq)
                    if last_seq is not None and seq > last_seq + 1:
                        gaps += seq - last_seq - 1
                    last_seq = seq if last_seq is None else max(seq, last_seq)
                    writer.message(topic, m.log_time, m.data, m.sequence, m.publish_time)
                    kept += 1
        report = RecoverReport(
            src=s,
            dst=d,
            indexed=stats.indexed,
            kept=kept,
            dropped=dropped,
            corrupt_chunks=stats.skipped_chunks,
            truncated_at=stats.truncated_at,
            sequence_gaps=gaps,
            attachments=kept_attachments,
            metadata=kept_metadata,
            problems=stats.problems,
            damaged_ranges=salvage.damaged_ranges,
            skipped_bytes=salvage.skipped_bytes,
            expected=salvage.expected,
        )
        writer.metadata(
            "tiremu.recovered",
            {
                "source": str(s),
                "recovered_wall_ns": str(time.time_ns()),
                "kept": str(kept),
                "dropped": str(dropped),
                "corrupt_chunks": str(stats.skipped_chunks),
                "truncated_at": "" if stats.truncated_at is None else str(stats.truncated_at),
                "sequence_gaps": str(gaps),
                "damaged_ranges": str(salvage.damaged_ranges),
                "skipped_bytes": str(salvage.skipped_bytes),
                "lost_at_least": str(report.lost_at_least),
            },
        )
        writer.finish()
        fout.flush()
        os.fsync(fout.fileno())
    return report
