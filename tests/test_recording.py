"""daemon.recording.Recorder and the format of docs/can-interface.md section 7."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import random
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import can
import pytest
from mcap.reader import make_reader

from tiremu.common.version import __version__
from tiremu.daemon import mcap_format as fmt
from tiremu.daemon.recording import Recorder, SegmentFile
from tiremu.dbc.quality import Quality, RecordingState
from tiremu.replay.io.mcap import read_frames
from tiremu.replay.mcap_reader import attachments, metadata, read_records, recover


def _msg(i: int, **kw: Any) -> can.Message:
    return can.Message(
        arbitration_id=kw.pop("arbitration_id", 0x100 + i % 4),
        data=kw.pop("data", i.to_bytes(8, "little")),
        is_extended_id=kw.pop("is_extended_id", False),
        **kw,
    )


def _files(tmp_path: Path) -> list[Path]:
    paths = []
    for name, text in (
        ("tiremu.toml", "[service]\ntick_ms = 10\n"),
        ("vehicle.dbc", 'VERSION ""\n'),
    ):
        p = tmp_path / name
        p.write_text(text)
        paths.append(p)
    return paths


def _wait_until(predicate: Any, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def test_round_trip_of_every_record_kind(tmp_path: Path) -> None:
    files = _files(tmp_path)
    rec = Recorder(
        tmp_path / "rec", attachments=files, tire_state={"size": "205/55R16", "wear": 0.2}
    )
    assert rec.state is RecordingState.OFF
    assert rec.start() is RecordingState.ON
    expected: list[tuple[str, int, dict[str, Any]]] = []
    frames = [
        _msg(1),
        _msg(2, arbitration_id=0x18FF1234, is_extended_id=True, data=b"\x01\x02"),
        _msg(3, is_fd=True, data=bytes(range(64))),
        _msg(4, is_remote_frame=True, data=b"", dlc=8),
        _msg(5, is_error_frame=True, arbitration_id=0x040, data=bytes(8)),
    ]
    for i, m in enumerate(frames):
        t_mono, t_wall = 1_000_000 + i, 1_700_000_000_000_000_000 + 10 * i
        rec.frame("vcan0", m, t_mono, t_wall)
        expected.append(("/can/vcan0", t_wall, fmt.frame_record("vcan0", m, t_mono)))
    rec.tx("out", _msg(6), 2_000_000, 1_700_000_000_100_000_000)
    expected.append(
        ("/can/out/tx", 1_700_000_000_100_000_000, fmt.frame_record("out", _msg(6), 2_000_000))
    )
    rec.tick(3_000_000, 1_700_000_000_200_000_000, 2)
    expected.append(
        ("/tiremu/tick", 1_700_000_000_200_000_000, {"t_mono_ns": 3_000_000, "missed": 2})
    )
    rec.event("bus_closed", 4_000_000, 1_700_000_000_300_000_000, bus="vcan0", error="ENODEV")
    expected.append(
        (
            "/tiremu/events",
            1_700_000_000_300_000_000,
            {"kind": "bus_closed", "t_mono_ns": 4_000_000, "bus": "vcan0", "error": "ENODEV"},
        )
    )
    log = {"timestamp": {"sec": 1_700_000_000, "nsec": 300_000_000}, "level": 4,
           "message": "bus_closed bus=vcan0 error=ENODEV", "name": "tiremu", "file": "",
           "line": 0}  # fmt: skip
    expected.append(("/tiremu/log", 1_700_000_000_300_000_000, log))
    est = {"mu": 0.95, "quality": Quality.FULL_SLIDING, "mu_std": "NOT_AVAILABLE", "age": 0.03,
           "slip_angle": -4.5, "lower_bound": True}  # fmt: skip
    rec.estimate("FR", 5_000_000, 1_700_000_000_400_000_000, est)
    expected.append(
        (
            "/tiremu/estimate/FR",
            1_700_000_000_400_000_000,
            {
                "wheel": "FR",
                "t_mono_ns": 5_000_000,
                **est,
                "mu_std": None,
                "quality": "FULL_SLIDING",
                "quality_code": 3,
                "available": True,
                "codes": {"mu_std": "NOT_AVAILABLE"},
            },
        )
    )
    rec.close()
    assert rec.state is RecordingState.OFF
    assert rec.dropped == 0
    assert rec.written == len(expected)
    [path] = rec.segments

    records = list(read_records(path))
    assert [(r.topic, r.log_time, r.data) for r in records] == expected
    assert [r.sequence for r in records] == list(range(1, len(expected) + 1))

    back = list(read_frames(path, include_tx=True))
    assert [f.bus for f in back] == ["vcan0"] * 5 + ["out"]
    assert [f.tx for f in back] == [False] * 5 + [True]
    for f, m in zip(back, [*frames, _msg(6)], strict=True):
        assert (f.msg.arbitration_id, bytes(f.msg.data), f.msg.dlc) == (
            m.arbitration_id,
            bytes(m.data),
            m.dlc,
        )
        assert (f.msg.is_extended_id, f.msg.is_fd, f.msg.is_remote_frame, f.msg.is_error_frame) == (
            m.is_extended_id,
            m.is_fd,
            m.is_remote_frame,
            m.is_error_frame,
        )
        assert f.msg.timestamp == pytest.approx(f.t_wall_ns / 1e9)
    assert [f.t_mono_ns for f in back] == [1_000_000 + i for i in range(5)] + [2_000_000]
    assert len(list(read_frames(path))) == 5  # tx frames only on request

    att = {a.name: a for a in attachments(path)}
    meta = metadata(path)
    assert set(att) == {"tiremu.toml", "vehicle.dbc"}
    for p in files:
        digest = hashlib.sha256(p.read_bytes()).hexdigest()
        assert att[p.name].data == p.read_bytes()
        assert att[p.name].sha256 == digest == meta["tiremu.attachments"][p.name]
    assert meta["tiremu"]["software_version"] == __version__
    assert json.loads(meta["tiremu"]["tire_state"]) == {"size": "205/55R16", "wear": 0.2}
    assert meta["tiremu.segment_end"]["records"] == str(len(expected))

    # An independent reader (mcap's own) sees the same messages and schemas.
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        seen = [(ch.topic, sc.name if sc else None, m.sequence)
                for sc, ch, m in reader.iter_messages(log_time_order=False)]  # fmt: skip
        summary = reader.get_summary()
    assert seen == [
        (t, fmt.schema_name_for_topic(t), i + 1) for i, (t, _, _) in enumerate(expected)
    ]
    assert summary is not None
    schemas = {sc.name: json.loads(sc.data) for sc in summary.schemas.values()}
    assert set(schemas) == set(fmt.SCHEMAS)
    assert schemas[fmt.CAN_FRAME_SCHEMA_NAME]["required"] == [
        "bus", "id", "extended", "fd", "remote", "error", "dlc", "data"
    ]  # fmt: skip


def test_part_file_is_renamed_when_finished_and_mode_is_0640(tmp_path: Path) -> None:
    old = os.umask(0o077)  # the mode must not depend on the service's umask
    try:
        rec = Recorder(tmp_path)
        rec.start()
    finally:
        os.umask(old)
    part = rec.current_path
    assert part is not None and part.name.endswith(".mcap.part") and part.exists()
    final = part.with_name(part.name.removesuffix(".part"))
    assert not final.exists()
    rec.frame("can0", _msg(0), 1, 2)
    assert stat.S_IMODE(part.stat().st_mode) == 0o640
    t0 = time.monotonic()
    rec.close()
    assert time.monotonic() - t0 < 1.0
    assert rec.segments == [final]
    assert final.exists() and not part.exists()
    assert stat.S_IMODE(final.stat().st_mode) == 0o640
    assert [r.data["id"] for r in read_records(final)] == [0x100]


def test_full_queue_drops_and_counts_instead_of_blocking(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    original = Recorder._handle

    def stalled(self: Recorder, item: Any) -> None:
        time.sleep(0.05)  # a writer stuck on a slow disk
        original(self, item)

    monkeypatch.setattr(Recorder, "_handle", stalled)
    rec = Recorder(tmp_path, queue_size=8)
    rec.start()
    n = 2000
    durations = []
    for i in range(n):
        t0 = time.perf_counter_ns()
        rec.frame("can0", _msg(i), i, i)
        durations.append(time.perf_counter_ns() - t0)
    # a blocking put would wait 50 ms for every free slot: 2000 calls would take 100 s
    assert sum(durations) < 200_000_000
    durations.sort()
    assert durations[n // 2] < 20_000  # median: microseconds
    assert rec.dropped >= n - 8 - 5  # the writer took a handful at most
    assert rec.new_drops() == rec.dropped and rec.new_drops() == 0  # for the drop event
    assert rec.state is RecordingState.ON
    time.sleep(0.5)  # the writer works off its queue of 8
    rec.frame("can0", _msg(n), n, n)
    t_close = time.monotonic()
    rec.close()
    assert time.monotonic() - t_close < 1.5
    [path] = rec.segments
    kept = [r.sequence for r in read_records(path)]
    assert len(kept) + rec.dropped == n + 1
    # the drops are visible as a gap in the one sequence
    assert kept == sorted(set(kept)) and kept[0] == 1 and kept[-1] == n + 1
    assert len(kept) <= 8 + 5 + 1


def test_rotation_by_size_gives_self_contained_segments(tmp_path: Path) -> None:
    files = _files(tmp_path)
    rec = Recorder(
        tmp_path / "rec", attachments=files, rotate_bytes=48 * 1024, chunk_size=8 * 1024,
        tire_state={"wear": 0.5}, compression="lz4",
    )  # fmt: skip
    rec.start()
    n = 6000
    for i in range(n):
        rec.frame("can0", _msg(i, data=os.urandom(8)), i, 10 * i)  # random data: little compression
        if i % 500 == 0:
            time.sleep(0.01)  # let the writer keep up with the queue
    rec.close()
    segments = rec.segments
    assert len(segments) >= 3
    assert sorted(p.name for p in (tmp_path / "rec").iterdir()) == [p.name for p in segments]
    sequences: list[int] = []
    for index, path in enumerate(segments):
        assert path.name.endswith(f"-{index:04d}.mcap")
        assert path.stat().st_size < 48 * 1024 + 16 * 1024  # at most about one chunk over
        meta = metadata(path)
        assert meta["tiremu"]["segment"] == str(index)
        assert meta["tiremu"]["recording_id"] == rec.recording_id
        assert {a.name: a.sha256 for a in attachments(path)} == meta["tiremu.attachments"]
        assert set(meta["tiremu.attachments"]) == {"tiremu.toml", "vehicle.dbc"}
        seqs = [r.sequence for r in read_records(path)]
        assert seqs and int(meta["tiremu"]["first_sequence"]) == seqs[0]
        sequences += seqs
    assert rec.dropped == 0
    assert sequences == list(range(1, n + 1))  # continuous across segments


def test_rotation_by_time(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, rotate_seconds=0.3, flush_interval=0.1)
    rec.start()
    t_end = time.monotonic() + 1.0
    i = 0
    while time.monotonic() < t_end:
        rec.frame("can0", _msg(i), i, i)
        i += 1
        time.sleep(0.002)
    rec.close()
    assert len(rec.segments) >= 3
    assert sum(len(list(read_records(p))) for p in rec.segments) == i


def test_other_write_errors_and_a_bad_directory_give_stopped_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("")
    rec = Recorder(not_a_dir)
    assert rec.start() is RecordingState.STOPPED_ERROR
    rec.frame("can0", _msg(0), 1, 1)
    assert rec.dropped == 1
    rec.close()

    def broken(self: SegmentFile, data: bytes | memoryview) -> int:
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(SegmentFile, "write", broken)
    rec = Recorder(tmp_path / "rec")
    assert rec.start() is RecordingState.STOPPED_ERROR
    assert rec.error is not None and "Input/output error" in rec.error
    rec.close()


def test_bad_records_are_dropped_not_raised(tmp_path: Path) -> None:
    rec = Recorder(tmp_path)
    rec.start()
    rec.frame("bad bus/name", _msg(0), 1, 1)
    rec.event("weird", 1, 1, value=object())  # not JSON
    rec.estimate("XX", 1, 1, {"mu": 1.0})
    rec.frame("can0", "not a message", 1, 1)  # type: ignore[arg-type]
    rec.frame("can0", _msg(1), 2, 2)
    rec.close()
    assert rec.dropped == 5  # the event and its /tiremu/log record
    assert rec.state is RecordingState.OFF
    assert [r.data["t_mono_ns"] for r in read_records(rec.segments[0])] == [2]


def test_records_after_close_are_ignored(tmp_path: Path) -> None:
    rec = Recorder(tmp_path)
    rec.frame("can0", _msg(0), 1, 1)  # not started: off, ignored
    rec.start()
    rec.close()
    rec.frame("can0", _msg(0), 1, 1)
    rec.close()  # idempotent
    assert rec.dropped == 0 and rec.written == 0


KILLED_WRITER = r"""
import sys, time, can
from tiremu.daemon.recording import Recorder
rec = Recorder(sys.argv[1], flush_interval=0.5, chunk_size=1 << 20)  # 3 s fit in one chunk
rec.start()
time.sleep(float(sys.argv[2]))  # the phase of the recording against the flushes
msg = can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False)
t0 = time.monotonic()
n = 0
while time.monotonic() - t0 < 3.0:
    for _ in range(20):
        rec.frame("can0", msg, time.monotonic_ns(), time.time_ns())
        n += 1
    time.sleep(0.01)   # about 2000 frames/s
