"""``pip install .`` gives a wheel that works outside the repository, DBC files included."""

import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd: list[str], cwd: Path, timeout: float = 600) -> str:
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{cmd} failed:\n{r.stdout}\n{r.stderr}"
    return r.stdout


@pytest.mark.slow
def test_wheel_installs_and_runs_outside_the_repository(tmp_path):
    wheels = tmp_path / "wheels"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(wheels),
            str(ROOT),
        ],
        cwd=tmp_path,
    )
    wheel = next(wheels.glob("tiremu-*.whl"))
    env_dir = tmp_path / "env"
    venv.create(env_dir, with_pip=True, system_site_packages=True)
    py = env_dir / "bin" / "python"
    _run([str(py), "-m", "pip", "install", "-q", str(wheel)], cwd=tmp_path)
    out = _run([str(env_dir / "bin" / "tiremu"), "--version"], cwd=tmp_path)
    assert out.startswith("tiremu ")
    out = _run(
        [
            str(env_dir / "bin" / "tiremu"),
            "mu",
            "--fy",
            "-2089",
            "--fz",
            "4000",
            "--mz",
            "23.15",
            "--a",
            "0.0555",
        ],
        cwd=tmp_path,
    )
    assert "valid" in out
    code = (
        "import dbc, estimator; p = dbc.reference_dbc_path(); "
        "print(p.is_file(), str(p).startswith(str(__import__('sys').prefix)), "
        "len(dbc.load_reference().messages) > 0, estimator.__file__)"
    )
    out = _run([str(py), "-c", code], cwd=tmp_path).split()
    assert out[:3] == ["True", "True", "True"]
    assert not out[3].startswith(str(ROOT))
