"""replay.mcap_reader: reading intact, unfinished, truncated and corrupt recordings."""

from __future__ import annotations

import json
import os
import stat
import struct
from pathlib import Path

import can
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from tiremu.daemon import mcap_format as fmt
from tiremu.daemon.recording import Recorder
from tiremu.replay.io.mcap import read_frames
from tiremu.replay.mcap_reader import (
    Record,
    RecordingError,
    attachments,
    metadata,
    read_records,
    recover,
)

N = 3000


def _recording(tmp_path: Path, compression: str = "zstd") -> Path:
    """A finished recording of N frames (and a tick every 10) in many small chunks."""
    cfg = tmp_path / "tiremu.toml"
    cfg.write_text("tick_ms = 10\n")
    rec = Recorder(
        tmp_path / "rec",
        attachments=[cfg],
        chunk_size=4096,
        compression=compression,  # type: ignore[arg-type]
    )
    rec.start()
    for i in range(N):
        msg = can.Message(arbitration_id=0x100, data=os.urandom(8), is_extended_id=False)
        rec.frame("can0", msg, 1000 + i, 10_000 + i)
        if i % 10 == 0:
            rec.tick(1000 + i, 10_000 + i, 0)
    rec.close()
    assert rec.dropped == 0
    [path] = rec.segments
    return path


def _chunks(path: Path) -> list[tuple[int, int, int]]:
    """(offset, length, messages) of every chunk, from the intact file's index."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        out = []
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            f.seek(ci.chunk_start_offset + ci.chunk_length)
            count = 0
            for off in ci.message_index_offsets.values():
                f.seek(off + 9 + 2)
                (length,) = struct.unpack("<I", f.read(4))
                count += length // 16
            out.append((ci.chunk_start_offset, ci.chunk_length, count))
    return out


def _data_end(path: Path) -> int:
    """Offset of the DataEnd record: cutting there leaves a killed writer's file."""
    data = path.read_bytes()
    (summary_start,) = struct.unpack("<Q", data[-8 - 20 : -8 - 12])
    return int(summary_start) - 13


