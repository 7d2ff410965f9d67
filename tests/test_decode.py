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

from tiremu.cli import main
from tiremu.dbc import load_reference, reference_dbc_path
from tiremu.replay.decode import Decoder
from tiremu.replay.io import FrameArray, LogFrame, read_log_array, write_log
from tiremu.replay.mixedlog import UNKNOWN_IDS, mixed, regular

logging.getLogger("can").setLevel(logging.ERROR)
MIXED_DBC = Path(__file__).parent / "data" / "mixed.dbc"


@pytest.fixture(scope="module")
def dbs() -> list[Any]:
    return [load_reference(), cantools.database.load_file(str(MIXED_DBC))]


@pytest.fixture(scope="module")
def mixed_frames(dbs: list[Any]) -> FrameArray:
    return mixed(dbs, 30000, seed=1)


RESERVED_NAMES = {"NOT_AVAILABLE", "ERROR"}


def _check_against_cantools(db_messages: list[Any], frames: FrameArray, result: Any) -> int:
    """Every decoded value equals cantools decode(decode_choices=False), except where
    cantools names the raw code NOT_AVAILABLE or ERROR of a signal whose value table has
    only those names: there the value is NaN and marked null. Returns values seen."""
    tables = {(t.frame_id, t.extended): t for t in result.tables}
    checked = 0
    for m in db_messages:
        table = tables[(m.frame_id, m.is_extended_frame)]
        mux_signals = {s.name for s in m.signals if s.multiplexer_signal is not None}
        physical = {
            s.name
            for s in m.signals
            if s.choices and {str(v) for v in s.choices.values()} <= RESERVED_NAMES
        }
        for i, row in enumerate(table.row):
            payload = frames.data[row, : frames.dlc[row]].tobytes()
            try:
                ref = m.decode(payload, decode_choices=False)
                named = m.decode(payload, decode_choices=True)
            except DecodeError:  # a multiplexer value that selects nothing
                ref = named = None
            for s in m.signals:
                value = table.columns[s.name][i]
                null = table.null.get(s.name)
                is_null = bool(null is not None and null[i])
                present = table.present.get(s.name)
                if ref is None:
                    assert np.isnan(value) == (s.name in mux_signals or is_null)
                    continue
                if s.name in ref:
                    assert present is None or present[i]
                    r = float(ref[s.name])
                    reserved = s.name in physical and str(named[s.name]) in RESERVED_NAMES
                    assert is_null == reserved, (m.name, s.name)
                    if reserved:
                        assert np.isnan(value)
                    else:
                        assert value == r or (np.isnan(value) and np.isnan(r)), (m.name, s.name)
                else:
                    assert np.isnan(value) and not present[i], (m.name, s.name)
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


def _frames_of_0x10(payloads: list[bytes]) -> FrameArray:
    """Classic 8-byte frames of ID 0x10 on can0, one a second."""
    n = len(payloads)
    return FrameArray(
        t=np.arange(n, dtype=np.float64), id=np.full(n, 0x10, np.uint32),
        extended=np.zeros(n, np.bool_), dlc=np.full(n, 8, np.uint8),
        data=np.frombuffer(b"".join(payloads), np.uint8).reshape(n, 8),
        error=np.zeros(n, np.bool_), remote=np.zeros(n, np.bool_), fd=np.zeros(n, np.bool_),
        brs=np.zeros(n, np.bool_), esi=np.zeros(n, np.bool_),
        channel=np.zeros(n, np.uint16), channels=("can0",),
    )  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(_layouts())
def test_random_layouts_and_payloads(case: tuple[Any, list[bytes]]) -> None:
    msg, payloads = case
    db = cantools.database.can.Database(messages=[msg])
    frames = _frames_of_0x10(payloads)
    column = Decoder([db]).decode(frames).tables[0].columns["S"]
    expected = [float(msg.decode(p, decode_choices=False)["S"]) for p in payloads]
    assert column.tolist() == expected