print(n, rec.dropped, flush=True)
time.sleep(60)
"""


@pytest.mark.slow
def test_sigkill_loses_at_most_about_one_second(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED_WRITER, str(tmp_path), "0.25"],
        stdout=subprocess.PIPE,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    try:
        assert proc.stdout is not None
        sent, dropped = map(int, proc.stdout.readline().split())
        os.kill(proc.pid, signal.SIGKILL)  # at once: the last flush may be up to 0.5 s old
    finally:
        proc.kill()
        proc.wait()
    assert dropped == 0 and sent > 4000
    rate = sent / 3.0
    [part] = tmp_path.iterdir()
    assert part.name.endswith(".mcap.part")
    reader = read_records(part, tolerant=True)
    frames = [r for r in reader if r.topic == "/can/can0"]
    assert not reader.stats.indexed  # no footer: read sequentially
    assert [r.sequence for r in frames] == list(
        range(1, len(frames) + 1)
    )  # nothing in between lost
    lost = sent - len(frames)
    # the flush interval (0.5 s) and a margin; docs/can-interface.md allows about 1 s
    assert 0 <= lost <= 0.7 * rate, f"lost {lost} of {sent} frames ({lost / rate:.2f} s)"
    recovered = tmp_path / "recovered.mcap"
    report = recover(part, recovered)
    assert report.kept == len(frames) and report.dropped == 0 and report.sequence_gaps == 0
    assert "tiremu" in report.metadata
    again = read_records(recovered)
    assert [r.sequence for r in again] == [r.sequence for r in frames]
    assert again.stats.indexed  # the recovered file has its footer and index


# -- recover: resynchronise after damage, report honestly --------------------------------


def _chunked_recording(tmp_path: Path, frames: int = 3000) -> Path:
    """A finished recording of ``frames`` frames (a tick every 10) in many 4 KiB chunks."""
    cfg = tmp_path / "tiremu.toml"
    cfg.write_text("[service]\ntick_ms = 10\n")
    rec = Recorder(tmp_path / "rec", attachments=[cfg], chunk_size=4096)
    rec.start()
    rng = random.Random(frames)
    for i in range(frames):
        rec.frame("can0", _msg(i, data=rng.randbytes(8)), 1000 + i, 10_000 + i)
        if i % 10 == 0:
            rec.tick(1000 + i, 10_000 + i, 0)
    rec.close()
    [path] = rec.segments
    return path


def _keys(records: list[Any]) -> set[tuple[str, int, int, str]]:
    return {(r.topic, r.sequence, r.log_time, json.dumps(r.data, sort_keys=True)) for r in records}


def _chunk_spans(path: Path) -> list[tuple[int, int]]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return sorted((c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes)


@pytest.mark.parametrize("where", ["inside a chunk", "between chunks", "in the summary"])
def test_recover_resynchronises_after_inserted_bytes(tmp_path: Path, where: str) -> None:
    path = _chunked_recording(tmp_path)
    intact = list(read_records(path))
    spans = _chunk_spans(path)
    start, length = spans[len(spans) // 2]
    at = {
        "inside a chunk": start + length // 2,
        "between chunks": start,
        "in the summary": spans[-1][0] + spans[-1][1] + 200,
    }[where]
    raw = path.read_bytes()
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(raw[:at] + random.Random(at).randbytes(58) + raw[at:])
    report = recover(damaged, tmp_path / "fixed.mcap")
    kept = list(read_records(tmp_path / "fixed.mcap"))
    assert _keys(kept) <= _keys(intact)  # nothing that was not in the recording
    per_chunk = len(intact) / len(spans)
    if where == "inside a chunk":  # that one chunk is lost, and said so
        assert len(intact) - 2 * per_chunk <= report.kept < len(intact)
        assert report.lost_at_least == len(intact) - report.kept
        assert report.damaged_ranges == 1
    else:
        assert report.kept == len(intact) and report.lost_at_least == 0
    assert report.attachments == ["tiremu.toml"]


def test_recover_keeps_every_intact_chunk_after_random_damage(tmp_path: Path) -> None:
    """Seeded random damage (insert, delete, overwrite) anywhere in a recording: what is
    kept is intact records only, and the report's loss accounts for the rest."""
    path = _chunked_recording(tmp_path, frames=1500)
    intact = list(read_records(path))
    raw = path.read_bytes()
    spans = _chunk_spans(path)
    rng = random.Random(12)
    for case in range(12):
        at = rng.randrange(8, len(raw))  # after the magic
        n = rng.randint(1, 80)
        kind = case % 3
        noise = rng.randbytes(n)
        data = (raw[:at] + noise + raw[at:], raw[:at] + raw[at + n :],
                raw[:at] + noise + raw[at + n :])[kind]  # fmt: skip
        src = tmp_path / f"d{case}.mcap"
        src.write_bytes(data)
        dst = tmp_path / f"f{case}.mcap"
        report = recover(src, dst)
        kept = list(read_records(dst))
        assert _keys(kept) <= _keys(intact), case
        hit = sum(1 for s, ln in spans if s - 9 <= at <= s + ln + n) or 1
        assert report.kept >= len(intact) - (hit + 1) * len(intact) / len(spans), case
        assert report.kept + report.lost_at_least >= len(intact) - len(intact) / len(spans), case


