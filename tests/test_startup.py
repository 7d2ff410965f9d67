"""Every command's import path: python-can without asammdf and pandas (start-up time), and
python-can's MF4 reader still there for the one reader that needs it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DBC = ROOT / "dbc" / "tiremu.dbc"


def _python(code: str) -> list[str]:
    return subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.splitlines()


def test_commands_import_no_mf4_stack() -> None:
    """The service's and the log tools' imports leave asammdf and pandas out, and asammdf
    importable after."""
    pytest.importorskip("asammdf")
    code = (
        "import sys\n"
        "from tiremu.common.python_can import import_can_without_asammdf\n"
        "import_can_without_asammdf()\n"
        "import tiremu.daemon.runner, tiremu.daemon.config, cantools.database\n"
        "import tiremu.replay.decode, tiremu.replay.estimate_cli, tiremu.replay.feed_cli\n"
        "print(sorted(m for m in ('asammdf', 'pandas') if m in sys.modules))\n"
        "import asammdf\n"
        "print('asammdf ok')\n"
    )
    assert _python(code) == ["[]", "asammdf ok"]


@pytest.mark.parametrize("command", ["decode", "estimate"])
def test_the_tiremu_command_imports_no_asammdf_or_pandas_writing_parquet(
    tmp_path: Path, command: str
) -> None:
    """`tiremu decode` and `tiremu estimate` of a candump log to Parquet, in-process as the
    console script runs it: neither asammdf nor pandas is imported (pyarrow's ``pa.array``
    would import pandas; the columns are built from their buffers, tiremu/common/arrow.py)."""
    pytest.importorskip("asammdf")
    pytest.importorskip("pandas")
    log = tmp_path / "x.log"
    log.write_text("(1700000000.000000) can0 100#0011223344556677\n")
    out = str(tmp_path / "x.parquet")
    args = ["decode", str(log), "--dbc", str(DBC)] if command == "decode" else [command, str(log)]
    code = (
        "import sys\n"
        "from tiremu.cli import main\n"
        f"rc = main({[*args, '-o', out, '-q']!r})\n"
        "print(rc, sorted(m for m in ('asammdf', 'pandas') if m in sys.modules))\n"
    )
    assert _python(code)[-1] == "0 []"
    import pyarrow.parquet as pq

    assert pq.read_table(out).num_rows > 0


def test_mf4_is_read_after_can_was_imported_without_asammdf(tmp_path: Path) -> None:
    """python-can's MF4 reader, imported without asammdf, is re-imported with it: an MF4
    file written by python-can decodes through the `tiremu` command, every frame."""
    pytest.importorskip("asammdf")
    import can

    path = tmp_path / "x.mf4"
    with can.Logger(str(path)) as writer:
        for k in range(30):
            writer.on_message_received(
                can.Message(
                    timestamp=1.7e9 + k * 0.01,
                    arbitration_id=0x100 + k % 3,
                    data=bytes([k] * 8),
                    is_extended_id=False,
                )
            )
    out = tmp_path / "x.csv"
    r = subprocess.run(
        [sys.executable, "-m", "tiremu", "decode", str(path), "--dbc", str(DBC), "-o", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert "decoded 30 of 30 frames" in r.stderr, r.stderr


def test_plain_import_can_pulls_asammdf() -> None:
    """The reason for the above: python-can imports asammdf (and pandas) at `import can`."""
    pytest.importorskip("asammdf")
    assert _python("import sys, can\nprint('asammdf' in sys.modules)\n") == ["True"]


def test_every_subcommands_help_imports_no_heavy_library() -> None:
    """``tiremu X --help`` builds only X's parser: no scipy (the filters, the simulator),
    pandas, asammdf or matplotlib, which a run imports when it needs them."""
    from tiremu.cli import SUBCOMMANDS

    heavy = ("scipy", "pandas", "asammdf", "matplotlib")
    code = (
        "import sys\n"
        "from tiremu.cli import main\n"
        "for name in sys.argv[1:]:\n"
        "    try:\n"
        "        main([name, '--help'])\n"
        "    except SystemExit:\n"
        "        pass\n"
        f"    print(name, sorted(m for m in {heavy!r} if m in sys.modules), file=sys.stderr)\n"
    )
    for sub in SUBCOMMANDS:  # one process each: what one --help imports is its own
        r = subprocess.run(
            [sys.executable, "-c", code, sub.name], cwd=ROOT, capture_output=True, text=True
        )
        assert r.returncode == 0, r.stderr
        assert r.stderr.strip().splitlines()[-1] == f"{sub.name} []"
