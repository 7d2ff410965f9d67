"""The service config: whatever ``check-config`` accepts, ``run`` can start; everything
else is one line naming the file (and the key or position)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.daemon_configs import config_text, write_config
from tiremu.cli import main
from tiremu.daemon.config import load_config, load_databases
from tiremu.daemon.core import Core
from tiremu.daemon.schema import ConfigError
from tiremu.dbc import reference_dbc_path

REFERENCE = reference_dbc_path().read_text(encoding="cp1252")


def _check(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """``tiremu check-config PATH``: exit status and stderr (one line on error)."""
    code = main(["check-config", str(path)])
    return code, capsys.readouterr().err


def _one_line_error(path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    code, err = _check(path, capsys)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0], err
    assert "Traceback" not in err
    return lines[0]


def _write(tmp_path: Path, text: str | bytes, name: str = "t.toml") -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    path.chmod(0o644)
    return path


def _with_dbcs(tmp_path: Path, *dbcs: tuple[str, str]) -> Path:
    """The test config on ``dbc = ["reference", *names]`` with the given DBC texts."""
    for name, text in dbcs:
        _write(tmp_path, text, name)
    listed = ", ".join(f'"{n}"' for n in ["reference", *(n for n, _ in dbcs)])
    text = config_text().replace("[buses.meas]\n", f"[buses.meas]\ndbc = [{listed}]\n", 1)
    return _write(tmp_path, text)


# -- DBC conflicts -----------------------------------------------------------------------


def test_a_second_dbc_redefining_an_input_frame_is_refused_naming_both_files(tmp_path, capsys):
    other = 'VERSION ""\n\nBU_: X\n\nBO_ 257 OTHER_MSG: 8 X\n SG_ A : 0|8@1+ (1,0) [0|255] "" X\n'
    path = _with_dbcs(tmp_path, ("conflict.dbc", other))
    line = _one_line_error(path, capsys)
    assert "conflict.dbc" in line and "tiremu.dbc" in line and "0x101" in line


def test_a_redefinition_with_the_same_names_and_another_scale_is_refused(tmp_path, capsys):
    # the same message, Fz scaled x2: cantools alone would decode with this scale
    at = REFERENCE.index("BO_ 257 WFT_F_FR")
    scaled = REFERENCE[:at] + REFERENCE[at:].replace(
        "SG_ Fz : 34|17@1+ (0.25,", "SG_ Fz : 34|17@1+ (0.5,", 1
    )
    assert scaled != REFERENCE
    path = _with_dbcs(tmp_path, ("scaled.dbc", scaled))
    line = _one_line_error(path, capsys)
    assert "scaled.dbc" in line and "WFT_F_FR" in line


def test_an_identical_copy_of_a_dbc_is_accepted(tmp_path, capsys):
    path = _with_dbcs(tmp_path, ("copy.dbc", REFERENCE))
    code, err = _check(path, capsys)
    assert code == 0, err
    db = load_databases(load_config(path).buses)["meas"]
    assert len(db.messages) == len(
        load_databases(load_config(write_config(tmp_path)).buses)["meas"].messages
    )


def test_one_loader_for_every_command():
    """Every module of the packages loads DBC files through dbc.load, not cantools directly."""
    root = Path(__file__).resolve().parents[1]
    modules = [
        p
        for package in ("daemon", "dbc", "estimator", "replay", "sim", "tiremu")
        for p in sorted((root / package).rglob("*.py"))
        if p != root / "dbc" / "load.py"
    ]
    assert len(modules) > 50
    for module in modules:
        text = module.read_text()
        assert not re.search(r"add_dbc_file|database\.load_file|load_string", text), module


# -- derived quantities: what run computes, check-config computes ------------------------


def _set(text: str, table: str, assignment: str) -> str:
    """``text`` with ``key = value`` set in ``[table]`` (replaced, added, or a new table)."""
    key = assignment.split("=", 1)[0].strip()
    header = f"[{table}]\n"
    if header not in text:
        return f"{text}\n{header}{assignment}\n"
    start = text.index(header) + len(header)
    end = text.find("\n[", start)
    end = len(text) if end < 0 else end + 1
    block = re.sub(rf"(?m)^{re.escape(key)} = .*\n", "", text[start:end])
    return text[:start] + assignment + "\n" + block + text[end:]


@pytest.mark.parametrize(
    ("table", "assignment", "key"),
    [
        ("filter", "cutoff_hz = 1e-300", "filter.cutoff_hz"),
        ("filter", "cutoff_hz = 0.1", "rate_hz"),  # a delay of seconds: too slow to align
        ("wheels.FR.inputs.forces", "rate_hz = 1e308", "inputs.forces.rate_hz"),
        ("wheels.FR.inputs.forces", "timeout_ms = 1e308", "inputs.forces.timeout_ms"),
        ("estimator.noise", "fy_n = inf", "estimator.noise.fy_n"),
        ("estimator.noise", "fy_n = nan", "estimator.noise.fy_n"),
        ("gates", "v_min = inf", "gates.v_min"),
        ("buses.meas", "bitrate = -5", "buses.meas.bitrate"),
        ("buses.meas", "receive_buffer_bytes = 1e300", "buses.meas.receive_buffer_bytes"),
        ("wheels.FR", "estimate_id = 0x100", "wheels.FR.estimate_id"),  # WFT_F_FL's ID
        ("output", "status_id = 0x120", "output.status_id"),  # SLIP_FL's ID
        ("recording", 'directory = "../.."', "recording.directory"),
        ("recording", 'directory = "/etc/tiremu"', "recording.directory"),
        ("recording", "max_megabytes = 1e308", "recording.max_megabytes"),
        ("service", "tick_ms = 99999999999999999999", "service.tick_ms"),
    ],
)
def test_config_refuses_what_run_could_not_do(tmp_path, capsys, table, assignment, key):
    text = _set(config_text(), table, assignment)
    line = _one_line_error(_write(tmp_path, text), capsys)
    assert key in line, line


def test_the_estimate_frames_of_the_reference_dbc_are_accepted(tmp_path):
    path = _write(tmp_path, config_text(wheels=("FR", "RL")))
    assert [w.estimate_id for w in load_config(path).wheels] == [0x301, 0x302]


def test_a_bus_name_must_be_usable_as_a_file_and_topic_name(tmp_path, capsys):
    text = config_text().replace("[buses.meas]", '[buses."a/b"]')
    text = text.replace('message = "WFT_F_FR"', 'message = "WFT_F_FR"\nbus = "a/b"')
    line = _one_line_error(_write(tmp_path, text), capsys)
    assert "buses.a/b" in line and "bus name" in line


def test_a_relative_recording_directory_below_the_config_is_accepted(tmp_path):
    path = _write(tmp_path, config_text() + '\n[recording]\ndirectory = "rec"\n')
    assert load_config(path).recording.directory == tmp_path / "rec"


# -- the file itself ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("content", "what"),
    [
        (b"\x00\x01\x02\xff\xfe binary", "not UTF-8"),
        ("[service]\n# r\xe9glage\ntick_ms = 10\n".encode("latin-1"), "line 2: not UTF-8"),
        (b"x = " + b"[" * 5000 + b"]" * 5000 + b"\n", "nested too deeply"),
        (b"[buses.meas]\ndbc = " + b"[" * 800 + b"]" * 800 + b"\n", ""),
    ],
)
def test_a_file_that_is_not_a_toml_config_is_one_line(tmp_path, capsys, content, what):
    line = _one_line_error(_write(tmp_path, content), capsys)
    assert what in line


@pytest.mark.parametrize(
    ("file_mode", "dir_mode"), [(0o664, 0o755), (0o646, 0o755), (0o644, 0o777), (0o644, 0o775)]
)
def test_a_config_others_can_change_is_refused(tmp_path, capsys, file_mode, dir_mode):
    d = tmp_path / "etc"
    d.mkdir()
    path = write_config(d)
    path.chmod(file_mode)
    d.chmod(dir_mode)
    try:
        line = _one_line_error(path, capsys)
    finally:
        d.chmod(0o755)
    assert "writable by others" in line or "others can write" in line


def test_a_config_in_a_sticky_directory_is_accepted(tmp_path, capsys):
    d = tmp_path / "tmp"
    d.mkdir()
    path = write_config(d)
    d.chmod(0o1777)
    try:
        code, err = _check(path, capsys)
    finally:
        d.chmod(0o755)
    assert code == 0, err


# -- configs attached to recordings ------------------------------------------------------


@pytest.mark.parametrize("name", ["/etc/passwd", "../tiremu.dbc", "sub/x.dbc", ".."])
def test_an_attached_config_names_only_its_attachments(tmp_path, name):
    path = _write(
        tmp_path, config_text().replace("[buses.meas]\n", f'[buses.meas]\ndbc = ["{name}"]\n', 1)
    )
    with pytest.raises(ConfigError, match="may name only its attachments") as err:
        load_config(path, check_permissions=False, attached=True)
    assert "root:" not in str(err.value)


def test_an_attached_config_may_name_an_attached_dbc_and_the_reference(tmp_path):
    (tmp_path / "mine.dbc").write_text(REFERENCE, encoding="cp1252")
    text = config_text().replace("[buses.meas]\n", '[buses.meas]\ndbc = ["mine.dbc"]\n', 1)
    cfg = load_config(_write(tmp_path, text), check_permissions=False, attached=True)
    assert cfg.buses["meas"].dbc_files == (tmp_path / "mine.dbc",)


# -- accepted means it runs --------------------------------------------------------------


def test_the_shipped_config_starts_the_core_and_ticks():
    from tiremu.daemon.config import DEFAULT_CONFIG

    cfg = load_config(DEFAULT_CONFIG)
    core = Core(cfg, load_databases(cfg.buses), 0)
    for bus in cfg.buses:
        core.bus_opened(0, bus)
    frames = [core.tick(round((k + 1) * cfg.tick_s * 1e9)) for k in range(10)]
    assert all(len(f) >= len(cfg.wheels) for f in frames)


def _recording(tmp_path: Path, config: Path, dbcs: list[Path] | None = None) -> Path:
    """A small tiremu recording on bus ``meas`` with ``config`` (and ``dbcs``) attached."""
    from tests.brush_frames import Point, wheel_frames
    from tiremu.daemon.recording import Recorder

    rec = Recorder(tmp_path / "rec", attachments=[config, *(dbcs or [])])
    rec.start()
    rec.event("start", 0, 0, tick_ns=10_000_000)
    rec.event("bus_opened", 0, 0, bus="meas")
    for k in range(1, 101):
        t = k * 2_000_000
        for msg in wheel_frames("FR", Point(3.0, 0.9), t / 1e9):
            rec.frame("meas", msg, t, t)
        if k % 5 == 0:
            rec.tick(t, t, 0)
    rec.close()
    [path] = rec.segments
    return path


def test_estimate_with_a_crafted_attached_config_reads_no_other_file(tmp_path, capsys):
    crafted = _write(
        tmp_path,
        config_text().replace("[buses.meas]\n", '[buses.meas]\ndbc = ["/etc/passwd"]\n', 1),
        "tiremu.toml",
    )
    rec = _recording(tmp_path, crafted)
    assert main(["estimate", str(rec), "-o", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "may name only its attachments" in err[0], err
    assert "root:" not in err[0]


def test_estimate_with_a_config_of_other_bus_names_passes_their_frames_over(tmp_path, capsys):
    rec = _recording(tmp_path, write_config(tmp_path))
    other = _write(tmp_path, config_text().replace("meas", "chassis"), "other.toml")
    out = tmp_path / "x.csv"
    assert main(["estimate", str(rec), "--config", str(other), "-o", str(out)]) == 0
    assert "frames on buses the config does not have" in capsys.readouterr().err
    assert out.is_file()


def test_decode_and_record_refuse_conflicting_dbc_files_naming_both(tmp_path, capsys):
    other = _write(
        tmp_path,
        'VERSION ""\n\nBU_: X\n\nBO_ 257 OTHER: 8 X\n SG_ A : 0|8@1+ (1,0) [0|255] "" X\n',
        "c.dbc",
    )
    log = _write(tmp_path, "(0.000000) vcan0 101#0A80FCCDF1270100\n", "x.log")
    ref = str(reference_dbc_path())
    for argv in (
        ["decode", str(log), "--dbc", ref, str(other), "-o", str(tmp_path / "o.csv")],
        [
            "record",
            "-i",
            "virtual",
            "-c",
            "x",
            "--dbc",
            ref,
            str(other),
            "-o",
            str(tmp_path / "r.mcap"),
        ],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "c.dbc" in err[0] and "tiremu.dbc" in err[0], err
