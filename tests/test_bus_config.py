"""The service config's bus keys: read strictly, and handed to python-can as they are.

No hardware: the interfaces' bus classes are replaced by a stub that keeps what python-can
hands it (after python-can's own config handling), and the virtual interface is real.
"""

from __future__ import annotations

import queue
import re
import tempfile
from pathlib import Path
from typing import Any, ClassVar

import can
import can.util
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from tests.daemon_configs import config_text
from tiremu.cli import main
from tiremu.daemon.bus import NOTHING_FILTER
from tiremu.daemon.bus_keys import INTERFACE_KEYS
from tiremu.daemon.config import load_config
from tiremu.daemon.schema import ConfigError
from tiremu.daemon.supervisor import BusSupervisor, open_python_can_bus

DOC = Path(__file__).resolve().parents[1] / "docs" / "can-interface.md"
BUS_TABLE = '[buses.meas]\ninterface = "virtual"\nchannel = "test"\n'
FILTERS: list[dict[str, int | bool]] = [{"can_id": 0x101, "can_mask": 0x7FF, "extended": False}]


def _examples() -> list[str]:
    """The ``[buses.meas]`` examples of docs/can-interface.md."""
    section = DOC.read_text().split("### The bus keys of the service config", 1)[1]
    return re.findall(r"```toml\n(\[buses\.meas\].*?)```", section.split("\n## ", 1)[0], re.S)


def _config(tmp_path: Path, bus_table: str) -> Path:
    text = config_text()
    assert BUS_TABLE in text
    path = tmp_path / "t.toml"
    path.write_text(text.replace(BUS_TABLE, bus_table, 1))
    path.chmod(0o644)
    return path


def _bus_table(interface: str, channel: str, *lines: str) -> str:
    return f'[buses.meas]\ninterface = "{interface}"\nchannel = "{channel}"\n' + "".join(
        f"{line}\n" for line in lines
    )


class Stub(can.BusABC):
    """Stands for an interface's bus class: keeps its arguments, receives nothing."""

    opened: ClassVar[list[tuple[Any, dict[str, Any]]]] = []

    def __init__(self, channel: Any = None, **kwargs: Any) -> None:
        Stub.opened.append((channel, kwargs))
        super().__init__(channel=channel)

    def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
        return None, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass


@pytest.fixture
def stub_interfaces(monkeypatch):
    """socketcan, pcan, kvaser and vector open :class:`Stub`; no python-can config file."""
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    for name in ("socketcan", "pcan", "kvaser", "vector"):
        monkeypatch.setitem(can.interfaces.BACKENDS, name, (__name__, "Stub"))
    Stub.opened = []
    return Stub.opened


def test_the_docs_show_an_example_per_interface():
    interfaces = [re.search(r'interface = "(\w+)"', e)[1] for e in _examples()]  # type: ignore[index]
    assert interfaces == ["socketcan", "pcan", "pcan", "kvaser", "vector"]


@pytest.mark.parametrize("example", _examples(), ids=lambda e: e.split("#", 1)[1].split("\n")[0])
def test_every_example_passes_check_config_and_opens_as_written(
    example, tmp_path, capsys, stub_interfaces
):
    path = _config(tmp_path, example)
    assert main(["check-config", str(path)]) == 0, capsys.readouterr().err
    bus = load_config(path).buses["meas"]
    written = {
        key: value
        for key, value in re.findall(r"(?m)^(\w+) = (.+?)\s*(?:#.*)?$", example)
        if key not in ("interface", "dbc")
    }
    events: queue.Queue[Any] = queue.Queue()
    supervisor = BusSupervisor(bus, FILTERS, events, max_backlog_s=2.0)
    supervisor.start()
    try:
        assert events.get(timeout=5).kind == "opened"  # the service's own factory opened it
    finally:
        supervisor.stop()
    channel, kwargs = stub_interfaces[0]
    assert str(channel) == bus.channel  # python-can makes a numeric channel an int
    for key, text in written.items():
        if key == "channel":
            continue
        want = {"true": True, "false": False}.get(text, text.strip('"'))
        got = kwargs[key]
        if key == "state":
            assert got is can.BusState[str(want)]  # python-can turned the name into its enum
        else:
            assert str(got).lower() == str(want).lower(), key
    if bus.interface == "socketcan":
        assert kwargs["can_filters"] == FILTERS
    else:
        assert "can_filters" not in kwargs  # filtered in Python there: error frames stay


def test_the_pcan_fd_example_timing_gives_the_bit_rates_it_states():
    """Independent check: python-can's BitTimingFd computes the rates of the example."""
    pcan_fd = next(e for e in _examples() if "f_clock_mhz" in e)
    values = {k: int(v) for k, v in re.findall(r"(?m)^(\w+) = (\d+)\b", pcan_fd)}
    timing = can.BitTimingFd(
        f_clock=values.pop("f_clock_mhz") * 1_000_000,
        **{k: v for k, v in values.items() if k.startswith(("nom_", "data_"))},
    )
    assert (timing.nom_bitrate, timing.data_bitrate) == (500_000, 2_000_000)


def test_a_virtual_bus_gets_its_keys(tmp_path):
    table = _bus_table(
        "virtual", "keys", "receive_own_messages = true", "rx_queue_size = 3",
        "preserve_timestamps = true",
    )  # fmt: skip
    bus_config = load_config(_config(tmp_path, table)).buses["meas"]
    bus = open_python_can_bus(bus_config, [])
    try:
        assert bus.preserve_timestamps is True and bus.queue.maxsize == 3
        bus.send(can.Message(arbitration_id=0x101, data=b"\x01", is_extended_id=False))
        echo = bus.recv(1.0)  # receive_own_messages reached python-can
        assert echo is not None and echo.arbitration_id == 0x101
    finally:
        bus.shutdown()


