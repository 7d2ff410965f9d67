"""``tiremu replay`` and :mod:`replay.schedule`: schedule arithmetic on a fake clock, the
command on python-can's virtual bus (in-process), back-pressure, damage. No timing asserts."""

from __future__ import annotations

import argparse
import errno
import itertools
import re
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from tiremu.common.exit_codes import UsageError
from tiremu.replay import record_cli, replay_cli
from tiremu.replay.io import LogFrame, read_log, write_log
from tiremu.replay.replay_cli import parse_channel_map, parse_ids
from tiremu.replay.replayer import IdFilter, ReadAhead, Replayer, SendError
from tiremu.replay.schedule import DeadlineScheduler, Lateness

_names = itertools.count()


def _channel() -> str:
    return f"test-replay-{next(_names)}"


class FakeClock:
    """A monotonic clock that advances 1 us per reading and by the slept time (+ overshoot)."""

    def __init__(self, overshoot_ns: int = 80_000) -> None:
        self.now = 1_000_000_000
        self.overshoot_ns = overshoot_ns
        self.sleeps: list[float] = []

    def clock(self) -> int:
        self.now += 1_000
        return self.now

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.now += int(s * 1e9) + self.overshoot_ns


def _frames(n: int, period: float = 0.001, t0: float = 1000.0, **kw: Any) -> list[can.Message]:
    return [
        can.Message(
            timestamp=t0 + i * period,
            arbitration_id=0x100 + i % 7,
            data=bytes([i % 256, (i * 7) % 256, 0xA5]),
            is_extended_id=False,
            channel=kw.get("channel", "vcan0"),
        )
        for i in range(n)
    ]


def _mixed(n: int, period: float = 0.001) -> list[can.Message]:
    """Standard, extended, remote and FD frames."""
    out = []
    for i in range(n):
        t = 1000.0 + i * period
        kind = i % 4
        if kind == 0:
            m = can.Message(
                timestamp=t, arbitration_id=0x123, is_extended_id=False, data=bytes([i % 256] * 8)
            )
        elif kind == 1:
            m = can.Message(
                timestamp=t,
                arbitration_id=0x18FEF100 + i % 3,
                is_extended_id=True,
                data=b"\x01\x02",
            )
        elif kind == 2:
            m = can.Message(
                timestamp=t, arbitration_id=0x321, is_extended_id=False, is_remote_frame=True, dlc=4
            )
        else:
            m = can.Message(
                timestamp=t,
                arbitration_id=0x456,
                is_extended_id=False,
                is_fd=True,
                bitrate_switch=True,
                data=bytes(range(i % 5, i % 5 + 12)),
            )
        m.channel = "vcan0"
        out.append(m)
    return out


def _key(m: can.Message) -> tuple[Any, ...]:
    data = b"" if m.is_remote_frame else bytes(m.data)
    return (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.is_fd, m.dlc, data)


def _replay_args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    replay_cli.add_arguments(p)
    return p.parse_args(list(argv))


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(0)) is not None:
        out.append(m)
    return out


def _replay_to(
    log: Path, *extra: str, channel: str | None = None
) -> tuple[int, list[can.Message], str]:
    """Replay ``log`` onto a fresh virtual channel; returns status, received frames, stderr."""
    ch = channel or _channel()
    rx = can.Bus(interface="virtual", channel=ch)
    try:
        status = replay_cli.run(_replay_args(str(log), "-i", "virtual", "-c", ch, *extra))
        return status, _drain(rx), ""
    finally:
        rx.shutdown()


# -- the scheduler --------------------------------------------------------------------------


def test_deadlines_follow_the_log_times_scaled_by_speed() -> None:
    fake = FakeClock()
    s = DeadlineScheduler(speed=2.0, clock=fake.clock, sleep=fake.sleep)
    start = s.deadline(50.0)
    rel = [s.deadline(50.0 + t) - start for t in (0.001, 0.002, 0.5, 0.75)]
    assert rel == [500_000, 1_000_000, 250_000_000, 375_000_000]


def test_a_long_gap_is_shortened_and_the_schedule_reanchored() -> None:
    fake = FakeClock()
    s = DeadlineScheduler(max_gap_s=1.0, clock=fake.clock, sleep=fake.sleep)
    d0 = s.deadline(0.0)
    d1 = s.deadline(0.5)
    d2 = s.deadline(10.5)  # a 10 s gap: shortened to 1 s
    d3 = s.deadline(10.6)
    assert (d1 - d0, d2 - d1, d3 - d2) == (500_000_000, 1_000_000_000, 100_000_000)
    assert s.gaps == 1


