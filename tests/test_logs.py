"""replay.io: every format read back, damage reported with its position, tolerant mode."""

from __future__ import annotations

import gc
import importlib.util
import logging
from pathlib import Path

import can
import hypothesis  # noqa: F401 - early: asammdf's failing destructor breaks a late import
import numpy as np
import pytest

from tiremu.replay.io import (
    SUPPORTED,
    FrameArray,
    LogError,
    ReadStats,
    read_log,
    read_log_array,
    write_log,
)

logging.getLogger("can").setLevel(logging.ERROR)

T0 = 1_700_000_000.0


def _frames(n: int = 600, seed: int = 3, kinds: str = "dxefr") -> list[can.Message]:
    """Data (d), extended (x), error (e), FD (f) and remote (r) frames, varying lengths."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        ts = T0 + i * 0.001
        kind = kinds[int(rng.integers(len(kinds)))] if i % 3 == 0 else "d"
        data = bytes(rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8))
        if kind == "e":
            m = can.Message(timestamp=ts, is_error_frame=True, arbitration_id=0x40,
                            is_extended_id=False, data=bytes(8))  # fmt: skip
        elif kind == "r":
            m = can.Message(timestamp=ts, arbitration_id=0x123, is_extended_id=False,
                            is_remote_frame=True, dlc=0)  # fmt: skip
        elif kind == "x":
            m = can.Message(timestamp=ts, arbitration_id=0x18FF1234 + i, data=data)
        elif kind == "f":
            size = int(rng.choice([8, 12, 16, 32, 64]))
            m = can.Message(timestamp=ts, arbitration_id=0x200, is_extended_id=False, is_fd=True,
                            bitrate_switch=(i // 3) % 2 == 1, error_state_indicator=i % 4 == 0,
                            data=bytes(rng.integers(0, 256, size, dtype=np.uint8)))  # fmt: skip
        else:
            m = can.Message(timestamp=ts, arbitration_id=int(rng.integers(0x800)),
                            is_extended_id=False, data=data)  # fmt: skip
        out.append(m)
    return out


KINDS = {".log": "dxefr", ".blf": "dxefr", ".asc": "dxefr", ".csv": "dxer", ".trc": "dx",
         ".mcap": "dxefr"}  # fmt: skip


def _same(a: can.Message, b: can.Message, fd: bool = True) -> bool:
    if a.is_error_frame or b.is_error_frame:
        return a.is_error_frame == b.is_error_frame
    return (
        a.arbitration_id == b.arbitration_id
        and a.is_extended_id == b.is_extended_id
        and a.is_remote_frame == b.is_remote_frame
        and (a.is_remote_frame or bytes(a.data) == bytes(b.data))
        and (not fd or _fd_flags(a) == _fd_flags(b))
    )


def _fd_flags(m: can.Message) -> tuple[bool, bool, bool]:
    """FD, and BRS and ESI of an FD frame."""
    return m.is_fd, m.is_fd and m.bitrate_switch, m.is_fd and m.error_state_indicator


@pytest.mark.parametrize("ext", list(KINDS))
def test_round_trip_every_format(tmp_path: Path, ext: str) -> None:
    sent = _frames(kinds=KINDS[ext])
    path = tmp_path / f"x{ext}"
    assert write_log(path, sent) == len(sent)
    stats = ReadStats()
    got = list(read_log(path, stats=stats))
    assert stats.frames == len(got) == len(sent)
    assert all(_same(a, g.msg, fd=ext != ".csv") for a, g in zip(sent, got, strict=True))
    if ext != ".trc":  # TRC keeps milliseconds relative to the start
        assert max(abs(a.timestamp - g.t_s) for a, g in zip(sent, got, strict=True)) < 2e-6
    arr = read_log_array(path)
    assert len(arr) == len(sent)
    assert np.array_equal(arr.id, [g.msg.arbitration_id for g in got])
    assert np.array_equal(arr.t, [g.t_s for g in got])
    for i, g in enumerate(got):
        n = int(arr.dlc[i])
        assert arr.data[i, :n].tobytes() == (b"" if g.msg.is_remote_frame else bytes(g.msg.data))


def test_mcap_frames_have_sequence_and_bus(tmp_path: Path) -> None:
    sent = _frames(50)
    write_log(tmp_path / "r.mcap", sent, channel="body")
    got = list(read_log(tmp_path / "r.mcap"))
    assert [g.sequence for g in got] == list(range(50))
    assert {g.channel for g in got} == {"body"}  # messages without a channel get the default
    assert all(g.t_mono_ns is None for g in got)


@pytest.mark.parametrize("ext", [".log", ".blf"])
def test_own_parsers_match_python_can(tmp_path: Path, ext: str) -> None:
    sent = _frames(3000, seed=9)
    path = tmp_path / f"p{ext}"
    if ext == ".log":  # python-can's writer (with the " R"/" T" direction suffix)
        with can.CanutilsLogWriter(str(path)) as w:
            for m in sent:
                w.on_message_received(m)
    else:
        write_log(path, sent)
    ref = list(can.LogReader(str(path)))
    got = list(read_log(path))
    assert len(ref) == len(got)
    for r, g in zip(ref, got, strict=True):
        assert r.timestamp == g.t_s
        assert _same(r, g.msg)
        if not r.is_error_frame:
            assert r.dlc == g.msg.dlc or r.is_remote_frame


FD_LOG = (
    "(1700000000.000100) can0 123##0" + "11" * 8 + "\n"  # FD without flags
    "(1700000000.000200) can0 123##1" + "22" * 12 + "\n"  # BRS
    "(1700000000.000300) can1 18FF1234##2" + "33" * 16 + "\n"  # ESI, extended
    "(1700000000.000400) can0 456##3" + "44" * 64 + "\n"  # BRS and ESI
    "(1700000000.000500) can0 456##7" + "55" * 5 + "\n"  # FDF bit (4) too
    "(1700000000.000600) can0 456##5AA\n"  # BRS and FDF
    "(1700000000.000700) can0 101#0102\n"  # classic
)


def _flags_and_payload(m: can.Message) -> tuple[object, ...]:
    return (m.arbitration_id, m.is_extended_id, *_fd_flags(m), bytes(m.data))


def test_can_fd_flags_of_a_candump_log_match_python_can(tmp_path: Path) -> None:
    path = tmp_path / "fd.log"
    path.write_text(FD_LOG)
    ref = [_flags_and_payload(m) for m in can.LogReader(str(path))]
    assert [r[3:5] for r in ref] == [(False, False), (True, False), (False, True),
                                     (True, True), (True, True), (True, False),
                                     (False, False)]  # fmt: skip
    assert [_flags_and_payload(f.msg) for f in read_log(path)] == ref
    arr = read_log_array(path)
    assert [(bool(b), bool(e)) for b, e in zip(arr.brs, arr.esi, strict=True)] == [
        r[3:5] for r in ref
    ]
    for ext in (".log", ".blf", ".asc", ".mcap"):  # written and read back: still there
        copy = tmp_path / f"copy{ext}"
        write_log(copy, (f.msg for f in read_log(path)))
        assert [_flags_and_payload(f.msg) for f in read_log(copy)] == ref, ext


def test_replay_of_a_can_fd_candump_log_sends_brs_and_esi(tmp_path: Path) -> None:
    from tiremu.replay.replayer import Replayer

    path = tmp_path / "fd.log"
    path.write_text(FD_LOG)
    channel = f"test-logs-fd-{id(path)}"
    tx = can.Bus(interface="virtual", channel=channel, fd=True, receive_own_messages=False)
    rx = can.Bus(interface="virtual", channel=channel, fd=True)
    try:
        Replayer({"out": tx}, lambda frame: "out", scheduler=None).play(read_log(path))
        got = []
        while (m := rx.recv(timeout=0.5)) is not None:
            got.append(_flags_and_payload(m))
    finally:
        tx.shutdown()
        rx.shutdown()
    assert got == [_flags_and_payload(m) for m in can.LogReader(str(path))]


def test_candump_variants(tmp_path: Path) -> None:
    text = (
        "(1.000000) can0 123#DEADBEEF\n"
        "\n"
        "(1.5) vcan1 1ABCDEF0#00 T\r\n"
        "(2.000000001) can0 321##3" + "11" * 12 + "\n"
        "(3.000000) can0 7FF#R\n"
        "(3.100000) can0 7FE#R4\n"
        "(4.000000) can0 20000004#0000080000000000\n"
    )
    path = tmp_path / "v.log"
    path.write_text(text, newline="")
    a = read_log_array(path)
    assert len(a) == 6
    assert a.t.tolist() == [1.0, 1.5, 2.000000001, 3.0, 3.1, 4.0]
    assert a.id.tolist() == [0x123, 0x1ABCDEF0, 0x321, 0x7FF, 0x7FE, 0x4]
    assert a.extended.tolist() == [False, True, False, False, False, False]
    assert a.fd.tolist() == [False, False, True, False, False, False]
    assert a.remote.tolist() == [False, False, False, True, True, False]
    assert a.error.tolist() == [False] * 5 + [True]
    assert a.dlc.tolist() == [4, 1, 12, 0, 4, 8]
    assert a.data.shape[1] == 64 and a.data[2, :12].tobytes() == b"\x11" * 12
    assert [a.channels[c] for c in a.channel] == ["can0", "vcan1", "can0", "can0", "can0", "can0"]


def _write(tmp_path: Path, ext: str, n: int = 3000) -> tuple[Path, list[can.Message]]:
    rng = np.random.default_rng(5)
    sent = [
        can.Message(timestamp=T0 + i * 0.001, arbitration_id=int(rng.integers(0x800)),
                    is_extended_id=False, data=bytes(rng.integers(0, 256, 8, dtype=np.uint8)))
        for i in range(n)
    ]  # fmt: skip
    path = tmp_path / f"good{ext}"
    write_log(path, sent)
    return path, sent


def _check_prefix(frames: list[can.Message], sent: list[can.Message]) -> None:
    assert len(frames) <= len(sent)
    assert all(_same(a, b) for a, b in zip(sent, frames, strict=False))


def _read_all(path: Path, tolerant: bool = False) -> tuple[list[can.Message], LogError | None]:
    got: list[can.Message] = []
    try:
        for f in read_log(path, tolerant=tolerant):
            got.append(f.msg)
    except LogError as exc:
        return got, exc
    return got, None


POSITION = {".log": "line", ".asc": "line", ".csv": "line", ".trc": "line",
            ".blf": "byte offset", ".mcap": "record"}  # fmt: skip


@pytest.mark.parametrize("ext", list(POSITION))
def test_truncated_file_yields_the_frames_before_then_one_line(tmp_path: Path, ext: str) -> None:
    path, sent = _write(tmp_path, ext)
    raw = path.read_bytes()
    last = len(raw) * 4 // 5 if ext == ".mcap" else len(raw) - 3  # MCAP: the summary is optional
    for cut in (len(raw) // 3 + 1, len(raw) // 2 + 7, last):
        bad = tmp_path / f"cut{ext}"
        bad.write_bytes(raw[:cut])
        got, err = _read_all(bad)
        assert err is not None, (ext, cut)
        text = str(err)
        assert "\n" not in text and text.startswith(f"{bad}: ")
        assert f" at {POSITION[ext]} " in text
        _check_prefix(got, sent)
        with pytest.raises(LogError) as info:
            read_log_array(bad)
        assert info.value.partial is not None and len(info.value.partial) == len(got)
        stats = ReadStats()
        tolerant = list(read_log(bad, tolerant=True, stats=stats))
        assert stats.skipped >= 1 and stats.errors
        assert len(tolerant) >= len(got)


@pytest.mark.parametrize("ext", [".log", ".asc", ".csv", ".trc"])
def test_garbage_line_is_reported_with_its_line_number(tmp_path: Path, ext: str) -> None:
    path, sent = _write(tmp_path, ext)
    lines = path.read_bytes().split(b"\n")
    at = len(lines) // 2
    lines.insert(at, b"garbage ### not a frame")
    bad = tmp_path / f"garbage{ext}"
    bad.write_bytes(b"\n".join(lines))
    got, err = _read_all(bad)
    assert err is not None
    assert str(err).endswith(f" at line {at + 1}")
    _check_prefix(got, sent)
    assert len(got) >= len(sent) // 2 - 25
    stats = ReadStats()
    assert len(list(read_log(bad, tolerant=True, stats=stats))) == len(sent)
    assert stats.skipped == 1 and f"line {at + 1}" in stats.errors[0]


@pytest.mark.parametrize("ext", [".blf", ".mcap"])
def test_flipped_bytes_in_binary_logs(tmp_path: Path, ext: str) -> None:
    path, sent = _write(tmp_path, ext, n=20000)
    raw = path.read_bytes()
    for off in (len(raw) // 2, len(raw) * 3 // 4):
        b = bytearray(raw)
        b[off] ^= 0x5A
        bad = tmp_path / f"flip{ext}"
        bad.write_bytes(bytes(b))
        got, err = _read_all(bad)
        assert err is not None, off
        assert f" at {POSITION[ext]} " in str(err) and "\n" not in str(err)
        _check_prefix(got, sent)
        stats = ReadStats()
        rest = list(read_log(bad, tolerant=True, stats=stats))
        assert stats.skipped >= 1
        assert len(got) <= len(rest) < len(sent)


def test_blf_error_names_the_container_offset(tmp_path: Path) -> None:
    path, _ = _write(tmp_path, ".blf", n=20000)
    raw = bytearray(path.read_bytes())
    raw[144] = ord("X")  # the signature of the first container
    bad = tmp_path / "sig.blf"
    bad.write_bytes(bytes(raw))
    with pytest.raises(LogError, match=r"at byte offset 144$"):
        list(read_log(bad))


def test_unknown_extension_lists_supported(tmp_path: Path) -> None:
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(LogError) as info:
        list(read_log(tmp_path / "x.txt"))
    assert all(ext in str(info.value) for ext in SUPPORTED)


def test_mf4_without_asammdf_is_one_line_naming_the_extra(tmp_path: Path) -> None:
    """The MF4 path without asammdf (a venv without the `mf4` or test extras); where
    asammdf is installed, as under `make test`, test_mf4 reads MF4 files instead."""
    if importlib.util.find_spec("asammdf") is not None:
        pytest.skip("asammdf is installed: test_mf4 reads MF4 files")
    path = tmp_path / "x.mf4"
    path.write_bytes(b"MDF     4.10    ")
    with pytest.raises(LogError, match=r"x\.mf4: reading MF4 needs asammdf .*tiremu\[mf4\]"):
        list(read_log(path))


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_mf4(tmp_path: Path) -> None:
    pytest.importorskip("asammdf", reason="MF4 needs the mf4 extra (pip install 'tiremu[mf4]')")
    sent = _frames(60, kinds="dx")
    path = tmp_path / "x.mf4"
    with can.io.MF4Writer(str(path)) as w:
        for m in sent:
            w.on_message_received(m)
    got = list(read_log(path))
    assert len(got) == len(sent)
    assert all(_same(a, g.msg) for a, g in zip(sent, got, strict=True))
    bad = tmp_path / "cut.mf4"
    bad.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(LogError, match=r"cut\.mf4: damaged MF4 file: .* at byte offset \d+$"):
        list(read_log(bad))
    gc.collect()  # asammdf's destructor of the failed reader complains here, not later


def test_frame_array_concat_merges_channels() -> None:
    a = FrameArray.from_messages([])
    assert len(a) == 0
    one = read_frames_array([("can1", 1), ("can0", 2)])
    two = read_frames_array([("can0", 3)])
    both = FrameArray.concat([one, two])
    assert [both.channels[c] for c in both.channel] == ["can1", "can0", "can0"]
    assert both.id.tolist() == [1, 2, 3]


def read_frames_array(spec: list[tuple[str, int]]) -> FrameArray:
    from tiremu.replay.io import LogFrame

    frames = [
        LogFrame(float(i), ch, can.Message(arbitration_id=ident, channel=ch, data=b"\1"))
        for i, (ch, ident) in enumerate(spec)
    ]
    return FrameArray.from_messages(frames)


def _bulk_lines(n: int, seed: int) -> list[bytes]:
    """Mostly plain lines of a few layouts, variants and damaged lines mixed in."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        t = f"({1_700_000_000 + i // 1000}.{i % 1000:06d})".encode()
        k = int(rng.integers(0, 100))
        data = rng.bytes(int(rng.integers(0, 9))).hex().upper().encode()
        if k < 70:
            line = t + b" can%d " % (i % 3) + b"%03X#" % int(rng.integers(0, 0x800)) + data
        elif k < 80:
            line = t + b" vcan12 " + b"%08X#" % int(rng.integers(0, 1 << 29)) + data
        elif k < 83:
            line = t + b" can0 20000004#0000080000000000"  # error frame
        elif k < 86:
            line = t + b" can0 7FF#R"
        elif k < 88:
            line = t + b" can1 321##3" + b"11" * 12
        elif k < 90:
            line = t + b" can0 123#" + data + b" T"
        else:  # damage at a fixed-layout position, one kind each
            line = bytearray(t + b" can0 123#DEADBEEF")
            spot = [1, 11, 18, 21, 24, 27, 30, 33][k % 8]
            line[spot : spot + 1] = b"GX. #)(Z"[k % 8 : k % 8 + 1]
            line = bytes(line)
        out.append(line)
    return out


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_fixed_layout_path_equals_the_general_parser(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    from tiremu.replay.io import candump
    from tiremu.replay.io.candump import _parse_candump, _parse_general

    lines = _bulk_lines(5000, seed)
    data = b"\n".join(lines) + b"\n"
    rows = []
    fixed = candump._parse_fixed
    monkeypatch.setattr(
        candump, "_parse_fixed", lambda r, n, lay: rows.append(len(r)) or fixed(r, n, lay)
    )
    fast = _parse_candump(data, 10)
    assert sum(rows) > 3500  # most lines went through the fixed-layout path
    slow = _parse_general(np.frombuffer(data, np.uint8), 11 + np.arange(len(lines)))
    assert len(fast.frames) > 4000 and slow.bad.size > 100
    for name in ("t", "id", "extended", "dlc", "data", "error", "remote", "fd", "brs", "esi"):
        assert np.array_equal(getattr(fast.frames, name), getattr(slow.frames, name)), name
    names_fast = np.array(fast.frames.channels)[fast.frames.channel]
    names_slow = np.array(slow.frames.channels)[slow.frames.channel]
    assert np.array_equal(names_fast, names_slow)
    assert np.array_equal(fast.line, slow.line) and np.array_equal(fast.bad, slow.bad)


@pytest.mark.parametrize("chunk", [997, 4096])
def test_candump_chunks_in_one_reused_buffer_keep_every_frame(
    chunk: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Lines cut at chunk ends, the read buffer reused for every chunk: the batches kept
    until the end equal one parse of the whole file (each batch owns its arrays), damaged
    lines skipped and counted alike."""
    from tiremu.replay.io import candump

    data = b"\n".join(_bulk_lines(4000, 4)) + b"\n"
    path = tmp_path / "c.log"
    path.write_bytes(data)
    parsed = candump._parse_candump(data, 0)
    whole = parsed.frames
    monkeypatch.setattr(candump, "_CHUNK_BYTES", chunk)
    stats = ReadStats()
    batches = list(candump.read_arrays(path, True, stats, None))  # tolerant: damage skipped
    assert len(batches) > 20 and stats.frames == len(whole) > 3500
    assert stats.skipped == parsed.bad.size > 100
    got = FrameArray.concat(batches)
    for name in ("t", "id", "extended", "dlc", "data", "error", "remote", "fd", "brs", "esi"):
        assert np.array_equal(getattr(got, name), getattr(whole, name)), name
    names = np.array(got.channels)[got.channel]
    assert np.array_equal(names, np.array(whole.channels)[whole.channel])


def test_damage_in_a_fixed_layout_line_is_reported_at_its_line(tmp_path: Path) -> None:
    lines = [b"(1700000000.%06d) can0 123#DEADBEEF" % i for i in range(3000)]
    lines[2345] = lines[2345][:30] + b"Z" + lines[2345][31:]
    path = tmp_path / "d.log"
    path.write_bytes(b"\n".join(lines) + b"\n")
    with pytest.raises(LogError) as info:
        read_log_array(path)
    assert str(info.value).endswith("at line 2346")
    assert info.value.partial is not None and len(info.value.partial) == 2345