@pytest.mark.parametrize(
    ("scale", "offset"),
    [(1, 0), (1, 7), (1, 2.5), (3, 0), (3, 0.25), (0.5, 1), (1.0, 7), (1e-3, -5)],
)
@pytest.mark.parametrize("signed", [False, True])
def test_signals_beyond_53_bits_round_as_cantools(
    scale: float, offset: float, signed: bool
) -> None:
    """cantools scales with Python numbers: an int scale (other than 1), or 1 with an int
    offset, is an exact integer rounded once; with a float scale, the raw value is rounded
    to float first. Raw values just above 2**53 tell the two apart."""
    sig = Signal("S", 0, 64, "little_endian", signed,
                 conversion=BaseConversion.factory(scale=scale, offset=offset))  # fmt: skip
    msg = Message(0x10, "M", 8, [sig], strict=True)
    rng = np.random.default_rng(5)
    raws = [2**53 + k for k in range(1, 200, 2)] + rng.integers(0, 2**63, 200).tolist()
    payloads = [int(r).to_bytes(8, "little") for r in raws]
    frames = _frames_of_0x10(payloads)
    db = cantools.database.can.Database(messages=[msg])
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


def test_a_multiplexed_signal_that_no_value_selects_is_never_decoded() -> None:
    """SG_MUL_VAL_ with an empty range (5-3, cantools loads it strictly): no row of it."""
    db = cantools.database.load_string(
        """VERSION ""
NS_ :
BS_:
BU_: N
BO_ 16 M: 8 N
 SG_ Mux M : 0|8@1+ (1,0) [0|255] "" N
 SG_ A m1M : 8|8@1+ (1,0) [0|255] "" N
SG_MUL_VAL_ 16 A Mux 5-3;
""",
        "dbc",
    )
    frames = FrameArray.from_messages(
        LogFrame(float(i), "can0", can.Message(arbitration_id=16, is_extended_id=False,
                                               data=bytes([mux, 9, 0, 0, 0, 0, 0, 0])))
        for i, mux in enumerate((1, 3, 4, 5))
    )  # fmt: skip
    table = Decoder([db]).decode(frames).tables[0]
    assert table.columns["Mux"].tolist() == [1.0, 3.0, 4.0, 5.0]
    assert np.isnan(table.columns["A"]).all()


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
            assert schema.name == "tiremu.decoded." + channel.topic.removeprefix("/decoded/")
            props = json.loads(schema.data)["properties"]
            record = json.loads(message.data)
            assert set(record) <= set(props)
            assert message.log_time in times
            count += 1
            if schema.name == "tiremu.decoded.MUXED":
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


# ------------------------------------------------------------------ reserved codes

GOLDEN = Path(__file__).parent / "data" / "golden"


