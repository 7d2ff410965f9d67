"""``tiremu monitor --plain`` on kernel SocketCAN, next to the running service.

The shared service (conftest ``service``) runs on vcan0, fed by the sensor sender at a known
operating point, so each line can be checked against the truth, and candump, as an
independent peer, says what was really on the bus: the qualities, the status frame, the
input rates and when the last input frame came. ``tiremu feed`` sends at the shipped
config's rates (500 Hz transducers): test_monitor_plain_on_tiremu_feed runs it at a tenth
of real time, which gives this VM's service config its rates.
"""

from __future__ import annotations

import itertools
import re
import signal
import statistics
import subprocess
import threading
import time
from pathlib import Path

import pytest

from tests.socketcan import harness as h
from tests.socketcan.conftest import Service

pytestmark = pytest.mark.socketcan

INTERVAL_S = 1.0
TOL_MU = 0.02
WHEEL = re.compile(
    r"FR mu (?P<mu>\S+) (?P<q>\w+) std (?P<std>\S+) age (?P<age>\S+) slip (?P<slip>\S+) "
    r"lb (?P<lb>[01]) e2e ok (?P<ok>\d+) lost (?P<lost>\d+) seq (?P<seq>\d+) crc (?P<crc>\d+)"
)
STATUS = re.compile(
    r"status (?P<service>\w+) rec (?P<rec>\w+) meas (?P<bus>\w+) gate FR (?P<gate>\w+) "
    r"rejected (?P<rejected>\d+) missed (?P<missed>\d+) e2e crc (?P<crc>\d+)"
)
INPUT = re.compile(
    r"(?P<name>\w+) 0x(?P<id>[0-9a-f]+) (?P<rate>\d+)/(?P<expected>[\d.]+) Hz"
    r"(?: (?P<age>[\d.]+) s)? (?P<state>[A-Z]+)"
)


class PlainMonitor:
    """``tiremu monitor --plain`` as a process; its lines with their arrival times."""

    def __init__(self, config: Path, log: Path) -> None:
        self._err = open(log, "w")  # noqa: SIM115
        args = ["monitor", "--config", str(config), "--plain", "--interval", str(INTERVAL_S)]
        self.proc = subprocess.Popen(
            [h.TIREMU, *args, "-i", "socketcan", "-c", h.IFACE],
            stdout=subprocess.PIPE,
            stderr=self._err,
            text=True,
        )
        self.lines: list[tuple[float, float, str]] = []  # (monotonic, wall, line)
        self._reader = threading.Thread(target=self._read, daemon=True, name="monitor-out")
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append((time.monotonic(), time.time(), line.rstrip("\n")))

    def wait_lines(self, n: int, timeout: float) -> None:
        """Until it printed ``n`` lines; a timeout or its exit fails with its stderr."""
        try:
            h.wait_for(lambda: len(self.lines) >= n or self.proc.poll() is not None, timeout,
                       f"{n} lines of tiremu monitor --plain", step=0.2)  # fmt: skip
        except AssertionError as err:
            raise AssertionError(f"{err} (got {len(self.lines)}); {self.stderr()}") from None
        assert self.proc.poll() is None, f"tiremu monitor exited: {self.stderr()}"

    def stderr(self) -> str:
        self._err.flush()
        return f"its stderr: {Path(self._err.name).read_text()[-2000:]!r}"

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(timeout=5)
        self._err.close()
        return self.proc.returncode


def _parts(line: str) -> tuple[float, dict[str, str], dict[str, str], dict[str, dict[str, str]]]:
    """elapsed, the wheel, the status and the inputs of one plain line (each must parse)."""
    elapsed, wheel, status, inputs = line.split(" | ")
    w, s = WHEEL.fullmatch(wheel), STATUS.fullmatch(status)
    assert w is not None and s is not None, line
    found = {}
    for part in inputs.removeprefix("inputs ").split(", "):
        m = INPUT.fullmatch(part)
        assert m is not None, part
        found[m["name"]] = m.groupdict()
    return float(elapsed.removesuffix(" s")), w.groupdict(), s.groupdict(), found


