"""One import namespace: every module of the project is imported as ``tiremu.<package>``.

The design's folders (estimator/, daemon/, dbc/, replay/, sim/) stay at the top of the
repository and are the subpackages ``tiremu.estimator`` ... (``tiremu/<name>`` links to
them; ``tiremu.common``, below them all, is a folder of tiremu/ itself), so an install
puts one top-level package, ``tiremu``, into site-packages. A stray ``import daemon`` would
work in a checkout and break (or pick up python-daemon) when installed, hence this check.
"""

from __future__ import annotations

import ast
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("estimator", "daemon", "dbc", "replay", "sim")


def _sources() -> list[Path]:
    out = subprocess.run(
        ["git", "ls-files", "*.py"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    return [ROOT / p for p in out if not p.startswith(tuple(f"tiremu/{f}/" for f in FOLDERS))]


def test_no_module_imports_a_folder_as_a_top_level_package() -> None:
    stray = []
    for path in _sources():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            stray += [
                f"{path.relative_to(ROOT)}:{node.lineno}: {n}"
                for n in names
                if n.split(".")[0] in FOLDERS
            ]
    assert not stray, stray


def test_each_folder_is_a_subpackage_of_tiremu() -> None:
    for name in FOLDERS:
        link = ROOT / "tiremu" / name
        assert link.is_symlink() and link.resolve() == ROOT / name, link
