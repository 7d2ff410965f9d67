"""daemon.linkinfo: links read over rtnetlink against `ip -details -json link show` on this
host, a CAN link's attributes from a reply laid out as the kernel does, and the bit-rate
check's verdicts. Real controllers (sja1000, can0 at 500 kbit/s) against `ip`:
tests/vm/test_systemd_guest.py."""

from __future__ import annotations

import dataclasses
import json
import shutil
import socket
import struct
import subprocess

import pytest

from tests.daemon_configs import write_config
from tiremu.daemon.config import BusConfig, load_config
from tiremu.daemon.linkinfo import (
    IFLA_CAN_BITTIMING,
    IFLA_CAN_RESTART_MS,
    IFLA_CAN_STATE,
    IFLA_IFNAME,
    IFLA_INFO_DATA,
    IFLA_INFO_KIND,
    IFLA_LINKINFO,
    RTM_NEWLINK,
    bitrate_check,
    parse_link,
    read_link,
)


@pytest.fixture
def bus(tmp_path) -> BusConfig:
    """A SocketCAN bus on lo at 500 kbit/s, as a config gives it."""
    path = write_config(tmp_path, interface="socketcan", channel="lo", extra="bitrate = 500000\n")
    return load_config(path).buses["meas"]


@pytest.mark.skipif(shutil.which("ip") is None, reason="no ip (iproute2) here")
def test_every_link_here_as_ip_shows_it():
    out = subprocess.run(
        ["ip", "-details", "-json", "link", "show"], capture_output=True, text=True, check=True
    )
    links = json.loads(out.stdout)
    assert links
    for link in links:
        got = read_link(link["ifname"])
        info = link.get("linkinfo", {})
        assert got is not None and got.kind == info.get("info_kind", ""), (link, got)
        bitrate = info.get("info_data", {}).get("bittiming", {}).get("bitrate")
        assert got.bitrate == bitrate, (link, got)


def test_a_missing_interface_is_none():
    names = {n for _, n in socket.if_nameindex()}
    missing = next(f"nocan{k}" for k in range(100) if f"nocan{k}" not in names)
    assert read_link(missing) is None


def _attr(kind: int, payload: bytes) -> bytes:
    raw = struct.pack("=HH", 4 + len(payload), kind) + payload
    return raw + b"\0" * (-len(raw) % 4)


def test_a_can_link_reply():
    """linux/can/netlink.h: struct can_bittiming (bitrate first), state, restart-ms."""
    timing = struct.pack("=8I", 250000, 875, 500, 6, 7, 2, 1, 4)
    data = (
        _attr(IFLA_CAN_BITTIMING, timing)
        + _attr(IFLA_CAN_STATE, struct.pack("=I", 2))
        + _attr(IFLA_CAN_RESTART_MS, struct.pack("=I", 100))
    )
    info = _attr(IFLA_INFO_KIND, b"can\0") + _attr(IFLA_INFO_DATA | 0x8000, data)  # nested
    attrs = _attr(IFLA_IFNAME, b"can0\0") + _attr(IFLA_LINKINFO | 0x8000, info)
    body = struct.pack("=BxHiII", 0, 280, 3, 0, 0) + attrs
    reply = struct.pack("=IHHII", 16 + len(body), RTM_NEWLINK, 0, 1, 0) + body
    link = parse_link("can0", reply)
    assert link is not None
    assert (link.kind, link.bitrate, link.state, link.restart_ms) == (
        "can",
        250000,
        "ERROR-PASSIVE",
        100,
    )


def test_bitrate_check_verdicts(bus):
    assert bitrate_check(bus) == (True, "bus meas: lo (no kind) has no bit rate")
    names = {n for _, n in socket.if_nameindex()}
    missing = next(f"nocan{k}" for k in range(100) if f"nocan{k}" not in names)
    ok, said = bitrate_check(dataclasses.replace(bus, channel=missing))
    assert ok and f"no interface {missing} here" in said
    assert bitrate_check(dataclasses.replace(bus, bitrate=None))[0]
    assert bitrate_check(dataclasses.replace(bus, interface="virtual"))[0]
