"""``tiremu record`` and ``tiremu recover`` on python-can's virtual bus (in-process, and in a
subprocess for SIGTERM/SIGKILL). No timing asserts beyond "about a second lost"."""

from __future__ import annotations

import argparse
import itertools
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path
from typing import Any

import can
import cantools
import pytest

from tiremu.replay import record_cli
from tiremu.replay.io import read_log
from tiremu.replay.io.candump import candump_line
from tiremu.replay.io.mcap import read_frames
from tiremu.replay.mcap_reader import read_records

ROOT = Path(__file__).resolve().parents[1]
DBC = ROOT / "dbc" / "tiremu.dbc"
_names = itertools.count()


def _channel() -> str:
    return f"test-record-{next(_names)}"


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    record_cli.add_arguments(p)
    return p.parse_args(list(argv))


def _key(m: can.Message) -> tuple[Any, ...]:
    data = b"" if m.is_remote_frame else bytes(m.data)
    return (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.is_fd, m.dlc, data)


def _record_while(args: argparse.Namespace, feed: Any) -> int:
    """Run ``record`` in a thread, call ``feed()`` once it is ready, then stop it."""
    stop, ready, status = threading.Event(), threading.Event(), []
    th = threading.Thread(
        target=lambda: status.append(record_cli.record(args, stop=stop, ready=ready))
    )
    th.start()
    try:
        assert ready.wait(10)
        feed()
        time.sleep(0.2)  # let the receive loop take the last frames off the queue
    finally:
        stop.set()
        th.join(15)
    assert status, "record did not finish"
    return status[0]


def _messages(n: int) -> list[can.Message]:
    out = []
    for i in range(n):
        if i % 5 == 4:
            out.append(
                can.Message(arbitration_id=0x1ABCDE0 + i % 3, is_extended_id=True, data=b"\x07")
            )
        elif i % 11 == 10:
            out.append(
                can.Message(arbitration_id=0x77, is_extended_id=False, is_remote_frame=True, dlc=3)
            )
        else:
            out.append(
                can.Message(
                    arbitration_id=0x100 + i % 4, is_extended_id=False, data=i.to_bytes(4, "little")
                )
            )
    return out


def test_candump_lines_round_trip(tmp_path: Path) -> None:
    msgs = [
        can.Message(arbitration_id=0x12, is_extended_id=False, data=b"\x01\x02"),
        can.Message(arbitration_id=0x1FFFFFFF, is_extended_id=True, data=b""),
        can.Message(arbitration_id=0x321, is_extended_id=False, is_remote_frame=True, dlc=4),
        can.Message(arbitration_id=0x40, is_error_frame=True, is_extended_id=True, data=bytes(8)),
        can.Message(
            arbitration_id=0x456,
            is_extended_id=False,
            is_fd=True,
            bitrate_switch=True,
            data=bytes(range(16)),
        ),
    ]
    lines = [candump_line(m, 1_700_000_000_123_456_789, "can0") for m in msgs]
    assert lines[0] == "(1700000000.123456) can0 012#0102\n"
    assert lines[2].endswith(" 321#R4\n") and lines[3].split()[2].startswith("20000040#")
    assert lines[4].split()[2].startswith("456##1000102")
    path = tmp_path / "x.log"
    path.write_text("".join(lines))
    got = [f.msg for f in read_log(path)]
    assert [_key(m) for m in got if not m.is_error_frame] == [
        _key(m) for m in msgs if not m.is_error_frame
    ]
    assert sum(m.is_error_frame for m in got) == 1
    assert all(f.t_s == pytest.approx(1_700_000_000.123456) for f in read_log(path))


def test_record_to_candump_log_with_rotation(tmp_path: Path) -> None:
    ch = _channel()
    out = tmp_path / "bus.log"
    msgs = _messages(600)
    tx = can.Bus(interface="virtual", channel=ch)

    def feed() -> None:
        for m in msgs:
            tx.send(m)

    try:
        status = _record_while(
            _args(
                "-i",
                "virtual",
                "-c",
                ch,
                "--bus-name",
                "chassis",
                "-o",
                str(out),
                "--rotate-mb",
                "0.004",
            ),
            feed,
        )
    finally:
        tx.shutdown()
    assert status == 0
    files = sorted(tmp_path.glob("bus-*.log"))
    assert len(files) >= 3 and not out.exists()
    assert all(f.stat().st_size >= 4096 for f in files[:-1])
    got = [fr for f in files for fr in read_log(f)]
    assert [_key(fr.msg) for fr in got] == [_key(m) for m in msgs]
    assert {fr.channel for fr in got} == {"chassis"}


