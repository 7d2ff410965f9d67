"""Gate 9, plausibility of the input signs (docs/plausibility.md, docs/can-interface.md section 3).

The rule is checked on the analytic brush model (estimator.brush) and on hand-computed
cases; the state machine with explicit times; the service's core on brush-model frames
(exact tick times) and on the simulator's drives (TreadSim, with sensor noise).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.brush_frames import A_NEW_24, C_P, Point
from tests.brush_frames import message as frame
from tests.plausibility_drives import (
    Run,
    drive,
    messages,
    ramp,
    simulate,
    sine,
    skid_pad,
    write_config,
)
from tiremu.daemon.config import load_config
from tiremu.daemon.schema import ConfigError
from tiremu.estimator import brush_forces, sliding_limit_angle
from tiremu.estimator.calibration import LoadedRadius, Offsets
from tiremu.estimator.plausibility import (
    C_MAX_REFERENCE,
    Confirmation,
    Finding,
    Plausibility,
    PlausibilityConfig,
    State,
    TickInputs,
    judge,
    message,
)
from tiremu.sim.faults import SensorFaults, six_channel_sensors

CFG = PlausibilityConfig()
MS = 1_000_000
TICK = 10 * MS
C_BRUSH = 2 * C_P * A_NEW_24**2  # the brush model's cornering stiffness, 75 kN/rad
FRESH = ("VALID", "FULL_SLIDING")
EVALUABLE = [f for f in Finding if f is not Finding.NOT_EVALUABLE]
CONTRADICTIONS = [f for f in Finding if f.contradiction]


def _point(alpha_deg: float, mu: float, fz: float = 4000.0, flip: str | None = None) -> TickInputs:
    f = brush_forces(math.radians(alpha_deg), mu, fz, A_NEW_24, C_P)
    fy, mz, alpha = float(f.fy), float(f.mz), alpha_deg
    if flip == "fy":
        fy = -fy
    elif flip == "mz":
        mz = -mz
    elif flip == "alpha":
        alpha = -alpha
    return TickInputs(0.0, fy, fz, mz, alpha, A_NEW_24, 0.1)


# -- the rule ---------------------------------------------------------------------------


@given(
    s=st.floats(0.01, 1.5),  # tan(alpha) / tan(alpha_sliding); > 1 is full sliding
    mu=st.floats(0.15, 1.3),
    fz=st.floats(1500.0, 8000.0),
    negative=st.booleans(),
)
def test_correct_signs_never_contradict_and_single_flips_never_look_consistent(
    s: float, mu: float, fz: float, negative: bool
) -> None:
    limit = float(sliding_limit_angle(mu, fz, A_NEW_24, C_P))
    alpha = math.degrees(math.atan(s * math.tan(limit))) * (-1 if negative else 1)
    assert not judge(_point(alpha, mu, fz), CFG).contradiction
    for flip, culprit in (("fy", Finding.FY), ("mz", Finding.MZ), ("alpha", Finding.ALPHA)):
        found = judge(_point(alpha, mu, fz, flip), CFG)
        assert found in (culprit, Finding.NOT_EVALUABLE)
        # Fy and the slip angle are judged wherever the rule applies at all
        if flip != "mz" and judge(_point(alpha, mu, fz), CFG) is not Finding.NOT_EVALUABLE:
            assert found is culprit


@pytest.mark.parametrize("flip", ["fy", "mz", "alpha"])
def test_each_flip_is_named_below_a_third_of_the_sliding_angle(flip: str) -> None:
    # 3 deg at mu = 1, 4 kN: x_pa = 0.14, a third of the sliding angle (9.1 deg)
    expected = {"fy": Finding.FY, "mz": Finding.MZ, "alpha": Finding.ALPHA}[flip]
    assert judge(_point(3.0, 1.0), CFG) is Finding.CONSISTENT
    assert judge(_point(3.0, 1.0, flip=flip), CFG) is expected
    assert judge(_point(-3.0, 1.0, flip=flip), CFG) is expected


def test_the_rule_is_judged_only_where_the_signs_can_be_told() -> None:
    base = TickInputs(0.0, -2000.0, 4000.0, 10.0, 1.0, 0.05, 0.1)  # x_pa = 0.1
    assert judge(base, CFG) is Finding.CONSISTENT
    assert judge(base._replace(alpha_deg=0.49), CFG) is Finding.NOT_EVALUABLE
    assert judge(base._replace(fy=-199.0, mz=1.0), CFG) is Finding.NOT_EVALUABLE  # < 0.05 Fz
    # |Mz| >= 3 sigma + offset + lever * |Fx| = 0.3 + 2 + 0.005 * 1000 = 7.3 Nm
    weak = base._replace(fx=1000.0, fy=-1000.0, mz=7.2)
    assert judge(weak, CFG) is Finding.NOT_EVALUABLE
    assert judge(weak._replace(mz=7.4), CFG) is Finding.CONSISTENT
    assert judge(base._replace(sigma_mz=2.7), CFG) is Finding.NOT_EVALUABLE
    for bad in (math.nan, math.inf):
        assert judge(base._replace(mz=bad), CFG) is Finding.NOT_EVALUABLE
    assert judge(base._replace(fz=0.0), CFG) is Finding.NOT_EVALUABLE
    assert judge(base._replace(a=0.0), CFG) is Finding.NOT_EVALUABLE


def test_x_pa_thresholds_and_implausible_sliding() -> None:
    # x_pa = -Mz / (a Fy) with a = 0.05 m, Fy = -2000 N: Mz = 100 x_pa Nm
    def at(x_pa: float, alpha_deg: float) -> Finding:
        return judge(TickInputs(0.0, -2000.0, 4000.0, 100.0 * x_pa, alpha_deg, 0.05, 0.1), CFG)

    assert at(-0.1, 3.0) is Finding.MZ
    assert at(-0.09, 3.0) is Finding.NOT_EVALUABLE  # a flipped Mz near sliding looks so
    assert at(0.09, 3.0) is Finding.AGREES_NEAR_SLIDING
    assert at(0.0, 3.0) is Finding.NOT_EVALUABLE  # Mz below its floor
    # sliding (x_pa <= 0) needs tan|alpha| >= 1.5 |Fy| / C_max = 0.01875: 1.074 deg
    assert at(-0.05, 1.0) is Finding.MZ
    assert at(-0.05, 1.1) is Finding.NOT_EVALUABLE
    assert at(0.05, 1.0) is Finding.AGREES_NEAR_SLIDING  # not sliding: the signs agree
    stiff = PlausibilityConfig(c_max=2 * C_MAX_REFERENCE)
    sliding = TickInputs(0.0, -2000.0, 4000.0, -5.0, 0.6, 0.05, 0.1)
    assert judge(sliding, CFG) is Finding.MZ
    assert judge(sliding, stiff) is Finding.NOT_EVALUABLE


def test_full_sliding_of_a_brush_tyre_is_plausible_even_at_c_max() -> None:
    # a tyre as stiff as C_max slides at tan(alpha) = 3 |Fy| / C: twice the rule's bound
    config = PlausibilityConfig(c_max=C_BRUSH)
    for mu in (0.2, 0.5, 1.0):
        limit = math.degrees(float(sliding_limit_angle(mu, 4000.0, A_NEW_24, C_P)))
        for alpha in (limit * 1.01, limit * 1.5):
            p = _point(alpha, mu)
            p = p._replace(mz=-2.5)  # full sliding with a small negative Mz (x_pa < 0)
            assert judge(p, config) is not Finding.MZ


# -- the state machine ------------------------------------------------------------------


def _feed(
    p: Plausibility, findings: list[Finding], t0: int = 0
) -> list[tuple[int, Confirmation | None]]:
    out = []
    for k, f in enumerate(findings):
        t = t0 + (k + 1) * TICK
        c = p.update(t, f)
        out.append((t, c))
    return out


def test_suspected_at_once_confirmed_after_the_detection_time() -> None:
    p = Plausibility(CFG, TICK)
    out = _feed(p, [Finding.MZ] * 49)
    assert p.state is State.SUSPECTED and p.suspected_since_ns == 0
    assert all(c is None for _, c in out)
    c = p.update(50 * TICK, Finding.MZ)
    assert p.state is State.CONFIRMED
    assert c is not None and c.culprit is Finding.MZ and c.duration_s == pytest.approx(0.5)
    assert message("FR", c) == (
        "FR: Mz sign contradicts the slip angle for 0.5 s: check axes/axis_overrides"
    )
    assert all(c is None for _, c in _feed(p, [Finding.MZ] * 100, 50 * TICK))  # once


def test_ticks_that_are_not_evaluable_neither_count_nor_reset() -> None:
    p = Plausibility(CFG, TICK)
    _feed(p, [Finding.FY, Finding.NOT_EVALUABLE] * 49)
    assert p.state is State.SUSPECTED
    _feed(p, [Finding.FY], 98 * TICK)
    assert p.state is State.CONFIRMED
    # a stall (one tick 10 s after the last) counts as one tick, not as 10 s
    q = Plausibility(CFG, TICK)
    q.update(TICK, Finding.MZ)
    q.update(10 * 1_000_000_000, Finding.MZ)
    assert q.state is State.SUSPECTED


def test_it_clears_only_after_the_detection_time_of_consistent_ticks() -> None:
    p = Plausibility(CFG, TICK)
    _feed(p, [Finding.ALPHA] * 60)
    assert p.state is State.CONFIRMED
    # the car stops: nothing is evaluable for a minute
    _feed(p, [Finding.NOT_EVALUABLE] * 6000, 60 * TICK)
    assert p.state is State.CONFIRMED
    t = 6060 * TICK
    _feed(p, [Finding.CONSISTENT] * 30 + [Finding.ALPHA] + [Finding.CONSISTENT] * 49, t)
    assert p.state is State.CONFIRMED  # the contradiction restarted the clearing
    p.update(t + 81 * TICK, Finding.CONSISTENT)
    assert p.state is State.CLEAR and p.suspected_since_ns is None


def test_a_suspicion_clears_the_same_way_and_names_the_majority_culprit() -> None:
    p = Plausibility(CFG, TICK)
    _feed(p, [Finding.MZ] * 10 + [Finding.CONSISTENT] * 50)
    assert p.state is State.CLEAR
    out = _feed(p, [Finding.FY] * 20 + [Finding.MZ] * 10 + [Finding.FY] * 20, 60 * TICK)
    confirmations = [c for _, c in out if c is not None]
    assert len(confirmations) == 1 and confirmations[0].culprit is Finding.FY


def test_signs_that_agree_near_sliding_clear_a_suspicion_but_not_a_confirmation() -> None:
    p = Plausibility(CFG, TICK)
    _feed(p, [Finding.MZ] * 3 + [Finding.NOT_EVALUABLE] * 20)  # a glitch, then a transient
    _feed(p, [Finding.AGREES_NEAR_SLIDING] * 49, 23 * TICK)
    assert p.state is State.SUSPECTED
    p.update(73 * TICK, Finding.AGREES_NEAR_SLIDING)
    assert p.state is State.CLEAR and p.suspected_since_ns is None
    q = Plausibility(CFG, TICK)
    _feed(q, [Finding.MZ] * 50)
    assert q.state is State.CONFIRMED
    _feed(q, [Finding.CONSISTENT] * 30 + [Finding.AGREES_NEAR_SLIDING] * 100, 50 * TICK)
    assert q.state is State.CONFIRMED  # neither counts nor resets the clearing
    _feed(q, [Finding.CONSISTENT] * 20, 180 * TICK)
    assert q.state is State.CLEAR


def test_the_config_is_checked() -> None:
    for bad in (
        {"detection_time_s": 1.5},
        {"detection_time_s": 0.0},
        {"c_max": 0.0},
        {"mz_offset_uncertainty_nm": -1.0},
        {"lever_uncertainty_m": math.nan},
    ):
        with pytest.raises(ValueError):
            PlausibilityConfig(**bad)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("text", "error"),
    [
        ("[plausibility]\ndetection_time_s = 2.0\n", r"plausibility\.detection_time_s: 2\.0"),
        ("[plausibility]\nlever_uncertainty_m = -0.1\n", r"plausibility\.lever_uncertainty_m"),
        ("[plausibility]\nmz_offset = 1.0\n", r"plausibility\.mz_offset: unknown key"),
        ("[wheels.FR.tyre]\nc_max_n_per_rad = 0.0\n", r"wheels\.FR\.tyre\.c_max_n_per_rad"),
    ],
)
def test_the_service_config_keys_are_strict(tmp_path: Path, text: str, error: str) -> None:
    with pytest.raises(ConfigError, match=error):
        load_config(write_config(tmp_path, extra=text))


def test_the_service_config_keys_reach_the_wheel(tmp_path: Path) -> None:
    extra = "[plausibility]\ndetection_time_s = 0.8\n[wheels.FR.tyre]\nc_max_n_per_rad = 9e4\n"
    cfg = load_config(write_config(tmp_path, extra=extra))
    assert cfg.plausibility.detection_time_s == 0.8
    assert cfg.wheels[0].c_max == 9e4


# -- the core on brush-model frames -----------------------------------------------------


def _brush_frames(p: Point, t_ns: int, flip: str | None) -> list[object]:
    """The reference schedule (WFT 500 Hz, slip 250 Hz, pressure 10 Hz) with one sign wrong."""
    fy, mz = p.forces()
    alpha = p.alpha_deg
    if flip == "fy":
        fy = -fy
    elif flip == "mz":
        mz = -mz
    elif flip == "alpha":
        alpha = -alpha
    k = t_ns // (2 * MS)
    out = [
        frame("WFT_F_FR", Fx=p.fx, Fy=fy, Fz=p.fz),
        frame("WFT_M_FR", Mx=0.0, My=0.0, Mz=mz),
    ]
    if k % 2 == 0:
        vx, vy = p.speed * math.cos(math.radians(alpha)), p.speed * math.sin(math.radians(alpha))
        out.append(frame("SLIP_FR", Speed=p.speed, Vx=vx, Vy=vy, SlipAngle=alpha))
    if k % 50 == 0:
        out.append(frame("PRES_FR", Pressure=p.pressure))
    return out


def _brush_drive(
    tmp_path: Path, phases: list[tuple[float, Point, str | None]], hold_s: float
) -> Run:
    """Phases of (end [s], point, flip), frames every 2 ms; a long hold time shows the held
    value through the suspicion and the confirmation."""
    import can

    frames: list[can.Message] = []
    t = 0
    for end, point, flip in phases:
        while t < round(end * 1e9):
            t += 2 * MS
            for m in _brush_frames(point, t, flip):
                assert isinstance(m, can.Message)
                m.timestamp = t / 1e9
                frames.append(m)
    extra = f"[service]\nhold_time_s = {hold_s}\n"
    return drive(write_config(tmp_path, extra=extra), frames)


HOLD_MAX_S = 2.53


@pytest.mark.parametrize(
    ("flip", "culprit"),
    [("fy", "Fy sign"), ("mz", "Mz sign"), ("alpha", "slip angle sign")],
)
def test_a_sign_error_is_suspected_confirmed_logged_once_and_cleared(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, flip: str, culprit: str
) -> None:
    good = Point(alpha_deg=3.0, mu=1.0)
    caplog.set_level(logging.WARNING, logger="tiremu.core")
    phases = [(1.0, good, None), (3.0, good, flip), (4.5, good, None)]
    run = _brush_drive(tmp_path, phases, hold_s=HOLD_MAX_S)
    assert run.times(quality=["VALID"])[0] < 1.0  # a held value from before the error
    suspected = run.times(state=[State.SUSPECTED])
    confirmed = run.times(state=[State.CONFIRMED])
    assert 1.0 < suspected[0] < 1.1
    assert not [t for t in run.times(quality=FRESH) if suspected[0] <= t < 3.0]
    # while suspected the held value is shown as HELD_LOW_EXCITATION, never a fresh one
    assert set(run.times(state=[State.SUSPECTED])) == set(
        run.times(state=[State.SUSPECTED], quality=["HELD_LOW_EXCITATION"])
    )
    assert confirmed[0] == pytest.approx(suspected[0] + 0.49, abs=1e-9)
    shown = run.times(state=[State.CONFIRMED], quality=["HELD_INPUT_INVALID"])
    assert {t for t in confirmed if t < 3.0} <= set(shown)
    gates = {g for t, g in run.status_gates if confirmed[0] < t <= confirmed[-1]}
    assert gates == {"PLAUSIBILITY"}
    lines = [r.getMessage() for r in caplog.records if "check axes" in r.getMessage()]
    assert len(lines) == 1 and lines[0].startswith(f"FR: {culprit} contradicts")
    # correct signs again: consistent for the detection time, then VALID
    cleared = next(t for t in run.times(state=[State.CLEAR]) if t > 3.0)
    assert 3.5 <= cleared < 3.6
    assert min(t for t in run.times(quality=["VALID"]) if t > 3.0) == cleared


def test_a_stop_does_not_clear_it(tmp_path: Path) -> None:
    good = Point(alpha_deg=3.0, mu=1.0)
    parked = Point(alpha_deg=0.0, mu=1.0, speed=0.0)
    run = _brush_drive(
        tmp_path,
        [(1.0, good, "mz"), (4.0, parked, None), (5.0, good, "mz"), (6.0, good, None)],
        hold_s=0.5,
    )
    confirmed = run.times(state=[State.CONFIRMED])
    assert confirmed[0] < 1.0 and max(confirmed) > 5.0
    assert not [t for t in run.times(state=[State.CLEAR]) if confirmed[0] < t < 5.5]
    assert not [t for t in run.times(quality=FRESH) if t < 5.5]
    assert {g for t, g in run.status_gates if confirmed[0] < t < 5.5} == {"PLAUSIBILITY"}
    assert 5.5 <= run.times(quality=["VALID"])[0] < 5.6


def test_a_glitch_at_moderate_slip_clears_and_the_wheel_estimates_again(tmp_path: Path) -> None:
    """Mz samples of -200 Nm for 20 ms (as random bytes in WFT_M_FR decode) on a steady drive
    at half the sliding angle, where x_pa = 0.077 < 0.1: the glitch's contradiction is
    never confirmed, and the suspicion clears on the steady ticks whose signs agree."""
    import can

    point = Point(alpha_deg=4.0, mu=0.9)
    fy, mz = point.forces()
    assert 0 < -mz / (A_NEW_24 * fy) < 0.1
    glitch = frame("WFT_M_FR", Mx=0.0, My=0.0, Mz=-200.0)
    frames: list[can.Message] = []
    for t in range(2 * MS, 4000 * MS, 2 * MS):
        for m in _brush_frames(point, t, None):
            assert isinstance(m, can.Message)
            if 1000 * MS < t <= 1020 * MS and m.arbitration_id == glitch.arbitration_id:
                m = can.Message(
                    arbitration_id=glitch.arbitration_id, data=glitch.data, is_extended_id=False
                )
            m.timestamp = t / 1e9
            frames.append(m)
    run = drive(write_config(tmp_path), frames)
    assert run.times(quality=["VALID"])[0] < 1.0
    suspected = run.times(state=[State.SUSPECTED])
    assert 1.0 < suspected[0] < 1.1 and run.times(finding=CONTRADICTIONS)[-1] < 1.2
    assert not run.times(state=[State.CONFIRMED])
    assert not [t for t in run.times(quality=FRESH) if suspected[0] <= t <= suspected[-1]]
    last_against = run.times(finding=CONTRADICTIONS)[-1]
    agrees = [t for t in run.times(finding=[Finding.AGREES_NEAR_SLIDING]) if t > last_against]
    cleared = next(t for t in run.times(state=[State.CLEAR]) if t > suspected[0])
    assert cleared == pytest.approx(agrees[0] + 0.49, abs=1e-9)
    assert cleared < 1.8  # within the detection time of the transient's end
    valid = run.times(quality=["VALID"])
    assert min(t for t in valid if t > 1.0) == cleared
    assert set(valid) >= {t / 1e9 for t in run.t_ns if t / 1e9 >= cleared}


# -- the core on simulated drives (TreadSim, sensor noise) ------------------------------


RAMPS = [(1.0, 7.0), (0.3, 2.5)]  # (mu, peak a_y): up to about a third of the sliding angle


@pytest.mark.slow
@pytest.mark.parametrize("flip", ["fy", "mz", "alpha"])
@pytest.mark.parametrize(("mu", "ay"), RAMPS)
def test_simulated_drives_with_one_sign_wrong(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, flip: str, mu: float, ay: float
) -> None:
    caplog.set_level(logging.WARNING, logger="tiremu.core")
    run = drive(write_config(tmp_path, flip), messages(simulate(ramp(mu, ay))))
    first = run.times(finding=EVALUABLE)[0]
    assert not [t for t in run.times(quality=FRESH) if t > first + 1.0]
    assert not run.times(quality=FRESH)  # in fact none at all
    assert run.times(state=[State.CONFIRMED])[0] <= first + 1.0
    assert "PLAUSIBILITY" in {g for _, g in run.status_gates}
    assert len([r for r in caplog.records if "check axes" in r.getMessage()]) == 1


@pytest.mark.slow
def test_a_flipped_mz_stays_confirmed_up_to_the_limit(tmp_path: Path) -> None:
    """Near full sliding (|x_pa| < 0.1) a flipped Mz looks like neither: it must not clear."""
    run = drive(write_config(tmp_path, "mz"), messages(simulate(skid_pad(1.0))))
    first = run.times(finding=EVALUABLE)[0]
    confirmed = run.times(state=[State.CONFIRMED])
    assert confirmed[0] <= first + 1.0 and confirmed[-1] == run.t_ns[-1] / 1e9
    assert not run.times(quality=FRESH)
    assert len(run.times(finding=[Finding.NOT_EVALUABLE], state=[State.CONFIRMED])) > 100


def _no_false_alarm(run: Run, min_consistent: int = 50) -> None:
    assert not run.times(finding=CONTRADICTIONS)
    assert set(run.state) == {State.CLEAR}
    assert "PLAUSIBILITY" not in {g for _, g in run.status_gates}
    assert len(run.times(finding=[Finding.CONSISTENT])) >= min_consistent  # not vacuous


@pytest.mark.parametrize(("mu", "ay"), RAMPS)
def test_no_false_alarm_on_the_ramps_that_show_the_errors(
    tmp_path: Path, mu: float, ay: float
) -> None:
    # 7 s: the conditioning gate (|Fy| >= 0.59 mu Fz) passes in the ramp's last sixth
    run = drive(write_config(tmp_path), messages(simulate(ramp(mu, ay, duration=7.0))))
    _no_false_alarm(run)
    assert len(run.times(quality=["VALID"])) > 100  # the drive excites the tyre


@pytest.mark.parametrize("frequency", [0.5, 1.0, 2.0])
def test_no_false_alarm_on_a_sine_steer(tmp_path: Path, frequency: float) -> None:
    _no_false_alarm(drive(write_config(tmp_path), messages(simulate(sine(frequency, 7.0)))))


@pytest.mark.parametrize(
    "offsets",
    [Offsets(mz_nm=2.0), Offsets(mz_nm=-2.0), Offsets(fy_n=100.0), Offsets(fy_n=-100.0)],
    ids=["mz0+2", "mz0-2", "fy0+100", "fy0-100"],
)
@pytest.mark.slow
@pytest.mark.parametrize(("mu", "ay"), RAMPS)
def test_no_false_alarm_with_transducer_offsets(
    tmp_path: Path, offsets: Offsets, mu: float, ay: float
) -> None:
    faults = {"FR": SensorFaults(offsets=offsets)}
    result = simulate(ramp(mu, ay), sensors=six_channel_sensors(), faults=faults)
    _no_false_alarm(drive(write_config(tmp_path), messages(result)), min_consistent=20)


@pytest.mark.parametrize("camber", [-2.0, 2.0])
def test_no_false_alarm_with_camber_and_the_input_chain(tmp_path: Path, camber: float) -> None:
    (tmp_path / "cal.toml").write_text(
        f'covers = ["FR"]\n[wheels.FR]\ncamber_deg = {camber}\noutboard_offset_m = 0.0\n'
        "[wheels.FR.offsets]\n"
        + "".join(f"{k} = 0.0\n" for k in ("fx_n", "fy_n", "fz_n", "mx_nm", "my_nm", "mz_nm"))
        + "[wheels.FR.mounting]\nroll_deg = 0.0\npitch_deg = 0.0\nyaw_deg = 0.0\n"
        + "[wheels.FR.radius]\nloaded_m = 0.30\n"
    )
    (tmp_path / "cal.toml").chmod(0o644)
    faults = {"FR": SensorFaults(camber_deg=camber, radius=LoadedRadius(loaded_m=0.30))}
    drive_7s = ramp(1.0, 7.0, duration=7.0)  # as on the ramps above
    result = simulate(drive_7s, sensors=six_channel_sensors(), faults=faults)
    run = drive(write_config(tmp_path, head='calibration = "cal.toml"\n'), messages(result))
    _no_false_alarm(run)
    assert len(run.times(quality=["VALID"])) > 100


@pytest.mark.slow
@pytest.mark.parametrize("mu", [1.0, 0.2])
def test_no_false_alarm_on_the_skid_pad(tmp_path: Path, mu: float) -> None:
    run = drive(write_config(tmp_path), messages(simulate(skid_pad(mu))))
    _no_false_alarm(run)
    assert len(run.times(quality=["VALID"])) > 100


def test_the_reference_c_max_covers_the_presets() -> None:
    """C_max bounds the cornering stiffness of both presets (brush check: 75 kN/rad)."""
    from tiremu.sim.presets import load_preset
    from tiremu.sim.response import build_table

    alpha = np.radians([0.0, 0.1])
    for name in ("faithful", "paper"):
        table = build_table(
            load_preset(name), 2.0, "worn", np.array([1.0]), np.array([16.7]),
            np.array([6000.0]), alpha,
        )  # fmt: skip
        c = float(table.fy[0, 0, 0, 1] / alpha[1])
        assert 0.5 * C_MAX_REFERENCE < c < C_MAX_REFERENCE
    assert C_BRUSH < C_MAX_REFERENCE
