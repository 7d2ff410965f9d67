"""``tiremu monitor``: the library against frames built by the service's own encoders, and
the command on a virtual bus fed by ``tiremu feed`` with the service running."""

from __future__ import annotations

import re
import threading
import time
import uuid

import can
import pytest

from tests.brush_frames import Point, wheel_frames
from tests.daemon_configs import write_config
from tiremu.cli import main
from tiremu.daemon.config import load_config
from tiremu.daemon.frames import (
    Code,
    EstimateFields,
    StatusFields,
    encode_estimates,
    encode_statuses,
)
from tiremu.daemon.notify import Notifier
from tiremu.daemon.service import Service
from tiremu.dbc.e2e import protect
from tiremu.dbc.quality import BusState, Gate, Quality, RecordingState, ServiceState
from tiremu.replay.monitor import reference_monitor, sparkline
from tiremu.replay.monitor_cli import plain_line


def _est(mu: float | Code, quality: Quality, counter: int, data_id: int = 0x301) -> can.Message:
    fields = EstimateFields(mu, quality, 0.012, 0.05, 3.2, False)
    data = encode_estimates([fields], [counter], [data_id])[0]
    return can.Message(arbitration_id=0x301, data=data, is_extended_id=False)


def _status(page: int, counter: int) -> can.Message:
    fields = StatusFields(
        service=ServiceState.DEGRADED,
        recording=RecordingState.ON,
        bus_states=(BusState.ERROR_PASSIVE,),
        healthy_wft=(False, True, False, False),
        healthy_slip=(False, True, False, False),
        nominal_pressure=(False, True, False, False),
        nominal_camber=(False, True, False, False),
        version=(0, 3, 1),
        first_failing_gate=(Gate.NONE, Gate.SLIP_ANGLE, Gate.NONE, Gate.NONE),
        rejected_frames=17,
        missed_ticks=4,
    )
    data = encode_statuses([(fields, page, counter)], 0x310)[0]
    return can.Message(arbitration_id=0x310, data=data, is_extended_id=False)


@pytest.fixture
def monitor(tmp_path):
    return reference_monitor(load_config(write_config(tmp_path)))


def test_estimate_and_status_frames_are_decoded_and_e2e_counted(monitor):
    monitor.feed(0.00, _est(0.853, Quality.VALID, 0))
    monitor.feed(0.01, _est(0.861, Quality.VALID, 1))
    monitor.feed(0.02, _est(0.870, Quality.VALID, 3))  # one lost
    monitor.feed(0.03, _est(0.870, Quality.VALID, 9))  # wrong sequence
    bad = bytearray(_est(0.5, Quality.VALID, 10).data)
    bad[0] ^= 0xFF
    monitor.feed(0.04, can.Message(arbitration_id=0x301, data=bytes(bad), is_extended_id=False))
    monitor.feed(0.05, _est(Code.NOT_AVAILABLE, Quality.HELD_INPUT_TIMEOUT, 11))
    monitor.feed(0.06, _status(0, 0))
    monitor.feed(0.16, _status(1, 1))
    snap = monitor.snapshot(0.2)
    (fr,) = snap.wheels
    assert fr.position == "FR"
    assert fr.fields is not None
    assert fr.fields["mu"] == "NOT_AVAILABLE"
    assert fr.fields["quality"] == "HELD_INPUT_TIMEOUT"
    assert fr.fields["mu_std"] == pytest.approx(0.012)  # raw 6 x 0.002
    assert fr.fields["age"] == pytest.approx(0.05)
    assert fr.fields["slip_angle"] == pytest.approx(3.2, abs=0.01)
    assert fr.fields["lower_bound"] is False
    assert fr.age_s == pytest.approx(0.15)
    # INITIAL, OK, OK_SOME_LOST, WRONG_SEQUENCE, ERROR (not decoded), OK_SOME_LOST (9 -> 11)
    assert fr.e2e == {"ok": 4, "lost": 2, "sequence": 1, "crc": 1}
    assert len(fr.mu_history) == 40 and fr.mu_history[-1] is None  # the last bin's last mu
    s = snap.status
    assert (s.service, s.recording) == ("DEGRADED", "ON")
    assert s.buses == {"meas": "ERROR_PASSIVE"}
    assert s.gates == {"FR": "SLIP_ANGLE"}
    assert (s.rejected, s.missed) == (17, 4)
    assert s.e2e == {"ok": 2, "lost": 0, "sequence": 0, "crc": 0}
    line = plain_line(snap, 1.0)
    assert "FR mu NOT_AVAILABLE HELD_INPUT_TIMEOUT std 0.012" in line
    assert "status DEGRADED rec ON meas ERROR_PASSIVE gate FR SLIP_ANGLE rejected 17" in line


