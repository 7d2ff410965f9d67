"""``tiremu run`` on kernel SocketCAN (vcan0), with can-utils as independent peers.

All tests share one service process (conftest ``service``); see tests/socketcan/harness.py
for the rates (the VM runs Python about 13x slower than the host).
"""

from __future__ import annotations

import itertools
import math
import os
import re
import statistics
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.brush_frames import Point
from tests.socketcan import harness as h
from tests.socketcan.conftest import Service

pytestmark = pytest.mark.socketcan

TOL_MU = 0.02
INPUTS = "101:7FF,109:7FF,121:7FF"  # candump filter: FR's transducer and slip sensor frames


def _check_e2e(
    frames: list[h.Frame], data_id: int, outage: tuple[float, float] | None = None
) -> None:
    """Every frame passes the E2E check and the counter advances by exactly one. Across an
    ``outage`` (wall times the link went down and up) one frame may be lost: the one the
    service sent as the link went down or came up (the kernel dropped it; its send did not
    fail). A counter that advanced for every failed send would skip many."""
    assert len(frames) > 5
    states = h.e2e_statuses(frames, data_id)
    assert states[0] == "INITIAL"
    cs = h.counters(frames)
    bad = [(i, s) for i, s in enumerate(states[1:], 1) if s != "OK"]
    if outage is not None:
        down, up = outage
        lost = sum((b - a) % 15 - 1 for a, b in itertools.pairwise(cs))
        assert lost <= 1, f"E2E: {lost} frames lost across the outage (counters {cs[:40]})"
        bad = [
            (i, s)
            for i, s in bad
            if not (s == "OK_SOME_LOST" and frames[i - 1].t <= up and frames[i].t >= down)
        ]
    assert not bad, f"E2E: {bad[:5]} (counters {cs[:30]})"
    if outage is None:
        assert all((b - a) % 15 == 1 for a, b in itertools.pairwise(cs))


@dataclass(frozen=True)
class Switch:
    """When the inputs changed to an operating point (kernel receive times on vcan0)."""

    point: Point
    first: float  # the first input frame carrying the new point
    last: float  # by now every input that differs from the previous point has switched


def _input_bytes(p: Point) -> dict[int, bytes]:
    """The payload of each filtered input frame (transducer, slip sensor) at a point."""
    wft, slip, _ = h.point_frames(p)
    return {int.from_bytes(b[:4], "little"): b[8:16] for b in (*wft, slip)}


def _switches(frames: list[h.Frame], points: list[Point]) -> list[Switch]:
    """points[0] is in force as the capture begins, each later one from its input frames on."""
    out = [Switch(points[0], -math.inf, -math.inf)]
    for prev, p in itertools.pairwise(points):
        old, new = _input_bytes(prev), _input_bytes(p)
        after = out[-1].first
        times = []
        for can_id, data in new.items():
            if old[can_id] == data:
                continue
            t = next(
                (f.t for f in frames if f.t > after and (f.can_id, f.data) == (can_id, data)), None
            )
            assert t is not None, f"no {can_id:#x} frame of {p} in the capture"
            times.append(t)
        assert times, f"{p} sends the same frames as {prev}"
        out.append(Switch(p, min(times), max(times)))
    return out


@dataclass
class TruthCheck:
    """What the check measured: frames checked, and per switch the observed input-to-output
    lag (to the first VALID frame at the new point) with that frame's age."""

    checked: int = 0
    in_transition: int = 0
    lags: dict[float, tuple[float, float]] = field(default_factory=dict)  # mu -> (lag, age)
    ages: list[float] = field(default_factory=list)  # of every VALID frame

    def summary(self, timing: h.FilterTiming) -> str:
        lags = "; ".join(
            f"to mu {mu}: {1000 * lag:.0f} ms (its age {1000 * age:.0f} ms)"
            for mu, (lag, age) in self.lags.items()
        )
        ages = sorted(self.ages) or [math.nan]
        return (
            f"VALID ages median {1000 * statistics.median(ages):.0f} ms, max "
            f"{1000 * ages[-1]:.0f} ms; {self.checked} VALID frames checked, "
            f"{self.in_transition} in transitions "
            f"(filters: group delay {1000 * timing.group_delay_s:.0f} ms, settle "
            f"{1000 * timing.settle_s:.0f} ms); input switch -> first VALID output at the new "
            f"point: {lags or 'none'}"
        )


