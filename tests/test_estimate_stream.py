"""``tiremu estimate`` streams: the log runs through the core in segments whose rows become
compact columns, and an MCAP log's truth is gathered without keeping its records."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tests.daemon_configs import write_config
from tiremu.cli import main
from tiremu.daemon import mcap_format as fmt
from tiremu.daemon.mcap_writer import McapWriter
from tiremu.replay import estimate_cli, offline
from tiremu.replay import io as log_io
from tiremu.replay.io import read_log
from tiremu.replay.mcap_reader import read_records
from tiremu.replay.truth import COLUMNS, TRUTH_PREFIX, Truth, read_csv


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 4-wheel feed drive of 6 s as candump and MCAP (the same seed), and its config."""
    d = tmp_path_factory.mktemp("drive")
    (d / "log").mkdir()
    (d / "mcap").mkdir()
    for suffix in (".log", ".mcap"):  # each with its own truth (a CSV beside, or topics)
        args = ["feed", "--wheels", "FL,FR,RL,RR", "--duration", "6", "--seed", "4"]
        assert main([*args, "-o", str(d / suffix[1:] / f"drive{suffix}"), "--quiet"]) == 0
    return d, write_config(d, wheels=("FL", "FR", "RL", "RR"))


def _estimate(log: Path, config: Path, out: Path) -> bytes:
    assert main(["estimate", str(log), "--config", str(config), "-o", str(out), "--quiet"]) == 0
    return out.read_bytes()


@pytest.mark.parametrize("suffix", [".log", ".mcap"])
def test_segments_of_any_size_give_the_rows_of_one_run(drive, tmp_path, monkeypatch, suffix):
    d, config = drive
    log = d / suffix[1:] / f"drive{suffix}"
    whole = _estimate(log, config, tmp_path / "whole.csv")
    whole_pq = _estimate_table(log, config, tmp_path / "whole.parquet")
    assert whole.count(b"\n") > 4 * 500  # 4 wheels, 600 ticks

    real = log_io.iter_log_arrays
    sizes = iter(np.random.default_rng(7).integers(1, 3000, 100_000).tolist())

    def sliced(*args, **kwargs):  # batches of 1 to 3,000 frames, not the reader's
        for part in real(*args, **kwargs):
            k = 0
            while k < len(part):
                n = next(sizes)
                yield part.take(slice(k, k + n))
                k += n

    monkeypatch.setattr(log_io, "iter_log_arrays", sliced)
    monkeypatch.setattr(estimate_cli, "SEGMENT_FRAMES", 2000)
    calls = []
    replay = offline.replay_arrays

    def counted(parts, config, start, *, inputs):  # the segments run: a fresh core only first
        calls.append(start is None)
        return replay(parts, config, start, inputs=inputs)

    monkeypatch.setattr(offline, "replay_arrays", counted)
    assert _estimate(log, config, tmp_path / "cut.csv") == whole
    assert _estimate_table(log, config, tmp_path / "cut.parquet").equals(whole_pq)
    assert len(calls) > 2 * 10 and calls.count(True) == 2  # CSV, Parquet: one start each


