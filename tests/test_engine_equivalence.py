"""One rule, two batch sizes: the core fed frame by frame (the service: one batch per tick)
and fed large chunks of varying size (``tiremu estimate``) gives the same frames.

The events are random drives of 1 or 4 wheels on the reference schedule with gaps (inputs
time out, filters restart), invalid samples (reserved codes, values out of range), frames
screened out (unknown ID, other ID type, wrong length, remote, CAN FD), receive times that
step back, error frames (bus-off, error passive, restarted), the bus closing and reopening,
stalled ticks and failed sends; per wheel, stretches of small slip angles (0.05-0.65 deg,
in and out of the slip-angle gate's hysteresis band) and of a flipped Mz sign (gate 9
suspected, confirmed, cleared), so that the state the rule carries from tick to tick is
carried across chunks. Every estimate and status frame, every field and every
filtered input must be equal, byte for byte and bit for bit.
"""

from __future__ import annotations

import itertools
import math
import random
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.brush_frames import DB, Point, wheel_frames
from tests.daemon_configs import config_text, write_config
from tests.test_daemon_chain import CALIBRATION
from tiremu.common.units import NS
from tiremu.daemon.config import ServiceConfig, load_config, load_databases
from tiremu.daemon.core import Core
from tiremu.daemon.samples import FrameBatch
from tiremu.daemon.wheel import TickState, WheelProcessor
from tiremu.dbc import WHEELS
from tiremu.replay.io.frames import FrameArray, LogFrame
from tiremu.replay.offline import replay_arrays

MS = 1_000_000
STEP = 2 * MS
TICK = 10 * MS


@dataclass(frozen=True)
class Event:
    kind: str  # frame, tick, opened, closed
    t_ns: int
    frame: can.Message | None = None
    missed: int = 0
    send_ok: tuple[bool, ...] = ()  # per output frame of a tick (cycled)


def _config(tmp: Path, wheels: tuple[str, ...]) -> ServiceConfig:
    """The drives are short (1.4 s at most): gate 9 confirms after 50 ms of contradiction."""
    extra = "[plausibility]\ndetection_time_s = 0.05\n"
    return load_config(
        write_config(tmp, wheels=wheels, timeouts_ms=(20.0, 20.0, 40.0, 500.0), extra=extra)
    )


def _odd_frame(rnd: random.Random, frame: can.Message) -> can.Message:
    """A frame the screen drops, or one that decodes to an invalid sample."""
    data = bytes(frame.data)
    fid = frame.arbitration_id
    kind = rnd.choice(["reserved", "random", "unknown", "extended", "short", "remote", "fd"])
    if kind == "reserved":  # all ones: NOT_AVAILABLE in every unsigned field
        return can.Message(arbitration_id=fid, data=b"\xff" * len(data), is_extended_id=False)
    if kind == "random":
        payload = bytes(rnd.getrandbits(8) for _ in data)
        return can.Message(arbitration_id=fid, data=payload, is_extended_id=False)
    if kind == "unknown":
        return can.Message(arbitration_id=0x7A0, data=data, is_extended_id=False)
    if kind == "extended":
        return can.Message(arbitration_id=fid, data=data, is_extended_id=True)
    if kind == "short":
        return can.Message(arbitration_id=fid, data=data[:-1], is_extended_id=False)
    if kind == "remote":
        return can.Message(arbitration_id=fid, is_remote_frame=True, dlc=8, is_extended_id=False)
    return can.Message(arbitration_id=fid, data=data, is_fd=True, is_extended_id=False)


def _error_frame(rnd: random.Random) -> can.Message:
    fid, detail = rnd.choice([(0x040, 0), (0x100, 0), (0x004, 0x10), (0x004, 0x40), (0x004, 0)])
    data = bytes([0, detail, 0, 0, 0, 0, 0, 0])
    return can.Message(arbitration_id=fid, data=data, is_error_frame=True)


