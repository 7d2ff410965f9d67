"""The systemd notify protocol (sd_notify(3)) without libsystemd.

A :class:`Notifier` sends newline-separated ``KEY=VALUE`` datagrams to the AF_UNIX socket
named by ``$NOTIFY_SOCKET``: ``READY=1`` once the service is ready, ``STATUS=...`` for
humans (``systemctl status tiremu``), ``WATCHDOG=1`` to keep ``WatchdogSec=`` from killing
the service, ``STOPPING=1`` on shutdown. Without ``$NOTIFY_SOCKET`` (not started by
systemd, or a unit without ``Type=notify``) every call is a no-op.

Watchdog rule: **only the service's main loop pings, after a completed iteration**, with
that iteration's monotonic time (``time.monotonic_ns()``). Never ping from a side thread
or a timer: a thread that keeps pinging while the main loop hangs defeats the watchdog.
With the watchdog enabled, :meth:`Notifier.watchdog` therefore refuses (``RuntimeError``)
to run on any thread but the one that built the notifier: build it in the loop's thread.

Sending never raises: a missing or full socket must not take the service down. Failures
are counted in :attr:`Notifier.send_errors` (the last one in :attr:`Notifier.last_error`),
for the service to log or report. Sends do not block (``MSG_DONTWAIT``): a stuck service
manager cannot stall the main loop; a dropped datagram counts as a failed send.
"""

from __future__ import annotations

import os
import socket
import threading
from collections.abc import Mapping
from typing import Final

__all__ = ["Notifier"]

_UNIX_PATH_MAX: Final = 108  # sizeof(sockaddr_un.sun_path) on Linux


def _parse_address(raw: str | None) -> bytes | None:
    """The socket address for ``$NOTIFY_SOCKET``, or None if unset or unusable.

    ``@name`` is an abstract address (leading NUL); ``/path`` a socket file. Anything else
    (empty, relative, or systemd 254's ``vsock:`` form) is not supported here.
    """
    if not raw:
        return None
    if raw.startswith("@"):
        address = b"\0" + os.fsencode(raw[1:])
    elif raw.startswith("/"):
        address = os.fsencode(raw)
    else:
        return None
    if len(address) < 2 or len(address) > _UNIX_PATH_MAX or b"\0" in address[1:]:
        return None
    return address


def _parse_watchdog_ns(env: Mapping[str, str], pid: int) -> int | None:
    """The watchdog timeout in ns if ``$WATCHDOG_USEC`` applies to ``pid``, else None.

    As sd_watchdog_enabled(3): ``$WATCHDOG_PID``, when set, must equal our PID (otherwise
    the variables were inherited from a parent and are not meant for us).
    """
    usec_text = env.get("WATCHDOG_USEC")
    if not usec_text:
        return None
    try:
        usec = int(usec_text)
    except ValueError:
        return None
    if usec <= 0:
        return None
    pid_text = env.get("WATCHDOG_PID")
    if pid_text:
        try:
            watchdog_pid = int(pid_text)
        except ValueError:
            return None
        if watchdog_pid != pid:
            return None
    return usec * 1000


class Notifier:
    """Sends service state to systemd; a no-op when there is no notify socket.

    Build it with :meth:`from_environment` in the main thread of the service.
    """

    def __init__(self, address: bytes | None, watchdog_timeout_ns: int | None = None) -> None:
        """Use ``address`` (a sockaddr_un path; leading NUL for abstract) or nothing.

        ``watchdog_timeout_ns`` is ``WatchdogSec=``; pings are due every half of it. It is
        ignored without an address.
        """
        self._address = address
        self._timeout_ns = watchdog_timeout_ns if address is not None else None
        self._sock: socket.socket | None = None
        self._last_ping_ns: int | None = None
        self._owner = threading.get_ident()
        self.send_errors = 0
        """Number of datagrams that could not be sent."""
        self.last_error: OSError | None = None
        """The error of the last failed send, if any."""

    @classmethod
    def from_environment(
        cls, env: Mapping[str, str] | None = None, pid: int | None = None
    ) -> Notifier:
        """Read ``NOTIFY_SOCKET``, ``WATCHDOG_USEC`` and ``WATCHDOG_PID`` from ``env``.

        ``env`` defaults to ``os.environ`` and ``pid`` to ``os.getpid()``.
        """
        env = os.environ if env is None else env
        pid = os.getpid() if pid is None else pid
        address = _parse_address(env.get("NOTIFY_SOCKET"))
        return cls(address, _parse_watchdog_ns(env, pid))

    @property
    def enabled(self) -> bool:
        """Whether there is a notify socket to send to."""
        return self._address is not None

    @property
    def watchdog_enabled(self) -> bool:
        """Whether systemd expects watchdog pings from this process."""
        return self._timeout_ns is not None

    @property
    def watchdog_interval_ns(self) -> int | None:
        """Time between pings (half of ``WatchdogSec=``), or None if disabled."""
        return None if self._timeout_ns is None else self._timeout_ns // 2

    def ready(self, status: str | None = None) -> bool:
        """Send ``READY=1`` (with a ``STATUS=`` line if given). True if sent."""
        return self._send(_lines(("READY", "1"), status))

    def status(self, text: str) -> bool:
        """Send ``STATUS=text`` (newlines become spaces). True if sent."""
        return self._send(_lines(None, text))

    def stopping(self, status: str | None = None) -> bool:
        """Send ``STOPPING=1`` (with a ``STATUS=`` line if given). True if sent."""
        return self._send(_lines(("STOPPING", "1"), status))

    def watchdog_due(self, now_ns: int) -> bool:
        """Whether a ping is due at monotonic time ``now_ns``.

        Due at the first call and then once half the watchdog timeout has elapsed since the
        last successful ping; never when the watchdog is disabled.
        """
        interval = self.watchdog_interval_ns
        if interval is None:
            return False
        return self._last_ping_ns is None or now_ns - self._last_ping_ns >= interval

    def watchdog(self, now_ns: int) -> bool:
        """Send ``WATCHDOG=1`` if due at ``now_ns``. True if a ping was sent.

        Call it from the main loop after each completed iteration, with that iteration's
        ``time.monotonic_ns()``. With the watchdog enabled, raises RuntimeError on any other
        thread than the one that built the notifier. A failed send is retried at the next
        call.
        """
        if self._timeout_ns is None:
            return False
        if threading.get_ident() != self._owner:
            raise RuntimeError("watchdog pings must come from the service's main loop thread")
        if not self.watchdog_due(now_ns):
            return False
        if not self._send("WATCHDOG=1"):
            return False
        self._last_ping_ns = now_ns
        return True

    def close(self) -> None:
        """Close the socket (a later send opens a new one)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _send(self, message: str) -> bool:
        if self._address is None:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.sendto(message.encode(), socket.MSG_DONTWAIT, self._address)
        except OSError as exc:
            self.send_errors += 1
            self.last_error = exc
            return False
        return True


def _lines(assignment: tuple[str, str] | None, status: str | None) -> str:
    """A notify message: optional ``KEY=VALUE`` then optional one-line ``STATUS=``."""
    parts = [] if assignment is None else [f"{assignment[0]}={assignment[1]}"]
    if status is not None:
        parts.append("STATUS=" + " ".join(status.splitlines()))
    return "\n".join(parts)