def test_the_parquet_is_the_whole_table_written_a_wheel_at_a_time(drive, tmp_path):
    """A row group per wheel, in the wheels' order, together the table of every wheel's
    columns (estimate_table.arrow_table), so memory never holds all of it twice."""
    from tiremu.daemon.config import load_config
    from tiremu.replay.estimate_table import arrow_table, estimate_columns

    d, config = drive
    log = d / "log" / "drive.log"
    written = _estimate_table(log, config, tmp_path / "e.parquet")
    frames = ((f.t_s, f.channel, f.msg) for f in read_log(log))
    result = offline.replay_log(frames, load_config(config))
    assert written.equals(arrow_table(estimate_columns(result)))
    meta = pq.ParquetFile(tmp_path / "e.parquet").metadata
    groups = [meta.row_group(k) for k in range(meta.num_row_groups)]
    assert [g.num_rows for g in groups] == [written.num_rows // 4] * 4
    wheel = written.column_names.index("wheel")
    assert [g.column(wheel).statistics.min for g in groups] == ["FL", "FR", "RL", "RR"]


def _estimate_table(log: Path, config: Path, out: Path) -> pa.Table:
    _estimate(log, config, out)
    return pq.read_table(out)


def _with_truth_topics(drive: tuple[Path, Path], path: Path, drop: str = "") -> Truth:
    """The candump drive as an MCAP log with its truth CSV as ``/truth/<wheel>`` records
    among the frames (in time order); returns that truth. ``drop``: a field left out of
    the records from the middle of the drive on."""
    d, _ = drive
    log = d / "log" / "drive.log"
    truth = read_csv(log.with_name("drive.truth.csv"))
    records = [
        (round(float(cols["t_s"][i]) * 1e9), TRUTH_PREFIX + wheel,
         {"wheel": wheel, **{c: float(cols[c][i]) for c in COLUMNS[2:]}})
        for wheel, cols in truth.items()
        for i in range(cols["t_s"].size)
    ]  # fmt: skip
    if drop:
        middle = (records[0][0] + records[-1][0]) / 2
        for _, _, data in (r for r in records if r[0] >= middle):
            del data[drop]
    for f in read_log(log):
        records.append((round(f.t_s * 1e9), "/can/can0", fmt.frame_record("can0", f.msg, None)))
    records.sort(key=lambda r: r[0])
    with path.open("wb") as out:
        writer = McapWriter(out, header=fmt.header_metadata())
        for seq, (t_ns, topic, data) in enumerate(records, 1):
            writer.channel(topic)
            writer.message(topic, log_time=t_ns, data=json.dumps(data).encode(), sequence=seq)
        writer.finish()
    return truth


def test_the_truth_topics_of_an_mcap_log_reach_the_report(drive, tmp_path, capsys):
    log = tmp_path / "truth.mcap"
    expected = _with_truth_topics(drive, log)
    truth, problem = estimate_cli._truth_from_mcap(log)
    assert problem is None
    assert set(truth) == set(expected) == {"FL", "FR", "RL", "RR"}
    for wheel, cols in expected.items():
        assert cols["t_s"].size > 100
        np.testing.assert_allclose(truth[wheel]["t_s"], cols["t_s"], rtol=0, atol=1e-6)
        for c in COLUMNS[2:]:
            np.testing.assert_array_equal(truth[wheel][c], cols[c])
    capsys.readouterr()
    _estimate(log, drive[1], tmp_path / "est.csv")
    err = capsys.readouterr().err
    assert err.count(" deg: ") >= 4  # the accuracy bands against the truth, per wheel


def test_only_the_topics_asked_for_are_read(drive, tmp_path):
    log = tmp_path / "truth.mcap"
    _with_truth_topics(drive, log)
    every = list(read_records(log))
    some = list(read_records(log, topic_prefix=TRUTH_PREFIX))
    assert some == [r for r in every if r.topic.startswith(TRUTH_PREFIX)]
    assert 0 < len(some) < len(every)


def test_a_malformed_truth_record_is_one_line_after_the_output(drive, tmp_path, capsys):
    """A /truth record without its mu: the estimate is written, the truth before it kept,
    and one line names the log and the record's time (exit 1, damaged input)."""
    log = tmp_path / "bad-truth.mcap"
    _with_truth_topics(drive, log, drop="mu")
    truth, problem = estimate_cli._truth_from_mcap(log)
    assert problem is not None and problem.startswith(f"{log}: a malformed truth record on /truth/")
    assert "KeyError: 'mu'" in problem and " at log time " in problem
    assert truth and all(cols["t_s"].size > 0 for cols in truth.values())
    capsys.readouterr()
    out = tmp_path / "est.csv"
    rc = main(["estimate", str(log), "--config", str(drive[1]), "-o", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1 and out.stat().st_size > 0, err
    assert sum("malformed truth record" in line for line in err.splitlines()) == 1, err
    assert "Traceback" not in err
