"""The virtual vehicle (tiremu feed), offline estimation (tiremu estimate) and the demo."""

from __future__ import annotations

import csv
import subprocess
import sys
import threading
import uuid
from pathlib import Path

import can
import numpy as np
import pytest

from tests.brush_frames import Point
from tests.daemon_configs import write_config
from tests.test_daemon_service import Feeder
from tiremu.cli import main
from tiremu.daemon.config import load_config
from tiremu.daemon.runner import build_service
from tiremu.dbc import load_reference
from tiremu.replay.feed import FeedOptions, simulate
from tiremu.replay.mcap_reader import read_records
from tiremu.replay.offline import replay_recording
from tiremu.sim.scenarios import SCENARIOS, DryWetIcy, Setup, params
from tiremu.sim.vehicle_frames import encode_many

ROOT = Path(__file__).resolve().parents[1]


def test_vectorised_encoding_equals_cantools_on_every_message():
    db = load_reference()
    rng = np.random.default_rng(5)
    for m in db.messages:
        n = 50
        values = {}
        for s in m.signals:
            if s.multiplexer_ids:
                continue
            lo = s.minimum if s.minimum is not None else 0
            hi = s.maximum if s.maximum is not None else 2**s.length - 1
            values[s.name] = rng.uniform(lo, hi, n)
        if m.is_multiplexed():
            continue  # the status frame is built by daemon.frames, not the feeder
        fast = encode_many(m, values)
        for i in range(n):
            ref = m.encode({k: float(v[i]) for k, v in values.items()}, scaling=True)
            assert bytes(fast[i]) == ref, m.name


def test_feed_is_deterministic_for_a_seed():
    a = simulate(FeedOptions(seed=3, duration=2.0))
    b = simulate(FeedOptions(seed=3, duration=2.0))
    c = simulate(FeedOptions(seed=4, duration=2.0))
    assert a.payloads == b.payloads and np.array_equal(a.t, b.t)
    assert a.payloads != c.payloads


