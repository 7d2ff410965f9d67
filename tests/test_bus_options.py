"""Every command that opens a bus takes python-can's bus options, the same way."""

from __future__ import annotations

import can
import can.util
import pytest

from tiremu.cli import _build_parser
from tiremu.daemon.bus import BusOpenError, open_bus
from tiremu.replay.bus_options import GROUP_TITLE, bus_settings

# command, the arguments it needs besides the bus, its default interface and channel
COMMANDS = (
    ("feed", [], "socketcan", "vcan0"),
    ("replay", ["x.log"], "socketcan", "vcan0"),
    ("record", ["-o", "x.mcap"], "socketcan", "vcan0"),
    ("monitor", [], None, None),  # the service config's output bus, at run time
    ("demo", [], "virtual", None),  # a private virtual channel, at run time
)
BUS = [
    "-i", "virtual", "-c", "side", "-b", "500000", "--fd", "--data-bitrate", "2000000",
    "--filter", "101:7FF", "--bus-kwargs", "receive_own_messages=True",
]  # fmt: skip


def _parse(argv: list[str]):
    parser, chosen = _build_parser(argv)
    assert chosen is not None
    return parser.parse_args(argv)


@pytest.fixture(autouse=True)
def no_python_can_config(monkeypatch):
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)


@pytest.mark.parametrize(("command", "extra", "interface", "channel"), COMMANDS)
def test_every_command_takes_the_same_bus_options(command, extra, interface, channel, capsys):
    args = _parse([command, *extra, *BUS])
    assert bus_settings(args) == {
        "interface": "virtual",
        "channel": "side",
        "bitrate": 500000,
        "fd": True,
        "data_bitrate": 2000000,
        "can_filters": [{"can_id": 0x101, "can_mask": 0x7FF}],
        "receive_own_messages": True,
    }
    bus = open_bus(bus_settings(args))
    try:
        assert bus.channel_info == "Virtual bus channel side"
    finally:
        bus.shutdown()
    defaults = bus_settings(_parse([command, *extra]))
    assert (defaults.get("interface"), defaults.get("channel")) == (interface, channel)
    with pytest.raises(SystemExit):
        _parse([command, "--help"])
    out = capsys.readouterr().out
    assert GROUP_TITLE in out and "--bitrate" in out and "--bus-kwargs" in out
    used = f"interface {interface or '(none)'}"
    assert f"Now used: {used}" in " ".join(out.split())


def test_python_can_environment_beats_the_default_and_the_command_line_beats_both(monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    assert bus_settings(_parse(["feed"]))["channel"] == "from-env"
    assert bus_settings(_parse(["feed", "-c", "given"]))["channel"] == "given"
    settings = bus_settings(_parse(["monitor"]), {"interface": "socketcan", "channel": "can0"})
    assert (settings["interface"], settings["channel"]) == ("virtual", "from-env")


def test_a_bus_that_cannot_be_opened_is_one_line():
    args = _parse(["record", "-o", "x.mcap", "-i", "socketcan", "-c", "tiremu-none0"])
    with pytest.raises(BusOpenError, match=r"^cannot open bus socketcan:tiremu-none0: ") as err:
        open_bus(bus_settings(args))
    assert "\n" not in str(err.value)
