"""``tiremu sim``: sweep output files and one-line usage errors (exit 2)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from tiremu.cli import main
from tiremu.sim.model import solve
from tiremu.sim.presets import load_preset


def test_sweep_csv_matches_the_model(tmp_path: Path) -> None:
    out = tmp_path / "sweep.csv"
    rc = main(
        [
            "sim",
            "sweep",
            "--preset",
            "faithful",
            "--pressure",
            "2.4",
            "--wear",
            "new",
            "worn",
            "--alpha-max",
            "4",
            "--alpha-step",
            "1",
            "-o",
            str(out),
        ]
    )
    assert rc == 0
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 10
    preset = load_preset("faithful")
    worn = [r for r in rows if r["wear"] == "worn"]
    alpha = np.radians([float(r["alpha_deg"]) for r in worn])
    ref = solve(alpha, preset.tire(2.4, "worn"), preset.options)
    np.testing.assert_allclose([float(r["fy_N"]) for r in worn], ref.fy, rtol=1e-9)
    np.testing.assert_allclose([float(r["mz_Nm"]) for r in worn], ref.mz, rtol=1e-9, atol=1e-9)


def test_sweep_parquet_has_all_cases(tmp_path: Path) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    out = tmp_path / "sweep.parquet"
    rc = main(
        [
            "sim",
            "sweep",
            "--preset",
            "paper",
            "faithful",
            "--alpha-max",
            "15",
            "--alpha-step",
            "0.5",
            "--fz",
            "3500",
            "-o",
            str(out),
        ]
    )
    assert rc == 0
    table = pq.read_table(out).to_pydict()
    assert len(table["fy_N"]) == 2 * 6 * 31
    assert set(table["preset"]) == {"paper", "faithful"}
    assert set(table["fz_N"]) == {3500.0}
    assert max(table["iterations"]) <= 30


def test_sweep_to_stdout(capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(
            [
                "sim",
                "sweep",
                "--pressure",
                "2.0",
                "--wear",
                "new",
                "--alpha-max",
                "1",
                "--alpha-step",
                "0.5",
            ]
        )
        == 0
    )
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("preset,pressure_bar,wear,alpha_deg") and len(lines) == 4


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--fz", "-4000"], "positive load"),
        (["--pressure", "3.5"], "outside the contact table"),
        (["--preset", "nosuch"], "unknown preset"),
        (["--wear", "half"], "wear must be"),
        (["--alpha-step", "0"], "alpha-step"),
        (["--alpha-max", "95"], "89 deg"),
        (["--speed", "0"], "speed"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(["sim", "sweep", "--alpha-max", "1", *argv])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1 and err.startswith("tiremu sim: error:")


def test_non_convergence_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = (Path(__file__).parents[1] / "sim" / "presets" / "faithful.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("max_iter = 30", "max_iter = 2"))
    rc = main(
        ["sim", "sweep", "--preset", str(bad), "--alpha-max", "2", "-o", str(tmp_path / "x.csv")]
    )
    assert rc == 2
    assert "did not converge" in capsys.readouterr().err


def test_pressure_outside_table_with_extrapolate(tmp_path: Path) -> None:
    out = tmp_path / "x.csv"
    assert (
        main(
            [
                "sim",
                "sweep",
                "--pressure",
                "3.0",
                "--extrapolate",
                "--alpha-max",
                "1",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert len(list(csv.DictReader(out.open()))) == 2 * 21


def test_assess_writes_summary_report_and_figures(tmp_path: Path) -> None:
    out = tmp_path / "assess"
    assert main(["sim", "assess", "--preset", "paper", "-o", str(out)]) == 0
    data = json.loads((out / "summary.json").read_text())
    assert data["all_pass"] is True
    assert {c["name"] for c in data["checks"]} >= {"P1", "P10", "I3", "I10"}
    report = (out / "report.md").read_text()
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert len(pngs) == 7
    for name in pngs:
        assert f"]({name})" in report
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sim_progress_at_a_terminal_only_and_quiet_silences_it(tmp_path):
    """The sim sweeps draw their phase at a terminal (tiremu/common/progress.py) and keep
    their output; --quiet leaves none."""
    from tests.test_feed_estimate import _stderr_at_a_tty

    sweep = ["sim", "sweep", "--preset", "faithful", "paper", "--pressure", "2.4",
             "--wear", "new", "--alpha-step", "1", "-o", "s.csv"]  # fmt: skip
    rc, err = _stderr_at_a_tty(sweep, tmp_path)
    assert rc == 0 and "sweeping" in err and "presets" in err and "ETA" in err
    assert len((tmp_path / "s.csv").read_text().splitlines()) == 1 + 2 * 16
    rc, err = _stderr_at_a_tty([*sweep, "--force", "--quiet"], tmp_path)
    assert rc == 0 and "sweeping" not in err and "ETA" not in err