def test_decoded_estimates_of_the_golden_recording_have_no_reserved_code_as_a_number(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The service's EST_FR frames (sent.log) decoded from its recording: Mu never above
    2.0, and null exactly where the frame's Mu bits are all ones (NOT_AVAILABLE)."""
    pq = pytest.importorskip("pyarrow.parquet")
    sent = [line.split("#") for line in (GOLDEN / "sent.log").read_text().split()]
    raw_mu = [
        int.from_bytes(bytes.fromhex(data), "little") >> 16 & 0x7FF
        for ident, data in sent
        if int(ident, 16) == 0x301
    ]
    assert 0x7FF in raw_mu and any(r <= 2000 for r in raw_mu)
    out = tmp_path / "g.parquet"
    rc, err = _run(
        capsys, GOLDEN / "golden.mcap", "--dbc", reference_dbc_path(), "-o", out,
        "--include-tx", "--choices",
    )  # fmt: skip
    assert rc == 0, err
    assert "2 error frames" in err  # the recording's bus-off and restart: frames, not damage
    t = pq.read_table(out).to_pydict()
    mu = [
        (v, lb)
        for m, s, v, lb in zip(t["message"], t["signal"], t["value"], t["label"], strict=True)
        if (m, s) == ("EST_FR", "Mu")
    ]
    assert len(mu) == len(raw_mu)
    assert [v is None for v, _ in mu] == [r == 0x7FF for r in raw_mu]
    assert [lb for v, lb in mu if v is None] == ["NOT_AVAILABLE"] * raw_mu.count(0x7FF)
    assert max(v for v, _ in mu if v is not None) <= 2.0
    quality = {lb for m, s, lb in zip(t["message"], t["signal"], t["label"], strict=True)
               if s == "Quality"}  # fmt: skip
    assert "INITIALISING" in quality  # an enumeration: its code is a value, its name a label


def _fz_frames(path: Path) -> None:
    """Three WFT_F_FR frames: Fz normal, NOT_AVAILABLE (raw all ones), ERROR."""
    m = load_reference().get_message_by_name("WFT_F_FR")
    raws = [4000, (1 << 17) - 1, (1 << 17) - 2]
    msgs = [
        can.Message(timestamp=1.0 + i, arbitration_id=m.frame_id, is_extended_id=False,
                    data=m.encode({"Fx": 100, "Fy": 200, "Fz": fz}, scaling=False))
        for i, fz in enumerate(raws)
    ]  # fmt: skip
    write_log(path, msgs, channel="can0")


@pytest.mark.parametrize("ext", [".parquet", ".csv", ".mcap"])
def test_an_input_reserved_code_decodes_to_null_in_every_format(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], ext: str
) -> None:
    log = tmp_path / "fz.log"
    _fz_frames(log)
    out = tmp_path / f"o{ext}"
    rc, err = _run(capsys, log, "--dbc", reference_dbc_path(), "-o", out, "--signals", "Fz")
    assert rc == 0, err
    assert "2 values NOT_AVAILABLE or ERROR" in err
    expected = [4000 * 0.25 - 2048, None, None]
    if ext == ".parquet":
        pq = pytest.importorskip("pyarrow.parquet")
        table = pq.read_table(out)
        assert table.column_names == ["t", "channel", "message", "signal", "value"]
        assert table.column("value").to_pylist() == expected
    elif ext == ".csv":
        rows = [line.replace('"', "").split(",") for line in out.read_text().splitlines()]
        assert [float(r[4]) if r[4] else None for r in rows[1:]] == expected
    else:
        from mcap.reader import make_reader

        with open(out, "rb") as f:
            records = [json.loads(msg.data) for _, _, msg in make_reader(f).iter_messages()]
        assert [r["Fz"] for r in records] == expected
        assert [r.get("codes") for r in records] == [
            None, {"Fz": "NOT_AVAILABLE"}, {"Fz": "ERROR"}
        ]  # fmt: skip


