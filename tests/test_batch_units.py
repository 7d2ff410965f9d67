"""tiremu batch without a cluster: segmented replay from checkpoints, the estimate table,
the manifest, planning and the dataset's commits (docs/campaign.md)."""

from __future__ import annotations

import itertools
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tiremu.cli import main
from tiremu.common.version import __version__
from tiremu.daemon.config import DEFAULT_CONFIG, load_config
from tiremu.daemon.schema import ConfigError
from tiremu.replay import dataset
from tiremu.replay.batch import LogJob, plan, run_segment
from tiremu.replay.estimate_table import arrow_table, estimate_columns
from tiremu.replay.io import read_log, write_log
from tiremu.replay.manifest import DEFAULT_MANIFEST, VehicleEntry, load_manifest
from tiremu.replay.offline import finish, replay_log, replay_segment


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 1.2 s drive with a 20 s silence in the middle (ticks skipped there)."""
    d = tmp_path_factory.mktemp("drive")
    plain = d / "plain.log"
    assert main(["feed", "-o", str(plain), "--duration", "1.2"]) == 0
    frames = list(read_log(plain))
    half = len(frames) // 2
    shifted = [
        (f.t_s + (20.0 if i >= half else 0.0), f.channel, f.msg) for i, f in enumerate(frames)
    ]
    for t, _, m in shifted:
        m.timestamp = t
    log = d / "gap.log"
    write_log(log, [m for _, _, m in shifted])
    return log


def _frames(log: Path) -> list[tuple[float, str | None, object]]:
    return [(f.t_s, f.channel, f.msg) for f in read_log(log)]


def _rows(result):
    return [(r.t_ns, r.wheel, r.fields) for r in result.rows]


def test_segments_from_checkpoints_equal_the_unsplit_replay(drive):
    """Cut anywhere (first frame, in the gap, the last frame), each segment from the pickled
    checkpoint of the one before: the rows and frames sent are replay_log's."""
    config = load_config(DEFAULT_CONFIG)
    frames = _frames(drive)
    whole = replay_log(frames, config)
    assert whole.skipped_ticks > 0  # the gap is skipped, so the cut crosses that state too
    n = len(frames)
    rng = np.random.default_rng(7)
    cuts = sorted({0, 1, n // 2, n // 2 + 1, n - 1, n, *rng.integers(2, n - 2, 4).tolist()})
    rows, sent, ticks, skipped, state = [], [], 0, 0, None
    for a, b in itertools.pairwise(cuts):
        part, state = replay_segment(iter(frames[a:b]), config, state)
        if b == n:
            finish(part, state)
        state = pickle.loads(pickle.dumps(state))
        assert state.frames == b
        rows += _rows(part)
        sent += part.sent
        ticks += part.ticks
        skipped += part.skipped_ticks
    assert rows == _rows(whole)
    assert sent == whole.sent
    assert (ticks, skipped) == (whole.ticks, whole.skipped_ticks)


def test_a_segment_leaves_its_start_checkpoint_unchanged(drive):
    config = load_config(DEFAULT_CONFIG)
    frames = _frames(drive)
    _, state = replay_segment(frames[:500], config, None)
    before = pickle.dumps(state)
    first, _ = replay_segment(frames[500:900], config, state)
    again, _ = replay_segment(frames[500:900], config, state)
    assert pickle.dumps(state) == before
    assert _rows(first) == _rows(again)


def test_estimate_table_is_tiremu_estimates_parquet(drive, tmp_path):
    out = tmp_path / "e.parquet"
    assert main(["estimate", str(drive), "-o", str(out)]) == 0
    ours = arrow_table(estimate_columns(replay_log(_frames(drive), load_config(DEFAULT_CONFIG))))
    theirs = pq.read_table(out)
    assert ours.schema == theirs.schema
    pd.testing.assert_frame_equal(ours.to_pandas(), theirs.to_pandas())


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_manifest_toml_and_csv_say_the_same(tmp_path):
    cfg = tmp_path / "car.toml"
    cfg.write_bytes(DEFAULT_CONFIG.read_bytes())
    toml = _write(
        tmp_path / "m.toml",
        '[[vehicle]]\nvehicle = "a"\nlogs = ["a/*.log", "x_*"]\nconfig = "car.toml"\n\n'
        '[[vehicle]]\nvehicle = "b"\n',
    )
    csv = _write(tmp_path / "m.csv", "vehicle,logs,config\na,a/*.log;x_*,car.toml\nb,,\n")
    for m in (load_manifest(toml), load_manifest(csv)):
        assert [e.vehicle for e in m.entries] == ["a", "b"]
        assert m.entries[0] == VehicleEntry("a", ("a/*.log", "x_*"), cfg)
        assert m.entry_for(tmp_path / "a" / "r.log").vehicle == "a"
        assert m.entry_for(Path("/elsewhere/x_1.blf")).vehicle == "a"  # by file name
        assert m.entry_for(tmp_path / "b" / "r.log").vehicle == "b"  # the catch-all


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            '[[vehicle]]\nvehicle = "a"\ncolour = "red"\n',
            "m.toml: vehicle[0]: unknown key 'colour'",
        ),
        ('[[vehicle]]\nvehicle = "a"\nconfig = "nope.toml"\n', "m.toml: vehicle[0]: "),
        ("[[vehicle]]\nlogs = [1]\n", "m.toml: vehicle[0]: vehicle: expected a name"),
        ("vehicle = 3\n", "m.toml: vehicle: expected [[vehicle]] tables"),
        ("[[vehicle\n", "m.toml: not valid TOML"),
    ],
)
def test_a_bad_manifest_is_one_line_naming_file_and_entry(tmp_path, text, message):
    with pytest.raises(ConfigError) as err:
        load_manifest(_write(tmp_path / "m.toml", text))
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_plan_finds_logs_but_not_truth_or_the_dataset(tmp_path):
    (tmp_path / "a").mkdir()
    for name in ("a/r1.log", "a/r1.truth.csv", "a/notes.txt", "r2.blf", "ds/x.log"):
        (tmp_path / name).parent.mkdir(exist_ok=True)
        (tmp_path / name).write_text("")
    jobs, unmatched = plan([str(tmp_path), str(tmp_path / "a" / "*.log")], DEFAULT_MANIFEST,
                           tmp_path / "ds", ["estimates"])  # fmt: skip
    assert sorted(j.path.name for j in jobs) == ["r1.log", "r2.blf"]  # each once
    assert unmatched == []
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "r1.log").write_text("")
    with pytest.raises(ValueError, match="same vehicle 'default' and file name"):
        plan([str(tmp_path / "a"), str(tmp_path / "b")], DEFAULT_MANIFEST, tmp_path / "ds",
             ["estimates"])  # fmt: skip
    with pytest.raises(ValueError, match=r"nothing\.log: no such file"):
        plan([str(tmp_path / "nothing.log")], DEFAULT_MANIFEST, tmp_path / "ds", ["estimates"])