def test_record_to_mcap_with_time_rotation_and_decoded_topics(tmp_path: Path) -> None:
    db = cantools.database.load_file(str(DBC))
    assert isinstance(db, cantools.database.can.Database)
    slip = db.get_message_by_name("SLIP_FL")
    ch = _channel()
    out = tmp_path / "drive.mcap"
    tx = can.Bus(interface="virtual", channel=ch)
    sent: list[can.Message] = []

    def feed() -> None:  # about 1.3 s of frames: more than two 0.4 s segments
        for i in range(130):
            m = can.Message(
                arbitration_id=slip.frame_id, is_extended_id=False, data=bytes([i % 256] * 8)
            )
            sent.append(m)
            tx.send(m)
            other = can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\x01")
            sent.append(other)
            tx.send(other)
            time.sleep(0.01)

    try:
        status = _record_while(
            _args(
                "-i", "virtual", "-c", ch, "-o", str(out), "--rotate-s", "0.4", "--dbc", str(DBC)
            ),
            feed,
        )
    finally:
        tx.shutdown()
    assert status == 0
    segments = sorted(tmp_path.glob("drive-*.mcap"))
    assert len(segments) >= 2 and not list(tmp_path.glob("*.part"))
    frames = [f for s in segments for f in read_frames(s)]
    assert [_key(f.msg) for f in frames] == [_key(m) for m in sent]
    assert all(f.t_mono_ns is not None and f.t_wall_ns > 0 for f in frames)
    decoded = [r for s in segments for r in read_records(s) if r.topic.startswith("/decoded/")]
    assert {r.topic for r in decoded} == {"/decoded/SLIP_FL"}
    assert len(decoded) == 130
    expect = slip.decode(bytes([5] * 8), decode_choices=False)
    assert {k: v for k, v in decoded[5].data.items() if k in expect} == pytest.approx(expect)
    assert decoded[5].data["bus"] == ch and isinstance(decoded[5].data["t_mono_ns"], int)
    # one sequence shared by frames and decoded records
    seqs = [r.sequence for s in segments for r in read_records(s)]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    # the schema and the DBC travel with every segment
    from tiremu.replay.mcap_reader import attachments

    assert [a.name for a in attachments(segments[-1])] == ["tiremu.dbc"]
    from mcap.reader import make_reader

    with segments[0].open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    schemas = {s.name: json.loads(s.data) for s in summary.schemas.values()}
    props = schemas["tiremu.decoded.SLIP_FL"]["properties"]
    signals = {s.name for s in slip.signals}
    assert set(props) == {"bus", "t_mono_ns", "codes", "labels", *signals}


def test_record_refuses_bad_output(tmp_path: Path) -> None:
    from tiremu.common.exit_codes import UsageError

    (tmp_path / "taken.mcap").write_bytes(b"")
    cases = [
        ["-o", str(tmp_path / "x.txt")],
        ["-o", str(tmp_path / "taken.mcap")],
        ["-o", str(tmp_path / "nodir" / "x.mcap")],
        ["-o", str(tmp_path / "x.log"), "--dbc", str(DBC)],
        ["-o", str(tmp_path / "x.mcap"), "--dbc", str(tmp_path / "missing.dbc")],
        ["-o", str(tmp_path / "x.mcap"), "--duration", "0"],
        ["-o", str(tmp_path / "x.mcap"), "--bus-name", "a b"],
    ]
    for argv in cases:
        with pytest.raises(UsageError):
            record_cli.record(_args("-i", "virtual", "-c", _channel(), *argv))


