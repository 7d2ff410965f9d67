"""``tiremu check-axes``: gate 9 over a log, and the single sign flip that fixes it."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from tests.plausibility_drives import flip_stream, messages, ramp, simulate, write_config
from tiremu.cli import main
from tiremu.daemon.config import WheelConfig, load_config
from tiremu.estimator.axes import AxisMap
from tiremu.replay.check_axes import Flip, flip
from tiremu.replay.io import write_log


def _log(tmp_path: Path, channel: str | None, ay: float = 7.0) -> Path:
    """A 5 s ramp to 7 m/s^2 (mu = 1) as a candump log, one sensor channel's sign flipped."""
    result = simulate(ramp(1.0, ay))
    if channel is not None:
        result = flip_stream(result, channel)
    path = tmp_path / "drive.log"
    write_log(path, messages(result))
    return path


@pytest.mark.slow
@pytest.mark.parametrize(
    ("channel", "table", "line"),
    [
        ("mz", "[wheels.FR.inputs.moments.axis_overrides]", 'mz = "-mz"'),
        ("slip_angle", "[wheels.FR.inputs.slip.axis_overrides]", 'alpha = "-alpha"'),
    ],
)
def test_a_flipped_channel_is_found_and_its_override_suggested(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], channel: str, table: str, line: str
) -> None:
    log = _log(tmp_path, channel)
    assert main(["check-axes", str(log), "--config", str(write_config(tmp_path))]) == 1
    out = capsys.readouterr()
    assert out.out.startswith("FR: contradiction")
    lines = [s.strip() for s in out.out.splitlines()]
    assert lines[-2:] == [table, line]
    assert "check axes" not in out.err  # the wheels' log lines are reported, not repeated


@pytest.mark.slow
def test_consistent_signs_exit_0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = _log(tmp_path, None)
    assert main(["check-axes", str(log), "--config", str(write_config(tmp_path))]) == 0
    assert capsys.readouterr().out.startswith("FR: signs consistent (")


@pytest.mark.slow
def test_a_wrong_override_in_the_config_is_undone(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _log(tmp_path, None)
    config = write_config(tmp_path, flip="mz")  # the config says -mz, the log is ISO
    assert main(["check-axes", str(log), "--config", str(config)]) == 1
    assert capsys.readouterr().out.splitlines()[-1].strip() == 'mz = "mz"'


@pytest.mark.slow
def test_a_drive_without_excitation_cannot_tell(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _log(tmp_path, "mz", ay=0.2)
    assert main(["check-axes", str(log), "--config", str(write_config(tmp_path))]) == 0
    assert "not enough excitation to tell" in capsys.readouterr().out


def test_usage_errors_are_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["check-axes", str(tmp_path / "missing.log")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "missing.log: no such file" in err
    bad = tmp_path / "bad.toml"
    bad.write_text("[plausibility]\ndetection_time_s = 3.0\n")
    bad.chmod(0o644)
    log = tmp_path / "empty.log"
    log.write_text("")
    assert main(["check-axes", str(log), "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.toml" in err


def test_a_flip_is_the_override_that_makes_it(tmp_path: Path) -> None:
    wheel = load_config(write_config(tmp_path)).wheels[0]
    flipped, f = flip(wheel, "mz")
    assert f == Flip("FR", "mz", "moments", "-mz")
    assert _axes(flipped, "moments") == AxisMap.from_spec("iso", {"mz": "-mz"})
    # under SAE axes Mz is already negated: the flip restores the sensor's sign
    sae = replace(
        wheel,
        inputs=tuple(
            replace(i, axes=AxisMap.named("sae")) if i.name == "moments" else i
            for i in wheel.inputs
        ),
    )
    again, g = flip(sae, "mz")
    assert g.term == "mz" and _axes(again, "moments").terms["mz"] == ("mz", 1)
    with pytest.raises(ValueError, match="no input carries"):
        flip(replace(wheel, inputs=()), "mz")


def _axes(wheel: WheelConfig, name: str) -> AxisMap:
    return next(i.axes for i in wheel.inputs if i.name == name)


def test_it_is_a_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        main(["check-axes", "--help"])
    assert done.value.code == 0
    assert "usage: tiremu check-axes" in capsys.readouterr().out