def _check_against_truth(
    rows: list[tuple[float, int, dict[str, str]]], switches: list[Switch], timing: h.FilterTiming
) -> TruthCheck:
    """VALID estimates (as cantools decoded them) match the point their inputs carried.

    Which inputs those were, the service says itself, so the margins come from this run: a
    frame sent at t with age A comes from a tick that began after the service's previous
    frame (at t_prev), and the oldest input sample of its estimate arrived after
    t_prev - A + group delay. The frame is checked against the point of the last switch at
    least a filter settling time before that instant, unless the next switch came before t;
    otherwise it is in a transition. A service that hid a backlog would claim new inputs
    and show an old point.
    """
    out = TruthCheck()
    sent = [r for r in rows if r[1] in (h.EST_FR, h.STATUS)]
    for (t_prev, _, _), (t, fid, sig) in itertools.pairwise(sent):
        if fid != h.EST_FR or sig["Quality"] != "VALID":
            continue
        mu, age = float(sig["Mu"]), float(sig["Age"])
        out.ages.append(age)
        for sw in switches[1:]:
            if sw.point.mu not in out.lags and sw.first < t and abs(mu - sw.point.mu) <= TOL_MU:
                out.lags[sw.point.mu] = (t - sw.first, age)
        if age >= 2.53:
            continue  # saturated: older than it says
        t_used = t_prev - age - h.AGE_LSB_S / 2 + timing.group_delay_s
        j = max(
            (k for k, sw in enumerate(switches) if sw.last + timing.settle_s <= t_used),
            default=None,
        )
        if j is None or (j + 1 < len(switches) and switches[j + 1].first <= t):
            out.in_transition += 1
            continue
        p = switches[j].point
        assert abs(mu - p.mu) <= TOL_MU and abs(float(sig["SlipAngle"]) - p.alpha_deg) <= 0.05, (
            f"VALID at {t:.3f} with age {age} s: its inputs arrived "
            f"{t_used - switches[j].last:.2f} s or more after they switched to mu {p.mu}, but "
            f"it shows {sig}: the service lags without saying so"
        )
        assert sig["MuLowerBound"] == "0"
        out.checked += 1
    return out


def test_started_before_interface_exists(service: Service) -> None:
    """Started with no vcan0: it waits, says the bus is not open, then runs when it appears."""
    b = service.before
    assert b["alive"], b["log"]
    assert "cannot open" in str(b["log"])  # it kept retrying to open the bus
    assert any("not open" in s for s in b["statuses"])  # type: ignore[attr-defined]
    assert float(b["waited_s"]) >= 2.0  # type: ignore[arg-type]
    assert service.first_frame_after_add_s < 15.0
    print(
        f"\n[socketcan] start-up: exec -> READY=1 {service.startup_s:.1f} s; first frame "
        f"{service.first_frame_after_add_s:.1f} s after {h.IFACE} was added"
    )


def test_feed_decoded_by_cantools(fed: Service, tmp_path: Path) -> None:
    """(a) sensor frames -> tiremu run -> candump -L -> `cantools decode`: truth, E2E."""
    points = [fed.feeder.point, Point(3.0, 0.8), Point(5.0, 1.0), Point(4.0, 0.6)]
    with h.Candump(tmp_path / "all.log", f"300:7F0,310:7FF,{INPUTS}") as cap:
        for p in points[1:]:
            fed.feeder.set_point(p)
            time.sleep(4.0)
        frames = cap.stop()
    sent = [f for f in frames if f.can_id >= 0x300]
    log = tmp_path / "out.log"
    log.write_text("\n".join(h.candump_line(f.t, f.can_id, f.data) for f in sent) + "\n")
    rows = h.cantools_decode(log)
    assert len(rows) == len(sent)  # cantools decoded every frame candump captured
    check = _check_against_truth(rows, _switches(frames, points), fed.timing)
    print(f"\n[socketcan] feeder: {check.summary(fed.timing)}")
    # a third of the ticks of the 12 s drive, beyond the lag and the settling after each switch
    assert check.checked >= 12.0 / (h.TICK_MS / 1000) / 3, check
    assert set(check.lags) == {0.8, 1.0, 0.6}, check  # each point was estimated
    _check_e2e(h.of_id(frames, h.EST_FR), h.EST_FR)
    _check_e2e(h.of_id(frames, h.STATUS), h.STATUS)
    assert {f.can_id for f in sent} == {h.EST_FR, h.STATUS}


