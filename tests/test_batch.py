"""``tiremu batch`` on a Dask cluster (two worker processes, started once for the module):
the acceptance of docs/campaign.md, read back with pyarrow.dataset, pandas and DuckDB; every
log format; what the user sees on stderr."""

from __future__ import annotations

import importlib.util
import os
import re
import select
import shutil
import sys
import urllib.parse
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import can
import duckdb
import pandas as pd
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from tiremu.cli import main
from tiremu.daemon.config import DEFAULT_CONFIG
from tiremu.dbc import reference_dbc_path
from tiremu.replay import batch, dataset
from tiremu.replay.batch_cli import BAR_WIDTH
from tiremu.replay.estimate_table import COLUMNS
from tiremu.replay.io import SUPPORTED, read_log, write_log

pytestmark = pytest.mark.slow

SCENARIOS = {"a": ("skid_pad", "sine_steer"), "b": ("friction_change", "dry_wet_icy")}
# a 1 s sine steer reaches the conditioning gate (|Fy| >= 0.59 mu Fz, docs/excitation.md)
# only with more than the default 5 m/s^2
SETTINGS = {"sine_steer": ["--set", "ay_amplitude=8"]}
ESTIMATE_COLUMNS = list(COLUMNS)  # tiremu estimate's columns


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    with batch.dask_client(None, 2, None) as client:
        yield client.scheduler.address


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """logs/{a,b}/ with two scenarios each (vehicle a: default config; b: its own copy of
    it), a truncated log, a garbage file, and the manifest."""
    d = tmp_path_factory.mktemp("campaign")
    for vehicle, scenarios in SCENARIOS.items():
        (d / "logs" / vehicle).mkdir(parents=True)
        for seed, s in enumerate(scenarios):
            log = d / "logs" / vehicle / f"{s}.log"
            assert main(["feed", "-o", str(log), "--scenario", s, "--duration", "1",
                         "--seed", str(seed), *SETTINGS.get(s, [])]) == 0  # fmt: skip
    whole = (d / "logs" / "a" / "skid_pad.log").read_bytes()
    (d / "logs" / "b" / "cut.log").write_bytes(whole[: len(whole) // 2].rstrip(b"\n")[:-3])
    (d / "logs" / "a" / "garbage.log").write_bytes(bytes(range(256)) * 8)
    shutil.copyfile(DEFAULT_CONFIG, d / "b.toml")
    (d / "manifest.toml").write_text(
        '[[vehicle]]\nvehicle = "car-a"\nlogs = ["logs/a/*"]\n\n'
        '[[vehicle]]\nvehicle = "car-b"\nlogs = ["logs/b/*"]\nconfig = "b.toml"\n'
    )
    return d


def _batch(campaign: Path, scheduler: str, out: Path, *extra: str) -> int:
    args = ["batch", str(campaign / "logs"), "-o", str(out), "--manifest",
            str(campaign / "manifest.toml"), "--scheduler", scheduler, *extra]  # fmt: skip
    return main(args)


@pytest.fixture(scope="module")
def first_run(campaign: Path, scheduler: str) -> tuple[Path, int]:
    """The campaign, logs split into segments of 700 frames, estimated and decoded."""
    out = campaign / "ds"
    return out, _batch(
        campaign, scheduler, out, "--segment-frames", "700", "--estimate", "--decode"
    )


def _estimates(root: Path) -> pd.DataFrame:
    return ds.dataset(root / "estimates", partitioning="hive").to_table().to_pandas()


def test_the_bad_files_are_reported_and_the_rest_written(first_run, capsys):
    out, status = first_run
    assert status == 1
    df = _estimates(out)
    assert sorted(df.groupby(["vehicle", "log"]).groups) == [
        ("car-a", "sine_steer.log"), ("car-a", "skid_pad.log"),
        ("car-b", "dry_wet_icy.log"), ("car-b", "friction_change.log"),
    ]  # fmt: skip
    assert list(df.columns) == [*ESTIMATE_COLUMNS, "wall_time", "vehicle", "date", "log"]
    assert not df.duplicated(["vehicle", "log", "wheel", "t_s"]).any()
    _, failed = dataset.markers(out, "estimates")
    reasons = {Path(f["source"]).name: f["error"] for f in failed}
    assert "truncated" in reasons["cut.log"] and "line" in reasons["cut.log"]
    assert "garbage.log" in reasons["garbage.log"] and "line 1" in reasons["garbage.log"]
    summary = pq.read_table(out / "report" / "summary.parquet").to_pandas()
    assert set(summary.loc[summary.error.notna(), "log"]) == {"cut.log", "garbage.log"}
    whole = summary[summary.error.isna() & summary.surface_mu.isna()]
    assert len(whole) == 4 and (whole.frames > 0).all()
    shares = whole.filter(like="share_").sum(axis=1)
    assert shares.to_numpy() == pytest.approx(1.0)  # every tick in one quality state
    surfaces = summary[summary.log == "dry_wet_icy.log"].surface_mu.dropna()
    assert surfaces.size >= 1  # from its .truth.csv
    report = (out / "report" / "report.md").read_text()
    assert "## Failed logs" in report and "cut.log" in report
    assert (out / "report" / "mu_by_vehicle.png").stat().st_size > 0


def test_each_log_equals_tiremu_estimate_row_for_row(first_run, campaign, tmp_path):
    """Every log was split into segments (700 frames): the parts together are the
    unsplit `tiremu estimate` output."""
    out, _ = first_run
    df = _estimates(out)
    for vehicle, scenarios in SCENARIOS.items():
        for s in scenarios:
            log = campaign / "logs" / vehicle / f"{s}.log"
            ref = tmp_path / f"{s}.parquet"
            assert main(["estimate", str(log), "-o", str(ref)]) == 0
            mine = df[(df.vehicle == f"car-{vehicle}") & (df.log == log.name)]
            assert len(list((out / mine.iloc[0:1].pipe(_partition)).glob("part-*"))) > 1
            got = mine[ESTIMATE_COLUMNS].reset_index(drop=True)
            pd.testing.assert_frame_equal(got, pq.read_table(ref).to_pandas())


def _partition(row: pd.DataFrame) -> str:
    r = row.iloc[0]
    return dataset.partition("estimates", r.vehicle, r.date, r.log)


def test_duckdb_and_pandas_agree_on_mu_per_vehicle(first_run):
    out, _ = first_run
    glob = str(out / "estimates" / "**" / "*.parquet")
    got = duckdb.sql(
        f"SELECT vehicle, avg(mu) AS mu FROM read_parquet('{glob}', hive_partitioning = true) "
        "WHERE quality = 'VALID' GROUP BY vehicle ORDER BY vehicle"
    ).fetchall()
    df = _estimates(out)
    expected = df[df.quality == "VALID"].groupby("vehicle", observed=True).mu.mean()
    assert [v for v, _ in got] == ["car-a", "car-b"]
    assert [m for _, m in got] == pytest.approx(expected.tolist(), rel=1e-12)


def test_decoded_dataset_has_every_good_log(first_run, campaign, tmp_path):
    out, _ = first_run
    decoded = ds.dataset(out / "decoded", partitioning="hive").to_table().to_pandas()
    assert decoded.groupby("log").size().size == 4
    ref = tmp_path / "d.parquet"
    log = campaign / "logs" / "a" / "skid_pad.log"
    assert main(["decode", str(log), "--dbc", str(reference_dbc_path()), "-o", str(ref)]) == 0
    mine = decoded[decoded.log == "skid_pad.log"]
    assert len(mine) == pq.read_table(ref).num_rows


def test_a_second_run_skips_what_is_done_and_force_redoes_it(
    first_run, campaign, scheduler, capsys
):
    out, _ = first_run
    marker = out / "_markers" / "estimates" / "car-a--skid_pad.log.json"
    before = marker.stat().st_mtime_ns
    capsys.readouterr()
    assert _batch(campaign, scheduler, out) == 1  # the two bad files fail again
    err = capsys.readouterr().err
    assert "6 logs: 0 done, 4 skipped, 2 failed" in err
    assert marker.stat().st_mtime_ns == before
    one = str(campaign / "logs" / "a" / "skid_pad.log")
    args = ["batch", one, "-o", str(out), "--manifest", str(campaign / "manifest.toml"),
            "--scheduler", scheduler, "--force"]  # fmt: skip
    assert main(args) == 0
    assert "1 logs: 1 done, 0 skipped, 0 failed" in capsys.readouterr().err
    assert marker.stat().st_mtime_ns > before


def test_an_interrupted_run_is_completed_without_duplicates(first_run, campaign, scheduler):
    """What a kill can leave: staged parts of a log never committed, a committed log
    whose marker was not written yet, a log not started. The re-run completes them."""
    out, _ = first_run
    work = campaign / "killed"
    shutil.copytree(out, work)
    shutil.rmtree(work / "report")
    m = work / "_markers" / "estimates"
    (m / "car-a--skid_pad.log.json").unlink()  # committed, marker not yet written
    done = dataset.read_marker(out, "estimates", "car-b--dry_wet_icy.log")
    shutil.rmtree(work / done["partition"])  # staged only: parts in _staging
    (m / "car-b--dry_wet_icy.log.json").unlink()
    staged = dataset.reset_staging(work, "estimates", "car-b--dry_wet_icy.log", "killed")
    shutil.copyfile(next((out / done["partition"]).glob("part-*")), staged / "part-00000.parquet")
    (m / "car-a--sine_steer.log.json").unlink()  # not started
    shutil.rmtree(
        work / dataset.read_marker(out, "estimates", "car-a--sine_steer.log")["partition"]
    )
    assert _batch(campaign, scheduler, work) == 1
    again, first = _estimates(work), _estimates(out)
    assert not again.duplicated(["vehicle", "log", "wheel", "t_s"]).any()
    key = ["vehicle", "log", "wheel", "t_s"]
    cols = [*ESTIMATE_COLUMNS, "vehicle", "log"]
    pd.testing.assert_frame_equal(
        again.sort_values(key)[cols].reset_index(drop=True),
        first.sort_values(key)[cols].reset_index(drop=True),
    )


def test_report_only_rewrites_the_report(first_run, capsys):
    out, _ = first_run
    (out / "report" / "report.md").unlink()
    assert main(["batch", "--report-only", str(out)]) == 0
    assert "4 logs estimated, 2 failed" in (out / "report" / "report.md").read_text()
    assert main(["batch", "--report-only", str(out / "estimates")]) == 2
    assert "not a tiremu batch dataset" in capsys.readouterr().err


# --- every log format ---------------------------------------------------------------


@pytest.fixture(scope="module")
def formats(tmp_path_factory: pytest.TempPathFactory, scheduler: str) -> tuple[Path, Path]:
    """One 1 s drive written in every format tiremu reads (MF4 by python-can's writer, the
    others by tiremu's), run through `tiremu batch` in segments of 500 frames."""
    d = tmp_path_factory.mktemp("formats")
    drive = d / "drive.log"
    assert main(["feed", "-o", str(drive), "--scenario", "sine_steer", "--duration", "1",
                 *SETTINGS["sine_steer"]]) == 0  # fmt: skip
    frames = [f.msg for f in read_log(drive)]
    logs = d / "logs"
    logs.mkdir()
    for ext in SUPPORTED:
        log = logs / f"drive{ext}"
        if ext != ".mf4":
            assert write_log(log, frames) == len(frames)
        elif importlib.util.find_spec("asammdf") is not None:
            with can.io.MF4Writer(str(log)) as writer:
                for m in frames:
                    writer.on_message_received(m)
    out = d / "ds"
    args = ["batch", str(logs), "-o", str(out), "--scheduler", scheduler,
            "--segment-frames", "500"]  # fmt: skip
    assert main(args) == 0
    return logs, out


@pytest.mark.parametrize("ext", SUPPORTED)
def test_every_format_gives_tiremu_estimates_rows(formats, ext, tmp_path):
    """Each format's log, read in three segments, is `tiremu estimate` of it row for row."""
    if ext == ".mf4":
        pytest.importorskip("asammdf", reason="MF4 needs the mf4 extra")
    logs, out = formats
    log = logs / f"drive{ext}"
    ref = tmp_path / "ref.parquet"
    assert main(["estimate", str(log), "-o", str(ref)]) == 0
    expected = pq.read_table(ref).to_pandas()
    assert (expected.quality == "VALID").sum() > 20  # the drive was estimated, not dropped
    marker = dataset.read_marker(out, "estimates", dataset.log_key("default", log.name))
    assert marker["segments"] == 3
    part = out / marker["partition"]
    got = ds.dataset(part).to_table().to_pandas()
    pd.testing.assert_frame_equal(got[ESTIMATE_COLUMNS], expected)


# --- what the user sees on stderr ---------------------------------------------------

# "tiremu batch: 2/3 done /x/a.log (1,234 frames/s, ETA 3 s)"
LOG_LINE = re.compile(
    r"tiremu batch: (\d+)/(\d+) (\w+) (\S+) \(([\d,]+) frames/s, ETA (\S+)( s)?\)"
)
# "[######------] 2/3 logs, 1,234 frames/s, ETA 3 s "
BAR = re.compile(r"\[(#*)(-*)\] (\d+)/(\d+) logs, ([\d,]+) frames/s, ETA (\S+)( s)? ")
SUMMARY = re.compile(
    r"tiremu batch: (\d+) logs: (\d+) done, (\d+) skipped, (\d+) failed in [\d.]+ s "
    r"\(([\d,]+) frames\); dataset (\S+), report (\S+)"
)


@pytest.fixture(scope="module")
def small(campaign: Path) -> tuple[list[str], dict[str, int]]:
    """Vehicle a's logs (two drives of two segments of 700 frames each, a garbage file):
    the batch arguments but -o, and each good log's frame count."""
    logs = campaign / "logs" / "a"
    frames = {p.name: sum(1 for _ in read_log(p)) for p in logs.glob("s*.log")}
    assert sorted(frames) == ["sine_steer.log", "skid_pad.log"]
    assert all(700 < n <= 1400 for n in frames.values())  # two segments each
    return ["batch", str(logs), "--segment-frames", "700"], frames


def _check_summary(line: str, counts: tuple[int, int, int], frames: int, out: Path) -> None:
    m = SUMMARY.fullmatch(line)
    assert m is not None, line
    assert tuple(int(x) for x in m.group(2, 3, 4)) == counts
    assert int(m.group(1)) == sum(counts)
    assert int(m.group(5).replace(",", "")) == frames
    assert (m.group(6), m.group(7)) == (str(out), str(out / "report" / "report.md"))


def _dashboard_line(line: str) -> None:
    """The scheduler's dashboard address: the loopback interface (the test cluster's)."""
    assert re.fullmatch(r"tiremu batch: dashboard http://127\.0\.0\.1:\d+/status", line), line


def test_progress_is_a_line_per_log_when_not_a_terminal(small, scheduler, tmp_path, capsys):
    args, frames = small
    out = tmp_path / "ds"
    assert main([*args, "-o", str(out), "--scheduler", scheduler]) == 1  # the garbage file
    lines = capsys.readouterr().err.splitlines()
    assert "\r" not in "".join(lines)  # no bar redrawn in place
    _dashboard_line(lines[0])
    logs = [LOG_LINE.fullmatch(line) for line in lines[1:4]]
    assert all(logs), lines
    assert [(int(m[1]), int(m[2])) for m in logs] == [(1, 3), (2, 3), (3, 3)]
    status = {Path(m[4]).name: m[3] for m in logs}
    assert status == {"skid_pad.log": "done", "sine_steer.log": "done", "garbage.log": "failed"}
    for m in logs:  # the rate of the frames estimated so far; the time left, known by then
        assert m[3] == "failed" or int(m[5].replace(",", "")) > 0
        assert m[6] != "?" and m[7] == " s"
    assert logs[-1][6] == "0"
    _check_summary(lines[4], (2, 0, 1), sum(frames.values()), out)
    assert lines[5].startswith("tiremu batch: failed: ") and "garbage.log" in lines[5]
    assert len(lines) == 6


def _at_a_terminal(args: list[str], monkeypatch: pytest.MonkeyPatch) -> tuple[int, str, list[str]]:
    """``main(args)`` with stderr a terminal (a pty, line-buffered as Python's stderr):
    the status, all that the terminal received, and what it had received by the end of
    each segment's progress update (so while the batch still ran)."""
    master, slave = os.openpty()
    received = bytearray()

    def drain() -> str:
        while select.select([master], [], [], 0)[0]:
            received.extend(os.read(master, 65536))
        return received.decode().replace("\r\n", "\n")  # the terminal's newline is \r\n

    seen: list[str] = []
    run_jobs = batch.run_jobs

    def watched(client, jobs, on_segment=None):
        def each(out, progress):
            on_segment(out, progress)
            seen.append(drain())

        return run_jobs(client, jobs, None if on_segment is None else each)

    with monkeypatch.context() as patch, os.fdopen(slave, "w", buffering=1) as tty:
        patch.setattr(batch, "run_jobs", watched)
        patch.setattr(sys, "stderr", tty)
        status = main(args)
        tty.flush()
        text = drain()
    os.close(master)
    return status, text, seen


def test_progress_is_a_bar_at_a_terminal(small, scheduler, tmp_path, monkeypatch):
    """One redraw per finished segment (five: two logs of two, the garbage file), each
    on the terminal as it happens; the bar's fill is the share of the logs done."""
    args, frames = small
    out = tmp_path / "ds"
    status, text, seen = _at_a_terminal([*args, "-o", str(out), "--scheduler", scheduler],
                                        monkeypatch)  # fmt: skip
    assert status == 1
    head, rest = text.split("\n", 1)
    _dashboard_line(head)
    bar, rest = rest.split("\n", 1)
    draws = bar.split("\r")
    assert draws[0] == ""  # each redraw starts at the line's start
    bars = [BAR.fullmatch(d) for d in draws[1:]]
    assert len(bars) == 5 and all(bars), draws
    done = [int(m[3]) for m in bars]
    assert done == sorted(done) and done[-1] == 3 and all(int(m[4]) == 3 for m in bars)
    for m, n in zip(bars, done, strict=True):
        assert (len(m[1]), len(m[1]) + len(m[2])) == (round(BAR_WIDTH * n / 3), BAR_WIDTH)
    assert bars[-1][6] == "0"
    assert int(bars[-1][5].replace(",", "")) > 0
    for k, so_far in enumerate(seen):  # the terminal had redraw k when segment k was done
        assert so_far.count("\r") == k + 1 and so_far.endswith(draws[k + 1])
    summary, failed, end = rest.split("\n")
    _check_summary(summary, (2, 0, 1), sum(frames.values()), out)
    assert failed.startswith("tiremu batch: failed: ") and "garbage.log" in failed
    assert end == "" and "/3 done" not in text  # no per-log lines


def test_quiet_shows_no_progress_only_the_dashboard_and_the_summary(
    small, scheduler, tmp_path, monkeypatch
):
    """At a terminal, over logs done already (each a skipped outcome, which the bar shows
    without --quiet), and on the fresh ones."""
    args, frames = small
    out = tmp_path / "ds"
    assert main([*args, "-o", str(out), "--scheduler", scheduler]) == 1
    for counts, total in (((0, 2, 1), 0), ((2, 0, 1), sum(frames.values()))):
        if counts[0]:
            shutil.rmtree(out)
        status, text, seen = _at_a_terminal(
            [*args, "-o", str(out), "--scheduler", scheduler, "--quiet"], monkeypatch
        )
        assert status == 1 and seen == []
        lines = text.split("\n")
        assert "\r" not in text and len(lines) == 4 and lines[3] == "", lines
        _dashboard_line(lines[0])
        _check_summary(lines[1], counts, total, out)
        assert lines[2].startswith("tiremu batch: failed: ") and "garbage.log" in lines[2]


def test_the_dashboard_serves_on_the_loopback_interface_only():
    """The local cluster's dashboard answers HTTP at the printed address, which is the
    loopback interface: a test vehicle's network does not see it."""
    with batch.dask_client(None, 1, "127.0.0.1:0") as client:
        link = client.dashboard_link
        host = urllib.parse.urlsplit(link).hostname
        assert host == "127.0.0.1", link
        with urllib.request.urlopen(link, timeout=30) as page:
            assert page.status == 200 and b"Dask" in page.read()


def test_a_local_cluster_prints_its_dashboard(small, tmp_path, capsys):
    """Without --scheduler: a local cluster of one worker, its dashboard on the loopback
    interface, or why there is none."""
    args, frames = small
    out = tmp_path / "ds"
    assert main([*args, "-o", str(out), "--workers", "1"]) == 1
    lines = capsys.readouterr().err.splitlines()
    _dashboard_line(lines[0])
    assert len(lines) == 6 and all(LOG_LINE.fullmatch(line) for line in lines[1:4]), lines
    _check_summary(lines[4], (2, 0, 1), sum(frames.values()), out)
    assert main([*args, "-o", str(out), "--workers", "1", "--dashboard", "none", "-q"]) == 1
    lines = capsys.readouterr().err.splitlines()
    assert lines[0] == "tiremu batch: dashboard off"
    _check_summary(lines[1], (0, 2, 1), 0, out)