def test_recover_command_with_nothing_kept_is_an_error(tmp_path: Path) -> None:
    path = _chunked_recording(tmp_path, frames=200)
    raw = bytearray(path.read_bytes())
    for start, length in _chunk_spans(path):  # every chunk's data damaged
        raw[start + length // 2] ^= 0xFF
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(raw))
    out = tmp_path / "fixed.mcap"
    r = subprocess.run(
        [sys.executable, "-m", "tiremu", "recover", str(damaged), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1
    assert "nothing to recover" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def test_recover_command_reports_what_was_lost(tmp_path: Path) -> None:
    path = _chunked_recording(tmp_path)
    spans = _chunk_spans(path)
    start = spans[3][0]
    raw = path.read_bytes()
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(raw[: start + 100] + bytes(range(58)) + raw[start + 100 :])
    r = subprocess.run(
        [sys.executable, "-m", "tiremu", "recover", str(damaged), "-o", str(tmp_path / "f.mcap")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    lost = int(r.stderr.split("at least ")[1].split()[0].replace(",", ""))
    assert lost > 0 and "damaged bytes skipped in 1 places" in r.stderr


@pytest.mark.parametrize(
    ("name", "state"),
    [
        ("ON", RecordingState.ON),
        ("STOPPED_DISK_FULL", RecordingState.STOPPED_DISK_FULL),
        ("stopped_disk_full", RecordingState.STOPPED_DISK_FULL),  # in any case
        ("off", RecordingState.OFF),
        ("paused", RecordingState.STOPPED_ERROR),  # a state it does not know: not recording
    ],
)
def test_a_recording_state_event_reads_back_as_the_status_frame_state(
    name: str, state: RecordingState
) -> None:
    assert fmt.recording_state(name) is state


def test_the_event_schema_names_every_kind_the_service_records() -> None:
    kinds = json.loads(fmt.schema_bytes(fmt.EVENT_SCHEMA_NAME))["properties"]["kind"]["enum"]
    assert set(fmt.BUS_EVENTS.values()) <= set(kinds)
    assert {"start", "send_failed", "recording_drops", "recording_state"} <= set(kinds)
