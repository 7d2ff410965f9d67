"""The service's import path: python-can without asammdf and pandas (start-up time)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_service_imports_no_mf4_stack() -> None:
    """`tiremu run`'s imports leave asammdf and pandas out, and asammdf importable after."""
    pytest.importorskip("asammdf")
    code = (
        "import sys\n"
        "from tiremu.daemon.cli import _import_can_without_mf4\n"
        "_import_can_without_mf4()\n"
        "import tiremu.daemon.runner, tiremu.daemon.config, cantools.database\n"
        "print(sorted(m for m in ('asammdf', 'pandas') if m in sys.modules))\n"
        "import asammdf\n"
        "print('asammdf ok')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.splitlines()
    assert out == ["[]", "asammdf ok"]


def test_plain_import_can_pulls_asammdf() -> None:
    """The reason for the above: python-can imports asammdf (and pandas) at `import can`."""
    pytest.importorskip("asammdf")
    code = "import sys, can\nprint('asammdf' in sys.modules)\n"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == "True"
