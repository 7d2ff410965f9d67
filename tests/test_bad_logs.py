"""Bad logs never hang, crash or lie: one test per defect found by fuzzing the readers.

Each test failed before its fix (docs/fuzzing.md lists what each one guards).
"""

from __future__ import annotations

import csv
import logging
import os
import re
import struct
import subprocess
import sys
import tempfile
import time
import tracemalloc
import zlib
from pathlib import Path

import can
import numpy as np
import pytest

from tests.brush_frames import Point, wheel_frames
from tiremu.cli import main
from tiremu.daemon.config import DEFAULT_CONFIG, load_config
from tiremu.daemon.schema import ConfigError
from tiremu.dbc import reference_dbc_path
from tiremu.replay import offline
from tiremu.replay.decode import Decoder
from tiremu.replay.feed import FeedOptions, simulate
from tiremu.replay.io import FrameArray, LogError, LogFrame, ReadStats, read_log, write_log
from tiremu.replay.io.checks import MAX_BLF_OBJECT_BYTES, MAX_FRAMES_PER_S, MAX_LINE_BYTES
from tiremu.replay.offline import output_period_ticks, replay_log
from tiremu.replay.record import CandumpWriter
from tiremu.replay.replayer import Replayer

logging.getLogger("can").setLevel(logging.ERROR)
FRAME = " 0.002000 1  101   Rx   d 8 00 80 00 80 7B 0A 02 00\n"
ASC_HEAD = "date Thu Dec 17 09:11:17.147 2026\nbase hex  timestamps absolute\n"
ASC_HEAD += "internal events logged\nBegin Triggerblock Thu Dec 17 09:11:17.147 2026\n"
ASC_END = "End TriggerBlock\n"


def _asc(tmp_path: Path, *lines: str) -> Path:
    path = tmp_path / "x.asc"
    path.write_bytes((ASC_HEAD + FRAME + "".join(lines) + FRAME + ASC_END).encode("latin-1"))
    return path


def _error(path: Path) -> LogError:
    with pytest.raises(LogError) as info:
        list(read_log(path))
    return info.value


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    code = main(list(argv))
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


# --------------------------------------------------------------------------- gaps


def test_a_huge_forward_jump_costs_a_bounded_number_of_ticks(tmp_path: Path) -> None:
    log = tmp_path / "j.log"
    log.write_text(
        "(0.000000) vcan0 101#0A80FCCDF1270100\n(9199999999.000000) vcan0 101#0A80FCCDF1270100\n"
    )
    config = load_config(DEFAULT_CONFIG)
    result = replay_log(((f.t_s, f.channel, f.msg) for f in read_log(log)), config)
    assert result.frames == 2 and result.gaps == 1
    assert result.ticks < 5000
    assert result.ticks + result.skipped_ticks == round(9199999999 / config.tick_s) + 1


