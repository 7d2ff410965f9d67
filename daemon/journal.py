"""The service's log lines, with their levels kept when stderr is the systemd journal.

journald reads a service's stderr line by line and logs each at priority info unless the
line starts with a syslog priority prefix ``<N>`` (sd-daemon(3), ``SyslogLevelPrefix=``).
systemd sets ``$JOURNAL_STREAM`` to ``DEVICE:INODE`` of the stream it connected
(systemd.exec(5)); when that is stderr, every line of a record, each line of a traceback
included, gets its level's prefix, so ``journalctl -u tiremu -p warning`` shows the
warnings and errors. Anywhere else the lines stay as they are.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
from collections.abc import Mapping
from types import TracebackType
from typing import Final, TextIO

__all__ = ["JournalFormatter", "configure_logging", "stream_is_journal", "syslog_priority"]

FORMAT: Final = "%(levelname)s %(name)s: %(message)s"

# syslog(3) priorities: 2 crit, 3 err, 4 warning, 6 info, 7 debug
_PRIORITIES: Final = (
    (logging.CRITICAL, 2),
    (logging.ERROR, 3),
    (logging.WARNING, 4),
    (logging.INFO, 6),
)


def syslog_priority(levelno: int) -> int:
    """The syslog priority of a logging level (a level between two takes the lower one's)."""
    for level, priority in _PRIORITIES:
        if levelno >= level:
            return priority
    return 7


def stream_is_journal(stream: TextIO, env: Mapping[str, str]) -> bool:
    """Whether ``stream`` is the journal stream ``$JOURNAL_STREAM`` (``DEVICE:INODE``) names."""
    raw = env.get("JOURNAL_STREAM", "")
    device, _, inode = raw.partition(":")
    try:
        stat = os.fstat(stream.fileno())
        return (stat.st_dev, stat.st_ino) == (int(device), int(inode))
    except (OSError, ValueError, AttributeError):
        return False


class JournalFormatter(logging.Formatter):
    """Formats as usual, then puts ``<N>`` (the record's syslog priority) before each line."""

    def format(self, record: logging.LogRecord) -> str:
        prefix = f"<{syslog_priority(record.levelno)}>"
        return "\n".join(prefix + line for line in super().format(record).split("\n"))


def configure_logging(
    level: int, stream: TextIO | None = None, env: Mapping[str, str] | None = None
) -> None:
    """Log to ``stream`` (stderr) at ``level``; with priority prefixes if it is the journal.

    Uncaught exceptions, in the main thread or any other, are logged at error level, so
    their tracebacks reach the journal at priority err as well.
    """
    stream = sys.stderr if stream is None else stream
    env = os.environ if env is None else env
    handler = logging.StreamHandler(stream)
    journal = stream_is_journal(stream, env)
    handler.setFormatter(JournalFormatter(FORMAT) if journal else logging.Formatter(FORMAT))
    logging.basicConfig(level=level, handlers=[handler], force=True)
    sys.excepthook = _log_uncaught
    threading.excepthook = _log_uncaught_in_thread


def _log_uncaught(
    kind: type[BaseException], value: BaseException, tb: TracebackType | None
) -> None:
    if issubclass(kind, KeyboardInterrupt):
        sys.__excepthook__(kind, value, tb)
        return
    logging.getLogger("tiremu").error("uncaught exception", exc_info=(kind, value, tb))


def _log_uncaught_in_thread(args: threading.ExceptHookArgs) -> None:
    if args.exc_value is None:
        return
    logging.getLogger("tiremu").error(
        "uncaught exception in thread %s",
        args.thread.name if args.thread else "?",
        exc_info=(args.exc_type, args.exc_value, args.exc_traceback),
    )
