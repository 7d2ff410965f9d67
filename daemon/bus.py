"""The one way tiremu opens a python-can bus: its settings, kernel filters, receive buffer,
and the wait before re-opening a lost one.

The service's bus supervisor (daemon.supervisor) and every command that opens a bus
(record, replay, feed, monitor, demo; their options: replay.bus_options) go through
:func:`create_bus`: ``can.Bus`` with the given keyword arguments, then, on SocketCAN, the
socket's receive buffer raised (docs/can-interface.md section 6: the default holds a few
hundred frames). :func:`open_bus` is the same for a command: any failure is one
:class:`BusOpenError` line naming interface, channel and reason. :func:`config_settings`
turns a service config's bus into those keyword arguments. A lost bus is re-opened after
:class:`Backoff`'s wait.
"""

from __future__ import annotations

import logging
import socket
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Final

from tiremu.common.exit_codes import BUS_UNAVAILABLE, CommandError
from tiremu.daemon.bus_keys import RECEIVE_BUFFER_BYTES

if TYPE_CHECKING:
    import can

    from tiremu.daemon.config import BusConfig

__all__ = [
    "NOTHING_FILTER",
    "Backoff",
    "BusOpenError",
    "config_settings",
    "create_bus",
    "describe",
    "open_bus",
]

log = logging.getLogger("tiremu.bus")


BACKOFF_MIN_S: Final = 0.1
BACKOFF_MAX_S: Final = 2.0

Filter = dict[str, int | bool]
NOTHING_FILTER: Final[Filter] = {"can_id": 0x1FFFFFFF, "can_mask": 0x1FFFFFFF, "extended": True}
"""A kernel filter that matches only the unused extended ID 0x1FFFFFFF: a bus without inputs."""


class BusOpenError(CommandError):
    """The bus cannot be opened: one line naming interface, channel and the reason; the
    command's exit status is ``BUS_UNAVAILABLE``."""

    code = BUS_UNAVAILABLE


def describe(settings: Mapping[str, Any]) -> str:
    """``interface:channel`` for messages."""
    return f"{settings.get('interface', '?')}:{settings.get('channel', '?')}"


def config_settings(config: BusConfig, filters: Sequence[Filter]) -> dict[str, Any]:
    """The ``can.Bus`` keyword arguments of a service config's bus, with ``filters`` (the
    inputs' IDs) as kernel filters on SocketCAN.

    Error frames pass kernel filters (CAN_RAW_ERR_FILTER); a bus without inputs (output
    only) gets :data:`NOTHING_FILTER`. Other interfaces filter in Python, where a filter
    list would drop error frames too, so they get none.
    """
    settings: dict[str, Any] = {"interface": config.interface, "channel": config.channel}
    if config.interface == "socketcan":
        settings["can_filters"] = list(filters) or [NOTHING_FILTER]
    if config.fd:
        settings["fd"] = True
    if config.bitrate:
        settings["bitrate"] = config.bitrate
    if config.data_bitrate:
        settings["data_bitrate"] = config.data_bitrate
    settings.update(config.options)
    return settings


def create_bus(
    settings: Mapping[str, Any],
    *,
    receive_buffer_bytes: int = RECEIVE_BUFFER_BYTES,
    name: str | None = None,
) -> can.BusABC:
    """``can.Bus(**settings)`` with a raised receive buffer; python-can's errors propagate.

    ``name`` (default: interface:channel) names the bus in the log line that says what
    receive buffer the kernel granted.
    """
    import can

    bus = can.Bus(**settings)
    sock = getattr(bus, "socket", None)
    if isinstance(sock, socket.socket):
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer_bytes)
            got = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        except OSError as err:
            shown = name or describe(settings)
            log.warning("bus %s: cannot set the receive buffer: %s", shown, err)
        else:
            log.info(
                "bus %s: receive buffer %d bytes (asked %d; the kernel doubles the value and "
                "caps it at net.core.rmem_max)",
                name or describe(settings),
                got,
                receive_buffer_bytes,
            )
    return bus


def open_bus(
    settings: Mapping[str, Any], *, receive_buffer_bytes: int = RECEIVE_BUFFER_BYTES
) -> can.BusABC:
    """:func:`create_bus` for a command: raises :class:`BusOpenError` (one line) when
    python-can cannot open the bus."""
    try:
        return create_bus(settings, receive_buffer_bytes=receive_buffer_bytes)
    except Exception as exc:
        raise BusOpenError(f"cannot open bus {describe(settings)}: {exc}") from None


class Backoff:
    """The wait before the next attempt at a lost bus: ``BACKOFF_MIN_S``, doubled after
    every failure up to ``BACKOFF_MAX_S``, back to the minimum once a frame arrives."""

    def __init__(self) -> None:
        self.delay = BACKOFF_MIN_S

    def failed(self) -> float:
        """The wait after a failure (:attr:`delay`); the next one is twice as long."""
        delay, self.delay = self.delay, min(self.delay * 2, BACKOFF_MAX_S)
        return delay

    def reset(self) -> None:
        self.delay = BACKOFF_MIN_S