def _flip_inside_chunk(path: Path, chunk_offset: int) -> None:
    data = bytearray(path.read_bytes())
    pos = chunk_offset + 9 + 8 + 8 + 8 + 4
    (clen,) = struct.unpack("<I", data[pos : pos + 4])
    pos += 4 + clen
    (dlen,) = struct.unpack("<Q", data[pos : pos + 8])
    data[pos + 8 + dlen // 2] ^= 0x10
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _recording(tmp_path_factory.mktemp("rec"))


def test_intact_file_is_read_through_its_index(recording: Path) -> None:
    reader = read_records(recording)
    records = list(reader)
    assert reader.stats.indexed
    assert len(records) == N + N // 10
    assert [r.sequence for r in records] == list(range(1, len(records) + 1))
    frames = list(read_frames(recording))
    assert len(frames) == N
    assert [f.t_mono_ns for f in frames] == [1000 + i for i in range(N)]
    assert [f.t_wall_ns for f in frames] == [10_000 + i for i in range(N)]
    assert all(f.msg.channel == "can0" and f.bus == "can0" for f in frames)


@pytest.mark.parametrize("footer", [True, False], ids=["finished", "unfinished"])
@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_flipped_byte_in_a_chunk_stops_after_the_earlier_records(
    tmp_path: Path, footer: bool, compression: str
) -> None:
    path = _recording(tmp_path, compression)
    chunks = _chunks(path)
    assert len(chunks) > 10
    intact = list(read_records(path))
    if not footer:
        os.truncate(path, _data_end(path))
    bad_offset, _length, lost = chunks[5]
    _flip_inside_chunk(path, bad_offset)
    before = sum(c[2] for c in chunks[:5])

    seen: list[Record] = []
    with pytest.raises(RecordingError) as err:
        seen.extend(read_records(path))
    assert str(err.value).startswith(f"{path}: corrupt chunk at byte offset {bad_offset}")
    assert err.value.offset == bad_offset
    assert seen == intact[:before]

    reader = read_records(path, tolerant=True)
    kept = list(reader)
    assert reader.stats.indexed is footer
    assert reader.stats.skipped_chunks == 1
    assert reader.stats.skipped_messages == lost
    assert kept == intact[:before] + intact[before + lost :]


def test_a_prefix_read_skips_the_chunks_that_hold_none_of_its_topics(tmp_path: Path) -> None:
    """Through the index, the chunks whose message index names only other topics are not
    read at all: a corrupt one is seen by a read that wants its topics, not by one that
    wants none of them (replay.mcap_reader ``_only_skipped``)."""
    path = _recording(tmp_path)
    bad_offset, _length, _lost = _chunks(path)[5]
    _flip_inside_chunk(path, bad_offset)
    full = read_records(path, tolerant=True)
    ticks = read_records(path, tolerant=True, topic_prefix=fmt.TICK_TOPIC)
    none = read_records(path, tolerant=True, topic_prefix="/truth/")
    every, some = list(full), list(ticks)
    assert some == [r for r in every if r.topic == fmt.TICK_TOPIC] and some
    assert full.stats.skipped_chunks == ticks.stats.skipped_chunks == 1  # ticks in every chunk
    assert list(none) == [] and none.stats.indexed
    assert none.stats.skipped_chunks == 0 and none.stats.problems == []


def test_truncated_file_stops_after_the_complete_records(tmp_path: Path) -> None:
    path = _recording(tmp_path)
    chunks = _chunks(path)
    intact = list(read_records(path))
    offset, length, _ = chunks[7]
    os.truncate(path, offset + length // 2)  # in the middle of chunk 7
    before = sum(c[2] for c in chunks[:7])

    seen: list[Record] = []
    with pytest.raises(RecordingError, match=f"truncated at byte offset {offset}") as err:
        seen.extend(read_records(path))
    assert str(err.value).startswith(str(path))
    assert seen == intact[:before]

    reader = read_records(path, tolerant=True)
    assert list(reader) == intact[:before]
    assert reader.stats.truncated_at == offset and not reader.stats.indexed


def test_file_cut_at_a_record_boundary_reads_without_error(tmp_path: Path) -> None:
    path = _recording(tmp_path)
    intact = list(read_records(path))
    os.truncate(path, _data_end(path))  # what a killed writer leaves after its last flush
    reader = read_records(path)
    assert list(reader) == intact
    assert not reader.stats.indexed and reader.stats.truncated_at is None
    assert [a.name for a in attachments(path)] == ["tiremu.toml"]
    assert metadata(path)["tiremu"]["segment"] == "0"


def test_recover_rebuilds_a_valid_indexed_file(tmp_path: Path) -> None:
    path = _recording(tmp_path)
    chunks = _chunks(path)
    intact = list(read_records(path))
    att = attachments(path)
    bad_offset, _length, lost = chunks[3]
    last_offset, last_length, last_count = chunks[-1]
    os.truncate(path, last_offset + last_length // 2)  # last chunk cut short
    _flip_inside_chunk(path, bad_offset)
    before = sum(c[2] for c in chunks[:3])

    dst = tmp_path / "fixed.mcap"
    report = recover(path, dst)
    expected = intact[:before] + intact[before + lost : len(intact) - last_count]
    assert report.kept == len(expected)
    assert report.dropped == lost
    assert report.corrupt_chunks == 1
    assert report.truncated_at == last_offset
    assert report.sequence_gaps == lost
    assert report.attachments == ["tiremu.toml"]
    assert {"tiremu", "tiremu.attachments"} <= set(report.metadata)
    assert stat.S_IMODE(dst.stat().st_mode) == 0o640
    assert not dst.with_name(dst.name + ".part").exists()

    reader = read_records(dst)
    assert list(reader) == expected
    assert reader.stats.indexed
    assert attachments(dst) == att
    meta = metadata(dst)
    assert meta["tiremu.recovered"]["dropped"] == str(lost)
    assert meta["tiremu.attachments"] == {"tiremu.toml": att[0].sha256}
    with open(dst, "rb") as f:  # mcap's own seeking reader accepts it
        assert sum(1 for _ in make_reader(f).iter_messages()) == len(expected)

    with pytest.raises(RecordingError, match="exists already"):
        recover(path, dst)


def test_recover_keeps_channels_whose_channel_record_was_lost(tmp_path: Path) -> None:
    path = _recording(tmp_path)
    chunks = _chunks(path)
    intact = list(read_records(path))
    os.truncate(path, _data_end(path))
    _flip_inside_chunk(path, chunks[0][0])  # the chunk holding the schemas and channels
    dst = tmp_path / "fixed.mcap"
    report = recover(path, dst)
    assert report.kept == len(intact) - chunks[0][2]
    assert list(read_records(dst)) == intact[chunks[0][2] :]


def _write_plain(path: Path, messages: list[tuple[int, dict[str, object]]]) -> None:
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start()
        sid = w.register_schema(
            fmt.CAN_FRAME_SCHEMA_NAME, "jsonschema", fmt.schema_bytes(fmt.CAN_FRAME_SCHEMA_NAME)
        )
        cid = w.register_channel("/can/log", "json", sid)
        for seq, record in messages:
            w.add_message(cid, 5_000_000_000 + seq, json.dumps(record).encode(), 0, seq)
        w.finish()  # type: ignore[no-untyped-call]


FRAME = {"bus": "log", "id": 0x123, "extended": False, "fd": False, "remote": False,
         "error": False, "dlc": 2, "data": "abcd"}  # fmt: skip


def test_converted_log_without_monotonic_times(tmp_path: Path) -> None:
    path = tmp_path / "converted.mcap"
    _write_plain(path, [(0, FRAME), (0, FRAME)])  # no sequence numbers, no t_mono_ns
    frames = list(read_frames(path))
    assert [f.t_mono_ns for f in frames] == [None, None]
    assert frames[0].msg.arbitration_id == 0x123 and bytes(frames[0].msg.data) == b"\xab\xcd"
    assert frames[0].msg.timestamp == pytest.approx(5.0)


def test_can_fd_flags_are_optional_fields(tmp_path: Path) -> None:
    """brs/esi: absent (older recordings, classic frames) reads as false; set, as set."""
    fd = {**FRAME, "fd": True}
    path = tmp_path / "fd.mcap"
    _write_plain(path, [(1, fd), (2, {**fd, "brs": True}), (3, {**fd, "esi": True})])
    flags = [(f.msg.bitrate_switch, f.msg.error_state_indicator) for f in read_frames(path)]
    assert flags == [(False, False), (True, False), (False, True)]
    bad = tmp_path / "badflag.mcap"
    _write_plain(bad, [(1, {**fd, "brs": "yes"})])
    with pytest.raises(RecordingError, match=r"record 1 on /can/log: .*'brs' must be bool"):
        list(read_frames(bad))


def test_bad_inputs_give_one_clear_error(tmp_path: Path) -> None:
    out_of_order = tmp_path / "order.mcap"
    _write_plain(out_of_order, [(1, FRAME), (3, FRAME), (2, FRAME)])
    seen: list[Record] = []
    with pytest.raises(RecordingError, match=r"record 2 .* after record 3 .*not in sequence order"):
        seen.extend(read_records(out_of_order))
    assert [r.sequence for r in seen] == [1, 3]
    reader = read_records(out_of_order, tolerant=True)
    assert [r.sequence for r in reader] == [1, 3, 2] and reader.stats.out_of_order == 1

    bad_frame = tmp_path / "badframe.mcap"
    _write_plain(bad_frame, [(1, {**FRAME, "data": "xyz"})])
    with pytest.raises(RecordingError, match=r"badframe.mcap: record 1 on /can/log: .*'data'"):
        list(read_frames(bad_frame))

    not_mcap = tmp_path / "x.mcap"
    not_mcap.write_bytes(b"hello world, not an mcap file")
    with pytest.raises(
        RecordingError, match=r"x.mcap: not an MCAP file \(bad magic\) at byte offset 0"
    ):
        list(read_records(not_mcap))
    with pytest.raises(RecordingError, match=r"missing\.mcap: cannot open"):
        list(read_records(tmp_path / "missing.mcap"))


def test_32_bit_sequence_numbers_are_unwrapped(tmp_path: Path) -> None:
    path = tmp_path / "wrap.mcap"
    top = 2**32
    _write_plain(path, [(top - 2, FRAME), (top - 1, FRAME), (0, FRAME), (1, FRAME)])
    assert [r.sequence for r in read_records(path)] == [top - 2, top - 1, top, top + 1]


def test_recover_a_part_file_into_its_final_name_keeps_the_source(tmp_path):
    from tiremu.daemon.recording import Recorder
    from tiremu.replay.mcap_reader import recover

    rec = Recorder(tmp_path, prefix="r")
    rec.start()
    import can

    for i in range(50):
        rec.frame("meas", can.Message(arbitration_id=0x101, data=bytes(8)), i, i)
    rec.close()
    final = next(tmp_path.glob("*.mcap"))
    part = final.with_name(final.name + ".part")
    final.rename(part)
    report = recover(part, final)
    assert part.is_file() and final.is_file()
    assert report.kept >= 50
