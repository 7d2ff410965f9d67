"""The interface-specific keys of a service config's bus, as python-can 4.6 takes them.

Each is passed to ``can.Bus`` unchanged (daemon.bus.config_settings), so its name, type
and range are python-can's (the interface's ``__init__`` documentation); python-can itself
turns a PCAN ``state`` name into ``can.BusState``. docs/can-interface.md section 6 lists
them with an example per interface. An interface not listed here takes the common keys
only (interface, channel, fd, bitrate, data_bitrate). :func:`read_options` reads and
checks them, and the rules that tie them to the common keys, so that a bus that
``check-config`` accepts is one python-can is asked to open as configured.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, cast

from tiremu.daemon.schema import Table

RECEIVE_BUFFER_BYTES: Final = 4 * 2**20
"""SO_RCVBUF asked for on SocketCAN unless configured (the kernel caps it at
net.core.rmem_max; systemd/60-tiremu-can.conf lifts the cap)."""

BusOption = bool | int | float | str


@dataclass(frozen=True)
class Key:
    """A key's type and, where python-can documents one, its range or its values."""

    kind: type
    low: float | None = None
    high: float | None = None
    choices: tuple[int | str, ...] = ()
    power_of_two: bool = False

    def problem(self, value: BusOption) -> str | None:
        """Why ``value`` (already of :attr:`kind`) is refused, or ``None``."""
        if self.choices:
            if value in self.choices:
                return None
            return f"{value!r} is not one of {', '.join(map(repr, self.choices))}"
        if isinstance(value, str):
            return None if value and value.isprintable() else f"{value!r}: expected a name"
        if isinstance(value, bool):
            return None
        if (self.low is not None and value < self.low) or (
            self.high is not None and value > self.high
        ):
            return f"{value!r} is out of range ({_range(self.low, self.high)})"
        if self.power_of_two and int(value) & (int(value) - 1):
            return f"{value!r} is not a power of 2"
        return None


def _range(low: float | None, high: float | None) -> str:
    if high is None:
        return f">= {low:g}"
    if low is None:
        return f"<= {high:g}"
    return f"{low:g}..{high:g}"


FLAG: Final = Key(bool)
POSITIVE: Final = Key(int, low=1)
PCAN_FD_CLOCKS_MHZ: Final = (20, 24, 30, 40, 60, 80)


def _span(low: int, high: int) -> Key:
    return Key(int, low=low, high=high)


PCAN_FD_TIMING: Final = {
    "nom_brp": _span(1, 1024),
    "nom_tseg1": _span(1, 256),
    "nom_tseg2": _span(1, 128),
    "nom_sjw": _span(1, 128),
    "data_brp": _span(1, 1024),
    "data_tseg1": _span(1, 32),
    "data_tseg2": _span(1, 16),
    "data_sjw": _span(1, 16),
}
"""PCAN's CAN FD bit timing: with ``fd``, PCAN ignores ``bitrate`` and ``data_bitrate``
and needs all of these and ``f_clock`` or ``f_clock_mhz``."""

INTERFACE_KEYS: Final[dict[str, dict[str, Key]]] = {
    "socketcan": {
        "receive_own_messages": FLAG,
        "local_loopback": FLAG,
        "ignore_rx_error_frames": FLAG,
    },
    "virtual": {
        "receive_own_messages": FLAG,
        "rx_queue_size": Key(int, low=0),  # 0: unbounded
        "preserve_timestamps": FLAG,
    },
    "pcan": {
        "device_id": _span(0, 2**32 - 1),
        "state": Key(str, choices=("ACTIVE", "PASSIVE")),
        "receive_own_messages": FLAG,
        "auto_reset": FLAG,
        "f_clock": Key(int, choices=tuple(m * 1_000_000 for m in PCAN_FD_CLOCKS_MHZ)),
        "f_clock_mhz": Key(int, choices=PCAN_FD_CLOCKS_MHZ),
        **PCAN_FD_TIMING,
    },
    "kvaser": {
        "accept_virtual": FLAG,
        "tseg1": POSITIVE,
        "tseg2": POSITIVE,
        "sjw": POSITIVE,
        "no_samp": Key(int, choices=(1, 3)),
        "driver_mode": FLAG,
        "single_handle": FLAG,
        "receive_own_messages": FLAG,
        "fd_non_iso": FLAG,
        "exclusive": FLAG,
        "override_exclusive": FLAG,
        "no_init_access": FLAG,
    },
    "vector": {
        "app_name": Key(str),
        "serial": Key(int, low=0),
        "poll_interval": Key(float, low=0.001, high=1.0),  # seconds
        "rx_queue_size": Key(int, low=16, high=524288, power_of_two=True),
        "receive_own_messages": FLAG,
        "listen_only": FLAG,
        "sjw_abr": POSITIVE,
        "tseg1_abr": POSITIVE,
        "tseg2_abr": POSITIVE,
        "sjw_dbr": POSITIVE,
        "tseg1_dbr": POSITIVE,
        "tseg2_dbr": POSITIVE,
    },
}

