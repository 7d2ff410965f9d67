"""The committed golden recording (tests/data/golden/, made by tests/golden_drive.py).

Offline estimation over the service's own recording must give back, byte for byte, the
frames the service sent then. Refactors keep this true; a change of behaviour regenerates
the recording in a commit of its own (``python -m tests.golden_drive tests/data/golden``).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tiremu.cli import main
from tiremu.daemon.config import load_config
from tiremu.replay.mcap_reader import attachments, read_records
from tiremu.replay.offline import iter_recording, replay_recording

GOLDEN = Path(__file__).parent / "data" / "golden"
RECORDING = GOLDEN / "golden.mcap"


def _sent() -> list[tuple[int, bytes]]:
    out = []
    for line in (GOLDEN / "sent.log").read_text().split():
        frame_id, data = line.split("#")
        out.append((int(frame_id, 16), bytes.fromhex(data)))
    return out


def test_the_golden_drive_reaches_every_quality_a_bus_can_cause():
    run = json.loads((GOLDEN / "run.json").read_text())
    assert set(run["qualities"]) == {
        "INITIALISING",
        "VALID",
        "FULL_SLIDING",
        "HELD_LOW_EXCITATION",
        "HELD_INPUT_TIMEOUT",
        "HELD_INPUT_INVALID",
        "BUS_FAULT",
        "NOT_AVAILABLE",
    }


def test_offline_estimation_reproduces_the_golden_frames(tmp_path):
    for a in attachments(RECORDING):
        (tmp_path / Path(a.name).name).write_bytes(a.data)
    (config,) = tmp_path.glob("*.toml")
    result = replay_recording(read_records(RECORDING), load_config(config, check_permissions=False))
    expected = _sent()
    assert result.dropped_records == 0
    assert result.recorded_tx == expected
    assert result.sent == expected


@pytest.mark.parametrize("part_ticks", [1, 7, 100])
def test_the_recording_replayed_in_parts_is_the_whole(tmp_path, part_ticks):
    """iter_recording's parts (what tiremu estimate keeps of a recording at a time), joined,
    are the golden run: its rows, inputs, frames and counts."""
    for a in attachments(RECORDING):
        (tmp_path / Path(a.name).name).write_bytes(a.data)
    (config_path,) = tmp_path.glob("*.toml")
    config = load_config(config_path, check_permissions=False)
    whole = replay_recording(read_records(RECORDING), config, inputs=True)
    parts = list(
        iter_recording(read_records(RECORDING), config, inputs=True, part_ticks=part_ticks)
    )
    assert len(parts) == -(-whole.ticks // part_ticks)
    assert all(p.ticks == part_ticks for p in parts[:-1])
    assert [r for p in parts for r in p.rows] == whole.rows
    assert [i for p in parts for i in p.inputs] == whole.inputs and whole.inputs
    assert [f for p in parts for f in p.sent] == whole.sent == _sent()
    assert [f for p in parts for f in p.recorded_tx] == whole.recorded_tx == _sent()
    assert sum(p.frames for p in parts) == whole.frames > 0
    for count in ("dropped_records", "unknown_bus_frames", "skipped_ticks", "gaps"):
        assert sum(getattr(p, count) for p in parts) == getattr(whole, count), count


def test_a_damaged_recording_replayed_in_parts_counts_its_gaps_once(tmp_path):
    """Records lost inside the recording (a sequence gap) are counted once, in the part
    they fall in, whatever the part size."""
    for a in attachments(RECORDING):
        (tmp_path / Path(a.name).name).write_bytes(a.data)
    (config_path,) = tmp_path.glob("*.toml")
    config = load_config(config_path, check_permissions=False)
    records = list(read_records(RECORDING))
    kept = records[:200] + records[260:900] + records[905:]  # two gaps: 60 and 5 records
    whole = replay_recording(iter(kept), config)
    assert whole.dropped_records == 65
    for part_ticks in (1, 7, 50):
        parts = list(iter_recording(iter(kept), config, part_ticks=part_ticks))
        assert sum(p.dropped_records for p in parts) == 65
        assert [r for p in parts for r in p.rows] == whole.rows


def test_tiremu_estimate_says_the_golden_frames_are_identical(tmp_path, capsys):
    assert main(["estimate", str(RECORDING), "-o", str(tmp_path / "est.csv")]) == 0
    err = capsys.readouterr().err
    assert f"output frames: {len(_sent())}, identical to" in err


@pytest.mark.parametrize("name", ["golden.mcap", "sent.log", "run.json", "tiremu.toml"])
def test_the_golden_files_are_committed(name):
    assert (GOLDEN / name).is_file()