def _drive_log(path: Path, t0: float, segments: list[tuple[float, Point]]) -> list[float]:
    """A candump log of a simulated drive (segments of steady points); segment start times."""
    lines, starts = [], []
    t = t0
    for duration, p in segments:
        starts.append(t - t0)
        wft, slip, pres = h.point_frames(p)
        n = round(duration / h.WFT_PERIOD_S)
        for k in range(n):
            tk = t + k * h.WFT_PERIOD_S
            for b in wft:
                lines.append(h.candump_line(tk, int.from_bytes(b[:4], "little"), b[8:16]))
            if k % h.SLIP_EVERY == 0:
                lines.append(h.candump_line(tk, int.from_bytes(slip[:4], "little"), slip[8:16]))
            if k % h.PRES_EVERY == 0:
                lines.append(h.candump_line(tk, int.from_bytes(pres[:4], "little"), pres[8:16]))
        t += n * h.WFT_PERIOD_S
    path.write_text("\n".join(lines) + "\n")
    return starts


def test_canplayer_drive_into_the_service(fed: Service, tmp_path: Path) -> None:
    """(b) canplayer replays a candump log of a drive (dry, then wet) into the service."""
    dry, wet = Point(4.0, 1.0), Point(3.0, 0.5)
    drive = tmp_path / "drive.log"
    starts = _drive_log(drive, 1_700_000_000.0, [(5.0, dry), (5.0, wet)])
    before = fed.feeder.point
    fed.feeder.pause()
    with h.Candump(tmp_path / "all.log") as cap:
        subprocess.run(["canplayer", "-I", str(drive)], check=True, timeout=120)
        time.sleep(0.5)
        frames = cap.stop()
    fed.feeder.resume()
    switches = _switches(frames, [before, dry, wet])
    # canplayer kept the log's timing, give or take its longest stall in this run
    played = [f for f in frames if f.can_id < 0x300]
    stall = max(b.t - a.t for a, b in itertools.pairwise(played))
    # (canplayer polls the wall clock every 1 ms and may start late: its own slack, 0.2 s,
    # or the longest stall, whichever is larger; this checks the harness, not tiremu)
    slack = max(stall, 0.2)
    assert abs((switches[2].first - switches[1].first) - (starts[1] - starts[0])) <= slack
    # the tool's view of the output frames only
    est_log = tmp_path / "est.log"
    est_log.write_text(
        "\n".join(h.candump_line(f.t, f.can_id, f.data) for f in frames if f.can_id >= 0x300) + "\n"
    )
    check = _check_against_truth(h.cantools_decode(est_log), switches, fed.timing)
    print(
        f"\n[socketcan] canplayer drive: {check.summary(fed.timing)}; longest gap between "
        f"played frames {1000 * stall:.0f} ms"
    )
    assert check.checked >= 10.0 / (h.TICK_MS / 1000) / 3, check  # a third of the 10 s
    assert {1.0, 0.5} <= set(check.lags), check  # both points were estimated
    _check_e2e(h.of_id(frames, h.EST_FR), h.EST_FR)
    _check_e2e(h.of_id(frames, h.STATUS), h.STATUS)


def _qualities(frames: list[h.Frame]) -> list[str]:
    return [h.quality(f) for f in h.of_id(frames, h.EST_FR)]


def _runs(seq: list[str]) -> list[str]:
    """Consecutive duplicates collapsed: the sequence of states."""
    return [s for i, s in enumerate(seq) if i == 0 or seq[i - 1] != s]


