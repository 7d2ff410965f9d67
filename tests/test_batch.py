"""``tiremu batch`` on a Dask cluster (two worker processes, started once for the module):
the acceptance of docs/campaign.md, read back with pyarrow.dataset, pandas and DuckDB."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import duckdb
import pandas as pd
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from tiremu.cli import main
from tiremu.daemon.config import DEFAULT_CONFIG
from tiremu.dbc import reference_dbc_path
from tiremu.replay import batch, dataset
from tiremu.replay.estimate_table import COLUMNS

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
