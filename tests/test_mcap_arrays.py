"""The MCAP reader's columns in one pass per chunk (replay/io/mcap.py ``read_arrays``,
replay/mcap_reader.py ``RecordReader.runs``) against the frame-by-frame path
(``message_arrays(read_log(...))``): the same arrays, errors and counts for any records,
damaged ones among them, strict and tolerant, with and without the ``/tx`` topics."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from tiremu.daemon import mcap_format as fmt
from tiremu.daemon.mcap_writer import McapWriter
from tiremu.replay.io import mcap
from tiremu.replay.io.dispatch import _limited_arrays, iter_log_arrays, read_log
from tiremu.replay.io.frames import COLUMNS, FrameArray, LogError, ReadStats, message_arrays
from tiremu.replay.mcap_reader import RecordRun, read_records

TOPICS = ("/can/a", "/can/b", "/can/a/tx", fmt.TICK_TOPIC)
T0 = 1_797_523_398_000_000_000  # log times near a real recording's (above 2**53 ns)


def _frame(draw: Any) -> dict[str, Any]:
    """A CanFrame record, valid or near it: FD, remote, error frames, optional fields."""
    fd = draw(st.booleans())
    remote = draw(st.booleans()) and draw(st.booleans())
    error = draw(st.booleans()) and draw(st.booleans())
    extended = draw(st.booleans())
    sizes = [*range(9), 12, 16, 20, 24, 32, 48, 64] if fd else list(range(9))
    n = draw(st.sampled_from(sizes) | st.integers(0, 70))  # some lengths are not allowed
    ident = draw(
        st.integers(0, 0x7FF)
        | st.integers(0, 0x1FFFFFFF)
        | st.integers(0x20000000, 0x3FFFFFFF)  # CAN_ERR_FLAG set (an error frame's ID)
        | st.integers(-5, -1)
    )
    record: dict[str, Any] = {
        "bus": draw(st.sampled_from(["a", "b", "é"])),
        "id": ident,
        "extended": extended,
        "fd": fd,
        "remote": remote,
        "error": error,
        "dlc": n if draw(st.integers(0, 9)) else draw(st.integers(-1, 70)),
        "data": draw(st.binary(min_size=n, max_size=n)).hex(),
    }
    for flag in ("brs", "esi"):  # allowed on classic frames too (read as false)
        if draw(st.booleans()):
            record[flag] = draw(st.booleans())
    if draw(st.booleans()):
        record["t_mono_ns"] = draw(st.integers(0, 2**62))
    return record


_BAD_VALUES = st.sampled_from(
    [None, "1", 1, 1.5, True, False, [], {}, "zz", "abc", "0a 0b", " 0a", "0A0B", "\u00e9"]
)


def _valid(draw: Any, t_mono: int | None) -> dict[str, Any]:
    """A valid CanFrame record (an error frame's ID may carry CAN_ERR_FLAG or be
    negative: its low 29 bits are the error class)."""
    r = _frame(draw)
    r.pop("t_mono_ns", None)
    if t_mono is not None:
        r["t_mono_ns"] = t_mono
    if not r["error"]:
        r["id"] = r["id"] & (0x1FFFFFFF if r["extended"] else 0x7FF)
    n = len(r["data"]) // 2
    if r["remote"]:
        r["fd"] = False
        r["dlc"] = draw(st.integers(0, 8))  # its data is dropped, whatever it is
    else:
        sizes = [*range(9), 12, 16, 20, 24, 32, 48, 64] if r["fd"] else list(range(9))
        n = max(k for k in sizes if k <= n)
        r["data"], r["dlc"] = r["data"][: 2 * n], n
    return r


def _one_wrong(draw: Any, record: dict[str, Any]) -> dict[str, Any]:
    """``record`` with one field changed so that its frame is not valid, or (data, ID
    of an error frame) is still."""
    key, value = draw(
        st.sampled_from(
            [
                ("dlc", record["dlc"] + 1),
                ("dlc", record["dlc"] - 1),
                ("id", 0x800),
                ("id", 0x20000000 | record["id"]),
                ("fd", not record["fd"]),
                ("remote", not record["remote"]),
                ("data", record["data"] + "00"),
                ("data", record["data"][:-2]),
                ("data", record["data"].upper()),
            ]
        )
    )
    return {**record, key: value}


@st.composite
def _payload(draw: Any, mono: bool, rate: int, i: int) -> bytes:
    """One message's data: a valid frame's JSON, or (one in ``rate``) an unusual one:
    damaged, invalid, or no JSON object."""
    if not rate or draw(st.integers(0, rate - 1)):
        return json.dumps(_valid(draw, i if mono else None), separators=(",", ":")).encode()
    record = _frame(draw)
    if not mono:
        record.pop("t_mono_ns", None)
    kind = draw(st.integers(0, 12))
    if kind >= 9:  # a valid frame but for one thing
        record = _one_wrong(draw, _valid(draw, i if mono else None))
    elif kind == 0:  # a field of another type or value
        record[draw(st.sampled_from([*record, "brs", "esi", "t_mono_ns"]))] = draw(_BAD_VALUES)
    elif kind == 1:  # a field missing
        record.pop(draw(st.sampled_from(sorted(record))))
    elif kind == 2:
        return draw(st.sampled_from([b"", b"{", b"[1]", b'"x"', b"12", b"null", b"\xff{}"]))
    elif kind == 3:  # not the usual spelling: spaces, BOM, UTF-16, two objects
        text = json.dumps(record)
        return draw(
            st.sampled_from(
                [
                    text.encode(),
                    f" {text}".encode(),
                    f"{text}\n".encode(),
                    text.encode("utf-16"),
                    text.encode("utf-16-le"),
                    f"{text},{text}".encode(),
                    b"\xef\xbb\xbf" + text.encode(),
                ]
            )
        )
    elif kind == 4:  # keys twice: the last wins
        return json.dumps(record)[:-1].encode() + b',"id":7}'
    return json.dumps(record, separators=(",", ":"), ensure_ascii=False).encode()


@st.composite
def _recording(draw: Any) -> list[tuple[str, int, int, bytes] | None]:
    """Messages (topic, sequence, log time, data) and chunk ends (``None``); one message
    in ``rate`` unusual (none if 0), one in 16 out of sequence order, one in 30 too late."""
    mono = draw(st.booleans())  # a recording's frames have monotonic times, or none do
    rate = draw(st.sampled_from([0, 2, 10, 40]))
    out: list[tuple[str, int, int, bytes] | None] = []
    seq = draw(st.integers(0, 10))
    t = T0
    for i in range(draw(st.integers(0, 40))):
        if draw(st.integers(0, 7)) == 0:
            out.append(None)
            continue
        step = draw(st.integers(0, 3)) if draw(st.integers(0, 15)) else draw(st.integers(-3, -1))
        seq = max(0, seq + step)
        t += draw(st.integers(0, 10**7)) if draw(st.integers(0, 30)) else 10**19
        out.append((draw(st.sampled_from(TOPICS)), seq, t % 2**64, draw(_payload(mono, rate, i))))
    return out


def _write(path: Path, messages: list[tuple[str, int, int, bytes] | None]) -> Path:
    """A raw-frame recording: every channel declared in a chunk of its own first (with a
    tick, as a chunk has a message), so the messages' chunks hold messages only (a chunk
    ends also at each ``None``)."""
    with open(path, "wb") as f:
        w = McapWriter(f, header=fmt.header_metadata(), compression="none", chunk_size=1 << 20)
        for topic in TOPICS:
            w.channel(topic)
        w.message(fmt.TICK_TOPIC, log_time=T0, data=fmt.tick_json(0, 0), sequence=0)
        w.flush()
        for m in messages:
            if m is None:
                w.flush()
            else:
                w.message(m[0], log_time=m[2], data=m[3], sequence=m[1])
        w.finish()
    return path


def _read(
    path: Path, batch: bool, tolerant: bool, include_tx: bool, size: int
) -> tuple[list[FrameArray], str | None, ReadStats]:
    stats = ReadStats()
    parts: list[FrameArray] = []
    if batch:
        arrays = _limited_arrays(path, mcap.read_arrays(path, tolerant, stats, include_tx, size))
    else:
        frames = read_log(path, tolerant=tolerant, stats=stats, include_tx=include_tx)
        arrays = message_arrays(frames, size)
    try:
        parts.extend(arrays)
    except LogError as exc:
        return parts, str(exc), stats
    return parts, None, stats


def _columns(frames: FrameArray) -> dict[str, Any]:
    """Every column with its dtype and shape, the channel table, t_mono."""
    out: dict[str, Any] = {
        c: (a.dtype.str, a.shape, a.tolist())
        for c in COLUMNS
        if (a := getattr(frames, c)) is not None
    }
    out["channels"] = frames.channels
    t_mono = frames.t_mono
    out["t_mono"] = None if t_mono is None else (t_mono.dtype.str, t_mono.tolist())
    return out


def _same_arrays(path: Path, tolerant: bool, include_tx: bool, size: int) -> None:
    new = _read(path, True, tolerant, include_tx, size)
    old = _read(path, False, tolerant, include_tx, size)
    assert [_columns(p) for p in new[0]] == [_columns(p) for p in old[0]]
    assert new[1] == old[1]
    assert new[2] == old[2]


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(_recording(), st.booleans(), st.booleans(), st.sampled_from([1, 3, 7, 4096]))
@example(
    [
        (
            "/can/a",
            1,
            T0,
            b'{"bus":"a","id":1,"extended":false,"fd":false,"remote":false,"error":false,"dlc":1,"data":"00"}',
        )
    ],
    False,
    False,
    1,
)
def test_batch_path_equals_frame_by_frame(
    tmp_path: Path,
    messages: list[tuple[str, int, int, bytes] | None],
    tolerant: bool,
    include_tx: bool,
    size: int,
) -> None:
    path = _write(tmp_path / "r.mcap", messages)
    _same_arrays(path, tolerant, include_tx, size)


@st.composite
def _clean(draw: Any) -> list[tuple[str, int, int, bytes] | None]:
    """Valid frames only (classic, FD, remote, error), monotonic times throughout or not."""
    mono = draw(st.booleans())
    out: list[tuple[str, int, int, bytes] | None] = []
    for i in range(draw(st.integers(1, 40))):
        if draw(st.integers(0, 7)) == 0:
            out.append(None)
        record = _valid(draw, i if mono else None)
        out.append((draw(st.sampled_from(TOPICS)), i, T0 + i, json.dumps(record).encode()))
    return out


@settings(max_examples=150, deadline=None)
@given(_clean(), st.booleans(), st.sampled_from([1, 3, 7, 4096]))
def test_valid_frames_take_the_batch_path(
    messages: list[tuple[str, int, int, bytes] | None], include_tx: bool, size: int
) -> None:
    """A chunk of valid frames becomes columns in one pass (not frame by frame), and
    they equal the frame-by-frame path's."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = _write(Path(tmp) / "r.mcap", messages)
        runs = [item for item in read_records(path).runs() if isinstance(item, RecordRun)]
        framed = [m for m in messages if m is not None]
        assert sum(len(r.topics) for r in runs) == len(framed)  # every record in a run
        topics = mcap._FrameTopics(include_tx)
        assert all(mcap._run_columns(r, topics) is not None for r in runs)
        _same_arrays(path, False, include_tx, size)


