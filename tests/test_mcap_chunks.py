"""The records of an MCAP chunk (replay/mcap_reader.py ``_chunk_records``, its leading
run of messages expanded) against mcap's own ``breakup_chunk``: the same records, or the
same exception, for any chunk content."""

from __future__ import annotations

import struct
import zlib

from hypothesis import example, given
from hypothesis import strategies as st
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Schema
from mcap.stream_reader import breakup_chunk

from tiremu.replay.mcap_reader import _chunk_records, _Run


def _record(opcode: int, body: bytes, length: int | None = None) -> bytes:
    return struct.pack("<BQ", opcode, len(body) if length is None else length) + body


def _message(channel: int, sequence: int, data: bytes) -> bytes:
    return _record(Opcode.MESSAGE, struct.pack("<HIQQ", channel, sequence, 5, 6) + data)


def _channel() -> bytes:
    c = Channel(id=1, topic="/can/meas", message_encoding="json", metadata={}, schema_id=1)
    return _serialised(c)


def _schema() -> bytes:
    return _serialised(Schema(id=1, name="tiremu.CanFrame", encoding="jsonschema", data=b"{}"))


def _serialised(record: Channel | Schema) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    data: bytes = builder.end()
    return data


_PIECES = st.one_of(
    st.builds(_message, st.integers(0, 3), st.integers(0, 2**32 - 1), st.binary(max_size=40)),
    st.just(_channel()),
    st.just(_schema()),
    st.builds(lambda b: _record(0x7F, b), st.binary(max_size=12)),  # unknown opcode
    st.builds(  # a message record whose length says less than its fields
        lambda n: _record(Opcode.MESSAGE, bytes(30), n), st.integers(0, 21)
    ),
)


def _expanded(chunk: Chunk) -> list[object]:
    """``_chunk_records`` with its run of messages as the messages."""
    out: list[object] = []
    for r in _chunk_records(chunk):
        out.extend(r.messages() if isinstance(r, _Run) else [r])
    return out


def _outcome(chunk: Chunk, parse: object) -> object:
    try:
        return [repr(r) for r in parse(chunk)]  # type: ignore[operator]
    except Exception as exc:  # compared by type and text
        return (type(exc).__name__, str(exc))


@given(st.lists(_PIECES, max_size=12), st.integers(0, 40), st.booleans())
@example([_message(1, 7, b"{}")] * 3, 0, False)
@example([_message(1, 7, b'{"a": 1}'), _channel()], 5, False)  # cut inside the channel
@example([], 0, True)  # a CRC that does not match
def test_chunk_records_are_mcaps(pieces: list[bytes], cut: int, bad_crc: bool) -> None:
    data = b"".join(pieces)
    data = data[: len(data) - cut] if cut else data
    crc = zlib.crc32(data) ^ (1 if bad_crc else 0)
    chunk = Chunk("", data, 0, 0, crc, len(data))
    assert _outcome(chunk, _expanded) == _outcome(
        chunk, lambda c: breakup_chunk(c, validate_crc=True)
    )