def test_link_down_then_up(fed: Service, tmp_path: Path) -> None:
    """ip link set down, then up: same PID, inputs time out, recover; the counter goes on."""
    d = fed.daemon
    pid = d.pid
    with h.Candump(tmp_path / "out.log", "300:7F0,310:7FF") as cap:
        time.sleep(1.0)
        down_wall = time.time()
        h.vcan_set(up=False)
        t_down = time.monotonic()
        time.sleep(3.0)
        t_up = time.monotonic()
        h.vcan_set(up=True)
        up_wall = time.time()
        fed.wait_valid(timeout=60)
        time.sleep(1.0)
        frames = cap.stop()
    assert d.alive() and d.pid == pid
    # while down it said so itself (notify STATUS, once a second): once it said the wheel
    # was not VALID (the first line may come from a tick before the link went down), it
    # kept saying so until the link came up
    said = [s for t, s in d.notify.statuses if t_down < t < t_up]
    noticed = next((i for i, s in enumerate(said) if "FR VALID" not in s), None)
    assert noticed is not None and not any("FR VALID" in s for s in said[noticed:]), said
    q = _runs(_qualities(frames))
    assert q[0] == "VALID" and q[-1] == "VALID", q
    # whatever goes out between (if any: the first frame that gets through after "up" may
    # already be VALID again) is held (a send failed, inputs timed out) or NOT_AVAILABLE
    assert set(q[1:-1]) <= {"HELD_INPUT_TIMEOUT", "BUS_FAULT", "NOT_AVAILABLE"}, q
    # no frame was sent while down (the send failed), and the counter continued by one (a
    # frame sent as the link went down or came up may be lost in the kernel)
    est = h.of_id(frames, h.EST_FR)
    gap = max(h.intervals_ms(est))
    assert gap >= 1000 * (t_up - t_down), (gap, t_up - t_down)
    _check_e2e(est, h.EST_FR, (down_wall, up_wall))
    _check_e2e(h.of_id(frames, h.STATUS), h.STATUS, (down_wall, up_wall))


def test_link_deleted_then_added(fed: Service, tmp_path: Path) -> None:
    """ip link del, then add: the service re-creates its bus and recovers."""
    d = fed.daemon
    pid = d.pid
    with h.Candump(tmp_path / "before.log", "300:7F0,310:7FF") as cap:
        time.sleep(1.0)
        h.vcan_del()  # candump's socket is gone with it
        before = cap.stop()
    time.sleep(3.0)
    h.vcan_add()
    t_add = time.monotonic()
    with h.Candump(tmp_path / "after.log", "300:7F0,310:7FF") as cap:
        fed.wait_valid(timeout=60)
        recovered = time.monotonic() - t_add
        time.sleep(1.0)
        after = cap.stop()
    assert d.alive() and d.pid == pid
    assert _qualities(before)[-1] == "VALID"
    q = _runs(_qualities(after))
    assert q[-1] == "VALID", q
    assert "re-creating" in d.log() or "cannot open" in d.log()
    _check_e2e(h.of_id(after, h.EST_FR), h.EST_FR)
    # the counter went on from where it was (no restart at 0): one more than the last
    # before, as nothing could be sent meanwhile
    last, first = h.counters(h.of_id(before, h.EST_FR))[-1], h.counters(h.of_id(after, h.EST_FR))[0]
    assert first != 0 or last == 14
    print(f"\n[socketcan] recovered {recovered:.1f} s after {h.IFACE} was added again")


def _tx_packets() -> int:
    return int(Path(f"/sys/class/net/{h.IFACE}/statistics/tx_packets").read_text())


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _longest_tick_ms(d: h.Daemon, m0: float, m1: float) -> float:
    """The longest tick's work the service's status lines report for [m0, m1]: each line
    covers the ticks since the line before it, so those received from m0 up to the second
    one received after m1 (sent at least a status cycle after the first, so after m1) cover
    it all; a superset, which can only loosen the bound it sets."""
    statuses = d.notify.statuses
    h.wait_for(
        lambda: sum(t > m1 for t, _ in statuses) >= 2, 60, "two status lines after the flood"
    )
    after = [t for t, _ in statuses if t > m1]
    found = [
        float(m.group(1))
        for t, s in statuses
        if m0 <= t <= after[1] and (m := re.search(r"longest tick ([0-9.]+) ms", s))
    ]
    assert found, statuses[-3:]
    return max(found)