_CHILD = textwrap.dedent(
    """
    import argparse, sys, threading, time
    import can
    from tiremu.replay import record_cli

    out, channel = sys.argv[1], sys.argv[2]
    p = argparse.ArgumentParser()
    record_cli.add_arguments(p)
    args = p.parse_args(["-i", "virtual", "-c", channel, "-o", out])
    ready = threading.Event()

    def feed():
        ready.wait()
        tx = can.Bus(interface="virtual", channel=channel)
        i = 0
        next_t = time.monotonic()
        while True:
            for _ in range(10):  # 1,000 frames/s
                data = i.to_bytes(4, "little")
                tx.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=data))
                i += 1
            print(i, flush=True)
            next_t += 0.01
            time.sleep(max(0.0, next_t - time.monotonic()))

    threading.Thread(target=feed, daemon=True).start()
    sys.exit(record_cli.record(args, ready=ready))
    """
)


def _child(tmp_path: Path, name: str) -> tuple[subprocess.Popen[str], Path]:
    out = tmp_path / name
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(out), _channel()],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )
    return proc, out


def _sent_until(proc: subprocess.Popen[str], n: int) -> int:
    assert proc.stdout is not None
    sent = 0
    while sent < n:
        line = proc.stdout.readline()
        assert line, f"the recorder child died: {proc.stderr.read() if proc.stderr else ''}"
        sent = int(line)
    return sent


def test_sigterm_leaves_a_finished_file(tmp_path: Path) -> None:
    proc, out = _child(tmp_path, "term.mcap")
    try:
        _sent_until(proc, 500)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert out.exists() and not list(tmp_path.glob("*.part"))
    data = [int.from_bytes(f.msg.data, "little") for f in read_frames(out)]
    assert len(data) >= 500 and data == list(range(len(data)))


def test_sigkill_then_recover_loses_at_most_about_a_second(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tiremu import cli

    proc, out = _child(tmp_path, "kill.mcap")
    try:
        sent = _sent_until(proc, 2500)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        proc.kill()
        proc.communicate()
    part = out.with_name(out.name + ".part")
    assert part.exists() and not out.exists()
    assert cli.main(["recover", str(part)]) == 0
    text = capsys.readouterr().err
    assert "kept" in text and "dropped" in text
    data = [int.from_bytes(f.msg.data, "little") for f in read_frames(out)]
    assert data == list(range(len(data)))  # a prefix, in order, nothing invented
    assert len(data) >= sent - 1500, (len(data), sent)  # 1,000 frames/s: about a second lost


def test_recover_of_an_unreadable_file_is_one_line_and_exit_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tiremu import cli

    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    assert cli.main(["recover", str(junk), "-o", str(tmp_path / "fixed.mcap")]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tiremu recover: error: ") and "junk" in lines[0]
    assert not (tmp_path / "fixed.mcap").exists()
    assert cli.main(["recover", str(tmp_path / "missing.mcap")]) == 2


def test_duration_stops_with_a_finished_file(tmp_path: Path) -> None:
    out = tmp_path / "short.mcap"
    status = record_cli.record(
        _args("-i", "virtual", "-c", _channel(), "-o", str(out), "--duration", "0.3")
    )
    assert status == 0 and out.exists() and list(read_frames(out)) == []


def test_decoded_signals_with_a_reserved_code_are_null_with_the_code() -> None:
    from tiremu.replay.decoded import DbcDecoder

    db = cantools.database.load_file(str(DBC))
    wft = db.get_message_by_name("WFT_F_FL")
    raw = {s.name: 0 for s in wft.signals}
    raw.update(Fx=(1 << 16) - 1, Fy=(1 << 18) - 2, Fz=1000)  # NOT_AVAILABLE, ERROR, a value
    data = wft.encode(raw, scaling=False, strict=False)
    msg = can.Message(arbitration_id=wft.frame_id, data=data, is_extended_id=False)
    decoded = DbcDecoder([DBC]).decode(msg)
    assert decoded is not None
    topic, values, codes = decoded
    assert topic == "/decoded/WFT_F_FL"
    assert values["Fx"] is None and values["Fy"] is None
    assert codes == {"Fx": "NOT_AVAILABLE", "Fy": "ERROR"}
    fz = wft.get_signal_by_name("Fz")
    assert values["Fz"] == pytest.approx(1000 * fz.scale + fz.offset)
