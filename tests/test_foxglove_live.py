"""The Foxglove live view with a real WebSocket client on loopback, and the shipped layout
against a service recording and the live server."""

from __future__ import annotations

import asyncio
import json
import struct
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import pytest
import websockets

from tests.brush_frames import Point
from tests.daemon_configs import write_config
from tests.test_daemon_service import LOOSE, Feeder
from tiremu.daemon import mcap_format as fmt
from tiremu.daemon.config import load_config
from tiremu.daemon.notify import Notifier
from tiremu.daemon.recording import Recorder
from tiremu.daemon.service import Service
from tiremu.dbc import WHEELS
from tiremu.dbc.quality import Gate, Quality
from tiremu.replay.foxglove_live import FoxgloveLive, parse_address
from tiremu.replay.io import read_log
from tiremu.replay.mcap_reader import metadata, read_records
from tiremu.replay.monitor import reference_monitor
from tiremu.replay.schedule import DeadlineScheduler

LAYOUT = Path(__file__).parent.parent / "docs" / "foxglove-layout.json"
MU = 0.9
N_ESTIMATES = 10


def layout_paths() -> list[tuple[str, str | None]]:
    """(topic, field or None) of every panel of the shipped layout."""
    out: list[tuple[str, str | None]] = []
    for panel in json.loads(LAYOUT.read_text())["configById"].values():
        for p in panel.get("paths", []):
            topic, _, field = p["value"].partition(".")
            out.append((topic, field))
        for key in ("topicPath", "topicToRender"):
            if key in panel:
                out.append((panel[key], None))
    return out


def _present(paths: list[tuple[str, str | None]], messages: dict[str, list[dict[str, Any]]]):
    """The paths without a message on their topic where the field is not null."""
    return [
        (t, f)
        for t, f in paths
        if not any(f is None or m.get(f) is not None for m in messages.get(t, []))
    ]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A service recording of four wheels on a virtual bus (1.5 s, the brush model)."""
    tmp = tmp_path_factory.mktemp("fox")
    channel = uuid.uuid4().hex
    path = write_config(tmp, wheels=WHEELS, channel=channel, timeouts_ms=LOOSE)
    config = load_config(path)
    recorder = Recorder(tmp / "rec", attachments=[path])
    recorder.start()
    feeder = Feeder(channel, {w: Point(4.0, MU) for w in WHEELS}, seconds=1.6)
    service = Service(config, notifier=Notifier(None), recorder=recorder)
    feeder.start()
    service.run(duration_s=1.5)
    feeder.stop_event.set()
    feeder.join(5)
    recorder.close()
    (segment,) = recorder.segments
    return config, segment


def test_the_recording_has_schema_version_4_and_plottable_estimates(recording):
    _, segment = recording
    assert metadata(segment)["tiremu"]["schema_version"] == str(fmt.SCHEMA_VERSION) == "4"
    estimates = [r.data for r in read_records(segment) if r.topic.startswith("/tiremu/est")]
    assert estimates
    for e in estimates:
        for key in fmt.VALUE_FIELDS:
            assert e[key] is None or isinstance(e[key], float)
        assert e["quality_code"] == int(Quality[e["quality"]])
        assert e["available"] is (e["mu"] is not None)
        assert e["gate"] in Gate.__members__  # why a tick is not VALID
        if e["quality"] == "VALID":
            assert e["gate"] == "NONE"
    logs = [r.data for r in read_records(segment) if r.topic == fmt.LOG_TOPIC]
    assert any(g["message"].startswith("start") and g["level"] == 2 for g in logs)


def test_every_layout_path_is_in_a_service_recording(recording):
    _, segment = recording
    messages: dict[str, list[dict[str, Any]]] = {}
    for r in read_records(segment):
        messages.setdefault(r.topic, []).append(r.data)
    paths = layout_paths()
    assert {t for t, _ in paths} >= {f"/tiremu/estimate/{w}" for w in WHEELS}
    assert _present(paths, messages) == []


async def _client(port: int, want: dict[str, int], out: dict[str, list[dict[str, Any]]]) -> None:
    """Subscribe to every channel; collect until each topic in ``want`` has that many."""
    protocols = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=protocols) as ws:
        topics: dict[int, str] = {}
        while any(len(out.get(t, [])) < n for t, n in want.items()):
            raw = await asyncio.wait_for(ws.recv(), 60)
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg["op"] == "advertise":
                    subs = []
                    for ch in msg["channels"]:
                        topics[ch["id"]] = ch["topic"]
                        subs.append({"id": ch["id"], "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            opcode, sub_id, _ = struct.unpack_from("<BIQ", raw)
            if opcode == 1:
                out.setdefault(topics[sub_id], []).append(json.loads(raw[13:]))


def test_a_websocket_client_receives_estimates_and_every_layout_path(recording):
    config, segment = recording
    monitor = reference_monitor(config)
    live = FoxgloveLive(config, monitor, "meas", "127.0.0.1", 0)
    paths = layout_paths()
    # every FR estimate frame of the recording arrives (a loaded machine sends fewer)
    n = sum(1 for r in read_records(segment) if r.topic == fmt.estimate_topic("FR"))
    assert n >= N_ESTIMATES
    want = {t: 1 for t, _ in paths} | {fmt.estimate_topic("FR"): n}
    got: dict[str, list[dict[str, Any]]] = {}
    client = threading.Thread(target=asyncio.run, args=(_client(live.port, want, got),))
    client.start()
    first = next(read_log(segment)).t_s
    try:
        deadline = time.monotonic() + 60
        while not live.has_subscribers(fmt.estimate_topic("FR")):
            assert time.monotonic() < deadline and client.is_alive(), "no client subscribed"
            time.sleep(0.05)
        next_snapshot = 0.0
        sched = DeadlineScheduler(max_gap_s=None)  # at its own speed: no backlog to drop
        for frame in read_log(segment, include_tx=True):
            sched.wait(frame.t_s - first)
            t = frame.t_s - first
            kind = monitor.feed(t, frame.msg)
            live.frame(t, frame.msg, kind)
            if t >= next_snapshot:
                live.snapshot(monitor.snapshot(t))
                next_snapshot = t + 0.25
        client.join(60)
    finally:
        live.close()
    assert not client.is_alive(), {t: len(got.get(t, [])) for t in want}
    estimates = got[fmt.estimate_topic("FR")]
    assert len(estimates) == n
    for e in estimates:
        assert e["wheel"] == "FR" and e["quality"] in Quality.__members__
        assert e["mu"] is None or 0.0 <= e["mu"] <= 2.0
    valid = [e["mu"] for e in estimates if e["quality"] == "VALID"]
    assert valid and valid[-1] == pytest.approx(MU, abs=0.01)
    assert _present(paths, got) == []
    assert got["/tiremu/inputs"][-1]["inputs"][0]["state"] in ("OK", "MISSING")


def test_addresses_default_to_loopback():
    assert parse_address("8765") == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    with pytest.raises(ValueError, match="PORT"):
        parse_address("localhost:http")