def test_feed_set_reaches_the_scenario_and_its_setup():
    short = {"t_dry": "1", "t_wet": "1", "t_icy": "1", "t_ramp": "0.2"}
    drive = simulate(
        FeedOptions(
            "dry_wet_icy", short | {"mu_icy": "0.2", "ay_icy": "1.5", "speed": "12", "noise": "0"}
        )
    )
    assert drive.scenario == DryWetIcy(
        mu_icy=0.2, ay_icy=1.5, t_dry=1.0, t_wet=1.0, t_icy=1.0, t_ramp=0.2, speed=12.0
    )
    fr = drive.truth["FR"]
    assert fr["t_s"][-1] == pytest.approx(3.0)
    icy = fr["t_s"] > 2.05
    assert np.all(np.abs(fr["mu"][icy] - 0.2) < 0.005)  # mu(slip speed), docs/model.md 2.11
    assert drive.at_limit_s == 0.0  # 1.5 m/s^2 is 0.76 of what mu = 0.2 carries
    quiet = simulate(FeedOptions("dry_wet_icy", short | {"noise": "0"}))
    noisy = simulate(FeedOptions("dry_wet_icy", short))
    assert quiet.payloads != noisy.payloads
    # the default 2.35 m/s^2 on ice of mu = 0.2 is more than it carries: said, not hidden
    too_much = simulate(FeedOptions("dry_wet_icy", short | {"mu_icy": "0.2"}))
    assert too_much.at_limit_s == pytest.approx(1.0, abs=0.02)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "foo=1"], "--set foo: not a parameter of skid_pad (valid: radius, v0,"),
        (["--set", "accel=fast"], "--set accel=fast: expected a number >= 0"),
        (["--set", "accel"], "--set accel: expected KEY=VALUE"),
        (["--set", "pressure=3.5"], "--set pressure=3.5: outside the faithful preset's contact"),
        (["--scenario", "ice"], "--scenario ice: unknown scenario (valid: skid_pad, sine_steer"),
        (["--preset", "nope"], "--preset unknown preset 'nope'"),
    ],
)
def test_feed_rejects_a_bad_option_in_one_line(tmp_path, capsys, args, message):
    assert main(["feed", "-o", str(tmp_path / "x.log"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "x.log").exists()


def test_feed_lists_every_scenario_and_parameter_with_its_default(capsys):
    assert main(["feed", "--list-scenarios"]) == 0
    out = capsys.readouterr().out
    for name, cls in SCENARIOS.items():
        assert f"\n{name}:\n" in out
        for p in params(cls):
            assert p.line() in out
    assert "mu_icy = 0.3 " in out and "clockwise = true" in out
    assert "every scenario also takes:" in out
    assert all(f"  {p.line()}" in out for p in params(Setup))


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".log", ".blf"])
def test_feed_then_estimate_recovers_the_true_mu(tmp_path, capsys, suffix):
    log = tmp_path / f"drive{suffix}"
    assert main(["feed", "-o", str(log), "--seed", "2"]) == 0
    assert (tmp_path / "drive.truth.csv").is_file()
    out = tmp_path / "est.csv"
    assert main(["estimate", str(log), "-o", str(out), "--plot", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").stat().st_size > 10_000
    rows = _read_csv(out)
    truth = _read_csv(tmp_path / "drive.truth.csv")
    t_true = np.array([float(r["t_s"]) for r in truth])
    mu_true = np.array([float(r["mu"]) for r in truth])
    slip_true = np.array([float(r["slip_angle_deg"]) for r in truth])
    valid = [r for r in rows if r["quality"] == "VALID"]
    assert len(valid) > 300
    t = np.array([float(r["t_s"]) for r in valid])
    err = np.interp(t, t_true, mu_true) - np.array([float(r["mu"]) for r in valid])
    slip = np.abs(np.interp(t, t_true, slip_true))
    # the paper's findings (docs/model.md 3.2 P3) allow 0.10 from 2 deg on; faithful TreadSim is
    # exact
    assert np.all(slip >= 2.0 - 0.3)  # at mu = 1 the conditioning gate holds small slip back
    assert np.max(np.abs(err)) <= 0.05
    assert abs(np.mean(err)) <= 0.01
    report = capsys.readouterr().err
    assert "2-3    deg" in report and "VALID" in report


def test_estimate_reproduces_the_service_byte_for_byte(tmp_path):
    channel = uuid.uuid4().hex
    cfg = load_config(
        write_config(
            tmp_path,
            wheels=("FL", "FR"),
            channel=channel,
            timeouts_ms=(100.0, 100.0, 150.0, 1000.0),
        )
    )
    service = build_service(cfg, record_dir=tmp_path / "rec")
    feeder = Feeder(channel, {"FL": Point(3.0, 0.7), "FR": Point(5.0, 1.05)}, seconds=1.3)
    feeder.start()
    service.run(duration_s=1.2)
    recording = next((tmp_path / "rec").glob("*.mcap"))
    result = replay_recording(read_records(recording), cfg)
    assert result.dropped_records == 0
    assert len(result.recorded_tx) > 10  # ticks: fewer on a loaded machine, never none
    first = next(
        (
            i
            for i, (a, b) in enumerate(zip(result.sent, result.recorded_tx, strict=False))
            if a != b
        ),
        None,
    )
    assert result.reproduced is True, (
        first,
        len(result.sent),
        len(result.recorded_tx),
        result.sent[first - 1 : first + 2] if first else None,
        result.recorded_tx[first - 1 : first + 2] if first else None,
    )
    # and through the command, with the recording's attached config
    out = tmp_path / "est.parquet"
    assert main(["estimate", str(recording), "-o", str(out)]) == 0
    import pyarrow.parquet as pq

    table = pq.read_table(out)
    assert set(table.column("wheel").to_pylist()) == {"FL", "FR"}


def test_estimate_of_a_truncated_log_keeps_what_came_before(tmp_path, capsys):
    log = tmp_path / "drive.log"
    assert main(["feed", "-o", str(log), "--duration", "3"]) == 0
    lines = log.read_text().splitlines()
    log.write_text("\n".join(lines[:2000]) + "\n(garbage line\n" + "\n".join(lines[2000:]) + "\n")
    out = tmp_path / "est.csv"
    assert main(["estimate", str(log), "-o", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "drive.log" in err and "line 2001" in err
    rows = _read_csv(out)
    assert 0 < float(rows[-1]["t_s"]) - float(rows[0]["t_s"]) < 3.0


def test_estimate_bad_input_is_one_line(tmp_path, capsys):
    def one_line() -> str:
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1, lines
        return lines[0]

    assert main(["estimate", str(tmp_path / "nope.log"), "-o", str(tmp_path / "x.csv")]) == 2
    assert "nope.log: no such file" in one_line()
    bad = tmp_path / "x.log"
    bad.write_text("(0.0) vcan0 101#00\n")
    assert main(["estimate", str(bad), "-o", str(tmp_path / "x.txt")]) == 2
    assert "unknown output format" in one_line()
    config = tmp_path / "bad.toml"
    config.write_bytes(b"[service]\ntick_ms = \xff\n")
    assert main(["estimate", str(bad), "--config", str(config), "-o", str(tmp_path / "x.csv")]) == 2
    assert "bad.toml: line 2: not UTF-8" in one_line()
    assert not (tmp_path / "x.csv").exists()


def test_feed_on_a_virtual_bus_sends_the_drive(tmp_path):
    channel = uuid.uuid4().hex
    listener = can.Bus(interface="virtual", channel=channel)
    args = [
        "feed",
        "--interface",
        "virtual",
        "--channel",
        channel,
        "--duration",
        "1.0",
        "--speed",
        "5",
    ]
    done = threading.Thread(target=main, args=(args,))
    done.start()
    done.join(30)
    got = []
    while (m := listener.recv(timeout=0)) is not None:
        got.append(m)
    listener.shutdown()
    expected = simulate(FeedOptions(duration=1.0))
    assert [m.arbitration_id for m in got] == [int(i) for i in expected.ids]
    assert [bytes(m.data) for m in got] == expected.payloads


@pytest.mark.slow
def test_demo_prints_the_live_view_and_writes_its_files(tmp_path):
    short = ["t_dry=2", "t_wet=2", "t_icy=2", "t_ramp=0.5"]
    r = subprocess.run(
        [sys.executable, "-m", "tiremu", "demo", "-o", str(tmp_path), "--speed", "2"]
        + [f"--set={s}" for s in short],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "surface  FR: true mu  estimate  quality" in out and "summary FR" in out
    # one summary row per surface, its VALID estimates within the faithful preset's bound
    rows = {}
    for line in out.splitlines():
        words = line.split()
        if words[:1] in (["dry"], ["wet"], ["icy"]) and "%" in words:
            rows[words[0]] = words
    assert set(rows) == {"dry", "wet", "icy"}, out
    for name, words in rows.items():
        true_mu = float(words[1])
        assert true_mu == pytest.approx({"dry": 0.97, "wet": 0.59, "icy": 0.30}[name], abs=0.02)
        if "no" not in words:  # how many ticks are VALID depends on the machine's load
            rms, max_abs = float(words[-2]), float(words[-1])
            assert rms <= max(0.02, 0.05 * true_mu) and max_abs <= 0.1, line
    assert "dry -> wet at 2.0 s" in out and "wet -> icy at 4.0 s" in out
    assert (tmp_path / "demo.png").stat().st_size > 10_000
    records = list(read_records(tmp_path / "demo.mcap"))
    topics = {rec.topic for rec in records}
    assert {"/can/meas", "/can/meas/tx", "/tiremu/tick", "/tiremu/estimate/FR"} <= topics


def test_demo_rejects_a_bad_setting_in_one_line(capsys):
    assert main(["demo", "--set", "mu_ice=0.2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--set mu_ice: not a parameter of dry_wet_icy" in err[0]
    assert "mu_icy" in err[0]


@pytest.mark.slow
def test_compare_model_writes_the_fig_6_figure(tmp_path, capsys):
    log = tmp_path / "drive.log"
    assert main(["feed", "-o", str(log), "--duration", "14"]) == 0
    out = tmp_path / "est.csv"
    assert main(["estimate", str(log), "-o", str(out), "--compare-model", "faithful"]) == 0
    png = tmp_path / "est.model-FR.png"
    assert png.stat().st_size > 10_000
    bad = ["estimate", str(log), "-o", str(out), "--force", "--compare-model", "nope"]
    assert main(bad) == 2
    assert "--compare-model nope" in capsys.readouterr().err


def test_measured_curves_fold_both_slip_signs():
    from tiremu.replay.model_compare import measured_curves

    inputs = [
        (0, {"FR": {"fy": -1000.0, "fz": 4000.0, "mz": 20.0, "alpha": 1.0, "pressure": 2.3}}),
        (1, {"FR": {"fy": 1000.0, "fz": 4000.0, "mz": -20.0, "alpha": -1.0, "pressure": None}}),
        (2, {"FR": {"fy": None, "fz": 4000.0, "mz": -20.0, "alpha": -1.0, "pressure": None}}),
    ]
    m = measured_curves(inputs, "FR", 2.4)
    assert list(m.alpha_deg) == [1.0, 1.0]
    assert list(m.fy_fz) == [0.25, 0.25] and list(m.mz) == [20.0, 20.0]
    assert m.pressure_bar == 2.3


GOLDEN = ROOT / "tests" / "data" / "golden" / "golden.mcap"


def _sent_ticks(tick_mono_ns: list[int], sent_mono_ns: list[int]) -> list[int]:
    """For each frame sent, the index of the tick it follows (the last at or before it)."""
    return [int(i) for i in np.searchsorted(tick_mono_ns, sent_mono_ns, side="right") - 1]


def test_estimate_and_decode_of_a_recording_share_one_time_axis(tmp_path, capsys):
    """Each re-estimated tick (wall time) meets the EST_FR frame the service sent at that
    tick in the decoded recording, a send latency later, with the same mu (null where the
    frame said NOT_AVAILABLE); t_mono_ns is the tick's monotonic time."""
    pq = pytest.importorskip("pyarrow.parquet")
    est, dec = tmp_path / "est.parquet", tmp_path / "dec.parquet"
    assert main(["estimate", str(GOLDEN), "-o", str(est)]) == 0
    assert main(["decode", str(GOLDEN), "--dbc", "reference", "-o", str(dec), "--include-tx",
                 "--signals", "EST_FR.Mu$", "--tolerant"]) == 0  # fmt: skip
    e = pq.read_table(est).to_pydict()
    d = pq.read_table(dec).to_pydict()
    ticks = {
        int(r.data["t_mono_ns"]): r.log_time
        for r in read_records(GOLDEN)
        if r.topic == "/tiremu/tick"
    }
    assert [ticks[t] / 1e9 for t in e["t_mono_ns"]] == pytest.approx(e["t_s"], abs=1e-6)
    assert min(e["t_s"]) > 1.7e9  # wall-clock time, not seconds since boot
    # the tick each sent frame follows; a tick sends none only while its bus is not open:
    # BUS_FAULT, or NOT_AVAILABLE while there is no held value (docs/can-interface.md 3)
    sent_ticks = _sent_ticks(e["t_mono_ns"], d["t_mono_ns"])
    assert sent_ticks == sorted(set(sent_ticks)) and len(sent_ticks) == len(d["t"])
    unsent = set(range(len(e["t_s"]))) - set(sent_ticks)
    faults = {"BUS_FAULT", "NOT_AVAILABLE"}
    assert len(unsent) < 5 and {e["quality"][i] for i in unsent} <= faults, unsent
    e = {k: [v[i] for i in sent_ticks] for k, v in e.items()}
    t_sent = np.array(d["t"])
    latency = t_sent - np.array(e["t_s"])  # the service sends each tick's frame after it
    assert latency.min() >= 0 and np.median(latency) < 0.005 and latency.max() < 0.2
    mono_latency = np.array(d["t_mono_ns"]) - np.array(e["t_mono_ns"])  # both clocks agree
    assert mono_latency.min() >= 0 and np.abs(mono_latency / 1e9 - latency).max() < 0.005
    assert [v is None for v in d["value"]] == [v is None for v in e["mu"]]
    sent = [(a, b) for a, b in zip(d["value"], e["mu"], strict=True) if a is not None]
    assert sent and all(abs(a - b) <= 0.0005 for a, b in sent)  # the frame's 0.001 steps
    assert None in e["mu"] and e["codes"][e["mu"].index(None)].startswith("mu=NOT_AVAILABLE")


def test_estimate_outputs_write_no_reserved_code_as_a_number(tmp_path):
    import json

    from mcap.reader import make_reader

    csv_out, mcap_out = tmp_path / "est.csv", tmp_path / "est.mcap"
    assert main(["estimate", str(GOLDEN), "-o", str(csv_out)]) == 0
    assert main(["estimate", str(GOLDEN), "-o", str(mcap_out)]) == 0
    rows = _read_csv(csv_out)
    na = [r for r in rows if "mu=NOT_AVAILABLE" in r["codes"]]
    assert na and all(r["mu"] == "" for r in na)
    assert all(float(r["mu"]) <= 2.0 for r in rows if r["mu"])
    with open(mcap_out, "rb") as f:
        records = [(m.log_time, json.loads(m.data)) for _, _, m in make_reader(f).iter_messages()]
    assert [d["mu"] for _, d in records] == [float(r["mu"]) if r["mu"] else None for r in rows]
    assert all(d["codes"]["mu"] == "NOT_AVAILABLE" for _, d in records if d["mu"] is None)
    assert [t for t, _ in records] == [round(float(r["t_s"]) * 1e9) for r in rows]
    assert [d["t_mono_ns"] for _, d in records] == [int(r["t_mono_ns"]) for r in rows]


def test_feed_writes_wall_clock_times_from_start(tmp_path, capsys):
    log = tmp_path / "d.log"
    assert main(["feed", "-o", str(log), "--duration", "0.5", "--start",
                 "2026-05-04T10:00:00Z"]) == 0  # fmt: skip
    start = 1777888800.0  # 2026-05-04T10:00:00Z
    first = float(log.read_text().split()[0].strip("()"))
    assert first == pytest.approx(start + float(simulate(FeedOptions(duration=0.5)).t[0]))
    truth = _read_csv(tmp_path / "d.truth.csv")
    assert start <= float(truth[0]["t_s"]) < start + 0.5
    now = tmp_path / "now.log"
    before = __import__("time").time()
    assert main(["feed", "-o", str(now), "--duration", "0.2"]) == 0
    assert abs(float(now.read_text().split()[0].strip("()")) - before) < 60
    capsys.readouterr()
    rel = tmp_path / "rel.log"
    assert main(["feed", "-o", str(rel), "--duration", "0.2", "--start", "0"]) == 0
    assert main(["decode", str(rel), "--dbc", "reference", "-o", str(tmp_path / "r.csv")]) == 0
    notes = [ln for ln in capsys.readouterr().err.splitlines() if "relative" in ln]
    assert len(notes) == 1 and "rel.log" in notes[0]
    with pytest.raises(SystemExit) as exit_:
        main(["feed", "-o", str(tmp_path / "x.log"), "--start", "soon"])
    assert exit_.value.code == 2 and "--start: 'soon': expected" in capsys.readouterr().err


def test_estimate_gate_column_is_the_status_frames_first_failing_gate(tmp_path):
    """Each page-1 status frame the service sent (sent.log) names the first failing gate
    of the tick whose estimate frame it follows: the estimate table's ``gate`` there."""
    pytest.importorskip("pyarrow.parquet")
    out, dec = tmp_path / "est.csv", tmp_path / "dec.parquet"
    assert main(["estimate", str(GOLDEN), "-o", str(out)]) == 0
    assert main(["decode", str(GOLDEN), "--dbc", "reference", "-o", str(dec), "--include-tx",
                 "--signals", "EST_FR.Mu$", "--tolerant"]) == 0  # fmt: skip
    import pyarrow.parquet as pq

    rows = _read_csv(out)
    sent_mono = pq.read_table(dec).to_pydict()["t_mono_ns"]
    # the ticks that sent frames (none while the output bus is not open), in sent.log order
    sent_ticks = _sent_ticks([int(r["t_mono_ns"]) for r in rows], sent_mono)
    gates = [rows[i]["gate"] for i in sent_ticks]
    status = load_reference().get_message_by_name("STATUS")
    tick, checked = -1, 0
    for line in (GOLDEN.parent / "sent.log").read_text().split():
        ident, data = line.split("#")
        if int(ident, 16) == 0x301:  # EST_FR: a tick that sent
            tick += 1
        elif int(ident, 16) == status.frame_id:
            decoded = status.decode(bytes.fromhex(data))
            if decoded["Page"] == 1:
                assert gates[tick] == str(decoded["FirstFailingGate_FR"]), tick
                checked += 1
    assert tick + 1 == len(gates) and checked > 10
    assert {"NONE", "TRANSIENT"} <= set(gates)


def _stderr_at_a_tty(argv: list[str], cwd: Path) -> tuple[int, str]:
    """Run ``tiremu ARGV`` with stderr on a pseudo-terminal; its exit status and stderr."""
    import os
    import pty
    import re

    master, slave = pty.openpty()
    env = {**os.environ, "TERM": "xterm", "COLUMNS": "160"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "tiremu", *argv], stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL, stderr=slave, env=env, cwd=cwd,
    )  # fmt: skip
    os.close(slave)
    out = b""
    while True:
        try:
            chunk = os.read(master, 65536)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        out += chunk
    os.close(master)
    rc = proc.wait(timeout=120)
    return rc, re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", out.decode(errors="replace"))


@pytest.mark.slow
def test_progress_at_a_terminal_only_and_quiet_silences_it(tmp_path):
    """feed -o, decode and estimate draw their phases at a terminal and still end with
    their summary; --quiet and a pipe leave only the summary lines."""
    rc, err = _stderr_at_a_tty(["feed", "-o", "d.log", "--duration", "1"], tmp_path)
    assert rc == 0 and "writing" in err and "frames" in err and "tiremu feed: wrote" in err
    decode = ["decode", "d.log", "--dbc", "reference", "-o", "d.parquet"]
    rc, err = _stderr_at_a_tty(decode, tmp_path)
    assert rc == 0 and "reading, decoding" in err and "bytes" in err and "ETA" in err
    assert "tiremu decode: d.parquet:" in err
    rc, err = _stderr_at_a_tty(["estimate", "d.log", "-o", "e.csv"], tmp_path)
    assert rc == 0 and "estimating" in err and "tiremu estimate:" in err
    rc, err = _stderr_at_a_tty([*decode, "--force", "--quiet"], tmp_path)
    assert rc == 0 and "reading" not in err and "ETA" not in err and "tiremu decode:" in err
    piped = subprocess.run(
        [sys.executable, "-m", "tiremu", *decode, "--force"], cwd=tmp_path, capture_output=True,
        text=True, timeout=120,
    )  # fmt: skip
    assert piped.returncode == 0 and "\x1b" not in piped.stderr and "ETA" not in piped.stderr
    assert len(piped.stderr.strip().splitlines()) == 1


def test_decode_reads_stdin_and_writes_csv_to_stdout(tmp_path):
    """Like ``cantools decode``: a candump log on stdin, the long table on stdout, the
    summary on stderr; a damaged stdin is one error line naming <stdin>."""
    log = tmp_path / "d.log"
    assert main(["feed", "-o", str(log), "--duration", "0.3", "--quiet"]) == 0
    args = [sys.executable, "-m", "tiremu", "decode", "-", "--dbc", "reference", "-o", "-"]
    r = subprocess.run(args, input=log.read_bytes(), capture_output=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    ref = tmp_path / "ref.csv"
    assert main(["decode", str(log), "--dbc", "reference", "-o", str(ref)]) == 0
    assert r.stdout == ref.read_bytes()
    bad = log.read_bytes()[:500] + b"\n(garbage\n"
    r = subprocess.run(args, input=bad, capture_output=True, timeout=120, cwd=ROOT)
    last = r.stderr.decode().strip().splitlines()[-1]
    assert r.returncode == 1 and last.startswith("tiremu decode: error: <stdin>: ")


def test_estimate_inputs_are_the_filtered_inputs_of_each_rows_tick(tmp_path):
    """``--inputs``: each row gets the filtered inputs of its tick and wheel. The estimate
    frame's slip angle is the filtered slip angle (0.02 deg steps), so the input column
    lines up with it row by row; a timed-out or invalid input is empty (null). The three formats
    hold the same values, and the MCAP records carry the gate."""
    import json

    import pyarrow.parquet as pq
    from mcap.reader import make_reader

    from tiremu.replay.estimate_table import COLUMNS, INPUT_COLUMNS

    outs = {s: tmp_path / f"est{s}" for s in (".csv", ".parquet", ".mcap")}
    for out in outs.values():
        assert main(["estimate", str(GOLDEN), "-o", str(out), "--inputs", "-q"]) == 0
    documented = "in_fx_N in_fy_N in_fz_N in_mz_Nm in_alpha_deg in_speed_mps in_pressure_bar"
    assert list(INPUT_COLUMNS.values()) == documented.split()  # docs/recording-format.md
    with outs[".csv"].open() as f:
        assert next(csv.reader(f)) == [*COLUMNS, *INPUT_COLUMNS.values()]
    rows = _read_csv(outs[".csv"])
    with_slip = [r for r in rows if r["slip_angle"]]
    assert len(with_slip) > 100
    for r in with_slip:
        assert abs(float(r["slip_angle"]) - float(r["in_alpha_deg"])) <= 0.0101, r
    # a timed-out input, or one that sent a reserved code (invalid), gives no number
    for quality in ("HELD_INPUT_TIMEOUT", "HELD_INPUT_INVALID"):
        held = [r for r in rows if r["quality"] == quality]
        assert held and all(any(r[c] == "" for c in INPUT_COLUMNS.values()) for r in held)
    assert all(float(r["in_fz_N"]) > 0 for r in rows if r["quality"] == "VALID")

    def number(text: str) -> float | None:
        return float(text) if text else None

    table = pq.read_table(outs[".parquet"]).to_pydict()
    with outs[".mcap"].open("rb") as f:
        records = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages()]
    assert len(records) == len(rows) == len(table["wheel"])
    for c in INPUT_COLUMNS.values():
        expected = [number(r[c]) for r in rows]
        assert table[c] == expected
        assert [d["inputs"][c] for d in records] == expected
    assert [d["gate"] for d in records] == [r["gate"] for r in rows]


def test_estimate_collects_garbage_rarely_and_restores_the_thresholds(tmp_path, monkeypatch):
    """A log's segments run with the young generation's threshold raised and everything
    collected after each (replay/estimate_cli.py ``_rare_collections``); the process's
    own thresholds are back after the command."""
    import gc

    from tiremu.replay import offline

    log = tmp_path / "d.log"
    assert main(["feed", "-o", str(log), "--duration", "1", "-q"]) == 0
    seen, collected = [], []
    replay_arrays, collect = offline.replay_arrays, gc.collect

    def spy(*args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(gc.get_threshold())
        return replay_arrays(*args, **kwargs)

    monkeypatch.setattr(offline, "replay_arrays", spy)
    monkeypatch.setattr(gc, "collect", lambda *a: collected.append(a) or collect(*a))
    before = gc.get_threshold()
    assert main(["estimate", str(log), "-o", str(tmp_path / "e.csv"), "-q"]) == 0
    assert gc.get_threshold() == before
    assert seen and all(t == (100_000, *before[1:]) for t in seen)
    assert len(collected) >= len(seen)  # every generation, after each segment