def _inputs(config: Path) -> dict[str, tuple[int, float, float]]:
    """The config's inputs: name -> (frame ID, rate [Hz], timeout [s])."""
    from tiremu.daemon.config import load_config

    cfg = load_config(config, check_permissions=False)
    return {i.name: (i.frame_id, i.rate_hz, i.timeout_s) for w in cfg.wheels for i in w.inputs}


def test_monitor_plain_lines_and_a_stopped_input(fed: Service, tmp_path: Path) -> None:
    """Per-wheel lines match the truth and candump; stopped inputs show as MISSING within
    one interval of being overdue, and not before."""
    truth = fed.feeder.point
    config = fed.workdir / "tiremu.toml"
    inputs = _inputs(config)
    with h.Candump(tmp_path / "bus.log") as cap:
        mon = PlainMonitor(config, tmp_path / "monitor.err")
        # it imports what the service imports: allow it what the service took to start here
        startup_s = max(300.0, 3 * fed.startup_s)
        try:
            mon.wait_lines(1, startup_s)
            mon.wait_lines(6, startup_s)
            t_pause, t_pause_wall = time.monotonic(), time.time()
            fed.feeder.pause()

            def all_missing() -> bool:
                return bool(mon.lines) and all(
                    i["state"] == "MISSING" for i in _parts(mon.lines[-1][2])[3].values()
                )

            h.wait_for(all_missing, startup_s, "every input MISSING in the monitor", step=0.2)
            mon.wait_lines(len(mon.lines) + 2, startup_s)  # two more, still MISSING
        finally:
            t_resume, t_resume_wall = time.monotonic(), time.time()
            fed.feeder.resume()
            rc = mon.stop()
        frames = cap.stop()
    err = (tmp_path / "monitor.err").read_text()
    assert rc in (0, 130), (rc, err)  # SIGINT: tiremu's "interrupted" exit
    parsed = [(t, wall, *_parts(line)) for t, wall, line in mon.lines]
    fed_lines = [p for p in parsed[1:] if p[0] < t_pause]  # the first: maybe a partial second
    assert len(fed_lines) >= 4, mon.lines

    # while fed: VALID at the truth, E2E clean, counts growing at the rate candump saw over
    # the same span (the lines' arrival; the service's rate varies on a loaded host)
    span = (fed_lines[0][1], fed_lines[-1][1])

    def rate(can_id: int) -> float:
        n = sum(span[0] < f.t <= span[1] for f in h.of_id(frames, can_id))
        return n / (span[1] - span[0])

    est_rate = rate(h.EST_FR)
    oks = []
    for _, _, _, w, s, _ in fed_lines:
        assert w["q"] == "VALID" and abs(float(w["mu"]) - truth.mu) <= TOL_MU, w
        assert abs(float(w["slip"]) - truth.alpha_deg) <= 0.05 and w["lb"] == "0", w
        assert (w["lost"], w["seq"], w["crc"]) == ("0", "0", "0"), w
        assert s["service"] == "RUNNING" and s["bus"] == "ERROR_ACTIVE" and s["crc"] == "0", s
        oks.append(int(w["ok"]))
    steps = [b - a for a, b in itertools.pairwise(oks)]
    assert all(d > 0 for d in steps), oks
    per_interval = statistics.mean(steps)
    assert 0.5 * est_rate * INTERVAL_S <= per_interval <= 1.5 * est_rate * INTERVAL_S, (
        oks,
        est_rate,
    )
    # the status frame's counters as candump's frames decode them (nothing rejected meanwhile)
    page1 = [p for p in h.status_pages(frames, 1) if p["_t"] < t_pause_wall]
    rejected = {p["RejectedFrames"] for p in page1}
    assert len(rejected) == 1, rejected
    assert {int(s["rejected"]) for *_, s, _ in fed_lines} == rejected
    # input rates against candump's
    for name, (can_id, rate_hz, _) in inputs.items():
        if rate_hz < 10:
            continue  # too few frames in the monitor's 1 s window to compare rates
        seen = rate(can_id)
        shown = statistics.median(float(i[name]["rate"]) for *_, i in fed_lines)
        assert abs(shown - seen) <= 0.15 * seen + 1.0, (name, shown, seen)
        assert all(i[name]["state"] == "OK" for *_, i in fed_lines), name

    # the inputs stopped: MISSING once overdue (never before), within one interval
    after = [p for p in parsed if t_pause <= p[0] < t_resume]
    for name, (can_id, _, timeout_s) in inputs.items():
        # the kernel's receive time of its last frame before the sender resumed
        last = max(f.t for f in h.of_id(frames, can_id) if f.t < t_resume_wall)
        k = next(k for k, p in enumerate(after) if p[5][name]["state"] == "MISSING")
        _, wall, elapsed, *_ = after[k]
        age = float(after[k][5][name]["age"])
        # the monitor read the last frame no earlier than the kernel received it
        assert wall >= last + timeout_s, (name, wall - last)
        # the monitor's own view: overdue at most one of its intervals before it said so: the
        # one since its line before, as its lines say (+ 0.1 s, their elapsed time's one
        # decimal; + 5 ms, the age's rounding)
        interval = elapsed - parsed[parsed.index(after[k]) - 1][2]
        assert timeout_s <= age <= timeout_s + interval + 0.105, (name, age, interval)
        assert all(p[5][name]["state"] == "MISSING" for p in after[k:]), name
        print(
            f"\n[socketcan] monitor: {name} MISSING {wall - last:.2f} s after its last frame "
            f"(timeout {timeout_s:g} s; shown age {age:.2f} s at {elapsed:.1f} s)"
        )
    # the wheel's quality after the inputs stopped: what the service sent (candump)
    sent = {h.quality(f) for f in h.of_id(frames, h.EST_FR) if t_pause_wall <= f.t < t_resume_wall}
    shown_q = {p[3]["q"] for p in after}
    assert shown_q <= sent and shown_q - {"VALID"}, (shown_q, sent)
    print(
        f"[socketcan] monitor --plain: {len(parsed)} lines, {len(fed_lines)} while fed at mu "
        f"{truth.mu}; E2E ok +{per_interval:.1f} per {INTERVAL_S:g} s (candump: "
        f"{est_rate * INTERVAL_S:.1f}); qualities after the stop {sorted(shown_q)}"
    )


