"""One output policy for every command that writes a file (tiremu.common.outputs): an existing
output only with --force, an input never (a full disk: tests/test_full_disk.py)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tiremu.cli import main
from tiremu.common.exit_codes import UsageError
from tiremu.common.outputs import check_output
from tiremu.replay.io import read_log, write_log

ROOT = Path(__file__).resolve().parents[1]


def test_check_output_refuses_an_existing_file_unless_forced(tmp_path):
    out = tmp_path / "out.csv"
    check_output(out, [], force=False)  # new: fine
    out.write_text("x")
    with pytest.raises(UsageError, match="exists already"):
        check_output(out, [], force=False)
    check_output(out, [], force=True)
    dangling = tmp_path / "dangling.csv"
    dangling.symlink_to(tmp_path / "nowhere")
    with pytest.raises(UsageError, match="exists already"):
        check_output(dangling, [], force=False)
    with pytest.raises(UsageError, match="is a directory"):
        check_output(tmp_path, [], force=True)


def test_check_output_never_accepts_an_input_even_forced(tmp_path):
    src = tmp_path / "rec.mcap"
    src.write_bytes(b"data")
    link = tmp_path / "link.mcap"
    link.symlink_to(src)
    hard = tmp_path / "hard.mcap"
    os.link(src, hard)
    for out in (src, link, hard, tmp_path / "." / "rec.mcap"):
        with pytest.raises(UsageError, match="is the input"):
            check_output(out, [src], force=True)


def _feed_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> Path:
    log = tmp_path / "drive.mcap"
    assert main(["feed", "-o", str(log), "--duration", "0.5"]) == 0
    capsys.readouterr()
    return log


def _mu_input(tmp_path: Path) -> Path:
    path = tmp_path / "points.csv"
    path.write_text("Fy,Fz,Mz,a\n-2000,4000,40,0.055\n")
    return path


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str], message: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_every_command_refuses_its_input_as_output(tmp_path, capsys):
    log = _feed_log(tmp_path, capsys)
    data = log.read_bytes()
    ref = str(ROOT / "dbc" / "tiremu.dbc")
    text_log = tmp_path / "drive.csv"  # decode X.csv -o X.csv: one name, log and table
    write_log(text_log, (f.msg for f in read_log(log)), channel="can0")
    text = text_log.read_bytes()
    _refused(["decode", str(text_log), "--dbc", ref, "-o", str(text_log), "--force"], capsys,
             "is the input")  # fmt: skip
    assert text_log.read_bytes() == text
    for argv in (
        ["decode", str(log), "--dbc", ref, "-o", str(log), "--force"],
        ["estimate", str(log), "-o", str(log), "--force"],
        ["recover", str(log), "-o", str(log), "--force"],
    ):
        _refused(argv, capsys, "is the input")
    assert log.read_bytes() == data


def test_every_command_refuses_an_existing_output_without_force(tmp_path, capsys):
    log = _feed_log(tmp_path, capsys)
    ref = str(ROOT / "dbc" / "tiremu.dbc")
    cases = {
        "decode.csv": ["decode", str(log), "--dbc", ref, "-o"],
        "estimate.csv": ["estimate", str(log), "-o"],
        "feed.log": ["feed", "--duration", "0.2", "-o"],
        "recovered.mcap": ["recover", str(log), "-o"],
        "sweep.csv": ["sim", "sweep", "--pressure", "2.4", "--wear", "new", "-o"],
        "mu.csv": ["mu", "--csv", str(_mu_input(tmp_path)), "-o"],
    }
    for name, argv in cases.items():
        out = tmp_path / name
        out.write_bytes(b"keep me")
        _refused([*argv, str(out)], capsys, "exists already (give --force")
        assert out.read_bytes() == b"keep me", name
        assert main([*argv, str(out), "--force"]) == 0, capsys.readouterr().err
        assert out.read_bytes() != b"keep me", name
        capsys.readouterr()


def test_record_refuses_an_existing_output_and_an_unfinished_one(tmp_path, capsys):
    out = tmp_path / "r.log"
    out.write_text("keep me")
    argv = ["record", "-i", "virtual", "-c", "x", "--duration", "0.1", "-o", str(out)]
    _refused(argv, capsys, "exists already (give --force")
    (tmp_path / "r.log.part").write_text("")
    _refused([*argv, "--force"], capsys, "an unfinished recording")
    assert out.read_text() == "keep me"