def _flipped_mz(frame: can.Message) -> can.Message:
    """A moment frame with its Mz negated (a sign error: gate 9), any other as it is."""
    m = DB.get_message_by_frame_id(frame.arbitration_id)
    if not m.name.startswith("WFT_M_"):
        return frame
    signals = dict(m.decode(frame.data, decode_choices=False))
    signals["Mz"] = -signals["Mz"]
    return can.Message(
        arbitration_id=frame.arbitration_id, data=m.encode(signals), is_extended_id=False
    )


def events(seed: int, wheels: tuple[str, ...]) -> list[Event]:
    """A random drive (see the module docstring), in the order the service sees it."""
    rnd = random.Random(seed)
    steps = rnd.randint(250, 700)
    out: list[Event] = []
    gaps: dict[str, int] = {}  # wheel -> step until which its frames are lost
    quiet_until = -1  # all frames lost (a gap in the log)
    closed_until: int | None = None
    mu = {w: rnd.uniform(0.3, 1.1) for w in wheels}
    mode = dict.fromkeys(wheels, "usual")  # or "small" slip angles, or a "flipped" Mz
    skip_ticks = 0
    for k in range(1, steps + 1):
        t = k * STEP
        for w in wheels:
            if rnd.random() < 0.004:
                mu[w] = rnd.uniform(0.3, 1.1)  # a change of surface: the transient gate
            if rnd.random() < 0.002:
                gaps[w] = k + rnd.randint(5, 60)
            if rnd.random() < 0.004:
                mode[w] = rnd.choice(["usual", "usual", "small", "flipped"])
        if rnd.random() < 0.002:
            quiet_until = k + rnd.randint(50, 400)
        if k > quiet_until:
            for w in wheels:
                if gaps.get(w, 0) >= k:
                    continue
                phase = wheels.index(w)
                alpha = 2.5 + 1.5 * math.sin(0.003 * k + phase)
                if mode[w] == "small":
                    alpha = 0.35 + 0.3 * math.sin(0.05 * k + phase)
                p = Point(alpha, mu[w], fz=4000.0 + 50.0 * rnd.random(), speed=15.0)
                frames = wheel_frames(w, p, t / 1e9)
                if mode[w] == "flipped":
                    frames = [_flipped_mz(f) for f in frames]
                for frame in frames:
                    if rnd.random() < 0.002:
                        frame = _odd_frame(rnd, frame)
                    jitter = rnd.choice([0] * 20 + [-1, 1, -STEP // 2, STEP // 2, -TICK])
                    out.append(Event("frame", t + jitter, frame))
            if rnd.random() < 0.003:
                out.append(Event("frame", t, _error_frame(rnd)))
        if closed_until is None and rnd.random() < 0.002:
            closed_until = k + rnd.randint(1, 40)
            out.append(Event("closed", t))
        elif closed_until is not None and k >= closed_until:
            closed_until = None
            out.append(Event("opened", t))
        if t % TICK == 0:
            if skip_ticks:
                skip_ticks -= 1
                continue
            if rnd.random() < 0.01:
                skip_ticks = rnd.randint(1, 3)
            missed = rnd.randint(1, 3) if rnd.random() < 0.01 else 0
            send = tuple(rnd.random() > 0.01 for _ in range(3))
            out.append(Event("tick", t, missed=missed, send_ok=send))
    return out


def _tick(core: Core, ev: Event, seen: list[object]) -> None:
    out = core.tick(ev.t_ns, ev.missed)
    for j, f in enumerate(out):
        core.send_result(ev.t_ns, f.arbitration_id, ev.send_ok[j % len(ev.send_ok)])
    seen.append([(f.arbitration_id, f.data, f.kind, f.wheel, f.fields) for f in out])
    seen.append(core.wheel_inputs())


def _bus_event(core: Core, ev: Event) -> None:
    if ev.kind == "opened":
        core.bus_opened(ev.t_ns, "meas")
    else:
        core.bus_closed(ev.t_ns, "meas")


def _fresh(config: ServiceConfig) -> Core:
    core = Core(config, load_databases(config.buses), 0)
    core.bus_opened(0, "meas")
    return core


def _summary(core: Core) -> tuple[object, ...]:
    return (dict(core.rejected), core.error_frames, dict(core.bus_state), core.missed_ticks)


def per_frame(config: ServiceConfig, evs: list[Event]) -> list[object]:
    """The service: frame by frame (one batch per tick)."""
    core = _fresh(config)
    seen: list[object] = []
    for ev in evs:
        if ev.kind == "frame":
            assert ev.frame is not None
            core.frame(ev.t_ns, "meas", ev.frame)
        elif ev.kind == "tick":
            _tick(core, ev, seen)
        else:
            _bus_event(core, ev)
    seen.append(_summary(core))
    return seen


def chunked(config: ServiceConfig, evs: list[Event], sizes: list[int]) -> list[object]:
    """Chunks of ``sizes`` events (cycled): each chunk's frames are one batch, received up
    to each other event."""
    core = _fresh(config)
    seen: list[object] = []
    start, k = 0, 0
    while start < len(evs):
        chunk = evs[start : start + sizes[k % len(sizes)]]
        start += len(chunk)
        k += 1
        frames = [(ev.t_ns, 0, ev.frame) for ev in chunk if ev.frame is not None]
        if frames:
            core.batch(FrameBatch.of_frames(frames))
        row = 0
        for ev in chunk:
            if ev.kind == "frame":
                row += 1
                continue
            if frames:
                core.receive(row)
            if ev.kind == "tick":
                _tick(core, ev, seen)
            else:
                _bus_event(core, ev)
        if frames:
            core.receive(row)
    seen.append(_summary(core))
    return seen


def _assert_same(a: list[object], b: list[object]) -> None:
    assert len(a) == len(b)
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        assert x == y, f"tick output {k // 2} differs"


CONFIGS: dict[tuple[str, ...], ServiceConfig] = {}


def _cached_config(tmp: Path, wheels: tuple[str, ...]) -> ServiceConfig:
    if wheels not in CONFIGS:
        CONFIGS[wheels] = _config(tmp, wheels)
    return CONFIGS[wheels]


@settings(max_examples=12)
@given(
    seed=st.integers(0, 2**32 - 1),
    wheels=st.sampled_from([("FR",), WHEELS]),
    sizes=st.lists(st.integers(1, 3000), min_size=1, max_size=6),
)
def test_chunks_of_any_size_give_the_frames_of_the_service(
    tmp_path_factory, seed: int, wheels: tuple[str, ...], sizes: list[int]
) -> None:
    config = _cached_config(tmp_path_factory.mktemp("cfg"), wheels)
    evs = events(seed, wheels)
    reference = per_frame(config, evs)
    _assert_same(reference, chunked(config, evs, sizes))


def _steady(seconds: float, wheels: tuple[str, ...], seed: int) -> list[LogFrame]:
    """A drive without faults on the reference schedule, the load slightly noisy: long
    enough for the online noise estimate (about a second of ticks) to take over."""
    rnd = random.Random(seed)
    out = []
    for k in range(1, round(seconds * NS / STEP) + 1):
        t = k * STEP
        for w in wheels:
            p = Point(3.0 + 0.5 * math.sin(0.002 * k), 0.9, fz=4000.0 + 50.0 * rnd.random())
            out += [LogFrame(t / NS, "meas", f) for f in wheel_frames(w, p, t / NS)]
    return out


def _log(evs: list[Event]) -> list[LogFrame]:
    return [LogFrame(ev.t_ns / 1e9, "meas", ev.frame) for ev in evs if ev.frame is not None]


@settings(max_examples=8)
@given(
    seed=st.integers(0, 2**32 - 1),
    wheels=st.sampled_from([("FR",), WHEELS]),
    cut=st.lists(st.integers(1, 5000), min_size=1, max_size=4),
)
def test_a_log_in_parts_of_any_size_gives_the_same_estimates(
    tmp_path_factory, seed: int, wheels: tuple[str, ...], cut: list[int]
) -> None:
    """tiremu estimate's driver (the tick schedule, gap skipping): the log in parts of one
    frame each, and in parts of varying size."""
    config = _cached_config(tmp_path_factory.mktemp("cfg"), wheels)
    frames = _log(events(seed, wheels))
    whole = FrameArray.from_messages(frames)
    singles = (whole.take(slice(i, i + 1)) for i in range(len(whole)))
    bounds = np.cumsum([0] + [cut[k % len(cut)] for k in range(len(whole))])
    bounds = [*bounds[bounds < len(whole)].tolist(), len(whole)]
    parts = (whole.take(slice(a, b)) for a, b in itertools.pairwise(bounds))
    one, _ = replay_arrays(singles, config, None, inputs=True)
    many, _ = replay_arrays(parts, config, None, inputs=True)
    counts = [(r.frames, r.ticks, r.skipped_ticks) for r in (one, many)]
    assert counts[0] == counts[1]
    assert one.sent == many.sent
    assert [(r.t_ns, r.wheel, r.fields, r.gate) for r in one.rows] == [
        (r.t_ns, r.wheel, r.fields, r.gate) for r in many.rows
    ]
    assert one.inputs == many.inputs


def test_a_step_failing_in_a_run_of_ticks_gives_the_service_frames(tmp_path, monkeypatch) -> None:
    """A wheel's step that raises at one tick puts that wheel in ERROR for that tick in the
    service; in a run of many ticks (Core.ticks) the run is repeated tick by tick from a
    copy, so the log in one part gives the frames of the log fed frame by frame."""
    config = _config(tmp_path, WHEELS)
    evs = events(7, WHEELS)
    frames = _log(evs)
    fail_at = round(frames[0].t_s * 1e9) + 40 * round(config.tick_s * 1e9)
    finish = WheelProcessor.finish

    def failing(self: WheelProcessor, ticks: list[TickState], *args: object) -> object:
        if any(t.t_ns == fail_at for t in ticks) and self.config.position == "FR":
            raise RuntimeError("planted")
        return finish(self, ticks, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(WheelProcessor, "finish", failing)
    whole = FrameArray.from_messages(frames)
    singles = (whole.take(slice(i, i + 1)) for i in range(len(whole)))
    one, _ = replay_arrays(singles, config, None, inputs=True)
    many, _ = replay_arrays([whole], config, None, inputs=True)
    failed = [r for r in one.rows if r.t_ns == fail_at and r.wheel == "FR"]
    assert [r.fields["quality"] for r in failed] == ["ERROR"]
    assert one.sent == many.sent
    assert [(r.t_ns, r.wheel, r.fields, r.gate) for r in one.rows] == [
        (r.t_ns, r.wheel, r.fields, r.gate) for r in many.rows
    ]


def test_with_an_input_chain_a_log_in_one_part_gives_the_service_estimates(tmp_path) -> None:
    """The input chain (calibration with offsets, mounting, lever and camber), evaluated
    over the ticks of a run in one array call, gives the values of one tick at a time; the
    drive is long enough (4 s) for the online noise estimate to take over from its prior."""
    (tmp_path / "cal.toml").write_text(CALIBRATION)
    path = tmp_path / "tiremu.toml"
    text = config_text(wheels=("FR",), timeouts_ms=(20.0, 20.0, 40.0, 500.0))
    path.write_text('calibration = "cal.toml"\n' + text)
    config = load_config(path)
    assert config.calibration is not None
    whole = FrameArray.from_messages(_steady(4.0, ("FR",), seed=11))
    singles = (whole.take(slice(i, i + 1)) for i in range(len(whole)))
    one, _ = replay_arrays(singles, config, None, inputs=True)
    many, _ = replay_arrays([whole], config, None, inputs=True)
    late = [r for r in one.rows if r.t_ns > 2 * NS]  # past the noise prior (daemon.wheel)
    assert late and all(r.fields["quality"] == "VALID" for r in late)
    assert one.sent == many.sent
    assert [(r.t_ns, r.fields, r.gate) for r in one.rows] == [
        (r.t_ns, r.fields, r.gate) for r in many.rows
    ]
    assert one.inputs == many.inputs