# `tiremu feed` at a tenth of real time sends the shipped config's rates slowed to this
# VM's service config: transducers 500 -> 50 Hz, slip 250 -> 25 Hz (pressure 10 -> 1 Hz,
# within its 2 s timeout)
FEED_SPEED = 0.1
FEED_MU = 0.9


def feed_tol_mu(mu: float) -> float:
    """The estimator's accuracy bound on the faithful preset, feed's default (E2 of
    docs/envelope.md, a p99 over the VALID ticks): the truth is the friction at the actual
    sliding speed."""
    return max(0.02, 0.05 * mu)


# E2's bound is a p99: offline, this drive slowed 10x through the VM config (12 seeds,
# 35,894 VALID ticks) put 0.43 % of the ticks beyond it, so some of a few dozen monitor lines
# may be (two CI runs failed so: 0.910 and 0.921 against 0.876). A line is judged by the
# bound plus the noise it says it carries (its mu_std, E4); the lines' median by the bound.
FEED_LINE_SIGMAS = 3.0


def test_monitor_plain_on_tiremu_feed(fed: Service, tmp_path: Path) -> None:
    """``tiremu feed`` (steady cornering at mu 0.9, slowed to the service config's rates)
    feeds the shared service in place of the sensor sender: the monitor's lines are VALID
    at the feed's truth with clean E2E, its input rates are candump's; the feed stopped
    (SIGSTOP), every input shows MISSING once overdue, not before."""
    config = fed.workdir / "tiremu.toml"
    inputs = _inputs(config)
    truth_csv = tmp_path / "feed.truth.csv"
    feed_err = tmp_path / "feed.err"
    settings = [f"mu_dry={FEED_MU}", f"mu_wet={FEED_MU}", "a_y=7", "duration=30"]
    cmd = [h.TIREMU, "feed", "--scenario", "friction_change", "--speed", str(FEED_SPEED),
           "--truth", str(truth_csv), "-q", "-i", "socketcan", "-c", h.IFACE]  # fmt: skip
    for s in settings:
        cmd += ["--set", s]
    fed.feeder.pause()
    feed: subprocess.Popen[bytes] | None = None
    startup_s = max(300.0, 3 * fed.startup_s)
    try:
        with h.Candump(tmp_path / "bus.log") as cap, open(feed_err, "w") as err_fh:
            feed = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err_fh)
            mon = PlainMonitor(config, tmp_path / "monitor.err")
            try:

                def valid_lines() -> int:
                    return sum(_parts(line)[1]["q"] == "VALID" for *_, line in mon.lines[1:])

                h.wait_for(lambda: valid_lines() >= 5 or feed.poll() is not None, startup_s,
                           "5 VALID lines of the monitor on tiremu feed", step=0.5)  # fmt: skip
                assert feed.poll() is None, feed_err.read_text()
                t_pause = time.monotonic()
                feed.send_signal(signal.SIGSTOP)

                def all_missing() -> bool:
                    return all(
                        i["state"] == "MISSING" for i in _parts(mon.lines[-1][2])[3].values()
                    )

                h.wait_for(all_missing, startup_s, "every input MISSING in the monitor", step=0.2)
                mon.wait_lines(len(mon.lines) + 1, startup_s)
            finally:
                t_resume_wall = time.time()
                rc = mon.stop()
            frames = cap.stop()
    finally:
        if feed is not None and feed.poll() is None:
            feed.send_signal(signal.SIGTERM)  # delivered at SIGCONT: it stops before a burst
            feed.send_signal(signal.SIGCONT)
            feed.wait(timeout=60)
        fed.feeder.resume()
    fed.wait_valid(120)
    assert rc in (0, 130), (rc, (tmp_path / "monitor.err").read_text())
    truth_mu = {float(row.split(",")[2]) for row in truth_csv.read_text().splitlines()[1:]}
    assert len(truth_mu) == 1, sorted(truth_mu)[:5]  # steady: one mu at its sliding speed
    (mu_true,) = truth_mu
    parsed = [(t, wall, *_parts(line)) for t, wall, line in mon.lines[1:]]
    valid = [p for p in parsed if p[0] < t_pause and p[3]["q"] == "VALID"]
    assert len(valid) >= 5, mon.lines
    bound = feed_tol_mu(mu_true)
    errors = [float(w["mu"]) - mu_true for *_, w, _, _ in valid]
    assert abs(statistics.median(errors)) <= bound, (errors, mu_true)
    for *_, w, s, _ in valid:
        line_bound = bound + FEED_LINE_SIGMAS * float(w["std"])
        assert abs(float(w["mu"]) - mu_true) <= line_bound, (w, mu_true, line_bound)
        assert (w["lost"], w["seq"], w["crc"]) == ("0", "0", "0"), w
        assert s["service"] == "RUNNING" and s["crc"] == "0", s
    # input rates as candump saw them over the VALID lines' span
    span = (valid[0][1], valid[-1][1])
    for name, (can_id, rate_hz, _) in inputs.items():
        if rate_hz < 10 or span[1] - span[0] < 2.0:
            continue
        seen = sum(span[0] < f.t <= span[1] for f in h.of_id(frames, can_id)) / (span[1] - span[0])
        shown = statistics.median(float(p[5][name]["rate"]) for p in valid)
        assert abs(shown - seen) <= 0.15 * seen + 1.0, (name, shown, seen)
    # the feed stopped: each input MISSING once overdue, never before
    after = [p for p in parsed if p[0] >= t_pause]
    for name, (can_id, _, timeout_s) in inputs.items():
        last = max(f.t for f in h.of_id(frames, can_id) if f.t < t_resume_wall)
        k = next(k for k, p in enumerate(after) if p[5][name]["state"] == "MISSING")
        assert after[k][1] >= last + timeout_s, (name, after[k][1] - last)
        assert all(p[5][name]["state"] == "MISSING" for p in after[k:]), name
    print(
        f"\n[socketcan] monitor --plain on tiremu feed (x{FEED_SPEED:g}): {len(valid)} VALID "
        f"lines, mu {min(float(p[3]['mu']) for p in valid):.3f}-"
        f"{max(float(p[3]['mu']) for p in valid):.3f} (truth {mu_true:.3f}); every input "
        f"MISSING after the feed stopped"
    )