def test_inputs_are_counted_against_their_rates_and_a_stopped_one_is_missing(monitor):
    p = Point(4.0, 0.9)
    t = 0.0
    for k in range(1, 1001):  # 2 s on the reference schedule
        t = k * 0.002
        for msg in wheel_frames("FR", p, t):
            monitor.feed(t, msg)
    health = {i.name: i for i in monitor.input_health(t)}
    assert {n: h.state for n, h in health.items()} == dict.fromkeys(health, "OK")
    assert health["forces"].rate_hz == pytest.approx(500, abs=1)
    assert health["slip"].rate_hz == pytest.approx(250, abs=1)
    assert health["pressure"].rate_hz == pytest.approx(10, abs=1)
    # the slip sensor stops: missing once its timeout (40 ms) is past, the others go on
    for k in range(1001, 1101):
        t = k * 0.002
        for msg in wheel_frames("FR", p, t):
            if msg.arbitration_id != 0x121:
                monitor.feed(t, msg)
    health = {i.name: i for i in monitor.input_health(t)}
    assert health["slip"].state == "MISSING" and health["slip"].age_s == pytest.approx(0.2)
    assert health["forces"].state == "OK"
    assert monitor.other_frames == 0


def test_an_input_never_seen_is_never_and_other_ids_are_only_counted(monitor):
    assert monitor.never_seen() is not None
    monitor.feed(0.0, can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False))
    assert {i.state for i in monitor.input_health(1.0)} == {"NEVER"}
    assert monitor.other_frames == 1
    assert monitor.never_seen() == (
        "no frame of the config's inputs forces 0x101, moments 0x109, slip 0x121, "
        "pressure 0x131; most frequent other IDs: 0x7ff (1)"
    )
    assert plain_line(monitor.snapshot(1.0), 1.0).split(" | ")[1] == "FR -"


def test_a_frame_that_fails_e2e_is_counted_not_shown(monitor):
    data = protect(bytes(8), 0x300, 0)  # another wheel's Data ID on FR's frame
    monitor.feed(0.0, can.Message(arbitration_id=0x301, data=data, is_extended_id=False))
    (fr,) = monitor.snapshot(0.1).wheels
    assert fr.fields is None and fr.e2e["crc"] == 1


def test_mu_history_is_binned_over_the_last_seconds(monitor):
    for k in range(10):
        monitor.feed(float(k), _est(0.1 * k, Quality.VALID, k))
    (fr,) = monitor.snapshot(10.0).wheels
    values = [m for m in fr.mu_history if m is not None]
    assert values == [pytest.approx(0.1 * k) for k in range(10)]
    assert fr.mu_history[::4] == tuple(pytest.approx(0.1 * k) for k in range(10))


def test_sparkline_scales_to_the_top_and_shows_gaps():
    assert sparkline((0.0, 0.6, 1.2, None, 2.4)) == "▁▃▅ █"  # 0, 1.75, 3.5, 7 of 7
    assert sparkline((0.0, 0.6, 1.2)) == "▁▅█"  # top 1.2: 0, 3.5, 7


@pytest.mark.slow
def test_monitor_plain_on_a_bus_fed_by_tiremu_feed_with_the_service_running(tmp_path, capsys):
    channel = uuid.uuid4().hex
    config = write_config(tmp_path, channel=channel, timeouts_ms=(100.0, 100.0, 150.0, 1000.0))
    service = Service(load_config(config), notifier=Notifier(None))
    service_thread = threading.Thread(target=service.run, kwargs={"duration_s": 600}, daemon=True)
    service_thread.start()
    watch = can.Bus(interface="virtual", channel=channel)
    feed = [
        "feed",
        "--interface",
        "virtual",
        "--channel",
        channel,
        "--duration",
        "3",
    ]  # skid_pad: slow start
    feeder = threading.Thread(target=main, args=(feed,), daemon=True)
    feeder.start()
    deadline = time.monotonic() + 120  # the feed simulates its drive first
    while (m := watch.recv(timeout=1.0)) is None or m.arbitration_id != 0x101:
        assert feeder.is_alive() and time.monotonic() < deadline, "tiremu feed sent nothing"
    watch.shutdown()
    try:
        args = ["monitor", "--config", str(config), "--plain", "--interval", "0.5"]
        assert main([*args, "-i", "virtual", "-c", channel, "--duration", "5"]) == 0
    finally:
        service.stop()
        feeder.join(30)
        service_thread.join(10)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) >= 8
    rates = [re.search(r"forces 0x101 (\d+)/500 Hz OK", ln) for ln in lines[:3]]
    assert any(m and 400 <= int(m[1]) <= 600 for m in rates), lines[:3]
    wheel = re.compile(
        r"FR mu (\S+) (\w+) std \S+ age \S+ slip (-?\d+\.\d\d|NOT_AVAILABLE) lb [01]"
    )
    assert all(wheel.fullmatch(ln.split(" | ")[1].split(" e2e ")[0]) for ln in lines), lines
    assert any(" gate FR SLIP_ANGLE " in ln and "status RUNNING" in ln for ln in lines), lines
    assert all("crc 0" in ln.split(" | ")[1] and "seq 0" in ln for ln in lines), lines
    # the feed stopped well before the end: the last line says each input is missing
    last = lines[-1].split(" | inputs ")[1]
    assert [part.split()[-1] for part in last.split(", ")] == ["MISSING"] * 4, last