def test_flood_of_other_ids(fed: Service, tmp_path: Path) -> None:
    """cangen -g 0 of other IDs: no crash, memory bounded, the output cycle kept (every tick
    sent or counted as missed, no burst); reports the jitter."""
    d = fed.daemon
    with h.Candump(tmp_path / "out.log", "300:7F0,310:7FF") as cap:
        time.sleep(3.0)
        rss0, cpu0, tx0 = d.rss_kb(), _cpu_s(d.pid), _tx_packets()
        t0, m0 = time.time(), time.monotonic()
        # the generator at the lowest priority: the flood is other ECUs' traffic, not a fight
        # for this machine's CPU (in the 2-CPU VM a busy loop would starve everything)
        flood = subprocess.Popen(
            ["nice", "-n", "19", "cangen", h.IFACE, "-g", "0", "-I", "555", "-L", "8", "-D", "r"]
        )
        time.sleep(8.0)
        flood.terminate()
        flood.wait(timeout=10)
        t1, m1 = time.time(), time.monotonic()
        rss1, cpu1, tx1 = d.rss_kb(), _cpu_s(d.pid), _tx_packets()
        time.sleep(2.0)
        frames = cap.stop()
    longest = _longest_tick_ms(d, m0, m1)
    assert d.alive()
    assert rss1 - rss0 < 30_000, (rss0, rss1)  # kB: the kernel filters drop the flood
    window = [f for f in frames if t0 + 0.5 <= f.t <= t1]
    est = h.of_id(window, h.EST_FR)
    iv = h.intervals_ms(est)
    dev = sorted(abs(x - h.TICK_MS) for x in iv)
    p99 = dev[int(0.99 * (len(dev) - 1))]
    span = est[-1].t - est[0].t
    expected = span * 1000 / h.TICK_MS
    missed = h.status_pages(window, 1)
    d_missed = (int(missed[-1]["MissedTicks"]) - int(missed[0]["MissedTicks"])) % 4096
    # no burst: a stall is not made up. A late frame followed by an on-time one is jitter,
    # not a burst (its interval is short); a burst sends more frames than ticks passed.
    # u = how far frame i runs ahead of the tick grid. The loop takes the tick of slot s in
    # [s, s + TICK) (a later one counts s as missed) and sends its frame a tick's work C
    # later, so from any earlier frame to a later one u grows by less than TICK + C (a
    # skipped tick lowers it); and by less than 2 TICK whatever C, as the next tick is taken
    # only after the earlier frame was sent. A burst making up n stalled ticks raises it by
    # about n ticks: caught from n = 2 while the ticks' work is short, from n = 3 otherwise
    u = [k * h.TICK_MS - (f.t - est[0].t) * 1000 for k, f in enumerate(est)]
    ahead = max(b - low for b, low in zip(u[1:], itertools.accumulate(u, min), strict=False))
    print(
        f"\n[socketcan] flood of {(tx1 - tx0) / (t1 - t0):,.0f} frames/s for {t1 - t0:.1f} s: "
        f"{len(est)} estimate frames in {span:.1f} s (grid {expected:.0f}; {d_missed} ticks "
        f"counted missed); interval mean {statistics.mean(iv):.2f} ms, jitter |dt-"
        f"{h.TICK_MS:g} ms| median {statistics.median(dev):.2f}, p99 {p99:.2f}, max "
        f"{dev[-1]:.2f} ms; ahead of the grid at most {ahead:.1f} ms (longest tick "
        f"{longest:.1f} ms); "
        f"service CPU {100 * (cpu1 - cpu0) / (t1 - t0):.0f} %; VmRSS "
        f"{rss0} -> {rss1} kB"
    )
    # every tick of the grid was sent or counted as missed
    assert len(est) + d_missed >= 0.9 * expected, (len(est), d_missed, expected)
    # + 2 ms: the status line's rounding, the kernel's delivery to candump
    assert ahead < min(h.TICK_MS + longest, 2 * h.TICK_MS) + 2.0, (ahead, longest, iv)
    q = _qualities([f for f in frames if f.t > t0 + 0.5])
    assert q.count("VALID") >= 0.9 * len(q), _runs(q)
    _check_e2e(h.of_id(frames, h.EST_FR), h.EST_FR)


