"""The one bus opener (daemon.bus): settings from a service config, kernel filters, the
receive buffer, one error line, and the backoff between attempts at a lost bus."""

from __future__ import annotations

import logging
import socket
from pathlib import Path
from typing import Any

import can
import can.util
import pytest

from tiremu.common.exit_codes import BUS_UNAVAILABLE
from tiremu.daemon import bus as opener
from tiremu.daemon.bus import (
    NOTHING_FILTER,
    Backoff,
    BusOpenError,
    config_settings,
    create_bus,
    open_bus,
)
from tiremu.daemon.config import BusConfig

FILTERS: list[dict[str, int | bool]] = [{"can_id": 0x101, "can_mask": 0x7FF, "extended": False}]


def _bus(interface: str, **changes: Any) -> BusConfig:
    fields: dict[str, Any] = {
        "name": "meas",
        "interface": interface,
        "channel": "can0",
        "fd": False,
        "dbc_files": (Path("x.dbc"),),
        "bitrate": None,
        "data_bitrate": None,
        "receive_buffer_bytes": 8192,
        "options": {},
    }
    return BusConfig(**{**fields, **changes})


def test_backoff_doubles_from_the_minimum_to_the_cap_and_resets():
    backoff = Backoff()
    waits = [backoff.failed() for _ in range(8)]
    assert waits == [min(opener.BACKOFF_MIN_S * 2**k, opener.BACKOFF_MAX_S) for k in range(8)]
    backoff.reset()
    assert backoff.failed() == opener.BACKOFF_MIN_S


def test_socketcan_gets_the_inputs_as_kernel_filters_and_an_idle_bus_a_filter_for_nothing():
    assert config_settings(_bus("socketcan"), FILTERS)["can_filters"] == FILTERS
    assert config_settings(_bus("socketcan"), [])["can_filters"] == [NOTHING_FILTER]
    assert "can_filters" not in config_settings(_bus("pcan"), FILTERS)  # error frames stay


def test_the_config_settings_carry_rates_and_interface_keys():
    bus = _bus(
        "kvaser", channel="0", fd=True, bitrate=500_000, data_bitrate=2_000_000,
        options={"accept_virtual": False},
    )  # fmt: skip
    assert config_settings(bus, FILTERS) == {
        "interface": "kvaser",
        "channel": "0",
        "fd": True,
        "bitrate": 500_000,
        "data_bitrate": 2_000_000,
        "accept_virtual": False,
    }
    assert config_settings(_bus("virtual"), []) == {"interface": "virtual", "channel": "can0"}


class SocketBus(can.BusABC):
    """A bus with a socket, as python-can's SocketCAN bus has."""

    def __init__(self, channel: Any = None, **kwargs: Any) -> None:
        super().__init__(channel=channel)
        self.socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)

    def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
        return None, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def shutdown(self) -> None:
        self.socket.close()
        super().shutdown()


def test_the_receive_buffer_is_raised_on_a_socket_and_logged(monkeypatch, caplog):
    monkeypatch.setitem(can.interfaces.BACKENDS, "socketcan", (__name__, "SocketBus"))
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])
    with caplog.at_level(logging.INFO, "tiremu.bus"):
        bus = create_bus({"interface": "socketcan", "channel": "x"}, receive_buffer_bytes=8192)
    try:
        assert bus.socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) == 2 * 8192  # Linux
        assert "bus socketcan:x: receive buffer 16384 bytes (asked 8192" in caplog.text
    finally:
        bus.shutdown()


def test_a_bus_that_cannot_be_opened_is_one_line_with_the_bus_unavailable_status():
    with pytest.raises(BusOpenError) as err:
        open_bus({"interface": "no-such-interface", "channel": "c"})
    assert err.value.code == BUS_UNAVAILABLE
    assert str(err.value).startswith("cannot open bus no-such-interface:c: ")
    assert "\n" not in str(err.value)


def test_create_bus_lets_python_cans_error_through_for_the_supervisor_to_log():
    with pytest.raises(can.CanInterfaceNotImplementedError):
        create_bus({"interface": "no-such-interface", "channel": "c"})