def test_times_going_backwards_are_held() -> None:
    fake = FakeClock()
    s = DeadlineScheduler(clock=fake.clock, sleep=fake.sleep)
    d = [s.deadline(t) for t in (1.0, 1.2, 1.1, 1.3)]
    assert d[2] == d[1] and d[3] - d[0] == 300_000_000


def test_wait_sleeps_coarsely_then_spins_to_the_deadline() -> None:
    fake = FakeClock(overshoot_ns=80_000)
    s = DeadlineScheduler(spin_s=0.0002, clock=fake.clock, sleep=fake.sleep)
    s.deadline(0.0)
    deadline = s.deadline(0.010)
    returned = s.wait_until(deadline)
    assert returned == deadline
    assert fake.now >= deadline  # never early
    assert fake.now - deadline < 10_000  # the spin ends right at it (fake clock steps of 1 us)
    assert len(fake.sleeps) == 1 and fake.sleeps[0] < 0.010 - 0.0002


def test_a_stall_reanchors_instead_of_bursting() -> None:
    fake = FakeClock()
    s = DeadlineScheduler(max_gap_s=1.0, clock=fake.clock, sleep=fake.sleep)
    d0 = s.wait(0.0)
    fake.now += 5_000_000_000  # the process was stopped for 5 s
    d1 = s.wait(0.001)
    s.sent(d1)
    assert s.stalls == 1
    d2 = s.deadline(0.002)
    assert d1 - d0 == 1_000_000
    assert d2 > fake.now - 10_000  # later frames are scheduled from now, not in the past
    assert s.lateness.max_ns > 4_000_000_000  # the stalled frame's lateness is reported


def test_wait_uses_the_slack_for_idle_work() -> None:
    fake = FakeClock()
    s = DeadlineScheduler(clock=fake.clock, sleep=fake.sleep)
    s.wait(0.0)
    calls = []

    def idle() -> bool:
        calls.append(fake.now)
        fake.now += 1_000_000  # 1 ms of work
        return len(calls) < 100

    s.wait(0.010, idle)
    assert 5 <= len(calls) <= 9  # stops while more than 2 ms remain


def test_lateness_percentiles() -> None:
    lat = Lateness()
    for us in range(1, 101):
        lat.add(us * 1000)
    lat.add(250_000_000)  # 250 ms: beyond the histogram
    lat.add(-5_000)  # early: counts as 0, min kept
    s = lat.summary()
    assert s.count == 102
    assert s.median_us == 50 and s.p90_us == 91 and s.max_us == 250_000 and s.min_us == -5
    assert lat.percentile(1.0) == 250_000
    assert "median 50 us" in s.line()


def test_scheduler_rejects_bad_parameters() -> None:
    for kw in ({"speed": 0.0}, {"speed": float("inf")}, {"max_gap_s": 0.0}, {"spin_s": -1.0}):
        with pytest.raises(ValueError):
            DeadlineScheduler(**kw)  # type: ignore[arg-type]


# -- parsing --------------------------------------------------------------------------------


def test_id_lists_and_filters() -> None:
    assert parse_ids("0x101, 0x120-0x12F,200") == [(0x101, 0x101), (0x120, 0x12F), (200, 200)]
    keep = IdFilter(tuple(parse_ids("0x100-0x1FF")), tuple(parse_ids("0x150")))
    assert keep(0x100) and keep(0x1FF) and not keep(0x150) and not keep(0x200)
    for bad in ("0xZZ", "0x200-0x100", "", "1-2-3"):
        with pytest.raises(UsageError):
            parse_ids(bad)


def test_channel_maps() -> None:
    assert parse_channel_map(["vcan0=can0", "vcan1=can1,vcan2=can0"]) == {
        "vcan0": "can0",
        "vcan1": "can1",
        "vcan2": "can0",
    }
    for bad in (["vcan0"], ["=can0"], ["a=b", "a=c"]):
        with pytest.raises(UsageError):
            parse_channel_map(bad)


# -- replay onto the virtual bus -----------------------------------------------------------


def _record_thread(ch: str, out: Path) -> tuple[threading.Thread, threading.Event, list[int]]:
    p = argparse.ArgumentParser()
    record_cli.add_arguments(p)
    args = p.parse_args(["-i", "virtual", "-c", ch, "--fd", "-o", str(out)])
    stop, ready, status = threading.Event(), threading.Event(), []
    th = threading.Thread(
        target=lambda: status.append(record_cli.record(args, stop=stop, ready=ready))
    )
    th.start()
    assert ready.wait(10)
    return th, stop, status