def test_commit_replaces_an_older_output_and_the_marker_comes_last(tmp_path):
    job = LogJob(tmp_path / "r.log", DEFAULT_MANIFEST.entries[0], tmp_path / "ds", "estimates")
    key, root = job.key, job.root
    table = pa.table({"t_s": [0.0, 0.01]})
    for date, run in (("2026-01-01", "one"), ("2026-01-02", "two")):
        staged = dataset.reset_staging(root, "estimates", key, run)
        dataset.write_part(staged, 0, table)
        part = dataset.partition("estimates", "default", date, "r.log")
        dataset.commit(root, "estimates", key, run, {"partition": part, "input_sha256": "i",
                                                     "config_sha256": "c"})  # fmt: skip
    assert not (root / "estimates/vehicle=default/date=2026-01-01").exists()
    assert pq.read_table(root / part).num_rows == 2
    assert dataset.read_marker(root, "estimates", key)["tiremu_version"] == __version__
    assert dataset.is_done(root, "estimates", key, "i", "c")
    assert not dataset.is_done(root, "estimates", key, "i", "other config")
    (root / part / "part-00000.parquet").unlink()
    (root / part).rmdir()
    assert not dataset.is_done(root, "estimates", key, "i", "c")  # output gone: redo


def test_batch_help_does_not_import_dask():
    code = (
        "import sys; from tiremu.cli import main\n"
        "try:\n    main(['batch', '--help'])\nexcept SystemExit:\n    pass\n"
        "print(sorted(m for m in ('dask', 'distributed', 'pyarrow') if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "usage: tiremu batch" in r.stdout
    assert r.stdout.strip().splitlines()[-1] == "[]"


def test_batch_usage_errors_are_one_line(tmp_path, capsys):
    (tmp_path / "m.toml").write_text("[[vehicle]]\nvehicle = 1\n")
    cases = [
        (["batch", str(tmp_path)], "give the logs and -o DATASET"),
        (["batch", str(tmp_path / "none.log"), "-o", str(tmp_path / "ds")], "none.log: no such"),
        (["batch", str(tmp_path), "-o", str(tmp_path / "ds"), "--manifest",
          str(tmp_path / "m.toml")], "m.toml: vehicle[0]: vehicle: expected a name"),
        (["batch", "--report-only", str(tmp_path)], "not a tiremu batch dataset"),
    ]  # fmt: skip
    for args, message in cases:
        assert main(args) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err


def test_a_recording_is_replayed_as_tiremu_estimate_does(tmp_path):
    """The golden recording (its attached config, its wall clock): one task, the rows of
    `tiremu estimate`, dated by the recording's start event."""
    golden = Path(__file__).parent / "data" / "golden" / "golden.mcap"
    job = LogJob(golden, DEFAULT_MANIFEST.entries[0], tmp_path / "ds", "estimates")
    out = run_segment(job, 0, None)
    assert (out.status, out.error) == ("done", None)
    assert out.date > "2020"
    ref = tmp_path / "ref.parquet"
    assert main(["estimate", str(golden), "-o", str(ref)]) == 0
    part = pq.read_table(dataset.staging_dir(job.root, job.kind, job.key, job.run))
    assert part.column("wall_time").type == pa.timestamp("us", "UTC")
    pd.testing.assert_frame_equal(
        part.drop_columns(["wall_time"]).to_pandas(), pq.read_table(ref).to_pandas()
    )