def test_bus_off_error_frame_then_restarted(fed: Service, tmp_path: Path) -> None:
    """An injected bus-off error frame: BUS_FAULT; a restarted one: back to VALID."""
    with h.Candump(tmp_path / "out.log", "300:7F0,310:7FF,#1FFFFFFF") as cap:
        time.sleep(1.0)
        h.send_error_frame(h.CAN_ERR_BUSOFF)
        time.sleep(3.0)
        h.send_error_frame(h.CAN_ERR_RESTARTED)
        time.sleep(3.0)
        frames = cap.stop()
    errors = [f for f in frames if f.error]
    assert [f.can_id for f in errors] == [h.CAN_ERR_BUSOFF, h.CAN_ERR_RESTARTED]  # vcan passed them
    t_off, t_on = errors[0].t, errors[1].t
    est = h.of_id(frames, h.EST_FR)
    assert _runs([h.quality(f) for f in est if f.t < t_off]) == ["VALID"]
    t_fault = next((f.t for f in est if f.t > t_off and h.quality(f) == "BUS_FAULT"), None)
    assert t_fault is not None, _runs([h.quality(f) for f in est])
    # the error frame came through the same socket as the inputs, before the inputs that
    # followed it: no VALID frame after it may be computed from inputs newer than it (the
    # age says how new they were; see _check_against_truth)
    sent = [f for f in frames if f.can_id in (h.EST_FR, h.STATUS)]
    for prev, f in itertools.pairwise(sent):
        if f.can_id == h.EST_FR and t_off < f.t < t_fault and h.quality(f) == "VALID":
            age = float(h.decode(f)["Age"])
            oldest_input = prev.t - age - h.AGE_LSB_S / 2 + fed.timing.group_delay_s
            assert oldest_input < t_off, (f.t - t_off, age)
    q_off = _runs([h.quality(f) for f in est if t_fault <= f.t < t_on])
    # BUS_FAULT holds the value; NOT_AVAILABLE once the held value is older than the hold time
    assert q_off[0] == "BUS_FAULT" and set(q_off) <= {"BUS_FAULT", "NOT_AVAILABLE"}, q_off
    # after the restart: the service has taken it when its status page says ERROR_ACTIVE
    # again (a held value may have expired during the fault, so the estimates alone cannot
    # tell); VALID once the transient test (docs/excitation.md) has seen the filters'
    # settling time, measured from this config, and two ticks; VALID only from then on
    bus = [(p["_t"], str(p["BusState0"])) for p in h.status_pages(frames, 0)]
    assert {s for t, s in bus if t_fault < t < t_on} == {"BUS_OFF"}, bus
    t_clear = next((t for t, s in bus if t > t_on and s == "ERROR_ACTIVE"), None)
    assert t_clear is not None, bus
    assert {s for t, s in bus if t >= t_clear} == {"ERROR_ACTIVE"}, bus
    t_valid = t_clear + fed.timing.settle_s + 2 * h.TICK_MS / 1000
    q_after = [h.quality(f) for f in est if f.t >= t_valid]
    assert q_after and set(q_after) == {"VALID"}, _runs(q_after)
    early = {h.quality(f) for f in est if t_clear < f.t < t_valid}
    assert early <= {"VALID", "NOT_AVAILABLE", "HELD_LOW_EXCITATION"}, early
    print(
        f"\n[socketcan] bus-off: BUS_FAULT {1000 * (t_fault - t_off):.0f} ms after the error "
        f"frame, VALID again {1000 * (t_clear - t_on):.0f} ms after the restart"
    )
    _check_e2e(est, h.EST_FR)


def test_malformed_input_frames(fed: Service, tmp_path: Path) -> None:
    """Wrong lengths and remote frames are rejected and counted; garbage (reserved codes)
    is invalid input; the estimate is unaffected (held or VALID at the truth)."""
    truth = fed.feeder.point
    wrong = [
        "101#0102",  # WFT_F_FR, 2 bytes
        "109#01020304050607",  # WFT_M_FR, 7 bytes
        "121#",  # SLIP_FR, empty
        "101#R",  # remote frame
    ]
    n_rounds = 10
    with h.Candump(tmp_path / "out.log", "300:7F0,310:7FF") as cap:
        time.sleep(1.5)
        for _ in range(n_rounds):
            for spec in wrong:
                subprocess.run(["cansend", h.IFACE, spec], check=True)
        time.sleep(1.5)
        t_garbage = time.time()
        for _ in range(5):  # all ones: the reserved NOT_AVAILABLE codes of every signal
            subprocess.run(["cansend", h.IFACE, "109#FFFFFFFFFFFFFFFF"], check=True)
            time.sleep(0.05)
        time.sleep(2.0)
        frames = cap.stop()
    pages = h.status_pages(frames, 1)
    rejected = [int(p["RejectedFrames"]) for p in pages]
    assert rejected[-1] - rejected[0] == n_rounds * len(wrong), rejected
    est = h.of_id(frames, h.EST_FR)
    q = _runs([h.quality(f) for f in est])
    assert "HELD_INPUT_INVALID" in q, q  # the all-ones frames
    assert q[-1] == "VALID"
    for f in est:
        d = h.decode(f)
        if str(d["Quality"]) in ("VALID", "HELD_INPUT_INVALID"):
            assert abs(float(d["Mu"]) - truth.mu) <= TOL_MU, (f.t - t_garbage, d)
    assert [str(h.decode(f)["Quality"]) for f in est if f.t < t_garbage].count("VALID") == len(
        [f for f in est if f.t < t_garbage]
    )
    _check_e2e(est, h.EST_FR)