def test_choices_gives_the_val_text_beside_the_null(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "fz.log"
    _fz_frames(log)
    out = tmp_path / "o.csv"
    rc, err = _run(
        capsys, log, "--dbc", reference_dbc_path(), "-o", out, "--signals", "Fz", "--choices"
    )
    assert rc == 0, err
    rows = [line.replace('"', "").split(",") for line in out.read_text().splitlines()]
    assert rows[0] == ["t", "channel", "message", "signal", "value", "label"]
    assert [r[5] for r in rows[1:]] == ["", "NOT_AVAILABLE", "ERROR"]
    assert [r[4] == "" for r in rows[1:]] == [False, True, True]


VENDOR_DBC = """VERSION ""
BO_ 16 VENDOR: 8 ECU
 SG_ Level : 0|8@1+ (0.5,0) [0|126] "bar" ECU
 SG_ Mode : 8|4@1+ (1,0) [0|15] "" ECU
 SG_ Counter : 12|4@1+ (1,0) [0|15] "" ECU
 SG_ Temp : 32|32@1- (1,0) [-100|100] "degC" ECU
SIG_VALTYPE_ 16 Temp : 1;
VAL_ 16 Level 255 "SNA" ;
VAL_ 16 Mode 0 "OFF" 1 "ON" 15 "FAULT" ;
"""


def test_only_reserved_code_tables_give_nulls_and_nan_floats_stay(tmp_path: Path) -> None:
    """A VAL_ table of only the two top codes makes them nulls (any text, e.g. SNA); an
    enumeration keeps its codes, a signal without a table its all-ones value, and a NaN
    float is a NaN value, not a null."""
    import struct

    path = tmp_path / "vendor.dbc"
    path.write_text(VENDOR_DBC)
    db = cantools.database.load_file(str(path))
    payloads = [
        bytes([255, 0xFF]) + b"\0\0" + struct.pack("<f", float("nan")),
        bytes([254, 0x2F]) + b"\0\0" + struct.pack("<f", 21.5),
    ]
    frames = FrameArray.from_messages(
        LogFrame(float(i), "can0", can.Message(arbitration_id=16, is_extended_id=False, data=p))
        for i, p in enumerate(payloads)
    )
    table = Decoder([db]).decode(frames).tables[0]
    assert table.null["Level"].tolist() == [True, False]
    assert table.columns["Level"][1] == 127.0  # 254 has no text: a value
    assert table.columns["Mode"].tolist() == [15.0, 15.0] and "Mode" not in table.null
    assert table.columns["Counter"].tolist() == [15.0, 2.0] and "Counter" not in table.null
    assert np.isnan(table.columns["Temp"][0]) and "Temp" not in table.null
    assert table.values("Temp") == 2


# ------------------------------------------------------------------ layouts


def test_per_message_layout_is_one_parquet_file_per_message(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], mixed_log: tuple[Path, FrameArray],
    dbs: list[Any],
) -> None:  # fmt: skip
    """Each file has a row per frame of its message and a column per signal: cantools'
    value, null for a reserved code or where the multiplexer does not select the signal."""
    import hashlib

    pq = pytest.importorskip("pyarrow.parquet")
    log, _ = mixed_log
    out = tmp_path / "by-message"
    rc, err = _run(capsys, log, "--dbc", MIXED_DBC, "-o", out, "--layout", "per-message")
    assert rc == 0, err
    db = dbs[1]
    frames = [m for m in read_log_array(log).messages()]
    for m in db.messages:
        table = pq.read_table(out / f"{m.name}.parquet")
        assert table.column_names == ["t", "channel", *(s.name for s in m.signals)]
        mine = [
            f for f in frames
            if (f.msg.arbitration_id, f.msg.is_extended_id) == (m.frame_id, m.is_extended_frame)
            and len(f.msg.data) >= m.length and not f.msg.is_remote_frame
        ]  # fmt: skip
        assert table.column("t").to_pylist() == [f.t_s for f in mine]
        for s in m.signals:
            got = table.column(s.name).to_pylist()
            for f, v in zip(mine, got, strict=True):
                try:
                    ref = m.decode(bytes(f.msg.data), decode_choices=True)
                except DecodeError:  # a multiplexer value that selects nothing
                    continue
                r = ref.get(s.name)
                if r is None or str(r) in RESERVED_NAMES:
                    assert v is None, (m.name, s.name, r)
                else:
                    assert v == float(r) or (np.isnan(v) and np.isnan(float(r))), (m.name, s.name)
        field = table.schema.field(m.signals[0].name)
        assert field.metadata[b"unit"].decode() == (m.signals[0].unit or "")
        meta = pq.read_metadata(out / f"{m.name}.parquet").metadata
        assert (
            meta[b"tiremu.source_sha256"].decode() == hashlib.sha256(log.read_bytes()).hexdigest()
        )
        dbc_meta = json.loads(meta[b"tiremu.dbc"])
        assert dbc_meta[0]["sha256"] == hashlib.sha256(MIXED_DBC.read_bytes()).hexdigest()
    rc, err = _run(capsys, log, "--dbc", MIXED_DBC, "-o", out, "--layout", "per-message")
    assert rc == 2 and "--force" in err


def _naive_as_of(rows: list[tuple[float, str, float | None]], grid: list[float], column: str):
    """The last value of ``column`` at or before each grid time (None: none yet)."""
    out = []
    for g in grid:
        last = None
        for t, c, v in rows:
            if c == column and t <= g + 1e-12:
                last = ("v", v)
        out.append(None if last is None else last[1])
    return out


