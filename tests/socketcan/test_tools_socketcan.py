"""``tiremu replay``, ``tiremu record`` and ``tiremu recover`` on kernel SocketCAN, checked
against can-utils (candump, cangen) as independent peers.

The shared service keeps running meanwhile (its sensor sender paused); every test uses IDs
of its own and compares only those frames.
"""

from __future__ import annotations

import itertools
import os
import re
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.socketcan import harness as h
from tests.socketcan.conftest import Service

pytestmark = pytest.mark.socketcan


@pytest.fixture
def quiet(service: Service) -> Iterator[Service]:
    """vcan0 up, the shared service's sensor sender paused (less load in the VM)."""
    h.vcan_add()
    service.feeder.pause()
    yield service
    service.feeder.resume()


_COMMANDS: list[str] = []


def _tool(*args: str) -> list[str]:
    """The tiremu command line; skips the test while that subcommand does not exist yet."""
    if not _COMMANDS:
        _COMMANDS.append(
            subprocess.run([h.TIREMU, "--help"], capture_output=True, text=True).stdout
        )
    if not re.search(rf"^\s+{args[0]}\s", _COMMANDS[0], re.MULTILINE):
        pytest.skip(f"tiremu {args[0]} does not exist (yet)")
    return [h.TIREMU, *args]


def _mcap_frames(path: Path, can_id: int) -> list[tuple[int, bytes]]:
    from tiremu.replay.io.mcap import read_frames

    return [
        (f.msg.arbitration_id, bytes(f.msg.data))
        for f in read_frames(path)
        if f.msg.arbitration_id == can_id and not f.msg.is_error_frame
    ]


def test_replay_onto_vcan(quiet: Service, tmp_path: Path) -> None:
    """(c) tiremu replay of a candump log onto vcan0: candump sees the same frames in the same
    order; the lateness statistics are reported."""
    log = tmp_path / "drive.log"
    t0, n, period = 1_700_000_000.0, 1500, 0.004  # 250 frames/s for 6 s
    lines = []
    for k in range(n):
        can_id = 0x500 + k % 7
        lines.append(h.candump_line(t0 + k * period, can_id, k.to_bytes(4, "little") + b"\xa5" * 4))
    log.write_text("\n".join(lines) + "\n")
    expected = h.parse_candump(lines)
    with h.Candump(tmp_path / "seen.log", "500:7F0") as cap:
        began = time.monotonic()
        run = subprocess.run(
            _tool("replay", str(log), "-i", "socketcan", "-c", h.IFACE, "--no-progress"),
            capture_output=True,
            text=True,
            timeout=600,
        )
        took = time.monotonic() - began
        seen = cap.stop()
    assert run.returncode == 0, run.stderr
    assert [(f.can_id, f.data) for f in seen] == [(f.can_id, f.data) for f in expected]
    lateness = [ln for ln in run.stderr.splitlines() if "lateness" in ln]
    assert lateness, run.stderr
    span = seen[-1].t - seen[0].t
    print(
        f"\n[socketcan] replay: {n} frames, {span:.2f} s on the bus (log {(n - 1) * period:.2f} s;"
        f" process {took:.1f} s): {lateness[0]}"
    )
    # the log's timing, give or take the longest stall in this run (deadlines are absolute:
    # a late frame does not delay the later ones)
    stall = max(b.t - a.t for a, b in itertools.pairwise(seen))
    assert abs(span - (n - 1) * period) <= stall, (span, stall)


def _cangen(can_id: int, gap_ms: float, count: int | None = None) -> subprocess.Popen[bytes]:
    cmd = ["cangen", h.IFACE, "-g", str(gap_ms), "-I", f"{can_id:X}", "-L", "8", "-D", "i"]
    if count is not None:
        cmd += ["-n", str(count)]
    return subprocess.Popen(cmd)


def _start_recorder(output: Path, log: Path) -> tuple[subprocess.Popen[str], object]:
    fh = open(log, "w")  # noqa: SIM115
    proc = subprocess.Popen(
        _tool("record", "-i", "socketcan", "-c", h.IFACE, "-o", str(output)),
        stdout=fh,
        stderr=subprocess.STDOUT,
        text=True,
    )
    h.wait_for(
        lambda: "recording" in log.read_text() or proc.poll() is not None,
        300,
        "tiremu record to start",
        step=0.2,
    )
    assert proc.poll() is None, log.read_text()
    time.sleep(0.5)
    return proc, fh


def test_record_holds_what_candump_saw(quiet: Service, tmp_path: Path) -> None:
    """(d) tiremu record while cangen sends: the recording holds exactly candump's frames."""
    out = tmp_path / "rec.mcap"
    with h.Candump(tmp_path / "seen.log", "6A0:7FF") as cap:
        rec, fh = _start_recorder(out, tmp_path / "record.log")
        gen = _cangen(0x6A0, 4, count=1000)  # 250 frames/s for 4 s
        gen.wait(timeout=120)
        time.sleep(1.0)
        rec.send_signal(signal.SIGTERM)
        rec.wait(timeout=120)
        seen = cap.stop()
    fh.close()  # type: ignore[attr-defined]
    text = (tmp_path / "record.log").read_text()
    assert rec.returncode == 0, text
    assert len(seen) == 1000
    recorded = _mcap_frames(out, 0x6A0)
    assert recorded == [(f.can_id, f.data) for f in seen], text
    print(f"\n[socketcan] record: {len(recorded)} cangen frames, identical to candump's")


def test_recorder_killed_then_recovered(quiet: Service, tmp_path: Path) -> None:
    """tiremu record killed with SIGKILL mid-stream: tiremu recover keeps all but at most
    about a second of the frames candump saw before the kill."""
    out = tmp_path / "kill.mcap"
    rate = 200.0
    with h.Candump(tmp_path / "seen.log", "6A1:7FF") as cap:
        rec, fh = _start_recorder(out, tmp_path / "record.log")
        gen = _cangen(0x6A1, 1000 / rate)
        time.sleep(6.0)
        os.kill(rec.pid, signal.SIGKILL)
        t_kill = time.time()
        rec.wait(timeout=30)
        time.sleep(0.5)
        gen.terminate()
        gen.wait(timeout=30)
        seen = cap.stop()
    fh.close()  # type: ignore[attr-defined]
    part = out.with_name(out.name + ".part")
    assert part.is_file() and not out.exists()
    fixed = tmp_path / "fixed.mcap"
    run = subprocess.run(
        _tool("recover", str(part), "-o", str(fixed)), capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, run.stdout + run.stderr
    recovered = _mcap_frames(fixed, 0x6A1)
    before_kill = [(f.can_id, f.data) for f in seen if f.t < t_kill]
    assert recovered == before_kill[: len(recovered)]  # a prefix: nothing reordered or invented
    lost = len(before_kill) - len(recovered)
    print(
        f"\n[socketcan] recover after SIGKILL: kept {len(recovered)} of {len(before_kill)} "
        f"frames seen before the kill, lost {lost} ({lost / rate:.2f} s at {rate:g}/s)"
    )
    assert len(recovered) > 0
    assert lost <= 1.5 * rate, lost
