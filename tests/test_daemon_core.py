"""The deterministic core: quality states, deadlines, hold, gates, frames (docs/can-interface.md
3-5).

Time is injected: every event carries its monotonic time, so the expected tick of every
transition is computed exactly.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import can
import pytest

from tests.brush_frames import Point, decode_estimate, message, wheel_frames
from tests.daemon_configs import write_config
from tiremu.daemon.config import load_config, load_databases
from tiremu.daemon.core import Core, OutFrame
from tiremu.daemon.inputs import Reject
from tiremu.daemon.samples import FrameBatch
from tiremu.daemon.wheel import WheelProcessor
from tiremu.dbc.e2e import E2EReceiver, E2EStatus
from tiremu.dbc.quality import BusState, Quality

MS = 1_000_000
TICK = 10 * MS
STEP = 2 * MS


@pytest.fixture
def make_core(tmp_path):
    def make(wheels=("FR",), extra="") -> Core:
        cfg = load_config(write_config(tmp_path, wheels=wheels, extra=extra))
        core = Core(cfg, load_databases(cfg.buses), start_ns=0)
        core.bus_opened(0, "meas")
        return core

    return make


class Drive:
    """Feeds a core the reference frame schedule and ticks it, recording the outputs."""

    def __init__(self, core: Core) -> None:
        self.core = core
        self.t = 0
        self.outputs: list[tuple[int, list[OutFrame]]] = []

    def run(
        self,
        until_ns: int,
        points: dict[str, Point],
        drop: Callable[[can.Message, int], bool] = lambda m, t: False,
        send_ok: bool = True,
    ) -> None:
        while self.t < until_ns:
            self.t += STEP
            for wheel, p in points.items():
                for msg in wheel_frames(wheel, p, self.t / 1e9):
                    if not drop(msg, self.t):
                        self.core.frame(self.t, "meas", msg)
            if self.t % TICK == 0:
                out = self.core.tick(self.t)
                for f in out:
                    self.core.send_result(self.t, f.arbitration_id, send_ok)
                self.outputs.append((self.t, out))

    def estimates(self, wheel: str = "FR") -> list[tuple[int, dict]]:
        return [
            (t, decode_estimate(f.data, wheel))
            for t, out in self.outputs
            for f in out
            if f.kind == "estimate" and f.wheel == wheel
        ]

    def qualities(self, wheel: str = "FR") -> list[tuple[int, str]]:
        return [(t, str(d["Quality"])) for t, d in self.estimates(wheel)]


def _first(qualities, name, after=0):
    return next(t for t, q in qualities if q == name and t > after)


def test_startup_sequence_then_valid_estimate(make_core):
    d = Drive(make_core())
    d.run(600 * MS, {"FR": Point(alpha_deg=4.0, mu=0.9)})
    q = d.qualities()
    # healthy from the first tick (10 ms); the 0.2 s start-up window ends at 210 ms
    assert {name for t, name in q if t < 210 * MS} == {"INITIALISING"}
    assert _first(q, "VALID") == 210 * MS
    last = d.estimates()[-1][1]
    assert last["Mu"] == pytest.approx(0.9, abs=0.003)
    assert last["MuLowerBound"] == 0
    assert last["SlipAngle"] == pytest.approx(4.0, abs=0.02)
    # age = (tick - oldest required sample used) + the filter's group delay
    gd = max(i.group_delay_s for i in d.core.wheels[0].required)
    assert last["Age"] == pytest.approx(gd, abs=0.006)


def test_two_wheels_are_estimated_independently(make_core):
    d = Drive(make_core(("FL", "FR")))
    d.run(500 * MS, {"FL": Point(3.0, 0.6), "FR": Point(5.0, 1.1)})
    assert d.estimates("FL")[-1][1]["Mu"] == pytest.approx(0.6, abs=0.003)
    assert d.estimates("FR")[-1][1]["Mu"] == pytest.approx(1.1, abs=0.003)


def test_full_sliding_is_a_lower_bound(make_core):
    d = Drive(make_core())
    d.run(400 * MS, {"FR": Point(alpha_deg=12.0, mu=0.8)})
    last = d.estimates()[-1][1]
    assert last["Quality"] == "FULL_SLIDING"
    assert last["MuLowerBound"] == 1
    assert last["Mu"] == pytest.approx(0.8, abs=0.003)


def test_small_slip_holds_then_is_not_available(make_core):
    d = Drive(make_core())
    d.run(400 * MS, {"FR": Point(alpha_deg=4.0, mu=0.9)})
    d.run(1200 * MS, {"FR": Point(alpha_deg=0.8, mu=0.9)})
    q = d.qualities()
    held = _first(q, "HELD_LOW_EXCITATION")
    assert held > 400 * MS
    est = dict(d.estimates())
    last_valid = max(t for t, name in q if name == "VALID" and t < held)
    assert est[held]["Mu"] == est[last_valid]["Mu"]  # the held value is the last VALID one
    assert est[held]["Age"] > est[last_valid]["Age"]  # and its age keeps growing
    gone = _first(q, "NOT_AVAILABLE", after=held)
    assert est[gone]["Mu"] == "NOT_AVAILABLE"
    assert est[gone - TICK]["Age"] <= 0.5 + 1e-9


def test_input_timeout_then_hold_expiry_exact_ticks(make_core):
    """HELD_INPUT_TIMEOUT at the first tick after the deadline; NOT_AVAILABLE at the first
    tick at which the held value's age exceeds the hold time (0.5 s)."""
    d = Drive(make_core())
    stop = 400 * MS
    d.run(stop, {"FR": Point(alpha_deg=4.0, mu=0.9)})
    last_slip = max(t for t in range(0, stop + 1, STEP) if (t // STEP) % 2 == 0)
    d.run(1200 * MS, {"FR": Point(4.0, 0.9)}, drop=lambda m, t: m.arbitration_id == 0x121)
    q = dict(d.qualities())
    est = dict(d.estimates())
    timeout_tick = next(t for t in sorted(q) if t - last_slip > 40 * MS)
    assert q[timeout_tick] == "HELD_INPUT_TIMEOUT"
    assert q[timeout_tick - TICK] == "VALID"
    assert est[timeout_tick]["SlipAngle"] == "NOT_AVAILABLE"  # never held at its last value
    # the held value was computed at the last VALID tick; its age keeps growing
    held_t_info = (timeout_tick - TICK) - est[timeout_tick - TICK]["Age"] * 1e9
    expiry = next(
        t for t in sorted(q) if t > timeout_tick and (t - held_t_info) / 1e9 > 0.5 + 0.005
    )
    assert q[expiry] == "NOT_AVAILABLE"
    assert all(q[t] == "HELD_INPUT_TIMEOUT" for t in q if timeout_tick <= t < expiry - TICK)


def test_invalid_sample_gives_held_input_invalid(make_core):
    d = Drive(make_core())
    d.run(400 * MS, {"FR": Point(4.0, 0.9)})
    bad = can.Message(arbitration_id=0x101, data=b"\xff" * 8, is_extended_id=False)  # NA codes
    d.core.frame(d.t + 1, "meas", bad)
    d.run(d.t + TICK, {"FR": Point(4.0, 0.9)})
    assert d.qualities()[-1][1] == "HELD_INPUT_INVALID"
    d.run(d.t + TICK, {"FR": Point(4.0, 0.9)})
    assert d.qualities()[-1][1] == "VALID"


def test_precedence_bus_fault_over_timeout_and_invalid_over_timeout(make_core):
    d = Drive(make_core())
    d.run(400 * MS, {"FR": Point(4.0, 0.9)})
    d.run(500 * MS, {"FR": Point(4.0, 0.9)}, drop=lambda m, t: m.arbitration_id == 0x121)
    assert d.qualities()[-1][1] == "HELD_INPUT_TIMEOUT"
    d.core.frame(
        d.t + 1, "meas", can.Message(arbitration_id=0x109, data=b"\xff" * 8, is_extended_id=False)
    )
    d.run(d.t + TICK, {"FR": Point(4.0, 0.9)}, drop=lambda m, t: m.arbitration_id == 0x121)
    assert d.qualities()[-1][1] == "HELD_INPUT_INVALID"
    d.core.bus_closed(d.t + 1, "meas")
    d.run(d.t + TICK, {"FR": Point(4.0, 0.9)}, drop=lambda m, t: m.arbitration_id == 0x121)
    assert d.qualities()[-1][1] == "BUS_FAULT"


def test_error_frame_is_never_decoded_and_reports_bus_off(make_core):
    d = Drive(make_core())
    d.run(300 * MS, {"FR": Point(4.0, 0.9)})
    state = d.core.wheels[0].inputs[0]
    before = state.last_ok_ns
    errors = [
        can.Message(arbitration_id=fid | 0x040, data=bytes(8), is_error_frame=True)
        for fid in (0x040, 0x101)  # bus-off class; and one that collides with an input's ID
    ]
    d.core.batch(FrameBatch.of_frames([(d.t + 1, 0, e) for e in errors]))
    d.core.receive(len(errors))
    assert not state.samples.ok_rows and not state.samples.bad_rows  # no sample of the input
    d.core.tick(d.t + 2)  # its deadline receives nothing of the error frames
    assert state.last_ok_ns == before and not state.invalid_since_tick
    assert d.core.error_frames == 2 and d.core.bus_state["meas"] is BusState.BUS_OFF
    d.run(d.t + TICK, {"FR": Point(4.0, 0.9)})
    assert d.qualities()[-1][1] == "BUS_FAULT"
    restarted = can.Message(arbitration_id=0x100, data=bytes(8), is_error_frame=True)
    d.core.frame(d.t + 1, "meas", restarted)
    d.run(d.t + TICK, {"FR": Point(4.0, 0.9)})
    assert d.qualities()[-1][1] == "VALID"


def test_malformed_frames_are_dropped_and_counted(make_core):
    d = Drive(make_core())
    d.run(300 * MS, {"FR": Point(4.0, 0.9)})
    junk = [
        can.Message(arbitration_id=0x101, data=bytes(4), is_extended_id=False),  # length
        can.Message(arbitration_id=0x101, is_remote_frame=True, is_extended_id=False),
        can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=True),  # ID type
        can.Message(arbitration_id=0x101, data=bytes(8), is_fd=True, is_extended_id=False),
        can.Message(arbitration_id=0x555, data=bytes(8), is_extended_id=False),  # unknown
    ]
    for m in junk:
        d.core.frame(d.t + 1, "meas", m)
    d.run(d.t + 50 * MS, {"FR": Point(4.0, 0.9)})
    assert {r.value: n for r, n in d.core.rejected.items()} == {
        "length": 1,
        "remote": 1,
        "id_type": 1,
        "fd": 1,
        "unknown_id": 1,
    }
    assert d.qualities()[-1][1] == "VALID"
    assert d.estimates()[-1][1]["Mu"] == pytest.approx(0.9, abs=0.003)


def test_every_output_frame_passes_e2e_and_the_counter_advances(make_core):
    d = Drive(make_core())
    d.run(300 * MS, {"FR": Point(4.0, 0.9)})
    rx = {0x301: E2EReceiver(0x301), 0x310: E2EReceiver(0x310)}
    statuses = [rx[f.arbitration_id].receive(f.data) for _, out in d.outputs for f in out]
    assert statuses[0] is E2EStatus.INITIAL
    assert set(statuses[2:]) == {E2EStatus.OK}
    # a failed send does not advance the counter: the frame is rebuilt with the same one
    d.run(d.t + TICK, {"FR": Point(4.0, 0.9)}, send_ok=False)
    d.run(d.t + TICK, {"FR": Point(4.0, 0.9)})
    a, b = (next(f for f in out if f.arbitration_id == 0x301) for _, out in d.outputs[-2:])
    assert a.data[1] & 0x0F == b.data[1] & 0x0F
    assert d.qualities()[-1][1] == "BUS_FAULT"  # own send failed less than 1 s ago


def test_same_events_give_byte_identical_output(make_core):
    runs = []
    for _ in range(2):
        d = Drive(make_core())
        d.run(400 * MS, {"FR": Point(3.0, 0.7)})
        runs.append([f.data for _, out in d.outputs for f in out])
    assert runs[0] == runs[1]


def test_processing_error_gives_error_state_and_recovers(make_core, monkeypatch):
    d = Drive(make_core())
    d.run(300 * MS, {"FR": Point(4.0, 0.9)})
    import tiremu.daemon.verdict

    def boom(*a, **k):
        raise RuntimeError("injected")

    monkeypatch.setattr(tiremu.daemon.verdict, "estimate", boom)
    d.run(d.t + TICK, {"FR": Point(4.0, 0.9)})
    last = d.estimates()[-1][1]
    assert last["Quality"] == "ERROR"
    assert last["Mu"] == "ERROR" and last["SlipAngle"] == "ERROR" and last["Age"] == "ERROR"
    monkeypatch.undo()
    d.run(d.t + 100 * MS, {"FR": Point(4.0, 0.9)})
    assert d.qualities()[-1][1] == "VALID"


def test_status_frame_every_100_ms_alternating_pages(make_core):
    d = Drive(make_core())
    d.run(500 * MS, {"FR": Point(4.0, 0.9)})
    status = [(t, f) for t, out in d.outputs for f in out if f.kind == "status"]
    times = [t for t, _ in status]
    assert times[0] == TICK  # the first tick, then every 100 ms on the grid
    assert all(b - a == 100 * MS for a, b in itertools.pairwise(times[1:]))
    from tests.brush_frames import DB

    decoded = [DB.get_message_by_name("STATUS").decode(f.data) for _, f in status]
    assert [s["Page"] for s in decoded[:4]] == [0, 1, 0, 1]
    page0 = [s for s in decoded if s["Page"] == 0][-1]
    assert page0["Healthy_WFT_FR"] == 1 and page0["Healthy_SLIP_FR"] == 1
    assert page0["Nominal_Pressure_FR"] == 0 and page0["ServiceState"] == "RUNNING"


def test_gates_in_order_with_slip_angle_hysteresis(make_core):
    # the paper's fixed 2 deg gate stays available through config
    d = Drive(make_core(extra="[gates]\nalpha_min_deg = 2.0\n"))
    d.run(400 * MS, {"FR": Point(2.5, 1.0)})
    assert d.qualities()[-1][1] == "VALID"
    # above 2.0 - 0.3: still passes (300 ms: the step itself is held by the transient gate)
    d.run(d.t + 300 * MS, {"FR": Point(1.85, 1.0, fz=4000.0)})
    assert d.core.wheels[0].report.gate.name in ("NONE", "CONDITIONING", "MU_STD")
    d.run(d.t + 100 * MS, {"FR": Point(1.6, 1.0)})
    assert d.core.wheels[0].report.gate.name == "SLIP_ANGLE"
    d.run(d.t + 100 * MS, {"FR": Point(4.0, 1.0, speed=2.0)})
    assert d.core.wheels[0].report.gate.name == "SPEED"
    d.run(d.t + 100 * MS, {"FR": Point(4.0, 1.0, fx=800.0)})
    assert d.core.wheels[0].report.gate.name == "FX"


def test_low_friction_is_served_by_the_default_gates(make_core):
    """mu = 0.3 slides fully at about 2.7 deg: the 0.5 deg floor lets the conditioning gate
    judge the excitation, where the paper's 2 deg gate leaves almost nothing."""
    ice = Point(1.2, 0.3)
    default = Drive(make_core())
    default.run(400 * MS, {"FR": ice})
    assert default.qualities()[-1][1] == "VALID"
    assert abs(decode_estimate(default.outputs[-1][1][0].data)["Mu"] - 0.3) <= 0.02
    old = Drive(make_core(extra="[gates]\nalpha_min_deg = 2.0\n"))
    old.run(400 * MS, {"FR": ice})
    assert old.core.wheels[0].report.gate.name == "SLIP_ANGLE"


def test_slip_angle_floor_has_hysteresis_at_the_default(make_core):
    d = Drive(make_core(extra="[gates]\nfy_min = 0.0\n"))  # the slip-angle gate alone
    d.run(400 * MS, {"FR": Point(1.0, 0.3)})
    assert d.qualities()[-1][1] == "VALID"
    d.run(d.t + 100 * MS, {"FR": Point(0.25, 0.3)})  # above 0.5 - 0.3: still passes
    assert d.core.wheels[0].report.gate.name != "SLIP_ANGLE"
    d.run(d.t + 100 * MS, {"FR": Point(0.15, 0.3)})
    assert d.core.wheels[0].report.gate.name == "SLIP_ANGLE"


def test_a_failed_tick_with_a_timeout_restarts_the_slip_angle_hysteresis(make_core, monkeypatch):
    """A tick whose required input timed out restarts the hysteresis even when the rest of
    its rule fails (the wheel in ERROR): back in the band, the gate must pass 0.5 again."""
    d = Drive(make_core(extra="[gates]\nfy_min = 0.0\n"))
    d.run(400 * MS, {"FR": Point(1.0, 0.3)})
    wheel = d.core.wheels[0]
    assert d.qualities()[-1][1] == "VALID" and wheel.alpha_passed
    finish = WheelProcessor.finish

    def failing(self: WheelProcessor, ticks: list, judged: list) -> object:
        if any(t.req_timeout for t in ticks):
            raise RuntimeError("planted")
        return finish(self, ticks, judged)

    monkeypatch.setattr(WheelProcessor, "finish", failing)
    moments = message("WFT_M_FR", Mx=0.0, My=0.0, Mz=0.0).arbitration_id
    d.run(d.t + 40 * MS, {"FR": Point(1.0, 0.3)}, drop=lambda m, t: m.arbitration_id == moments)
    assert d.qualities()[-1][1] == "ERROR" and not wheel.alpha_passed
    monkeypatch.undo()
    d.run(d.t + 300 * MS, {"FR": Point(0.25, 0.3)})  # above 0.5 - 0.3, below 0.5
    assert wheel.report.gate.name == "SLIP_ANGLE"


def test_relative_fx_gate_scales_with_the_estimate(make_core):
    """|Fx| <= fx_rel mu_hat Fz (0.3 * 0.3 * 4 kN = 360 N) bites before fx_max (0.2: 800 N)."""
    d = Drive(make_core(extra="[gates]\nfx_max = 0.2\n"))
    d.run(400 * MS, {"FR": Point(1.5, 0.3, fx=300.0)})
    assert d.qualities()[-1][1] == "VALID"
    d.run(d.t + 100 * MS, {"FR": Point(1.5, 0.3, fx=380.0)})
    assert d.core.wheels[0].report.gate.name == "FX"
    d.run(d.t + 100 * MS, {"FR": Point(1.5, 1.0, fx=380.0)})  # at mu = 1 the same Fx passes
    assert d.core.wheels[0].report.gate.name != "FX"


def test_a_step_is_held_by_the_transient_gate_then_valid(make_core):
    """A step of the operating point mixes two states in the filters: no VALID tick until
    they settled, then the new state alone (docs/excitation.md, the transient gate)."""
    d = Drive(make_core())
    d.run(500 * MS, {"FR": Point(3.0, 1.0)})
    step = d.t
    d.run(d.t + 400 * MS, {"FR": Point(2.0, 0.6)})
    after = [(t, e) for t, e in d.estimates() if t > step]
    first_valid = next(t for t, e in after if e["Quality"] == "VALID")
    held = [e for t, e in after if t < first_valid]
    assert 50 * MS <= first_valid - step <= 300 * MS
    assert held and {str(e["Quality"]) for e in held} == {"HELD_LOW_EXCITATION"}
    for t, e in after:
        if e["Quality"] == "VALID":
            assert e["Mu"] == pytest.approx(0.6, abs=0.01), (t - step, e)


def test_default_fx_max_holds_drive_force_at_low_friction(make_core):
    """The default fx_max (docs/combined-slip.md: 0.04) binds before fx_rel at mu = 0.3."""
    d = Drive(make_core())
    d.run(400 * MS, {"FR": Point(1.5, 0.3, fx=150.0)})  # 0.0375 Fz
    assert d.qualities()[-1][1] == "VALID"
    d.run(d.t + 100 * MS, {"FR": Point(1.5, 0.3, fx=200.0)})  # 0.05 Fz < 0.3 mu Fz = 360 N
    assert d.core.wheels[0].report.gate.name == "FX"


def test_bus_recreation_restarts_deadlines(make_core):
    core = make_core()
    d = Drive(core)
    d.run(300 * MS, {"FR": Point(4.0, 0.9)})
    core.bus_closed(d.t, "meas")
    core.bus_opened(d.t + 1, "meas")
    reopened = d.t + 1
    d.t += 100 * MS  # nothing arrives after the re-creation
    out = core.tick(d.t)
    assert decode_estimate(out[0].data)["Quality"] == "HELD_INPUT_TIMEOUT"
    assert d.t - reopened > 40 * MS


def test_quality_enum_codes_on_the_wire(make_core):
    d = Drive(make_core())
    d.run(100 * MS, {"FR": Point(4.0, 0.9)})
    raw = d.outputs[-1][1][0].data
    assert (int.from_bytes(raw, "little") >> 27) & 0xF == Quality.INITIALISING


def test_an_input_sending_only_error_codes_times_out_and_is_never_held(make_core):
    """Reserved codes are invalid samples: they neither enter the filters nor meet the
    deadline, so the last valid value is never reused as fresh."""
    d = Drive(make_core())
    d.run(400 * MS, {"FR": Point(4.0, 0.9)})
    err = message("SLIP_FR", Speed="ERROR", Vx="ERROR", Vy="ERROR", SlipAngle="ERROR")
    replaced = {}

    def drop_slip(m: can.Message, t: int) -> bool:
        if m.arbitration_id == 0x121:
            replaced[t] = True
            d.core.frame(t, "meas", err)
            return True
        return False

    d.run(1500 * MS, {"FR": Point(4.0, 0.9)}, drop=drop_slip)
    after = [(t, q) for t, q in d.qualities() if t > 460 * MS]
    assert {q for _, q in after} <= {"HELD_INPUT_INVALID", "HELD_INPUT_TIMEOUT", "NOT_AVAILABLE"}
    assert after[-1][1] in ("HELD_INPUT_INVALID", "NOT_AVAILABLE")
    assert all(
        decode_estimate(f.data)["Mu"] == "NOT_AVAILABLE"
        for t, out in d.outputs
        if t > 1000 * MS
        for f in out
        if f.kind == "estimate"
    )


def test_a_frame_the_decoder_cannot_handle_is_counted_not_fatal(make_core, monkeypatch):
    """The bus's inputs are decoded together (daemon.inputs.BusDecoder); when that fails,
    each input alone, and only the one whose decoder fails loses its frames (counted)."""
    d = Drive(make_core())
    d.run(300 * MS, {"FR": Point(4.0, 0.9)})
    state = d.core.wheels[0].inputs[0]
    [bus] = d.core._decoders

    def broken(*args):
        raise KeyError("page")

    monkeypatch.setattr(bus, "decode", broken)
    d.run(d.t + 20 * MS, {"FR": Point(4.0, 0.9)})
    assert d.core.rejected[Reject.UNDECODABLE] == 0  # each input decoded alone
    assert d.qualities()[-1][1] == "VALID"
    monkeypatch.setattr(state.decoder, "decode_array", broken)
    d.run(d.t + 20 * MS, {"FR": Point(4.0, 0.9)})
    assert d.core.rejected[Reject.UNDECODABLE] >= 10


def test_float_signals_are_decoded_exactly(tmp_path):
    dbc = tmp_path / "float.dbc"
    dbc.write_text(
        'VERSION ""\nNS_ :\nBS_:\nBU_: WFT\n'
        "BO_ 513 FLOAT_F: 8 WFT\n"
        ' SG_ Fx : 0|32@1- (1,0) [-1e5|1e5] "N" Vector__XXX\n'
        ' SG_ Fy : 32|32@1- (1,0) [-1e5|1e5] "N" Vector__XXX\n'
        "BO_ 514 FLOAT_Z: 8 WFT\n"
        ' SG_ Fz : 0|32@1- (1,0) [-1e5|1e5] "N" Vector__XXX\n'
        "SIG_VALTYPE_ 513 Fx : 1;\nSIG_VALTYPE_ 513 Fy : 1;\nSIG_VALTYPE_ 514 Fz : 1;\n"
    )
    from tiremu.daemon.config import load_config
    from tiremu.daemon.inputs import InputDecoder, Sample

    (tmp_path / "t.toml").write_text(
        '[buses.meas]\ninterface = "virtual"\ndbc = ["reference", "float.dbc"]\n'
        '[wheels.FR.inputs.forces]\nmessage = "FLOAT_F"\nrate_hz = 500.0\n'
        'signals = { fx = "Fx", fy = "Fy" }\n'
        '[wheels.FR.inputs.load]\nmessage = "FLOAT_Z"\nrate_hz = 500.0\nsignals = { fz = "Fz" }\n'
        '[wheels.FR.inputs.moments]\nmessage = "WFT_M_FR"\n'
        'signals = { mx = "Mx", my = "My", mz = "Mz" }\n'
        '[wheels.FR.inputs.slip]\nmessage = "SLIP_FR"\n'
        'signals = { speed = "Speed", alpha = "SlipAngle" }\n'
    )
    cfg = load_config(tmp_path / "t.toml")
    db = load_databases(cfg.buses)["meas"]
    forces = next(i for i in cfg.wheels[0].inputs if i.name == "forces")
    msg = db.get_message_by_name("FLOAT_F")
    decoder = InputDecoder(forces, msg)
    status, values = decoder.decode(msg.encode({"Fx": 12.5, "Fy": -1234.5625}))
    assert status is Sample.OK
    assert dict(zip(decoder.roles, values, strict=True)) == {"fx": 12.5, "fy": -1234.5625}
    nan = msg.encode({"Fx": float("nan"), "Fy": 1.0})
    assert decoder.decode(nan)[0] is Sample.INVALID


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ("[output]\nstatus_data_id = 0x1310\n", "is not a 12-bit Data ID"),
        ("[gates]\nalpha_min_deg = 1.0\nalpha_hysteresis_deg = 1.0\n", "smaller than alpha_min"),
    ],
)
def test_config_rejects_what_would_fail_at_run_time(tmp_path, extra, message):
    from tiremu.daemon.config import load_config
    from tiremu.daemon.schema import ConfigError

    path = write_config(tmp_path, extra=extra)
    with pytest.raises(ConfigError, match=message):
        load_config(path)


