"""The recording directory's quota (daemon.retention): oldest finished recordings first,
never the segment being written nor an unfinished one; every deletion logged."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import can
import pytest

from tests.daemon_configs import write_config
from tiremu.daemon.config import load_config
from tiremu.daemon.recording import Recorder
from tiremu.daemon.retention import enforce_quota, recordings
from tiremu.daemon.schema import ConfigError


def _file(directory: Path, name: str, size: int, age_s: int) -> Path:
    path = directory / name
    path.write_bytes(b"x" * size)
    t = 1_700_000_000 - age_s
    os.utime(path, (t, t))
    return path


def test_oldest_finished_first_never_the_one_being_written(tmp_path, caplog):
    old = _file(tmp_path, "a-0000.mcap", 400, age_s=50)
    part = _file(tmp_path, "b-0000.mcap.part", 300, age_s=40)  # a crashed run's
    mid = _file(tmp_path, "c-0000.mcap", 400, age_s=30)
    new = _file(tmp_path, "c-0001.mcap", 400, age_s=20)
    writing = _file(tmp_path, "c-0002.mcap.part", 5000, age_s=0)
    _file(tmp_path, "notes.txt", 10_000, age_s=60)  # not a recording
    with caplog.at_level(logging.INFO, "tiremu.recording"):
        deleted = enforce_quota(tmp_path, quota_bytes=2000, reserve_bytes=600, writing=writing)
    # 400 + 300 + 400 + 400 + 600 = 2100 > 2000: the oldest finished one goes
    assert deleted == [old]
    assert [p for p, _ in recordings(tmp_path)] == [part, mid, new, writing]
    said = [r.getMessage() for r in caplog.records]
    assert said == [
        "recording: deleted a-0000.mcap (400 bytes, the oldest) to stay under the quota "
        "of 2000 bytes"
    ]


def test_over_the_quota_with_only_unfinished_ones_left_says_so(tmp_path, caplog):
    part = _file(tmp_path, "a-0000.mcap.part", 3000, age_s=50)
    done = _file(tmp_path, "b-0000.mcap", 100, age_s=40)
    writing = _file(tmp_path, "c-0000.mcap.part", 10, age_s=0)
    with caplog.at_level(logging.INFO, "tiremu.recording"):
        deleted = enforce_quota(tmp_path, quota_bytes=1000, reserve_bytes=100, writing=writing)
    assert deleted == [done] and part.exists() and writing.exists()
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "over the quota of 1000 bytes" in warnings[0].getMessage()


def test_a_rotating_recorder_stays_under_its_quota(tmp_path, caplog):
    rotate, chunk = 8192, 1024
    quota = 3 * rotate
    rec = Recorder(
        tmp_path, rotate_bytes=rotate, quota_bytes=quota, chunk_size=chunk, compression="none"
    )
    with caplog.at_level(logging.INFO, "tiremu.recording"):
        rec.start(timeout=60)  # generous: a loaded machine (the timeouts are not the point)
        for k in range(3000):
            msg = can.Message(arbitration_id=0x101, data=k.to_bytes(8, "little"))
            rec.frame("meas", msg, k * 1_000_000, 1_700_000_000_000_000_000 + k * 1_000_000)
        rec.close(timeout=60)
    assert rec.dropped == 0 and rec.error is None
    finished = rec.segments
    assert len(finished) >= 8  # it rotated often
    left = [p for p, _ in recordings(tmp_path)]
    # as the newest opened, the others and room for it (its cap and a chunk) fit the quota
    others = sum(p.stat().st_size for p in left[:-1])
    assert others + rotate + chunk <= quota, (others, quota)
    # the newest segments are kept, the oldest deleted, each deletion logged
    assert left == finished[-len(left) :]
    said = [r.getMessage() for r in caplog.records if "deleted" in r.getMessage()]
    assert [s.split()[2] for s in said] == [p.name for p in finished[: -len(left)]]


def test_a_quota_below_two_segments_is_refused(tmp_path):
    extra = "[recording]\nmax_megabytes = 100\nquota_megabytes = 150\n"
    with pytest.raises(ConfigError, match=r"recording\.quota_megabytes: 150: at least twice"):
        load_config(write_config(tmp_path, extra=extra))
    extra = "[recording]\nmax_megabytes = 100\nquota_megabytes = 200\n"
    assert load_config(write_config(tmp_path, extra=extra)).recording.quota_bytes == 200 * 2**20
