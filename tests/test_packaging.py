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
        "from tiremu import dbc, estimator; p = dbc.reference_dbc_path(); "
        "print(p.is_file(), str(p).startswith(str(__import__('sys').prefix)), "
        "len(dbc.load_reference().messages) > 0, estimator.__file__)"
    )
    out = _run([str(py), "-c", code], cwd=tmp_path).split()
    assert out[:3] == ["True", "True", "True"]
    assert not out[3].startswith(str(ROOT))


def _closure(extras: set[str]) -> set[str]:
    """The distributions ``tiremu[extras]`` needs, transitively (installed metadata)."""
    from importlib.metadata import PackageNotFoundError, requires

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    todo, seen = [("tiremu", frozenset(extras))], set()
    while todo:
        name, wanted = todo.pop()
        seen.add(canonicalize_name(name))
        try:
            reqs = requires(name) or []
        except PackageNotFoundError:
            continue
        for text in reqs:
            req = Requirement(text)
            ok = req.marker is None or any(
                req.marker.evaluate({"extra": e}) for e in (wanted or {""})
            )
            if ok and canonicalize_name(req.name) not in seen:
                todo.append((req.name, frozenset(req.extras)))
    return seen


_BLOCKING_DEMO = """
import importlib.abc, sys
blocked = set(sys.argv[1].split(","))

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in blocked:
            raise ModuleNotFoundError(f"No module named {name!r} (not in tiremu[plot])", name=name)
        return None

sys.meta_path.insert(0, Block())
from tiremu.cli import main
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.slow
def test_the_demo_needs_only_the_runtime_and_the_plot_extra(tmp_path):
    """`make demo` installs tiremu[plot] only: the demo runs with every other installed
    distribution made unimportable (python-can's optional formats then stay off, as there)."""
    from importlib.metadata import packages_distributions

    from packaging.utils import canonicalize_name

    allowed = _closure({"plot"}) | {"tiremu"}
    blocked = {
        module
        for module, dists in packages_distributions().items()
        if module not in sys.stdlib_module_names
        and not any(canonicalize_name(d) in allowed for d in dists)
    }
    assert {"pytest", "pyarrow", "rich"} <= blocked and "matplotlib" not in blocked
    short = ["--set=t_dry=1", "--set=t_wet=1", "--set=t_icy=1", "--set=t_ramp=0.5"]
    argv = ["demo", "-o", str(tmp_path), "--speed", "4", *short]
    r = subprocess.run(
        [sys.executable, "-c", _BLOCKING_DEMO, ",".join(sorted(blocked)), *argv],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    assert "summary FR" in r.stdout and (tmp_path / "demo.png").is_file()


@pytest.mark.slow
def test_installs_beside_python_daemon(tmp_path):
    """One import namespace, ``tiremu``: installed beside python-daemon (whose package is
    ``daemon``), neither overwrites the other, in either order."""
    wheels = tmp_path / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
          "-w", str(wheels), str(ROOT)], cwd=tmp_path)  # fmt: skip
    wheel = next(wheels.glob("tiremu-*.whl"))
    check = (
        "import daemon, tiremu.daemon.config as c; "
        "print(hasattr(daemon, 'DaemonContext'), c.__name__)"
    )
    for order in ([str(wheel), "python-daemon"], ["python-daemon", str(wheel)]):
        env_dir = tmp_path / f"env-{order[0] == 'python-daemon'}"
        venv.create(env_dir, with_pip=True, system_site_packages=True)
        py = str(env_dir / "bin" / "python")
        for item in order:
            _run([py, "-m", "pip", "install", "-q", item], cwd=tmp_path)
        out = _run([py, "-c", check], cwd=tmp_path).split()
        assert out == ["True", "tiremu.daemon.config"], order
