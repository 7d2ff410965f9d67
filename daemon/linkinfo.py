"""What the kernel says about a SocketCAN interface: its kind, bit rate, controller state
and restart-ms, read over rtnetlink (RTM_GETLINK), the numbers `ip -details link show`
prints. No `ip` process and no privileges: reading a link needs only an AF_NETLINK socket.

Used to report a configured bit rate that differs from the interface's
(docs/can-interface.md section 6): the daemon never sets the bit rate itself
(systemd-networkd or `ip link set` does). `tiremu check-config` checks it; the service
logs it when it may ask (the shipped unit allows no AF_NETLINK, so there it says so).
"""

from __future__ import annotations

import errno
import os
import socket
import struct
from dataclasses import dataclass

from tiremu.daemon.config import BusConfig

# linux/rtnetlink.h, linux/if_link.h, linux/can/netlink.h
RTM_NEWLINK = 16
RTM_GETLINK = 18
NLMSG_ERROR = 2
NLM_F_REQUEST = 1
IFLA_IFNAME = 3
IFLA_LINKINFO = 18
IFLA_INFO_KIND = 1
IFLA_INFO_DATA = 2
IFLA_CAN_BITTIMING = 1
IFLA_CAN_STATE = 4
IFLA_CAN_RESTART_MS = 6
NLA_TYPE_MASK = 0x3FFF  # without NLA_F_NESTED and NLA_F_NET_BYTEORDER
CAN_STATES = ("ERROR-ACTIVE", "ERROR-WARNING", "ERROR-PASSIVE", "BUS-OFF", "STOPPED", "SLEEPING")
_NLMSGHDR = struct.Struct("=IHHII")  # len, type, flags, seq, pid
_IFINFOMSG = struct.Struct("=BxHiII")  # family, type, index, flags, change
_NLATTR = struct.Struct("=HH")  # len, type


@dataclass(frozen=True)
class CanLink:
    """One interface as the kernel reports it; ``bitrate`` is None without bit timing
    (vcan, or a controller whose bit rate was never set)."""

    name: str
    kind: str  # IFLA_INFO_KIND: "can" for a controller driver, "vcan", ...
    bitrate: int | None
    state: str | None  # CAN_STATES, controllers only
    restart_ms: int | None


def _attributes(buf: bytes) -> dict[int, bytes]:
    """Netlink attributes (type -> payload) of one nesting level."""
    out = {}
    i = 0
    while i + _NLATTR.size <= len(buf):
        length, kind = _NLATTR.unpack_from(buf, i)
        if length < _NLATTR.size:
            break
        out[kind & NLA_TYPE_MASK] = buf[i + _NLATTR.size : i + length]
        i += (length + 3) & ~3
    return out


def parse_link(name: str, reply: bytes) -> CanLink | None:
    """The link in an RTM_GETLINK reply; None for ENODEV (no such interface).

    Raises OSError for another netlink error or a reply that is not a link.
    """
    length, kind = _NLMSGHDR.unpack_from(reply)[:2]
    if kind == NLMSG_ERROR:
        (code,) = struct.unpack_from("=i", reply, _NLMSGHDR.size)
        if -code == errno.ENODEV:
            return None
        raise OSError(-code, f"rtnetlink RTM_GETLINK {name}: {os.strerror(-code)}")
    if kind != RTM_NEWLINK:
        raise OSError(errno.EPROTO, f"rtnetlink RTM_GETLINK {name}: reply of type {kind}")
    attrs = _attributes(reply[_NLMSGHDR.size + _IFINFOMSG.size : length])
    info = _attributes(attrs.get(IFLA_LINKINFO, b""))
    link_kind = info.get(IFLA_INFO_KIND, b"").rstrip(b"\0").decode()
    data = _attributes(info.get(IFLA_INFO_DATA, b"")) if link_kind == "can" else {}
    timing = data.get(IFLA_CAN_BITTIMING, b"")
    bitrate = struct.unpack_from("=I", timing)[0] if len(timing) >= 4 else 0
    state = data.get(IFLA_CAN_STATE, b"")
    code = struct.unpack_from("=I", state)[0] if len(state) >= 4 else None
    restart = data.get(IFLA_CAN_RESTART_MS, b"")
    return CanLink(
        name,
        link_kind,
        bitrate or None,
        None if code is None else CAN_STATES[code] if code < len(CAN_STATES) else str(code),
        struct.unpack_from("=I", restart)[0] if len(restart) >= 4 else None,
    )


def read_link(name: str) -> CanLink | None:
    """The interface ``name`` as the kernel reports it now; None when it does not exist.

    OSError when the kernel cannot be asked (e.g. AF_NETLINK not allowed).
    """
    ifname = name.encode() + b"\0"
    attr = _NLATTR.pack(_NLATTR.size + len(ifname), IFLA_IFNAME) + ifname
    attr += b"\0" * (-len(attr) % 4)
    body = _IFINFOMSG.pack(socket.AF_UNSPEC, 0, 0, 0, 0) + attr
    request = _NLMSGHDR.pack(_NLMSGHDR.size + len(body), RTM_GETLINK, NLM_F_REQUEST, 1, 0) + body
    with socket.socket(socket.AF_NETLINK, socket.SOCK_RAW, socket.NETLINK_ROUTE) as sock:
        sock.settimeout(2.0)
        sock.send(request)
        return parse_link(name, sock.recv(65536))


def bitrate_check(bus: BusConfig) -> tuple[bool, str]:
    """Whether the bus's configured bit rate matches its SocketCAN interface, and what was
    found (one line). True when there is nothing to compare (no bit rate configured, not
    SocketCAN, no such interface here, an interface without bit timing such as vcan)."""
    if bus.interface != "socketcan" or not bus.bitrate:
        return True, f"bus {bus.name}: no bit rate to check"
    try:
        link = read_link(bus.channel)
    except OSError as err:
        why = "no AF_NETLINK here (the unit's sandbox)" if err.errno == errno.EAFNOSUPPORT else err
        return True, (
            f"bus {bus.name}: bit rate of {bus.channel} not checked ({why}); "
            "`tiremu check-config` checks it"
        )
    if link is None:
        return True, f"bus {bus.name}: no interface {bus.channel} here; bit rate not checked"
    if link.bitrate is None:
        return True, f"bus {bus.name}: {bus.channel} ({link.kind or 'no kind'}) has no bit rate"
    if link.bitrate != bus.bitrate:
        return False, (
            f"bus {bus.name}: {bus.channel} runs at {link.bitrate} bit/s (ip -details link), "
            f"but buses.{bus.name}.bitrate is {bus.bitrate}: set the interface's bit rate "
            f"(systemd-networkd BitRate=) or fix the config"
        )
    return True, f"bus {bus.name}: {bus.channel} at {link.bitrate} bit/s as configured"