def test_a_damaged_record_inside_a_chunk_names_it_after_the_frames_before(
    tmp_path: Path,
) -> None:
    """A bad frame in the middle of a chunk of good ones: the frames before it come out
    (the arrays before the error), then the one-line error naming its record (the
    first chunk's tick is record 1)."""
    good = [
        (
            "/can/a",
            i,
            T0 + i,
            fmt.frame_json("a", 0x10 + i, False, False, False, False, 1, b"\x01", i),
        )
        for i in range(10)
    ]
    bad = ("/can/a", 10, T0 + 10, b'{"bus":"a","id":1,"extended":false}')
    path = _write(tmp_path / "r.mcap", [*good, bad, *good])
    with pytest.raises(LogError) as err:
        list(iter_log_arrays(path))
    assert str(err.value) == (
        f"{path}: bad frame on /can/a (CanFrame field 'fd' must be bool, got None) at record 12"
    )
    parts: list[FrameArray] = []
    with pytest.raises(LogError):
        for part in iter_log_arrays(path):
            parts.append(part)
    assert np.array_equal(FrameArray.concat(parts).id, np.arange(0x10, 0x1A))
    stats = ReadStats()
    frames = FrameArray.concat(iter_log_arrays(path, tolerant=True, stats=stats))
    assert len(frames) == 20 and stats.skipped == 1 and stats.errors[0].startswith("record 12:")


