"""replay.decode: the numpy decoder equals cantools on every signal; tiremu decode end to end."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np
import pytest
from cantools.database.can import Message, Signal
from cantools.database.conversion import BaseConversion
from cantools.database.errors import DecodeError
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import load_reference, reference_dbc_path
from replay.decode import Decoder
from replay.logs import FrameArray, LogFrame, read_log_array, write_log
from replay.mixedlog import UNKNOWN_IDS, mixed, regular
from tiremu.cli import main

logging.getLogger("can").setLevel(logging.ERROR)
MIXED_DBC = Path(__file__).parent / "data" / "mixed.dbc"


@pytest.fixture(scope="module")
def dbs() -> list[Any]:
    return [load_reference(), cantools.database.load_file(str(MIXED_DBC))]


@pytest.fixture(scope="module")
def mixed_frames(dbs: list[Any]) -> FrameArray:
    return mixed(dbs, 30000, seed=1)


def _check_against_cantools(db_messages: list[Any], frames: FrameArray, result: Any) -> int:
    """Every decoded value equals cantools decode(decode_choices=False); returns values seen."""
    tables = {(t.frame_id, t.extended): t for t in result.tables}
    checked = 0
    for m in db_messages:
        table = tables[(m.frame_id, m.is_extended_frame)]
        mux_signals = {s.name for s in m.signals if s.multiplexer_signal is not None}
        for i, row in enumerate(table.row):
            payload = frames.data[row, : frames.dlc[row]].tobytes()
            try:
                ref = m.decode(payload, decode_choices=False)
            except DecodeError:  # a multiplexer value that selects nothing
                ref = None
            for s in m.signals:
                value = table.columns[s.name][i]
                if ref is None:
                    assert np.isnan(value) == (s.name in mux_signals)
                    continue
                if s.name in ref:
                    r = float(ref[s.name])
                    assert value == r or (np.isnan(value) and np.isnan(r)), (m.name, s.name)
                else:
                    assert np.isnan(value), (m.name, s.name)
                checked += 1
    return checked


def test_decoder_equals_cantools_on_every_signal_of_a_mixed_log(
    dbs: list[Any], mixed_frames: FrameArray
) -> None:
    result = Decoder(dbs).decode(mixed_frames)
    messages = [m for db in dbs for m in db.messages]
    assert {t.name for t in result.tables} == {m.name for m in messages}
    assert _check_against_cantools(messages, mixed_frames, result) > 50_000


def test_counts_of_what_is_not_decoded(dbs: list[Any], mixed_frames: FrameArray) -> None:
    f = mixed_frames
    result = Decoder(dbs).decode(f)
    lengths = {
        (m.frame_id, m.is_extended_frame): (m.name, m.length) for db in dbs for m in db.messages
    }
    data = ~f.error & ~f.remote
    unknown = {k: 0 for k in UNKNOWN_IDS}
    short: dict[str, int] = {}
    decoded = 0
    for ident, ext, dlc, ok in zip(f.id.tolist(), f.extended.tolist(), f.dlc.tolist(), data,
                                   strict=True):  # fmt: skip
        if not ok:
            continue
        if (ident, ext) not in lengths:
            unknown[(ident, ext)] += 1
            continue
        name, length = lengths[(ident, ext)]
        if dlc < length:
            short[name] = short.get(name, 0) + 1
        else:
            decoded += 1
    assert result.error_frames == int(f.error.sum()) > 0
    assert result.remote_frames == int((f.remote & ~f.error).sum()) > 0
    assert result.unknown == {k: v for k, v in unknown.items() if v}
    assert len(result.unknown) == len(UNKNOWN_IDS)
    assert result.bad_length == short and short
    assert result.decoded == decoded == sum(len(t) for t in result.tables)


def test_regular_log_decodes_every_frame(dbs: list[Any]) -> None:
    f = regular([dbs[0]], 5000)
    result = Decoder([dbs[0]]).decode(f)
    assert result.decoded == 5000 and not result.unknown and not result.bad_length
    assert _check_against_cantools(list(dbs[0].messages), f, result) > 10_000


def _layouts() -> Any:
    @st.composite
    def layout(draw: Any) -> tuple[Any, list[bytes]]:
        length = draw(st.integers(1, 64))
        big = draw(st.booleans())
        first = draw(st.integers(0, 64 - length))  # first bit, LSB-first (LE) or MSB-first (BE)
        start = 8 * (first // 8) + 7 - first % 8 if big else first
        signed = draw(st.booleans()) if length > 1 else False
        scale = draw(st.sampled_from([1, 0.5, 0.1, 0.001, 3, -2.5]))
        offset = draw(st.sampled_from([0, -100, 2.5, 1e3]))
        sig = Signal(
            "S", start, length, "big_endian" if big else "little_endian", signed,
            conversion=BaseConversion.factory(scale=scale, offset=offset),
        )  # fmt: skip
        msg = Message(0x10, "M", 8, [sig], strict=True)
        payloads = draw(st.lists(st.binary(min_size=8, max_size=8), min_size=1, max_size=40))
        return msg, payloads

    return layout()


@settings(max_examples=300, deadline=None)
@given(_layouts())
def test_random_layouts_and_payloads(case: tuple[Any, list[bytes]]) -> None:
    msg, payloads = case
    db = cantools.database.can.Database(messages=[msg])
    n = len(payloads)
    frames = FrameArray(
        t=np.arange(n, dtype=np.float64), id=np.full(n, 0x10, np.uint32),
        extended=np.zeros(n, np.bool_), dlc=np.full(n, 8, np.uint8),
        data=np.frombuffer(b"".join(payloads), np.uint8).reshape(n, 8),
        error=np.zeros(n, np.bool_), remote=np.zeros(n, np.bool_), fd=np.zeros(n, np.bool_),
        channel=np.zeros(n, np.uint16), channels=("can0",),
    )  # fmt: skip
    column = Decoder([db]).decode(frames).tables[0].columns["S"]
    expected = [float(msg.decode(p, decode_choices=False)["S"]) for p in payloads]
    assert column.tolist() == expected


def test_multiplexed_signals_only_where_selected(dbs: list[Any]) -> None:
    db = dbs[1]
    m = db.get_message_by_name("MUXED")
    payloads = [bytes([mux | (7 << 3), 0x34, 0x12, 0x56, 0x78, 0x9A]) for mux in range(8)]
    frames = FrameArray.from_messages(
        LogFrame(float(i), "can0", can.Message(arbitration_id=m.frame_id, is_extended_id=False,
                                               data=p))
        for i, p in enumerate(payloads)
    )  # fmt: skip
    table = Decoder([db]).decode(frames).tables[0]
    assert table.columns["Plain"].tolist() == [7.0] * 8
    assert ~np.isnan(table.columns["A0"]).tolist()[0] and np.isnan(table.columns["A0"][1:]).all()
    assert np.flatnonzero(~np.isnan(table.columns["B1"])).tolist() == [1]
    assert np.flatnonzero(~np.isnan(table.columns["C0"])).tolist() == [2]
    assert np.flatnonzero(~np.isnan(table.columns["D0"])).tolist() == [5]
    assert m.decode(payloads[5], decode_choices=False)["D0"] == table.columns["D0"][5]


# ------------------------------------------------------------------ the command


@pytest.fixture(scope="module")
def mixed_log(tmp_path_factory: pytest.TempPathFactory, dbs: list[Any]) -> tuple[Path, FrameArray]:
    frames = mixed(dbs, 6000, seed=4)
    path = tmp_path_factory.mktemp("decode") / "mixed.log"
    write_log(path, (f.msg for f in frames.messages()))
    return path, frames


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    rc = main(["decode", *map(str, argv)])
    return rc, capsys.readouterr().err


def test_parquet_output_is_the_long_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], mixed_log: tuple[Path, FrameArray],
    dbs: list[Any],
) -> None:  # fmt: skip
    pq = pytest.importorskip("pyarrow.parquet")
    log, frames = mixed_log
    out = tmp_path / "o.parquet"
    rc, err = _run(capsys, log, "--dbc", reference_dbc_path(), MIXED_DBC, "-o", out)
    assert rc == 0, err
    assert "unknown IDs" in err and "error frames" in err
    table = pq.read_table(out).to_pydict()
    assert list(table) == ["t", "channel", "message", "signal", "value"]
    ref = Decoder(dbs).decode(read_log_array(log))
    assert len(table["t"]) == ref.values
    by_key: dict[tuple[str, str, float], float] = {}
    for t, m, s, v in zip(table["t"], table["message"], table["signal"], table["value"],
                          strict=True):  # fmt: skip
        by_key[(m, s, t)] = v
    db = {m.name: m for d in dbs for m in d.messages}
    for tab in ref.tables[:6]:
        for i in range(0, len(tab), 7):
            row = tab.row[i]
            payload = frames.data[row, : frames.dlc[row]].tobytes()
            try:
                decoded = db[tab.name].decode(payload, decode_choices=False)
            except DecodeError:
                continue
            for name, value in decoded.items():
                assert by_key[(tab.name, name, float(frames.t[row]))] == float(value)


def test_csv_output_and_signal_filter(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], mixed_log: tuple[Path, FrameArray]
) -> None:
    log, _ = mixed_log
    out = tmp_path / "o.csv"
    rc, err = _run(capsys, log, "--dbc", reference_dbc_path(), "-o", out, "--signals", "^F[xyz]$")
    assert rc == 0, err
    lines = out.read_text().splitlines()
    assert lines[0].replace('"', "") == "t,channel,message,signal,value"
    signals = {ln.split(",")[3].strip('"') for ln in lines[1:]}
    assert signals == {"Fx", "Fy", "Fz"}


def test_mcap_output_has_a_topic_and_schema_per_message(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], mixed_log: tuple[Path, FrameArray]
) -> None:
    from mcap.reader import make_reader

    log, frames = mixed_log
    out = tmp_path / "o.mcap"
    rc, err = _run(capsys, log, "--dbc", MIXED_DBC, "-o", out)
    assert rc == 0, err
    times = set(np.round(frames.t * 1e9).astype(np.int64).tolist())
    count = 0
    with open(out, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert channel.topic == f"/dbc/{schema.name}"
            props = json.loads(schema.data)["properties"]
            record = json.loads(message.data)
            assert set(record) <= set(props)
            assert message.log_time in times
            count += 1
            if schema.name == "MUXED":
                assert ("A0" in record) == (record["Mux"] == 0)
    assert count > 1000


def test_bad_dbc_and_unmatched_regex_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], mixed_log: tuple[Path, FrameArray]
) -> None:
    log, _ = mixed_log
    bad = tmp_path / "bad.dbc"
    bad.write_text('VERSION ""\nBO_ 1 X: 8 N\n SG_ A : 0|99@1+ (1,0) [0|1] "" N\n')
    rc, err = _run(capsys, log, "--dbc", bad, "-o", tmp_path / "o.csv")
    assert rc == 2 and len(err.strip().splitlines()) == 1 and str(bad) in err
    rc, err = _run(capsys, log, "--dbc", MIXED_DBC, "-o", tmp_path / "o.csv", "--signals", "Nope")
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "matches no signal" in err
    rc, err = _run(capsys, tmp_path / "x.txt", "--dbc", MIXED_DBC, "-o", tmp_path / "o.csv")
    assert rc == 2 and ".blf" in err


@pytest.mark.parametrize("ext", [".log", ".blf", ".asc", ".csv", ".mcap"])
def test_damaged_log_writes_the_rows_before_and_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], dbs: list[Any], ext: str
) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    frames = regular([dbs[0]], 8000, seed=2)
    good = tmp_path / f"g{ext}"
    write_log(good, (f.msg for f in frames.messages()))
    raw = good.read_bytes()
    bad = tmp_path / f"b{ext}"
    bad.write_bytes(raw[: len(raw) * 2 // 3])
    out = tmp_path / "o.parquet"
    rc, err = _run(capsys, bad, "--dbc", reference_dbc_path(), "-o", out)
    assert rc == 1
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"tiremu decode: error: {bad}: ") and " at " in last
    rows = pq.read_table(out).num_rows
    assert rows > 0
    try:
        read_log_array(bad)
    except Exception as exc:
        partial = exc.partial  # type: ignore[attr-defined]
    assert rows == Decoder([dbs[0]]).decode(partial).values
    rc, err = _run(capsys, bad, "--dbc", reference_dbc_path(), "-o", out, "--tolerant", "--force")
    assert rc == 0 and "skipped" in err
    assert pq.read_table(out).num_rows >= rows