def test_a_config_without_interface_keys_opens_as_before(tmp_path, stub_interfaces):
    bus = load_config(_config(tmp_path, _bus_table("socketcan", "can0"))).buses["meas"]
    assert (bus.bitrate, bus.data_bitrate, bus.options) == (None, None, {})
    open_python_can_bus(bus, []).shutdown()
    channel, kwargs = stub_interfaces[0]
    assert channel == "can0" and kwargs["can_filters"] == [NOTHING_FILTER]
    assert not {"fd", "bitrate", "data_bitrate"} & set(kwargs)


PCAN_FD = [
    "fd = true", "f_clock_mhz = 80", "nom_brp = 2", "nom_tseg1 = 63", "nom_tseg2 = 16",
    "nom_sjw = 16", "data_brp = 2", "data_tseg1 = 15", "data_tseg2 = 4", "data_sjw = 4",
]  # fmt: skip


@pytest.mark.parametrize(
    ("interface", "channel", "lines", "key", "words"),
    [
        ("socketcan", "can0", ['app_name = "x"'], "app_name", "a key of vector"),
        ("socketcan", "can0", ["colour = 1"], "colour", "unknown key"),
        ("socketcan", "can0", ["local_loopbak = true"], "local_loopbak", "local_loopback"),
        ("pcna", "can0", [], "interface", "not a python-can interface"),
        ("socketcan", "can0", ["data_bitrate = 2000000"], "data_bitrate", "needs fd = true"),
        ("socketcan", "can0", ["fd = true", "data_bitrate = 2000000"], "data_bitrate", "dbitrate"),
        ("virtual", "x", ["data_bitrate = 500"], "data_bitrate", "out of range"),
        ("pcan", "PCAN_USBBUS1", ['state = "OFF"'], "state", "'ACTIVE', 'PASSIVE'"),
        ("pcan", "PCAN_USBBUS1", ["nom_brp = 2"], "nom_brp", "needs fd = true"),
        ("pcan", "PCAN_USBBUS1", ["fd = true"], "fd", "f_clock"),
        ("pcan", "PCAN_USBBUS1", [*PCAN_FD, "bitrate = 500000"], "bitrate", "ignores"),
        ("pcan", "PCAN_USBBUS1", [*PCAN_FD[:-1]], "fd", "data_sjw"),
        ("pcan", "PCAN_USBBUS1", [*PCAN_FD, "data_bitrate = 2000000"], "data_bitrate", "ignores"),
        ("pcan", "PCAN_USBBUS1", [*PCAN_FD, "f_clock = 80000000"], "fd", "exactly one"),
        ("pcan", "PCAN_USBBUS1", ["f_clock_mhz = 81"], "f_clock_mhz", "not one of"),
        ("kvaser", "can0", [], "channel", "numbers"),
        ("kvaser", "0", ["no_samp = 2"], "no_samp", "not one of 1, 3"),
        ("kvaser", "0", ["tseg1 = true"], "tseg1", "got a boolean"),
        ("kvaser", "0", ["tseg1 = 0"], "tseg1", "out of range"),
        ("vector", "0", ["rx_queue_size = 1000"], "rx_queue_size", "power of 2"),
        ("vector", "0", ["poll_interval = 0"], "poll_interval", "out of range"),
        ("vector", "0", ['app_name = ""'], "app_name", "expected a name"),
        ("vector", "0", ["serial = -1"], "serial", "out of range"),
    ],
)
def test_a_bad_bus_key_is_one_line_naming_file_and_key(
    tmp_path, capsys, interface, channel, lines, key, words
):
    path = _config(tmp_path, _bus_table(interface, channel, *lines))
    assert main(["check-config", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert f"{path}: buses.meas.{key}: " in err and words in err, err


def test_a_recordings_config_may_name_an_interface_python_can_lacks(tmp_path):
    """Estimating a recording needs no bus: its config is read without the interface check."""
    path = _config(tmp_path, _bus_table("not-installed-here", "0"))
    assert load_config(path, attached=True).buses["meas"].interface == "not-installed-here"


_KEYS = sorted({k for keys in INTERFACE_KEYS.values() for k in keys} | {"fd", "data_bitrate"})
_VALUES = st.one_of(
    st.booleans(),
    st.sampled_from([0, 1, 2, 3, 16, 80, 1000, 16384, 500_000, 2_000_000, 80_000_000, 2**32]),
    st.integers(-(2**40), 2**40),
    st.floats(allow_nan=False, allow_infinity=False, width=32),
    st.sampled_from(["ACTIVE", "PASSIVE", "x", ""]),
)


def _toml(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return f'"{value}"' if isinstance(value, str) else repr(value)


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    interface=st.sampled_from(["socketcan", "pcan", "kvaser", "vector", "virtual"]),
    channel=st.sampled_from(["0", "1", "can0", "PCAN_USBBUS1"]),
    entries=st.dictionaries(st.sampled_from(_KEYS), _VALUES, max_size=6),
)
def test_a_bus_table_check_config_accepts_opens_without_an_error(
    stub_interfaces, interface, channel, entries
):
    """Refused in one line naming the file, or opened by the service's own factory (python-
    can's config handling included) without an exception: never a crash of ``run``."""
    lines = [f"{key} = {_toml(value)}" for key, value in entries.items()]
    with tempfile.TemporaryDirectory() as tmp:
        path = _config(Path(tmp), _bus_table(interface, channel, *lines))
        try:
            bus = load_config(path).buses["meas"]
        except ConfigError as err:
            assert "\n" not in str(err) and f"{path}: buses.meas" in str(err)
            event("refused")
            return
    event(f"opened {interface}")
    open_python_can_bus(bus, FILTERS).shutdown()