def test_config_rejects_two_inputs_on_one_frame(tmp_path):
    from tests.daemon_configs import config_text
    from tiremu.daemon.config import load_config
    from tiremu.daemon.schema import ConfigError

    text = (
        config_text() + '[wheels.FR.inputs.again]\nmessage = "PRES_FR"\n'
        'signals = { camber = "Pressure" }\n'
    )
    (tmp_path / "t.toml").write_text(text)
    with pytest.raises(ConfigError, match=r"is already the input wheels\.FR\.inputs\.pressure"):
        load_config(tmp_path / "t.toml")


def test_a_failed_tick_reports_no_inputs_for_its_wheel(make_core, monkeypatch):
    """One tick whose rule fails after the input stage: its wheel is ERROR, and the inputs
    the tick reports for it (``Core.ticks(inputs=True)``) are none, as wheel_inputs()."""
    d = Drive(make_core())
    d.run(400 * MS, {"FR": Point(4.0, 0.9)})
    for m in wheel_frames("FR", Point(4.0, 0.9), (d.t + STEP) / 1e9):
        d.core.frame(d.t + STEP, "meas", m)
    [good] = d.core.ticks([d.t + TICK], inputs=True)
    assert good.inputs is not None and good.inputs["FR"]["fy"] is not None

    def broken(*args):
        raise RuntimeError("planted")

    monkeypatch.setattr(WheelProcessor, "finish", broken)
    for m in wheel_frames("FR", Point(4.0, 0.9), (d.t + TICK + STEP) / 1e9):
        d.core.frame(d.t + TICK + STEP, "meas", m)
    [failed] = d.core.ticks([d.t + 2 * TICK], inputs=True)
    assert decode_estimate(failed.frames[0].data, "FR")["Quality"] == "ERROR"
    assert failed.inputs == d.core.wheel_inputs()
    assert failed.inputs is not None and set(failed.inputs["FR"].values()) == {None}


def test_a_failed_input_stage_drops_the_samples_of_its_tick(make_core, monkeypatch):
    """The input stage fails at a tick (every wheel ERROR): the samples that arrived by
    it are dropped with it, so an invalid one among them does not hold the next tick."""
    import tiremu.daemon.core as core_module

    d = Drive(make_core())
    d.run(1000 * MS, {"FR": Point(4.0, 0.9)})
    assert d.qualities()[-1][1] == "VALID"
    real, fail_at = core_module.run_deadlines, d.t + TICK

    def failing(states, rows, times):
        if int(times[0]) == fail_at:
            raise RuntimeError("planted")
        return real(states, rows, times)

    monkeypatch.setattr(core_module, "run_deadlines", failing)
    forces = message("WFT_F_FR", Fx=0.0, Fy=0.0, Fz=4000.0)
    bad = can.Message(arbitration_id=forces.arbitration_id, data=b"\xff" * 8, is_extended_id=False)
    d.core.frame(d.t + 1, "meas", bad)  # reserved codes: an invalid sample
    d.run(d.t + 2 * TICK, {"FR": Point(4.0, 0.9)})
    assert [q for _, q in d.qualities()[-2:]] == ["ERROR", "VALID"]