def _fz_pressure_frames(msgs: list[Any], dbs: list[Any]) -> FrameArray:
    """WFT_F_FR every 3.1 ms (Fz NOT_AVAILABLE in two frames) and PRES_FR now and then."""
    m = dbs[0].get_message_by_name("WFT_F_FR")
    p = dbs[0].get_message_by_name("PRES_FR")
    for i in range(60):
        fz = (1 << 17) - 1 if i in (20, 21) else 4000 + i
        data = m.encode({"Fx": 1, "Fy": 2, "Fz": fz}, scaling=False)
        t = 100.0 + 0.0031 * i
        msgs.append(can.Message(timestamp=t, arbitration_id=m.frame_id, data=data,
                                is_extended_id=False))  # fmt: skip
        if i % 17 == 5:
            data = p.encode({"Pressure": 2.0 + i / 100})
            msgs.append(can.Message(timestamp=t + 1e-4, arbitration_id=p.frame_id, data=data,
                                    is_extended_id=False))  # fmt: skip
    return FrameArray.from_messages(LogFrame(x.timestamp, "can0", x) for x in msgs)


def test_wide_layout_is_the_as_of_value_on_the_raster_across_batches(
    tmp_path: Path, dbs: list[Any]
) -> None:
    """The wide table equals a plain as-of lookup in the long table, also when the log
    comes in several batches; a reserved code is null until the next value."""
    pq = pytest.importorskip("pyarrow.parquet")
    from tiremu.replay.decode_tables import SinkOptions, WideSink

    msgs: list[Any] = []
    frames = _fz_pressure_frames(msgs, dbs)
    decoder = Decoder([dbs[0]], r"^(WFT_F_FR\.Fz|PRES_FR\.Pressure)$")
    tables = []
    for k, cuts in enumerate(([len(frames)], [13, 40, len(frames)])):
        path = tmp_path / f"w{k}.parquet"
        sink = WideSink(path, decoder, SinkOptions(layout="wide", raster_ns=5_000_000))
        start = 0
        for end in cuts:
            sink.write(decoder.decode(frames.take(slice(start, end))))
            start = end
        sink.close()
        tables.append(pq.read_table(path).to_pydict())
    assert tables[0] == tables[1]
    wide = tables[0]
    long_rows = []
    for t in decoder.decode(frames).tables:
        for name, col in t.columns.items():
            null = t.null.get(name, np.zeros(len(t), np.bool_))
            for i in range(len(t)):
                value = None if null[i] else float(col[i])
                long_rows.append((float(t.t[i]), f"{t.name}.{name}", value))
    grid = wide["t"]
    assert grid[0] == pytest.approx(100.0) and np.allclose(np.diff(grid), 0.005)
    assert grid[-1] <= max(x.timestamp for x in msgs) < grid[-1] + 0.005
    for column in ("WFT_F_FR.Fz", "PRES_FR.Pressure"):
        assert wide[column] == _naive_as_of(long_rows, grid, column), column
    assert None in wide["WFT_F_FR.Fz"][1:]  # the NOT_AVAILABLE frames


def test_layout_options_are_checked_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], mixed_log: tuple[Path, FrameArray]
) -> None:
    log, _ = mixed_log
    for extra, text in (
        (["--layout", "wide"], "--raster"),
        (["--raster", "10ms"], "--raster"),
        (["--layout", "wide", "--raster", "fast"], "expected a time"),
    ):
        rc, err = _run(capsys, log, "--dbc", MIXED_DBC, "-o", tmp_path / "w.parquet", *extra)
        assert rc == 2 and len(err.strip().splitlines()) == 1 and text in err, err
    rc, err = _run(capsys, log, "--dbc", MIXED_DBC, "-o", tmp_path / "x.csv", "--layout",
                   "per-message")  # fmt: skip
    assert rc == 2 and "directory" in err