@settings(max_examples=150, deadline=None)
@given(_clean(), st.data(), st.booleans(), st.booleans())
def test_one_changed_frame_among_valid_ones(
    messages: list[tuple[str, int, int, bytes] | None],
    data: st.DataObject,
    tolerant: bool,
    include_tx: bool,
) -> None:
    """One record of a chunk of valid frames changed (most often made invalid): the same
    arrays, error and counts as frame by frame."""
    import tempfile

    framed = [i for i, m in enumerate(messages) if m is not None]
    at = data.draw(st.sampled_from(framed))
    topic, seq, t, raw = messages[at]  # type: ignore[misc]
    changed = _one_wrong(data.draw, json.loads(raw))
    messages = [*messages[:at], (topic, seq, t, json.dumps(changed).encode()), *messages[at + 1 :]]
    with tempfile.TemporaryDirectory() as tmp:
        _same_arrays(_write(Path(tmp) / "r.mcap", messages), tolerant, include_tx, 3)


def test_frames_without_t_mono_leave_the_next_arrays_theirs(tmp_path: Path) -> None:
    """A frame without t_mono_ns, then a chunk of frames with it across an array bound:
    only the array holding the first frame lacks t_mono, as message_arrays cuts them."""

    def record(i: int, mono: int | None) -> tuple[str, int, int, bytes]:
        data = fmt.frame_json("a", 0x10, False, False, False, False, 1, b"\x01", mono)
        return ("/can/a", i, T0 + i, data)

    messages = [record(0, None), record(1, 1), None, *(record(i, i) for i in range(2, 12))]
    path = _write(tmp_path / "r.mcap", messages)
    _same_arrays(path, False, False, 3)
    parts = _read(path, True, False, False, 3)[0]
    assert [p.t_mono is None for p in parts] == [True, False, False, False]
