"""A real full disk: a small tmpfs, mounted for one child process in its own user and mount
namespace (``unshare -rm``), under the service's recorder, ``tiremu recover -o``,
``tiremu estimate -o`` and ``tiremu feed -o``. Only the child sees the tmpfs: what is on
it when the child ends is copied out for the test to look at."""

from __future__ import annotations

import functools
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import can
import pytest

from tests.daemon_configs import write_config
from tiremu.cli import main

ROOT = Path(__file__).resolve().parents[1]
CHILD_TIMEOUT_S = 120.0

# The child: mount a tmpfs of $1 bytes at $2, run the command, copy the tmpfs to $3.
_WRAPPER = (
    'mount -t tmpfs -o size="$1",mode=0755 tmpfs "$2" || exit 125; '
    'disk=$2; after=$3; shift 3; "$@"; rc=$?; cp -a "$disk"/. "$after"/ || exit 126; exit $rc'
)


def _logged() -> list[str]:
    """The messages tiremu logs (INFO and up) from now on, in order."""
    logged: list[str] = []

    class Capture(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            logged.append(record.getMessage())

    logging.getLogger("tiremu").addHandler(Capture())
    logging.getLogger("tiremu").setLevel(logging.INFO)
    return logged


@dataclass
class DiskRun:
    """A command's run on a small tmpfs: its result, the mount point, and the tmpfs's
    files when it ended (copied to ``after``)."""

    result: subprocess.CompletedProcess[str]
    disk: Path
    after: Path

    def stderr_lines(self) -> list[str]:
        """stderr's lines; no traceback allowed."""
        assert "Traceback" not in self.result.stderr, self.result.stderr
        return self.result.stderr.strip().splitlines()


@functools.cache
def _cannot_mount() -> str | None:
    """Why a tmpfs cannot be mounted in a user namespace here, or None."""
    if shutil.which("unshare") is None:
        return "no unshare(1) on this machine"
    with tempfile.TemporaryDirectory() as where:
        probe = subprocess.run(
            ["unshare", "-rm", "sh", "-c", 'mount -t tmpfs -o size=4096 tmpfs "$1"', "sh", where],
            capture_output=True,
            text=True,
            timeout=30,
        )
    if probe.returncode != 0:
        return f"cannot mount a tmpfs in a user namespace: {probe.stderr.strip()}"
    return None


def on_tmpfs(tmp_path: Path, size: int, argv: list[str]) -> DiskRun:
    """Run ``argv`` (cwd: the project) with a tmpfs of ``size`` bytes at ``tmp_path/disk``;
    skips the test if a tmpfs cannot be mounted, fails it under ``make test``
    (TIREMU_REQUIRE_TMPFS=1: CI's machine can)."""
    reason = _cannot_mount()
    if reason is not None:
        if os.environ.get("TIREMU_REQUIRE_TMPFS") == "1":
            pytest.fail(reason)
        pytest.skip(reason)
    disk, after = tmp_path / "disk", tmp_path / "after"
    disk.mkdir()
    after.mkdir()
    result = subprocess.run(
        ["unshare", "-rm", "sh", "-c", _WRAPPER, "sh", str(size), str(disk), str(after), *argv],
        capture_output=True,
        text=True,
        timeout=CHILD_TIMEOUT_S,
        cwd=ROOT,
    )
    assert result.returncode not in (125, 126), result.stderr
    return DiskRun(result, disk, after)


def _tiremu(*args: str) -> list[str]:
    return [sys.executable, "-m", "tiremu", *args]


def _feed_log(tmp_path: Path, seconds: float, capsys: pytest.CaptureFixture[str]) -> Path:
    log = tmp_path / "drive.mcap"
    assert main(["feed", "-o", str(log), "--duration", str(seconds)]) == 0
    capsys.readouterr()
    return log


# -- the recorder under the service -----------------------------------------------------

ROOM = 12 * 1024
"""Bytes left free on the tmpfs once the first segment's header and attachments are on
it: the service's idle-bus recording fills them within a few seconds."""


def service_child(disk: str, config: str) -> None:
    """Run inside the namespace: the service, recording onto ``disk`` until it is full, then
    ticking on while space is freed; prints what happened as JSON."""
    from tiremu.daemon.config import load_config
    from tiremu.daemon.runner import build_service
    from tiremu.dbc.quality import RecordingState
    from tiremu.replay.mcap_reader import read_records

    logged = _logged()
    cfg = load_config(Path(config))
    listener = can.Bus(interface="virtual", channel=cfg.buses["meas"].channel)
    service = build_service(cfg, record_dir=Path(disk))
    recorder = service.recorder
    assert recorder is not None and recorder.state is RecordingState.ON
    part = recorder.current_path
    assert part is not None
    free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
    filler = Path(disk) / "filler"
    filler.write_bytes(b"\0" * max(0, free - ROOM))
    thread = threading.Thread(target=service.run, daemon=True)
    thread.start()

    def estimates() -> list[can.Message]:
        got = []
        while (m := listener.recv(timeout=0)) is not None:
            got.append(m)
        return got

    frames = estimates()
    deadline = time.monotonic() + 60
    while recorder.state is RecordingState.ON and time.monotonic() < deadline:
        time.sleep(0.05)
        frames += estimates()
    full_after = len(frames)
    size_at_stop = part.stat().st_size
    filler.unlink()  # space freed: the recorder stays stopped (daemon.recording)
    dropped_at_free = recorder.dropped
    time.sleep(2.0)
    frames += estimates()
    service.stop()
    thread.join(10)
    frames += estimates()
    status = [
        int.from_bytes(m.data, "little") >> 22 & 7
        for m in frames
        if m.arbitration_id == 0x310 and int.from_bytes(m.data, "little") >> 16 & 0xF == 0
    ]
    kept = list(read_records(part, tolerant=True))
    print(
        json.dumps(
            {
                "state": recorder.state.name,
                "error": recorder.error,
                "part": str(part),
                "files": sorted(p.name for p in Path(disk).iterdir()),
                "segments": [str(p) for p in recorder.segments],
                "size_at_stop": size_at_stop,
                "size_at_end": part.stat().st_size,
                "dropped_at_free": dropped_at_free,
                "dropped_at_end": recorder.dropped,
                "estimates_after_full": [m.arbitration_id for m in frames[full_after:]].count(
                    0x301
                ),
                "status_recording": status,
                "kept_topics": sorted({r.topic for r in kept}),
                "kept": len(kept),
                "logged": logged,
                "alive": thread.is_alive(),
            }
        )
    )


def test_a_full_disk_stops_the_recording_once_and_the_service_ticks_on(tmp_path):
    cfg = write_config(tmp_path, channel=uuid.uuid4().hex, timeouts_ms=(100, 100, 150, 1000))
    code = "import sys; from tests.test_full_disk import service_child as c; c(*sys.argv[1:])"
    child = [sys.executable, "-c", code, str(tmp_path / "disk"), str(cfg)]
    run = on_tmpfs(tmp_path, 256 * 1024, child)
    assert run.result.returncode == 0, run.result.stderr
    out = json.loads(run.result.stdout)
    assert not out["alive"]
    assert out["state"] == "STOPPED_DISK_FULL"
    # said once, naming the file; nothing else logged about it
    stopped = [line for line in out["logged"] if "recording" in line]
    assert len(stopped) == 1, out["logged"]
    assert out["part"] in stopped[0] and "No space left on device" in stopped[0]
    assert out["error"] is not None and out["part"] in out["error"]
    # the service kept ticking: an estimate every 10 ms tick after the disk was full
    assert out["estimates_after_full"] >= 100, out
    # the status frame says so: ON (after the first tick's OFF), then STOPPED_DISK_FULL to
    # the end, space freed or not
    status = out["status_recording"]
    first_stop = status.index(2)
    assert 1 in status[:first_stop] and set(status[first_stop:]) == {2}, status
    # stopped for good: nothing written after, every later record dropped and counted,
    # the unfinished segment left as .part (nothing renamed, nothing deleted)
    assert out["size_at_end"] == out["size_at_stop"]
    assert out["dropped_at_end"] > out["dropped_at_free"] > 0
    assert out["segments"] == [] and out["files"] == [Path(out["part"]).name]
    # what was written before is readable with the project's reader
    assert out["kept"] > 0
    assert {"/tiremu/tick", "/can/meas/tx"} <= set(out["kept_topics"]), out["kept_topics"]
    copy = run.after / Path(out["part"]).name
    from tiremu.replay.mcap_reader import read_records

    assert len(list(read_records(copy, tolerant=True))) == out["kept"]


def quota_child(disk: str, quota: str) -> None:
    """Run inside the namespace: 20,000 frames of random bytes (about 1.4 MB of MCAP) into
    16 kB segments on ``disk``, with the directory's quota (bytes, or "none"); prints the
    outcome as JSON."""
    from tiremu.daemon.recording import Recorder
    from tiremu.replay.mcap_reader import read_records

    logged = _logged()
    rec = Recorder(
        disk, rotate_bytes=16384, quota_bytes=None if quota == "none" else int(quota),
        chunk_size=4096,
    )  # fmt: skip
    rec.start()
    n = 20000
    for i in range(n):
        msg = can.Message(arbitration_id=0x100, data=os.urandom(8), is_extended_id=False)
        rec.frame("can0", msg, i, i)
        if i % 500 == 0:
            time.sleep(0.02)  # the writer keeps up: nothing dropped for a full queue
    time.sleep(0.5)
    rec.close(timeout=10)
    files = sorted(Path(disk).iterdir())
    kept = [r.sequence for p in files for r in read_records(p, tolerant=True)]
    print(
        json.dumps(
            {
                "state": rec.state.name,
                "dropped": rec.dropped,
                "segments": len(rec.segments),
                "files": [p.name for p in files],
                "bytes": sum(p.stat().st_size for p in files),
                "last_sequence": max(kept, default=0),
                "deleted": sum("to stay under the quota" in line for line in logged),
                "stopped": [line for line in logged if "recording stopped" in line],
            }
        )
    )


def test_the_quota_keeps_a_small_disk_from_filling(tmp_path):
    """The same recording on the same 160 kB disk: without a quota the disk fills and the
    recording stops; with a 64 kB quota the oldest segments go and it records to the end."""
    code = "import sys; from tests.test_full_disk import quota_child as c; c(*sys.argv[1:])"
    out = {}
    for quota in ("none", "65536"):
        (tmp_path / quota).mkdir()
        child = [sys.executable, "-c", code, str(tmp_path / quota / "disk"), quota]
        run = on_tmpfs(tmp_path / quota, 160 * 1024, child)
        assert run.result.returncode == 0, run.result.stderr
        out[quota] = json.loads(run.result.stdout)
    full, kept = out["none"], out["65536"]
    assert full["state"] == "STOPPED_DISK_FULL" and len(full["stopped"]) == 1
    assert full["last_sequence"] < 20000
    assert kept["state"] == "OFF" and kept["stopped"] == [] and kept["dropped"] == 0
    assert kept["last_sequence"] == 20000  # the newest records are there
    assert kept["segments"] > 20 and kept["deleted"] == kept["segments"] - len(kept["files"])
    assert kept["bytes"] <= 65536 + 4096  # daemon.retention: its closing summary may add


# -- recover and estimate onto a full disk ----------------------------------------------


def test_recover_onto_a_full_disk_is_one_line_and_leaves_nothing(tmp_path, capsys):
    log = _feed_log(tmp_path, 1.0, capsys)
    size = 16 * 1024
    assert log.stat().st_size > 2 * size
    out = tmp_path / "disk" / "fixed.mcap"
    run = on_tmpfs(tmp_path, size, _tiremu("recover", str(log), "-o", str(out)))
    assert run.result.returncode == 1  # README, Exit status: an output that failed
    lines = run.stderr_lines()
    assert lines == [f"tiremu recover: error: {out}: No space left on device"]
    assert list(run.after.iterdir()) == []


def test_estimate_onto_a_full_disk_is_one_line_and_leaves_no_part_file(tmp_path, capsys):
    log = _feed_log(tmp_path, 2.0, capsys)
    for name in ("est.csv", "est.parquet", "est.mcap"):
        (tmp_path / name).mkdir()
        out = tmp_path / name / "disk" / name
        run = on_tmpfs(tmp_path / name, 4096, _tiremu("estimate", str(log), "-o", str(out), "-q"))
        assert run.result.returncode == 1, run.result.stderr  # README, Exit status
        lines = run.stderr_lines()
        assert len(lines) == 1, lines  # pyarrow words it its own way
        assert lines[0].startswith(f"tiremu estimate: error: {out}: "), lines
        assert lines[0].endswith("No space left on device"), lines
        assert list(run.after.iterdir()) == [], name


def test_feed_onto_a_full_disk_leaves_no_truncated_log(tmp_path):
    for name in ("d.log", "d.blf"):
        (tmp_path / name).mkdir()
        log = tmp_path / name / "disk" / name
        run = on_tmpfs(tmp_path / name, 8192, _tiremu("feed", "-o", str(log), "--duration", "1"))
        assert run.result.returncode == 1, run.result.stderr  # README, Exit status
        lines = run.stderr_lines()
        assert lines[-1] == f"tiremu feed: error: {log}: cannot write: No space left on device"
        assert list(run.after.iterdir()) == [], name  # neither the log nor a temporary file