NUMBERED_CHANNELS: Final = ("kvaser", "vector")
"""Interfaces whose channel is a number (python-can: ``int(channel)``); a tiremu bus is one."""

BIT_RATE_FROM_SYSTEM: Final = ("socketcan",)
"""Interfaces whose bit rates the system sets (``ip link set can0 type can bitrate ...
dbitrate ... fd on``; systemd/README.md), not python-can: their ``bitrate`` is the rate
the interface must run at (daemon.linkinfo logs a difference), and a ``data_bitrate``
would be checked by nothing, so it is refused."""


def read_options(
    t: Table,
    interface: str,
    channel: str,
    *,
    fd: bool,
    bitrate: int | None,
    data_bitrate: int | None,
    check_interface: bool,
) -> dict[str, BusOption]:
    """The interface-specific keys of the bus table ``t``, checked with the common ones.

    ``check_interface``: the interface must be one python-can has (not for a recording's
    config, read where that interface need not be installed).
    """
    if check_interface:
        from can.interfaces import VALID_INTERFACES

        if interface not in VALID_INTERFACES:
            known = ", ".join(sorted(VALID_INTERFACES))
            raise t.error("interface", f"{interface!r} is not a python-can interface ({known})")
    keys = INTERFACE_KEYS.get(interface, {})
    for key in t.names():
        owners = [name for name, known in INTERFACE_KEYS.items() if key in known]
        if key not in keys and owners:
            raise t.error(key, f"not a key of interface {interface} (a key of {', '.join(owners)})")
    options: dict[str, BusOption] = {}
    for key, spec in keys.items():
        if t.has(key):
            value = cast(BusOption, t.require(key, spec.kind))
            problem = spec.problem(value)
            if problem is not None:
                raise t.error(key, problem)
            options[key] = value
    if data_bitrate and not fd:
        raise t.error("data_bitrate", "needs fd = true (it is the CAN FD data phase's bit rate)")
    if interface in BIT_RATE_FROM_SYSTEM and data_bitrate:
        raise t.error(
            "data_bitrate",
            f"{interface} takes its data bit rate from the system, not from python-can "
            f"(ip link set {channel} type can ... dbitrate N fd on; systemd/README.md)",
        )
    if interface in NUMBERED_CHANNELS and not (channel.isascii() and channel.isdigit()):
        raise t.error("channel", f"{interface} channels are numbers (0, 1, ...), got {channel!r}")
    if interface == "pcan":
        _check_pcan_fd(t, options, fd=fd, rates={"bitrate": bitrate, "data_bitrate": data_bitrate})
    return options


def _check_pcan_fd(
    t: Table, options: dict[str, BusOption], *, fd: bool, rates: dict[str, int | None]
) -> None:
    """PCAN's FD bit timing: all of it with ``fd``, none of it without."""
    fd_keys = [k for k in ("f_clock", "f_clock_mhz", *PCAN_FD_TIMING) if k in options]
    if not fd:
        if fd_keys:
            raise t.error(fd_keys[0], "is CAN FD bit timing: needs fd = true")
        return
    given = [k for k, rate in rates.items() if rate]
    if given:
        timing = ", ".join(("f_clock or f_clock_mhz", *PCAN_FD_TIMING))
        raise t.error(
            given[0], f"pcan with fd = true ignores it: give the FD bit timing ({timing})"
        )
    clocks = [k for k in ("f_clock", "f_clock_mhz") if k in options]
    if len(clocks) != 1:
        raise t.error("fd", "pcan with fd = true needs exactly one of f_clock and f_clock_mhz")
    missing = [k for k in PCAN_FD_TIMING if k not in options]
    if missing:
        raise t.error("fd", f"pcan with fd = true needs the FD bit timing: {', '.join(missing)}")
