"""The golden recording: a short service recording that passes through the quality states.

``python -m tests.golden_drive tests/data/golden`` runs the real service (threads, python-can's
virtual bus) on a scripted drive of the front-right wheel and leaves in the directory:

- ``golden.mcap``: the service's own recording (raw frames with both times, ticks, events,
  the frames it sent, the config attached);
- ``sent.log``: the estimate and status frames it sent, as candump lines in send order;
- ``run.json``: the tiremu version, the Python and library versions and the quality states
  the drive reached.

The drive (seconds from the start): 0-0.6 VALID (5 deg, mu 1.0) after INITIALISING;
0.6-0.9 FULL_SLIDING (12 deg, mu 0.6); 0.9-1.1 HELD_LOW_EXCITATION (0.3 deg); 1.1-1.3 VALID;
1.3-1.4 HELD_INPUT_INVALID (Fz sent as its not-available code); 1.4-1.6 VALID; 1.6-2.2 no
moments frame (HELD_INPUT_TIMEOUT, then NOT_AVAILABLE when the hold expires); 2.2-2.5
VALID; at 2.5 a bus-off error frame (BUS_FAULT), at 2.75 a restarted one; VALID to 3.1.
ERROR is not reached: it needs an exception inside a tick, which no bus input can cause.

The recording is made once and committed; tests/test_golden.py checks that offline
estimation reproduces ``sent.log`` byte for byte. A change of behaviour regenerates it in a
commit of its own that says why.
"""

from __future__ import annotations

import json
import platform
import sys
import threading
import time
import uuid
from importlib.metadata import version
from pathlib import Path

import can

from tests.brush_frames import DB, Point, wheel_frames
from tests.daemon_configs import config_text
from tiremu.daemon.config import load_config
from tiremu.daemon.runner import build_service
from tiremu.dbc.quality import Quality

CAN_ERR_FLAG = 0x20000000
CAN_ERR_BUSOFF = 0x40
CAN_ERR_RESTARTED = 0x100
STEP_S = 0.002
DURATION_S = 3.1


def frames_at(t: float) -> list[can.Message]:
    """What the FR sensors send at drive time ``t`` (the scripted phases above)."""
    if 0.6 <= t < 0.9:
        frames = wheel_frames("FR", Point(12.0, 0.6), t)
    elif 0.9 <= t < 1.1:
        frames = wheel_frames("FR", Point(0.3, 1.0), t)
    else:
        frames = wheel_frames("FR", Point(5.0, 1.0), t)
    if 1.3 <= t < 1.4:
        forces = DB.get_message_by_name("WFT_F_FR")
        raw = dict(forces.decode(frames[0].data, scaling=False))
        raw["Fz"] = (1 << forces.get_signal_by_name("Fz").length) - 1  # not available
        data = forces.encode(raw, scaling=False)
        frames[0] = can.Message(arbitration_id=forces.frame_id, data=data, is_extended_id=False)
    if 1.6 <= t < 2.2:
        moments = DB.get_message_by_name("WFT_M_FR").frame_id
        frames = [f for f in frames if f.arbitration_id != moments]
    return frames


def error_frame(error_class: int) -> can.Message:
    return can.Message(
        arbitration_id=CAN_ERR_FLAG | error_class, is_error_frame=True, data=bytes(8)
    )


class Drive(threading.Thread):
    """Sends the scripted drive on absolute deadlines."""

    def __init__(self, channel: str) -> None:
        super().__init__(daemon=True)
        self.bus = can.Bus(interface="virtual", channel=channel)

    def run(self) -> None:
        t0 = time.monotonic()
        k = 0
        sent_off = sent_on = False
        while k * STEP_S < DURATION_S:
            k += 1
            t = k * STEP_S
            delay = t0 + t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            for msg in frames_at(t):
                self.bus.send(msg)
            if t >= 2.5 and not sent_off:
                self.bus.send(error_frame(CAN_ERR_BUSOFF))
                sent_off = True
            if t >= 2.75 and not sent_on:
                self.bus.send(error_frame(CAN_ERR_RESTARTED))
                sent_on = True
        self.bus.shutdown()


def make(out: Path) -> None:
    from tiremu.replay.mcap_reader import read_records
    from tiremu.replay.offline import replay_recording

    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("*.mcap"):
        old.unlink()
    channel = uuid.uuid4().hex
    source = out / "tiremu.toml"
    source.write_text(config_text(channel=channel, timeouts_ms=(100.0, 100.0, 150.0, 1000.0)))
    source.chmod(0o644)
    cfg = load_config(source)
    rec_dir = out / "rec"
    service = build_service(cfg, record_dir=rec_dir)
    drive = Drive(channel)
    drive.start()
    service.run(duration_s=DURATION_S + 0.1)
    drive.join()
    (recording,) = rec_dir.glob("*.mcap")
    recording.rename(out / "golden.mcap")
    rec_dir.rmdir()
    result = replay_recording(read_records(out / "golden.mcap"), cfg)
    assert result.reproduced, "the fresh recording does not reproduce: not a golden one"
    lines = [f"{i:03X}#{d.hex().upper()}" for i, d in result.recorded_tx]
    (out / "sent.log").write_text("\n".join(lines) + "\n")
    est = DB.get_message_by_name("EST_FR")
    qualities = sorted(
        {
            Quality(int(est.decode(d, decode_choices=False)["Quality"])).name
            for i, d in result.recorded_tx
            if i == est.frame_id
        }
    )
    run = {
        "tiremu": version("tiremu"),
        "python": platform.python_version(),
        "python-can": version("python-can"),
        "cantools": version("cantools"),
        "numpy": version("numpy"),
        "scipy": version("scipy"),
        "qualities": qualities,
    }
    (out / "run.json").write_text(json.dumps(run, indent=2) + "\n")
    print(f"{out / 'golden.mcap'}: {len(lines)} frames sent; qualities {qualities}")


if __name__ == "__main__":
    make(Path(sys.argv[1]))
