"""daemon.journal: syslog priority prefixes exactly when stderr is the journal's stream."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

import pytest

from tiremu.daemon.journal import configure_logging, stream_is_journal, syslog_priority

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def log_file(tmp_path: Path) -> Iterator[TextIO]:
    with open(tmp_path / "stderr.log", "w+") as fh:
        yield fh
    logging.basicConfig(handlers=[logging.NullHandler()], force=True)
    sys.excepthook = sys.__excepthook__


def _journal_env(fh: TextIO) -> dict[str, str]:
    st = os.fstat(fh.fileno())
    return {"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"}


def _emit(fh: TextIO, env: dict[str, str]) -> list[str]:
    configure_logging(logging.DEBUG, stream=fh, env=env)
    log = logging.getLogger("tiremu.bus")
    log.debug("d")
    log.info("i")
    log.warning("bus %s: w", "can0")
    log.error("e")
    try:
        raise ValueError("boom")
    except ValueError:
        log.exception("failed")
    fh.flush()
    fh.seek(0)
    return fh.read().splitlines()


def test_priorities_follow_syslog() -> None:
    levels = [logging.DEBUG, logging.INFO, logging.WARNING, logging.ERROR, logging.CRITICAL]
    assert [syslog_priority(lv) for lv in levels] == [7, 6, 4, 3, 2]
    assert syslog_priority(logging.WARNING + 5) == 4


def test_prefixes_on_every_line_when_stderr_is_the_journal(log_file: TextIO) -> None:
    lines = _emit(log_file, _journal_env(log_file))
    assert lines[:4] == [
        "<7>DEBUG tiremu.bus: d",
        "<6>INFO tiremu.bus: i",
        "<4>WARNING tiremu.bus: bus can0: w",
        "<3>ERROR tiremu.bus: e",
    ]
    traceback = lines[4:]
    assert traceback[0] == "<3>ERROR tiremu.bus: failed"
    assert traceback[-1] == "<3>ValueError: boom"
    assert len(traceback) > 3 and all(line.startswith("<3>") for line in traceback)


@pytest.mark.parametrize("value", [None, "", "1:2", "garbage", "1:x"])
def test_unchanged_elsewhere(log_file: TextIO, value: str | None) -> None:
    env = {} if value is None else {"JOURNAL_STREAM": value}
    lines = _emit(log_file, env)
    assert lines[:4] == [
        "DEBUG tiremu.bus: d",
        "INFO tiremu.bus: i",
        "WARNING tiremu.bus: bus can0: w",
        "ERROR tiremu.bus: e",
    ]
    assert not any(line.startswith("<") for line in lines)


def test_stream_is_journal_needs_the_same_file(log_file: TextIO, tmp_path: Path) -> None:
    with open(tmp_path / "other", "w") as other:
        assert stream_is_journal(log_file, _journal_env(log_file))
        assert not stream_is_journal(log_file, _journal_env(other))


def test_uncaught_exception_reaches_the_journal_at_err(tmp_path: Path) -> None:
    """A crash's traceback (sys.excepthook) goes through the same formatter."""
    path = tmp_path / "stderr.log"
    code = (
        "import os, sys\n"
        "from tiremu.daemon.journal import configure_logging\n"
        "st = os.fstat(2)\n"
        "configure_logging(20, env={'JOURNAL_STREAM': f'{st.st_dev}:{st.st_ino}'})\n"
        "raise RuntimeError('crash')\n"
    )
    with open(path, "w") as fh:
        proc = subprocess.run([sys.executable, "-c", code], stderr=fh, cwd=ROOT, check=False)
    assert proc.returncode == 1
    lines = path.read_text().splitlines()
    assert lines[0] == "<3>ERROR tiremu: uncaught exception"
    assert lines[-1] == "<3>RuntimeError: crash"
    assert all(line.startswith("<3>") for line in lines)