def test_skipped_ticks_leave_the_output_the_service_would_have_sent(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The frames after a skipped gap equal those of running every tick (reference)."""
    config = load_config(DEFAULT_CONFIG)
    msgs = simulate(FeedOptions(seed=1, duration=0.6)).messages()
    half = len(msgs) // 2
    frames = [(m.timestamp + (40.0 if i >= half else 0.0), None, m) for i, m in enumerate(msgs)]
    fast = replay_log(frames, config)
    monkeypatch.setattr(offline, "_skip", lambda *args: 0)
    every = replay_log(frames, config)
    period = output_period_ticks(config)
    assert period is not None and fast.skipped_ticks % period == 0 and fast.skipped_ticks > 0
    assert fast.ticks + fast.skipped_ticks == every.ticks
    i = next(k for k, (a, b) in enumerate(zip(fast.sent, every.sent, strict=False)) if a != b)
    n_skipped = len(every.sent) - len(fast.sent)
    assert fast.sent == every.sent[:i] + every.sent[i + n_skipped :]
    kept = {(r.t_ns, r.wheel) for r in fast.rows}
    assert [r for r in every.rows if (r.t_ns, r.wheel) in kept] == fast.rows


ROOT = Path(__file__).resolve().parents[1]
J_LOG = "(0.000000) vcan0 101#0A80FCCDF1270100\n(9999999999.000000) vcan0 101#0A80FCCDF1270100\n"


def _bounded(argv: list[str], timeout: float) -> tuple[int, str, int]:
    """``tiremu ARGV`` in a child: its exit status, stderr and peak RSS in kB; a run
    over ``timeout`` seconds (a hang) is killed and fails the test."""
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tiremu", *argv], stdout=subprocess.DEVNULL, stderr=err,
            cwd=ROOT,
        )  # fmt: skip
        deadline = time.monotonic() + timeout
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() > deadline:
                proc.kill()
                os.wait4(proc.pid, 0)
                pytest.fail(f"tiremu {' '.join(argv)}: still running after {timeout} s")
            time.sleep(0.02)
        proc.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        text = err.read().decode()
    assert "Traceback" not in text, text
    return proc.returncode, text, usage.ru_maxrss


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_the_issues_j_log_through_the_command_ends_at_once_with_one_line(
    tmp_path: Path,
) -> None:
    """The issue's example, as a command: the 9,999,999,999 s timestamp is over
    MAX_TIMESTAMP_S, an error at its line; the first frame is estimated (one tick)."""
    log, out = tmp_path / "j.log", tmp_path / "j.csv"
    log.write_text(J_LOG)
    ref, ref_out = tmp_path / "one.log", tmp_path / "one.csv"
    ref.write_text(J_LOG.splitlines(keepends=True)[0])  # the same without the jump
    code, err, peak = _bounded(["estimate", str(log), "-o", str(out), "-q"], 60)
    ref_code, _, ref_peak = _bounded(["estimate", str(ref), "-o", str(ref_out), "-q"], 60)
    assert ref_code == 0
    assert peak < ref_peak + 100_000  # kB: the hang grew by about 20 MB/s
    errors = [line for line in err.splitlines() if ": error: " in line]
    assert code == 1 and errors == [
        f"tiremu estimate: error: {log}: timestamp 9999999999.0 s outside [0, 9.2e+09] "
        "(MAX_TIMESTAMP_S) at line 2"
    ], err
    assert "RuntimeWarning" not in err
    [row] = _rows(out)  # the tick after the first frame: nothing known yet
    assert row["t_s"] == "0.01" and row["quality"] == "INITIALISING" and row["mu"] == ""
    assert "mu=NOT_AVAILABLE" in row["codes"]
    assert _rows(out) == _rows(ref_out)


@pytest.mark.parametrize(
    "stamp",
    ["9999999999.999999999", "9300000000.000000000", "9200000001.000000000"],
)
@pytest.mark.parametrize("frame", ["123#1122", "123#R"])  # the fixed layout, the general parser
def test_a_candump_time_past_the_limit_never_wraps_into_a_frame(
    tmp_path: Path, stamp: str, frame: str
) -> None:
    """Times over MAX_TIMESTAMP_S with 9 decimals are past int64 nanoseconds: damage at their
    line, named by the limit, after the frame before them; never a frame at a wrapped time."""
    log = tmp_path / "late.log"
    log.write_text(f"(1.000000) can0 {frame}\n({stamp}) can0 {frame}\n")
    got = []
    with pytest.raises(LogError, match=r"\(MAX_TIMESTAMP_S\) at line 2$"):
        got.extend(read_log(log))
    assert [f.t_s for f in got] == [1.0]


def test_a_forward_jump_within_the_limits_runs_and_resumes(tmp_path: Path) -> None:
    """1.5 s of a steady drive, a jump of 1,000,000 s, 1.5 s more: done quickly, with
    the timeout after the first part, nothing for the skipped ticks, VALID again after."""
    p = Point(5.0, 1.05)
    msgs = []
    for start in (0.0, 1_000_000.0):
        for k in range(1, 751):
            for m in wheel_frames("FR", p, k * 0.002):
                m.timestamp = start + k * 0.002
                msgs.append(m)
    log, out = tmp_path / "gap.log", tmp_path / "gap.csv"
    write_log(log, msgs, channel="vcan0")
    code, err, _ = _bounded(["estimate", str(log), "-o", str(out), "-q"], 60)
    assert code == 0, err
    assert f"{len(msgs)} frames" in err and "ticks of repeated output in 1 gaps" in err
    rows = _rows(out)
    t = np.array([float(r["t_s"]) for r in rows])
    assert np.all(np.diff(t) > 0) and len(rows) < 2000  # of 10**8 ticks
    before = [r for r, ti in zip(rows, t, strict=True) if ti < 1e6]
    after = [r for r, ti in zip(rows, t, strict=True) if ti >= 1e6]
    assert before[0]["quality"] == "INITIALISING" and "VALID" in {r["quality"] for r in before}
    quality = [r["quality"] for r in before]
    held = quality.index("HELD_INPUT_TIMEOUT")  # the inputs timed out after 1.5 s
    assert 1.5 < t[held] < 1.6 and "VALID" not in quality[held:]
    assert quality[-1] == "NOT_AVAILABLE" and before[-1]["mu"] == ""
    assert "mu=NOT_AVAILABLE" in before[-1]["codes"]
    assert 1e6 - 1 < float(before[-1]["t_s"]) < 1e6  # the last period before the next frame
    valid = next(float(r["t_s"]) for r in after if r["quality"] == "VALID")
    assert valid < 1e6 + 0.05 and after[-1]["quality"] == "VALID"  # within a few ticks
    assert float(after[-1]["mu"]) == pytest.approx(1.05, abs=0.005)


# --------------------------------------------------------------------------- IDs, lengths


def _bad_id_files(tmp_path: Path) -> list[Path]:
    asc = _asc(tmp_path, " 0.002000 1  3A4F   Rx   d 8 00 80 00 80 7B 0A 02 00\n")
    bad = can.Message(
        timestamp=1.0, arbitration_id=0x3A4F, is_extended_id=False, data=bytes(8), check=False
    )
    good = can.Message(timestamp=0.5, arbitration_id=0x101, is_extended_id=False, data=bytes(8))
    paths = [asc]
    for ext in (".csv", ".blf", ".mcap", ".log"):
        path = tmp_path / f"x{ext}"
        if ext == ".log":
            path.write_text("(0.5) can0 101#00\n(1.0) can0 A4F#0000000000000000\n")
        else:
            write_log(path, [good, bad, good])
        paths.append(path)
    return paths


def test_a_standard_id_above_0x7ff_is_damage_in_every_format(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dbc = Path(__file__).parents[1] / "dbc" / "tiremu.dbc"
    for path in _bad_id_files(tmp_path):
        err = _error(path)
        assert "0x3a4f" in err.what or "A4F#" in err.what, path
        code, text = _run(capsys, "decode", str(path), "--dbc", str(dbc), "-o", str(path) + ".csv")
        assert code == 1 and " at " in text.splitlines()[-1], path


def test_the_decoder_counts_an_out_of_range_standard_id_as_unknown() -> None:
    m = can.Message(arbitration_id=0x3A4F, is_extended_id=False, data=bytes(8), check=False)
    frames = FrameArray.from_messages([LogFrame(0.0, None, m)])
    from tiremu.dbc import load_reference

    result = Decoder([load_reference()]).decode(frames)
    assert result.unknown == {(0x3A4F, False): 1} and result.decoded == 0


def test_a_can_fd_frame_is_not_decoded_with_a_classic_message() -> None:
    from tiremu.dbc import load_reference

    db = load_reference()
    message = next(m for m in db.messages if not m.is_fd and m.length == 8)
    m = can.Message(arbitration_id=message.frame_id, is_extended_id=False, is_fd=True,
                    data=bytes(12))  # fmt: skip
    result = Decoder([db]).decode(FrameArray.from_messages([LogFrame(0.0, None, m)]))
    assert result.decoded == 0 and result.wrong_kind == {message.name: 1}
    assert "CAN FD frames of classic messages" in result.summary()


# --------------------------------------------------------------------------- BLF


def _blf_with_incomplete_container(tmp_path: Path) -> tuple[Path, int]:
    """A BLF file whose first log container inflates only partly (a sync-flushed stream)."""
    path = tmp_path / "x.blf"
    msgs = [
        can.Message(timestamp=1.0 + i / 1000, arbitration_id=0x101, is_extended_id=False,
                    data=bytes([i % 256] * 8))
        for i in range(200)
    ]  # fmt: skip
    write_log(path, msgs)
    raw = bytearray(path.read_bytes())
    pos = struct.unpack_from("<L", raw, 4)[0]  # the file header's size: the first object
    assert raw[pos : pos + 4] == b"LOBJ"
    osize = struct.unpack_from("<L", raw, pos + 8)[0]
    body = bytes(raw[pos + 16 : pos + osize])
    method = struct.unpack_from("<H", body)[0]
    assert method == 2
    stream = zlib.decompress(body[16:])
    z = zlib.compressobj()
    partial = z.compress(stream) + z.flush(zlib.Z_SYNC_FLUSH)  # no end of stream
    new_body = body[:16] + partial
    obj = bytearray(raw[pos : pos + 16]) + new_body
    struct.pack_into("<L", obj, 8, len(obj))
    obj += b"\0" * (len(obj) % 4)
    raw[pos : pos + osize + osize % 4] = obj
    path.write_bytes(bytes(raw))
    return path, pos


def test_a_blf_container_that_does_not_inflate_to_the_end_gives_no_frames(
    tmp_path: Path,
) -> None:
    path, pos = _blf_with_incomplete_container(tmp_path)
    err = _error(path)
    assert err.position == f"byte offset {pos}" and "incomplete compressed data" in err.what
    assert list(read_log(path, tolerant=True)) == []


# --------------------------------------------------------------------------- ASC, CSV


def test_an_asc_frame_line_with_a_bad_channel_is_reported(tmp_path: Path) -> None:
    err = _error(_asc(tmp_path, " 0.003000 1x  101   Rx   d 8 00 80 00 80 7B 0A 02 00\n"))
    assert err.position == "line 6" and "unreadable ASC line" in err.what


def test_a_stray_byte_in_an_asc_frame_line_is_reported(tmp_path: Path) -> None:
    err = _error(_asc(tmp_path, " 0.003000 1  101   Rx \xaf d 8 00 80 00 80 7B 0A 02 00\n"))
    assert err.position == "line 6" and "unreadable ASC line" in err.what


@pytest.mark.parametrize(
    "line",
    [  # damage found by `make fuzz` (seed 2026, ASC): each was read as another frame or passed over
        " 0.003000 1  109     \x1a3RE\x84 \xc6s        Rx   d 8 00 80 00 80 46 04 02 00\n",
        " 0.003000 1  109 02 00\n",  # bytes deleted across a line end
        " 0.003000 1  101             Rx   d 8 01 80    d 8 00 80 00 80 D0 03 02 00\n",
        " 0.003000 1  109     [ \xb3     Rx   d 8 00 80 00 80 63 03 02 00\n",
        " 0.003000 1  109 \x03           Rx   d 8 00 80 00 80 0C 04 02 00\n",
        " 0.003000 1  101             Rx   d 8 01 80 0D F7 35 8B 01\n",  # a byte short
        ' 0.003000 1  109"\xb89 \xd9        Rx   d 8 00 80 00 80 4D 04 02 00\n',
        " 0.003000 1  0.198000 1  109             Rx   d 8 00 80 00 80 E6 04 02 00\n",
        " 0.003000 21             Rx   d 8 FB 01 FB 81 01 80 8C 80\n",
    ],
)
def test_a_damaged_asc_classic_frame_line_is_reported(tmp_path: Path, line: str) -> None:
    err = _error(_asc(tmp_path, line))
    assert err.position == "line 6" and "unreadable ASC line" in err.what


def test_whole_asc_classic_lines_are_frames(tmp_path: Path) -> None:
    lines = [
        " 0.003000 1  1A0x          Tx   d 2 01 02  Length = 136000 BitCount = 70 ID = 416x\n",
        " 0.003000 2  101             Rx   r\n",
        " 0.003000 1  101             Rx   d 0\n",
    ]
    got = [f.msg for f in read_log(_asc(tmp_path, *lines))]
    assert [
        (m.arbitration_id, m.is_extended_id, m.is_remote_frame, bytes(m.data)) for m in got
    ] == [
        (0x101, False, False, bytes.fromhex("008000807B0A0200")),
        (0x1A0, True, False, b"\x01\x02"),
        (0x101, False, True, b""),
        (0x101, False, False, b""),
        (0x101, False, False, bytes.fromhex("008000807B0A0200")),
    ]


def test_an_asc_file_without_end_triggerblock_is_truncated(tmp_path: Path) -> None:
    path = tmp_path / "x.asc"
    path.write_text(ASC_HEAD + FRAME + FRAME)
    got: list[LogFrame] = []
    with pytest.raises(LogError, match="no End TriggerBlock"):
        got.extend(read_log(path))
    assert len(got) == 2


@pytest.mark.parametrize(
    "stamp", ["nan", "inf", "-inf", "1e300", "-1", "9300000000"]
)  # 9.3e9: past int64 ns
def test_csv_timestamps_must_be_finite_and_plausible(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], stamp: str
) -> None:
    path = tmp_path / "x.csv"
    write_log(path, [can.Message(timestamp=1.0, arbitration_id=0x101, is_extended_id=False,
                                 data=bytes(8))])  # fmt: skip
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join([*lines, stamp + lines[1][lines[1].index(",") :]]))
    err = _error(path)
    assert err.position == "line 3" and "MAX_TIMESTAMP_S" in err.what
    code, text = _run(capsys, "estimate", str(path), "-o", str(tmp_path / "e.csv"))
    assert code == 1 and text.splitlines()[-1].endswith("at line 3")
    dbc = Path(__file__).parents[1] / "dbc" / "tiremu.dbc"
    code, _ = _run(capsys, "decode", str(path), "--dbc", str(dbc), "-o", str(tmp_path / "d.csv"))
    assert code == 1 and "nan" not in (tmp_path / "d.csv").read_text()


@pytest.mark.parametrize(
    "line",
    [
        "0.28,0x101,0,0,00,8,AQIBggOATYE=",  # two lines run together by a deletion
        "0.28,0x101,0,0,2,8,AQIBggOATYE=",  # a flag python-can reads as 0
        "0.28,0x101,0,0,0,8,AQIB*ggOATYE=",  # a character b64decode passes over
        "0.28,0x101,0,0,0, 8,AQIBggOATYE=",
        "0.28,101,0,0,0,8,AQIBggOATYE=",
    ],
)
def test_a_csv_frame_line_not_as_python_can_writes_it_is_damage(tmp_path: Path, line: str) -> None:
    path = tmp_path / "x.csv"
    write_log(path, [can.Message(timestamp=1.0, arbitration_id=0x101, is_extended_id=False,
                                 data=bytes(8))] * 2)  # fmt: skip
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join([*lines[:2], line + "\n", lines[2]]))
    err = _error(path)
    assert err.position == "line 3" and "not a whole frame line" in err.what
    assert len(list(read_log(path, tolerant=True))) == 2


@pytest.mark.parametrize("ext", [".log", ".asc", ".csv", ".trc"])
def test_a_line_over_the_limit_is_an_error_naming_it(tmp_path: Path, ext: str) -> None:
    path = tmp_path / f"x{ext}"
    write_log(path, [can.Message(timestamp=1.0, arbitration_id=0x101, is_extended_id=False,
                                 data=bytes(8))] * 3)  # fmt: skip
    lines = path.read_bytes().splitlines(keepends=True)
    long = (9 << 20) if ext == ".log" else MAX_LINE_BYTES + 10  # candump: past a read chunk
    lines.insert(len(lines) - 1, b"x" * long + b"\n")
    path.write_bytes(b"".join(lines))
    err = _error(path)
    assert "MAX_LINE_BYTES" in err.what and err.position == f"line {len(lines) - 1}"


# --------------------------------------------------------------------------- explicit limits

INPUT = "can0 101#0A80FCCDF1270100"  # WFT_F_FR of the reference DBC


def _dense_second(tmp_path: Path, n: int) -> Path:
    """Two input frames, ``n`` frames in the second 1 s of log time, one at 2 s."""
    path = tmp_path / f"dense{n}.log"
    with path.open("w") as f:
        f.write(f"(0.000000) {INPUT}\n(0.010000) {INPUT}\n")
        f.write("(1.500000) can0 7FF#\n" * n)
        f.write(f"(2.000000) {INPUT}\n")
    return path


def _csv_column(path: Path, name: str) -> list[float]:
    lines = path.read_text().splitlines()
    col = [c.strip('"') for c in lines[0].split(",")].index(name)
    return [float(line.split(",")[col]) for line in lines[1:]]


@pytest.mark.slow
def test_more_frames_per_second_than_the_limit_is_an_error_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """MAX_FRAMES_PER_S in one second passes; one more is one error line at that frame,
    after the frames before it were decoded and estimated."""
    for n, over in ((MAX_FRAMES_PER_S, False), (MAX_FRAMES_PER_S + 1, True)):
        log = _dense_second(tmp_path, n)
        decoded, estimated = tmp_path / f"d{n}.csv", tmp_path / f"e{n}.csv"
        for argv, out in (
            (["decode", str(log), "--dbc", "reference", "-o", str(decoded)], decoded),
            (["estimate", str(log), "-o", str(estimated), "-q"], estimated),
        ):
            code, err = _run(capsys, *argv)
            errors = [line for line in err.splitlines() if ": error: " in line]
            assert out.is_file(), err
            if not over:
                assert code == 0 and errors == [], err
                continue
            assert code == 1
            assert errors == [
                f"tiremu {argv[0]}: error: {log}: more than 1,000,000 frames in the second 1 s "
                f"of log time (MAX_FRAMES_PER_S) at frame {n + 2}"
            ]
        times = sorted(set(_csv_column(decoded, "t")))
        assert times == ([0.0, 0.01] if over else [0.0, 0.01, 2.0])
        ticks = _csv_column(estimated, "t_s")
        assert ticks[0] == pytest.approx(0.01)
        assert ticks[-1] == (pytest.approx(1.5, abs=0.011) if over else pytest.approx(2.0))


_LIMIT_CASES = ("container inflating to", "object of")


def _blf_around_the_object_limit(tmp_path: Path, case: str, size: int) -> tuple[Path, int]:
    """A BLF log: a container of two frames, then a log container whose data inflates to
    ``size`` bytes (a filler object and two more frames), or a skipped object of ``size``
    bytes (a sparse file) and a container of the two frames; and the crafted object's
    byte offset."""
    path = tmp_path / f"big{size}.blf"
    msgs = [
        can.Message(timestamp=1.0 + i / 100, arbitration_id=0x101, is_extended_id=False,
                    data=bytes([i] * 8))
        for i in range(4)
    ]  # fmt: skip
    write_log(path, msgs)
    raw = path.read_bytes()
    pos = struct.unpack_from("<L", raw, 4)[0]  # the file header's size: the first object
    osize = struct.unpack_from("<L", raw, pos + 8)[0]
    stream = zlib.decompress(raw[pos + 32 : pos + osize])
    half = 2 * struct.unpack_from("<L", stream, 8)[0]  # equal CAN_MESSAGE objects

    def obj(otype: int, body: bytes, size: int | None = None, header: int = 16) -> bytes:
        n = 16 + len(body) if size is None else size
        return struct.pack("<4sHHLL", b"LOBJ", header, 1, n, otype) + body + b"\0" * (n % 4)

    def container(data: bytes) -> bytes:
        return obj(10, struct.pack("<H6xL4x", 2, len(data)) + zlib.compress(data, 9))

    def filler(n: int) -> bytes:  # an object of a type no reader takes (skipped)
        return obj(65, struct.pack("<LHHQ", 2, 0, 0, 0) + bytes(n - 32), header=32)

    with path.open("wb") as f:
        f.write(raw[:pos] + container(stream[:half]))
        at = f.tell()
        if case == "container inflating to":
            f.write(container(filler(size - (len(stream) - half)) + stream[half:]))
        else:
            f.write(obj(65, b"", size))
            f.seek(at + size + size % 4)
            f.write(container(stream[half:]))
    return path, at


@pytest.mark.slow
@pytest.mark.parametrize("case", _LIMIT_CASES)
def test_a_blf_object_over_the_limit_is_an_error_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    """MAX_BLF_OBJECT_BYTES passes (every frame read); four bytes more is one error line
    naming the limit at the object's byte offset, after the frames before it."""
    for size in (MAX_BLF_OBJECT_BYTES, MAX_BLF_OBJECT_BYTES + 4):
        log, at = _blf_around_the_object_limit(tmp_path, case, size)
        over = size > MAX_BLF_OBJECT_BYTES
        decoded, estimated = tmp_path / f"d{size}.csv", tmp_path / f"e{size}.csv"
        for argv in (
            ["decode", str(log), "--dbc", "reference", "-o", str(decoded)],
            ["estimate", str(log), "-o", str(estimated), "-q"],
        ):
            code, err = _run(capsys, *argv)
            errors = [line for line in err.splitlines() if ": error: " in line]
            if not over:
                assert code == 0 and errors == [], err
                continue
            what = (
                f"corrupt log container: inflates to more than {MAX_BLF_OBJECT_BYTES} bytes"
                if case == "container inflating to"
                else f"BLF object of {size} bytes (MAX_BLF_OBJECT_BYTES {MAX_BLF_OBJECT_BYTES})"
            )
            assert code == 1 and len(errors) == 1, err
            assert errors[0].startswith(f"tiremu {argv[0]}: error: {log}: {what}"), errors
            assert "MAX_BLF_OBJECT_BYTES" in errors[0]
            assert errors[0].endswith(f" at byte offset {at}"), errors
        times = sorted(set(_csv_column(decoded, "t")))  # the log's times start at 0
        assert times == pytest.approx([0.0, 0.01] if over else [0.0, 0.01, 0.02, 0.03])
        assert _csv_column(estimated, "t_s")[-1] == pytest.approx(0.01 if over else 0.03)


def _traced_peak(path: Path) -> tuple[int, str]:
    """The frames read (or the error) and the peak of Python's allocations meanwhile."""
    tracemalloc.start()
    try:
        result = str(sum(1 for _ in read_log(path)))
    except LogError as exc:
        result = str(exc)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak, result


@pytest.mark.parametrize(("ext", "n"), [(".asc", 10000), (".csv", 16000), (".trc", 8000)])
def test_text_readers_stream_in_memory_independent_of_the_file(
    tmp_path: Path, ext: str, n: int
) -> None:
    """The ASC reader took about 7x, the CSV reader 3x the file size: now they hold a line
    (files of about 600 kB; the readers' own peak is about 50 kB)."""
    path = tmp_path / f"x{ext}"
    frames = [
        can.Message(timestamp=1 + i * 1e-3, arbitration_id=0x101, is_extended_id=False,
                    data=bytes(8))
        for i in range(n)
    ]  # fmt: skip
    write_log(path, frames)
    peak, read = _traced_peak(path)
    assert read == str(n)
    assert peak < path.stat().st_size / 4, (peak, path.stat().st_size)


@pytest.mark.parametrize("ext", [".log", ".asc", ".csv", ".trc"])
def test_a_50_mb_line_is_refused_in_memory_bounded_by_the_limit(tmp_path: Path, ext: str) -> None:
    """A 50 MB line cost about 1 GB; it is refused after MAX_LINE_BYTES (candump: after
    one 8 MiB read chunk, whose limit is the same)."""
    path = tmp_path / f"x{ext}"
    write_log(path, [can.Message(timestamp=1.0, arbitration_id=0x101, is_extended_id=False,
                                 data=bytes(8))] * 3)  # fmt: skip
    lines = path.read_bytes().splitlines(keepends=True)
    lines.insert(len(lines) - 1, b"1" * (50 << 20) + b"\n")
    path.write_bytes(b"".join(lines))
    del lines
    peak, error = _traced_peak(path)
    assert error.endswith(f"(MAX_LINE_BYTES) at line {len(path.read_bytes().splitlines()) - 1}")
    bound = 3 * (8 << 20) if ext == ".log" else 1 << 20
    assert peak < bound, peak


# --------------------------------------------------------------------------- tools


def test_replay_sends_a_frame_stamped_before_the_first() -> None:
    class Bus:
        def __init__(self) -> None:
            self.sent: list[can.Message] = []

        def send(self, msg: can.Message) -> None:
            self.sent.append(msg)

    bus = Bus()
    frames = [
        LogFrame(t, None, can.Message(timestamp=t, arbitration_id=0x101, is_extended_id=False))
        for t in (1.0, 0.5, 1.001)
    ]
    replayer = Replayer({"b": bus}, lambda f: "b", scheduler=None)  # type: ignore[dict-item]
    replayer.play(iter(frames))
    assert [m.timestamp for m in bus.sent] == [1.0, 0.5, 1.001]
    assert replayer.stats.skipped_window == 0


def test_damage_before_any_frame_exits_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    empty = tmp_path / "e.blf"
    empty.write_bytes(b"")
    mcap = tmp_path / "m.mcap"
    write_log(mcap, [can.Message(timestamp=1.0, arbitration_id=0x101, is_extended_id=False)])
    mcap.write_bytes(mcap.read_bytes()[:20])
    for path in (empty, mcap):
        code, text = _run(capsys, "estimate", str(path), "-o", f"{path}.csv")
        assert code == 1 and " at " in text.splitlines()[-1], text


def test_candump_recordings_are_created_0640_whatever_the_umask(tmp_path: Path) -> None:
    old = os.umask(0)
    try:
        writer = CandumpWriter(tmp_path / "x.log", "can0")
        writer.start()
        writer.close()
    finally:
        os.umask(old)
    assert (tmp_path / "x.log").stat().st_mode & 0o777 == 0o640


def test_random_garbage_is_an_error_not_a_frame(tmp_path: Path) -> None:
    """Fuzzer smoke check: random bytes in every format are an error with a position."""
    rng = np.random.default_rng(0)
    for ext in (".log", ".asc", ".blf", ".trc", ".csv", ".mcap"):
        path = tmp_path / f"g{ext}"
        path.write_bytes(bytes(rng.integers(0, 256, 4096, dtype=np.uint8)))
        err = _error(path)
        assert err.position.split()[0] in ("line", "byte", "record", "frame"), ext


def test_short_derandomised_fuzzing_finds_no_failure(tmp_path: Path) -> None:
    """`make fuzz` in small: one damaged log per format, every tool, a fixed seed."""
    from tests.fuzz import FAILURES, fuzz

    cases = fuzz(1, seed=7, directory=tmp_path)
    failed = [c for c in cases if c.outcome in FAILURES]
    assert cases and not failed, failed


def test_a_damaged_mf4_is_one_line_without_a_destructor_traceback(tmp_path: Path) -> None:
    """asammdf's destructor of a reader that failed to open printed a traceback. The
    damage passes the block check: a DZ block's unknown zip type (asammdf's KeyError)."""
    pytest.importorskip("asammdf", reason="MF4 needs the mf4 extra (pip install 'tiremu[mf4]')")
    import subprocess
    import sys

    from tests.fuzz import valid_log

    good = valid_log(tmp_path, ".mf4")
    data = bytearray(good.read_bytes())
    data[data.index(b"##DZ") + 24 + 2] = 0xD3  # the zip type (MDF 4.1 DZ block)
    cut = tmp_path / "cut.mf4"
    cut.write_bytes(bytes(data))
    dbc = Path(__file__).parents[1] / "dbc" / "tiremu.dbc"
    argv = ["decode", str(cut), "--dbc", str(dbc), "-o", str(tmp_path / "d.csv")]
    done = subprocess.run([sys.executable, "-m", "tiremu.cli", *argv], capture_output=True,
                          text=True, timeout=120, check=False)  # fmt: skip
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    assert done.stderr.splitlines()[-1].endswith("at frame 1")


def _mf4_cycles_at(data: bytes) -> int:
    """The byte offset of the cycle count of the first channel group of an MF4 file
    (ASAM MDF 4.1 CG block: 24-byte header, 6 links, record ID, then the cycle count)."""
    return data.index(b"##CG") + 24 + 6 * 8 + 8


def test_a_damaged_mf4_cycle_count_is_refused_before_asammdf_allocates(tmp_path: Path) -> None:
    """Fuzz case #196 of seed 2027: two changed bytes made a cycle count of 6e16, and
    asammdf allocated 300 MB for a 10 kB file before it failed. The block structure is
    checked first: the error names the field, and asammdf never reads the file."""
    pytest.importorskip("asammdf", reason="MF4 needs the mf4 extra (pip install 'tiremu[mf4]')")
    from tests.fuzz import run, valid_log

    good = valid_log(tmp_path, ".mf4")
    data = bytearray(good.read_bytes())
    at = _mf4_cycles_at(data)
    frames = len(list(read_log(good)))
    assert struct.unpack_from("<Q", data, at) == (frames,)
    data[at + 6] = 0xD3  # the damage of the fuzz case: the cycle count's 7th byte
    data[at + 10] = 0xCC  # and the path separator's first
    bad = tmp_path / "bad.mf4"
    bad.write_bytes(bytes(data))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("can.io.mf4.MF4Reader", None)  # any use of asammdf would fail
        err = _error(bad)
    assert err.position == f"byte offset {at}"
    assert re.fullmatch(r"damaged MF4 file: \d+ records of \d+ bytes, more than the \d+ bytes "
                        r"of data", err.what), err.what  # fmt: skip
    stats = ReadStats()
    assert list(read_log(bad, tolerant=True, stats=stats)) == []
    assert stats.skipped == 1 and stats.errors == [f"byte offset {at}: {err.what}"]
    out = tmp_path / "runs"
    ref, got = run("decode", good, out / "good"), run("decode", bad, out / "bad")
    assert ref.code == 0 and got.code == 1, got.stderr
    assert got.stderr.strip().endswith(f"at byte offset {at}")
    assert got.rss_mb < ref.rss_mb + 20, (got.rss_mb, ref.rss_mb)


def _put(data: bytearray, at: int, fmt: str, value: int) -> int:
    struct.pack_into(fmt, data, at, value)
    return at


# Other MDF 4.1 fields that size an allocation, each set to a huge value (or a loop):
# the damage, and where the error must be (both from the offset of a block's ID).
MF4_RELATIVES = {
    # a CG's invalidation bytes: records of 14 MB (the error is at its cycle count)
    "cg invalidation bytes": lambda d: _put(d, d.index(b"##CG") + 100, "<I", 0xD30000) - 20,
    # a DZ block's inflated size: 1 TiB
    "dz inflated size": lambda d: _put(d, d.index(b"##DZ") + 32, "<Q", 1 << 40),
    # the first CN's bit count: a channel of 2^31 bits (the error is at its byte offset)
    "cn bit count": lambda d: _put(d, d.index(b"##CN") + 24 + 64 + 8, "<I", 1 << 31) - 4,
    # the first DG's next link to itself: asammdf would loop
    "dg chain loop": lambda d: _put(d, d.index(b"##DG") + 24, "<Q", d.index(b"##DG")) - 24,
    # an unfinalised file: asammdf rewrites the blocks before reading
    "unfinalised": lambda d: _put(d, 60, "<H", 1),
}


@pytest.mark.parametrize("field", sorted(MF4_RELATIVES))
def test_mf4_fields_that_size_an_allocation_are_checked_first(tmp_path: Path, field: str) -> None:
    pytest.importorskip("asammdf", reason="MF4 needs the mf4 extra (pip install 'tiremu[mf4]')")
    from tests.fuzz import valid_log

    data = bytearray(valid_log(tmp_path, ".mf4").read_bytes())
    at = MF4_RELATIVES[field](data)
    bad = tmp_path / "bad.mf4"
    bad.write_bytes(bytes(data))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("can.io.mf4.MF4Reader", None)  # any use of asammdf would fail
        err = _error(bad)
    assert err.what.startswith("damaged MF4 file: ") and err.position == f"byte offset {at}"


# --------------------------------------------------------------------------- config


def test_check_config_refuses_two_dbc_files_of_one_name(tmp_path: Path) -> None:
    """`run --record` attaches the config and its DBC files by name: two of one name
    crashed the recorder after check-config had passed."""
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        (tmp_path / sub / "x.dbc").write_bytes(reference_dbc_path().read_bytes())
    text = DEFAULT_CONFIG.read_text().replace('dbc = ["reference"]', 'dbc = ["a/x.dbc", "b/x.dbc"]')
    assert 'dbc = ["a/x.dbc", "b/x.dbc"]' in text
    config = tmp_path / "t.toml"
    config.write_text(text)
    config.chmod(0o644)
    with pytest.raises(ConfigError, match=r"file names must differ: .*a/x\.dbc.*b/x\.dbc"):
        load_config(config)