@pytest.mark.parametrize("suffix", [".log", ".blf", ".mcap"])
def test_replay_then_record_gives_back_the_same_frames(tmp_path: Path, suffix: str) -> None:
    sent = _mixed(120)
    if suffix == ".blf":  # python-can's BLF writer: classic frames only in this test
        sent = [m for m in sent if not m.is_fd]
    log = tmp_path / f"in{suffix}"
    write_log(log, sent, channel="vcan0")
    ch = _channel()
    th, stop, status = _record_thread(ch, tmp_path / "out.mcap")
    try:
        rc = replay_cli.run(
            _replay_args(str(log), "-i", "virtual", "-c", ch, "--fd", "--speed", "4")
        )
    finally:
        stop.set()
        th.join(10)
    assert rc == 0 and status == [0]
    got = [f.msg for f in read_log(tmp_path / "out.mcap")]
    assert [_key(m) for m in got] == [_key(m) for m in sent]


def test_replay_counts_and_prints_lateness(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sent = _frames(30)
    err = can.Message(timestamp=1000.0305, arbitration_id=0x40, is_error_frame=True, dlc=8)
    err.channel = "vcan0"
    log = tmp_path / "in.log"
    write_log(log, [*sent, err], channel="vcan0")
    status, got, _ = _replay_to(log)
    text = capsys.readouterr().err
    assert status == 0 and len(got) == 30
    assert not any(m.is_error_frame for m in got)
    assert "sent 30 frames" in text and "1 error frames" in text and "0 send retries" in text
    assert re.search(
        r"lateness median [\d,]+ us, p90 [\d,]+ us, p99 [\d,]+ us, max [\d,]+ us", text
    )


def test_speed_divides_the_schedule(tmp_path: Path) -> None:
    """On a fake clock, --speed 4 sends each frame at (t - t0) / 4 after the start."""
    fake = FakeClock()
    times: list[int] = []

    class Clocked(can.BusABC):
        def __init__(self) -> None:
            super().__init__(channel="fake")

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            times.append(fake.now)

    frames = [
        LogFrame(10.0 + t, "vcan0", m) for t, m in zip((0, 0.1, 0.2, 1.0), _frames(4), strict=True)
    ]
    r = Replayer(
        {"b": Clocked()},
        lambda f: "b",
        scheduler=DeadlineScheduler(speed=4.0, clock=fake.clock, sleep=fake.sleep),
    )
    r.play(iter(frames))
    rel = [(t - times[0]) / 1e6 for t in times]
    assert rel == pytest.approx([0, 25, 50, 250], abs=0.05)
    assert r.lateness.count == 4


def test_start_end_and_id_filters(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sent = _frames(100, period=0.01)  # 0 .. 0.99 s
    log = tmp_path / "in.log"
    write_log(log, sent, channel="vcan0")
    status, got, _ = _replay_to(log, "--start", "0.2", "--end", "0.5", "--speed", "5")
    assert status == 0
    assert [_key(m) for m in got] == [_key(m) for m in sent[20:51]]
    assert "20 before --start" in capsys.readouterr().err

    status, got, _ = _replay_to(log, "--ids", "0x100-0x102,0x105", "--exclude-ids", "0x101")
    keep = {0x100, 0x102, 0x105}
    assert [_key(m) for m in got] == [_key(m) for m in sent if m.arbitration_id in keep]
    n_skipped = sum(m.arbitration_id not in keep for m in sent)
    assert f"skipped {n_skipped} by ID filter" in capsys.readouterr().err


def test_channel_mapping_routes_frames_to_buses(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    frames = []
    for i, m in enumerate(_frames(60)):
        m.channel = ("vcan0", "vcan1", "vcan2")[i % 3]
        frames.append(m)
    log = tmp_path / "in.log"
    write_log(log, frames, channel="vcan0")
    a, b = _channel(), _channel()
    rx_a, rx_b = can.Bus(interface="virtual", channel=a), can.Bus(interface="virtual", channel=b)
    try:
        status = replay_cli.run(
            _replay_args(str(log), f"vcan0={a}", "-i", "virtual", "--map", f"vcan1={b}")
        )
        got_a, got_b = _drain(rx_a), _drain(rx_b)
    finally:
        rx_a.shutdown()
        rx_b.shutdown()
    assert status == 0
    assert [_key(m) for m in got_a] == [_key(m) for m in frames[0::3]]
    assert [_key(m) for m in got_b] == [_key(m) for m in frames[1::3]]
    assert "20 unmapped" in capsys.readouterr().err


def test_loop_and_ignore_timestamps(tmp_path: Path) -> None:
    sent = _frames(20, period=0.5)  # 10 s at the original timing
    log = tmp_path / "in.log"
    write_log(log, sent, channel="vcan0")
    status, got, _ = _replay_to(log, "--loop", "3", "--ignore-timestamps")
    assert status == 0
    assert [_key(m) for m in got] == [_key(m) for m in sent] * 3


class _FullQueueBus(can.BusABC):
    """Raises ENOBUFS (as SocketCAN does on a full transmit queue) for the first ``n`` sends."""

    def __init__(self, n: int, code: int | None = errno.ENOBUFS) -> None:
        super().__init__(channel="full")
        self.failures = n
        self.code = code
        self.sent: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.failures > 0:
            self.failures -= 1
            raise can.CanOperationError("No buffer space available", error_code=self.code)
        self.sent.append(msg)

    def shutdown(self) -> None:
        super().shutdown()


def test_a_full_transmit_queue_is_retried_and_counted(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    sent = _frames(10)
    log = tmp_path / "in.log"
    write_log(log, sent, channel="vcan0")
    bus = _FullQueueBus(5)
    monkeypatch.setattr(can, "Bus", lambda **kw: bus)
    status = replay_cli.run(_replay_args(str(log), "-i", "socketcan", "-c", "vcan0"))
    assert status == 0
    assert [_key(m) for m in bus.sent] == [_key(m) for m in sent]
    assert "5 send retries" in capsys.readouterr().err


def test_a_lasting_other_send_error_aborts_with_one_line() -> None:
    fake = FakeClock()
    bus = _FullQueueBus(10**9, code=errno.ENETDOWN)
    r = Replayer(
        {"b": bus},
        lambda f: "b",
        scheduler=DeadlineScheduler(clock=fake.clock, sleep=fake.sleep),
        sleep=lambda s: setattr(fake, "now", fake.now + int(s * 1e9)),
    )
    with pytest.raises(SendError, match="failed for 2 s"):
        r.play(iter([LogFrame(0.0, "vcan0", _frames(1)[0])]))
    assert r.stats.retries > 10 and not bus.sent


def test_back_pressure_without_errno_is_retried_forever() -> None:
    fake = FakeClock()
    bus = _FullQueueBus(1000, code=None)  # e.g. the virtual bus or a vendor interface

    def sleep(s: float) -> None:
        fake.now += int(s * 1e9)

    r = Replayer(
        {"b": bus},
        lambda f: "b",
        scheduler=DeadlineScheduler(clock=fake.clock, sleep=fake.sleep),
        sleep=sleep,
    )
    r.play(iter([LogFrame(0.0, "vcan0", _frames(1)[0])]))
    assert r.stats.retries == 1000 and len(bus.sent) == 1


def test_a_truncated_log_replays_what_came_before_then_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sent = _frames(25)
    log = tmp_path / "in.log"
    write_log(log, sent, channel="vcan0")
    with log.open("a") as f:
        f.write("(1000.030000) vcan0 12")  # cut in the middle of a line
    status, got, _ = _replay_to(log)
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 1
    assert [_key(m) for m in got] == [_key(m) for m in sent]
    assert err[-1].startswith("tiremu replay: error: ") and str(log) in err[-1]
    assert "line 26" in err[-1]
    assert "sent 25 frames" in "\n".join(err)


def test_a_truncated_mcap_replays_the_complete_chunks(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tiremu.daemon.recording import Recorder

    src = tmp_path / "rec"
    frames = _frames(3000)
    rec = Recorder(src, chunk_size=4096, rotate_bytes=None)
    rec.start()
    for i, m in enumerate(frames):
        rec.frame("vcan0", m, 10**9 + i * 10**6, int(m.timestamp * 1e9))
    rec.close(timeout=5)
    (full,) = rec.segments
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    status, got, _ = _replay_to(cut, "--speed", "50")
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 1
    assert 0 < len(got) < len(frames)
    assert [_key(m) for m in got] == [_key(m) for m in frames[: len(got)]]
    assert err[-1].startswith("tiremu replay: error: ") and str(cut) in err[-1]


def test_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tiremu import cli

    log = tmp_path / "in.log"
    write_log(log, _frames(3), channel="vcan0")
    cases = [
        [str(tmp_path / "missing.log")],
        [str(tmp_path / "x.txt")],
        [str(log), "--speed", "0"],
        [str(log), "--ids", "0xZZ"],
        [str(log), "--loop", "zero"],
        [str(log), "--start", "2", "--end", "1"],
        [str(log), "vcan0"],
    ]
    for argv in cases:
        assert cli.main(["replay", "-i", "virtual", *argv]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("tiremu replay: error: "), argv


def test_read_ahead_keeps_frames_before_a_read_error() -> None:
    def frames() -> Iterator[LogFrame]:
        yield from (LogFrame(i * 0.01, "vcan0", m) for i, m in enumerate(_frames(3)))
        raise OSError("disk gone")

    source = ReadAhead(frames())
    while source.fill_one():
        pass
    assert [source.next() is not None for _ in range(3)] == [True, True, True]
    with pytest.raises(OSError, match="disk gone"):
        source.next()
