"""The ``tiremu`` command: dispatcher, ``tiremu mu``, ``tiremu demo``, lazy imports."""

import csv
import subprocess
import sys

import pytest

from estimator import brush_forces
from tiremu import __version__
from tiremu.cli import main


def _tiremu(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tiremu", *args], capture_output=True, text=True, timeout=60
    )


def test_version_and_help():
    r = _tiremu("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"tiremu {__version__}"
    r = _tiremu("--help")
    assert r.returncode == 0 and "mu" in r.stdout and "demo" in r.stdout


@pytest.mark.parametrize(
    "command", ["run", "check-config", "demo", "feed", "estimate", "mu", "sim", "tare"]
)
def test_every_subcommand_has_help(command):
    r = _tiremu(command, "--help")
    assert r.returncode == 0, r.stderr
    assert "usage: tiremu " + command in r.stdout


def test_subcommands_import_only_what_they_need():
    code = (
        "import sys; from tiremu.cli import main; main(['mu', '--fy', '-2000', '--fz', '4000', "
        "'--mz', '20', '--a', '0.0555']); "
        "print(sorted(m for m in ('can', 'cantools', 'scipy', 'mcap', 'matplotlib', 'sim') "
        "if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"


def test_mu_single_point(capsys):
    f = brush_forces(0.05, 0.8, 4000.0, 0.0555, 1.2174e7)
    assert main(["mu", "--fy", str(f.fy), "--fz", "4000", "--mz", str(f.mz), "--a", "0.0555"]) == 0
    out = dict(line.split() for line in capsys.readouterr().out.splitlines())
    assert float(out["mu"]) == pytest.approx(0.8, abs=1e-8)
    assert out["status"] == "valid"


def test_mu_conventions_agree(capsys):
    """The same physical state in SAE axes (Fy, Fz, Mz negated) gives the same mu."""
    f = brush_forces(0.05, 0.8, 4000.0, 0.0555, 1.2174e7)
    main(
        [
            "mu",
            "--fy",
            str(-f.fy),
            "--fz",
            "-4000",
            "--mz",
            str(-f.mz),
            "--a",
            "0.0555",
            "--convention",
            "sae",
        ]
    )
    out = dict(line.split() for line in capsys.readouterr().out.splitlines())
    assert float(out["mu"]) == pytest.approx(0.8, abs=1e-8)


def test_mu_missing_argument_is_one_line_and_exit_2(capsys):
    assert main(["mu", "--fy", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing --fz, --mz, --a" in err[0]


def test_mu_csv(tmp_path):
    f = brush_forces([0.05, 0.2], 0.6, 4000.0, 0.0555, 1.2174e7)
    src = tmp_path / "in.csv"
    src.write_text(
        "time,Fy,Fz,Mz,a\n"
        f"0.0,{f.fy[0]},4000,{f.mz[0]},0.0555\n"
        f"0.1,{f.fy[1]},4000,{f.mz[1]},0.0555\n"
        "0.2,oops,4000,1,0.0555\n"
        "0.3,-1000,0,1,0.0555\n"
        "0.4,-300,4000,6,0.0555\n"
    )
    out = tmp_path / "out.csv"
    assert main(["mu", "--csv", str(src), "-o", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert [r["time"] for r in rows] == ["0.0", "0.1", "0.2", "0.3", "0.4"]
    assert float(rows[0]["mu"]) == pytest.approx(0.6, abs=1e-8)
    assert [r["status"] for r in rows] == [
        "valid",
        "full_sliding",
        "invalid_input",
        "invalid_input",
        "low_excitation",
    ]
    assert rows[2]["mu"] == ""
    assert set(rows[0]) >= {"mu", "lambda", "x_pa", "status", "mu_std"}


def test_mu_csv_with_epsilon_uses_the_corrected_estimator(tmp_path):
    from estimator.corrected import skewed_brush_forces

    f = skewed_brush_forces([0.05], 0.9, 4000.0, 0.0555, 1.2174e7, 0.2)
    src = tmp_path / "in.csv"
    src.write_text(
        f"Fy,Fz,Mz,a,epsilon\n{f.fy[0]},4000,{f.mz[0]},0.0555,0.2\n"
        f"{f.fy[0]},4000,{f.mz[0]},0.0555,\n"
    )
    out = tmp_path / "out.csv"
    assert main(["mu", "--csv", str(src), "-o", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert float(rows[0]["mu"]) == pytest.approx(0.9, abs=1e-6)
    assert abs(float(rows[1]["mu"]) - 0.9) > 0.01  # empty epsilon: eqs 1-4


def test_mu_csv_missing_column(tmp_path, capsys):
    src = tmp_path / "in.csv"
    src.write_text("Fy,Fz,a\n1,2,3\n")
    assert main(["mu", "--csv", str(src)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "in.csv: missing column(s) Mz" in err[0]


def test_mu_csv_missing_file(tmp_path, capsys):
    assert main(["mu", "--csv", str(tmp_path / "nope.csv")]) == 2
    assert "nope.csv" in capsys.readouterr().err


def test_demo_brush_table(capsys):
    assert main(["demo", "--brush-table", "--samples", "200"]) == 0
    out = capsys.readouterr().out
    assert "low_excitation" in out and "valid" in out and "full_sliding" in out
    rows = [line.split() for line in out.splitlines() if line.split() and line.split()[0] == "3.00"]
    assert float(rows[0][5]) == pytest.approx(1.0, abs=1e-9)  # exact on the brush model
