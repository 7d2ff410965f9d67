"""The service configuration (TOML): strict schema, resolved against the DBC files.

See ``daemon/configs/tiremu.toml`` for a documented example. Every problem is one
:class:`~daemon.schema.ConfigError` line naming the file and the key path (and the line,
where the TOML parser gives one).
"""

from __future__ import annotations

import math
import stat
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from daemon.schema import ConfigError, Table
from dbc import WHEELS
from estimator.axes import CONVENTIONS, AxisMap
from estimator.calibration import Calibration, load_calibration
from estimator.conditioning import SensorNoise
from estimator.contact import contact_half_length
from estimator.contact_load import LAWS, ContactLoadModel

if TYPE_CHECKING:
    from cantools.database.can import Database, Message

# Roles and their units (can-interface.md section 2). The axis map applies to the first nine.
ROLES: dict[str, str] = {
    "fx": "N", "fy": "N", "fz": "N", "mx": "Nm", "my": "Nm", "mz": "Nm",
    "vx": "m/s", "vy": "m/s", "alpha": "deg",
    "speed": "m/s", "wheel_speed": "rad/s", "pressure": "bar", "camber": "deg",
}  # fmt: skip
REQUIRED_ROLES = ("fx", "fy", "fz", "mx", "my", "mz", "speed", "alpha")
DEFAULT_CONFIG = Path(__file__).with_name("configs") / "tiremu.toml"


@dataclass(frozen=True)
class BusConfig:
    """One python-can bus and the DBC files that describe its frames."""

    name: str
    interface: str
    channel: str
    fd: bool
    dbc_files: tuple[Path, ...]
    bitrate: int | None
    receive_buffer_bytes: int


@dataclass(frozen=True)
class InputConfig:
    """One input message of a wheel: which signals carry which roles, its rate and deadline."""

    name: str
    bus: str
    message: str
    frame_id: int
    extended: bool
    length: int
    fd: bool
    signals: dict[str, str]  # role -> DBC signal name
    rate_hz: float
    timeout_s: float
    axes: AxisMap
    required: bool  # carries a required role


@dataclass(frozen=True)
class ContactConfig:
    """Where the contact half-length comes from: Table 1 by pressure and wear, or fixed;
    and how it follows the load (estimator.contact_load; ``fixed`` keeps Table 1's value)."""

    source: str  # "table1" | "fixed"
    fixed_m: float | None
    wear: str | float
    extrapolate: bool
    load_model: ContactLoadModel


@dataclass(frozen=True)
class WheelConfig:
    position: str
    estimate_id: int
    data_id: int
    inputs: tuple[InputConfig, ...]
    nominal_pressure_bar: float
    contact: ContactConfig


@dataclass(frozen=True)
class GateConfig:
    """The gates of can-interface.md section 3, in their order."""

    v_min: float = 3.0
    fz_min: float = 500.0
    fx_max: float = 0.1
    fy_min: float = 0.05
    alpha_min_deg: float = 2.0
    alpha_hysteresis_deg: float = 0.3
    x_max: float = 0.21
    std_max: float = 0.05
    mu_max: float = 2.0


@dataclass(frozen=True)
class RecordingConfig:
    enabled: bool = False
    directory: Path = Path("/var/lib/tiremu")
    max_bytes: int = 512 * 1024 * 1024
    max_seconds: float = 3600.0
    queue_size: int = 100_000


@dataclass(frozen=True)
class ServiceConfig:
    source: Path
    buses: dict[str, BusConfig]
    output_bus: str
    tick_s: float
    startup_window_s: float
    hold_time_s: float
    status_id: int
    status_data_id: int
    status_cycle_s: float
    filter_cutoff_hz: float
    filter_order: int
    trail_form: str
    noise: SensorNoise
    gates: GateConfig
    wheels: tuple[WheelConfig, ...]
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    calibration: Calibration | None = None  # the input chain (docs/input-chain.md)
    calibration_file: Path | None = None

    def input_ids(self, bus: str) -> list[tuple[int, bool]]:
        """(frame ID, extended) of every input on ``bus``: the kernel filter list."""
        return sorted(
            {(i.frame_id, i.extended) for w in self.wheels for i in w.inputs if i.bus == bus}
        )


def _check_not_world_writable(path: Path, what: str) -> None:
    mode = path.stat().st_mode
    if mode & stat.S_IWOTH:
        raise ConfigError(
            f"{path}: {what} is writable by others (mode {stat.filemode(mode)}); refusing it"
        )


def load_config(path: Path, *, check_permissions: bool = True) -> ServiceConfig:
    """Read, validate and resolve a config file; raises ConfigError (one line)."""
    try:
        raw = tomllib.loads(path.read_text())
    except OSError as err:
        raise ConfigError(f"{path}: {err.strerror}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: {err}") from None
    if check_permissions:
        _check_not_world_writable(path, "the config")
    return _resolve(Table(raw, "", str(path)), path, check_permissions)


def _positive(v: float) -> bool:
    return math.isfinite(v) and v > 0


def _frame_id(t: Table, key: str, default: int) -> int:
    value = t.get(key, int, default)
    if not 0 <= value <= 0x7FF:
        raise t.error(key, f"{value:#x} is not a standard 11-bit CAN ID")
    return value


def _resolve(root: Table, path: Path, check_permissions: bool) -> ServiceConfig:
    base = path.parent
    service = root.table("service")
    tick_s = service.number("tick_ms", 10.0, lambda v: 1 <= v <= 1000, "1..1000 ms") / 1000
    startup = service.number("startup_window_s", 0.2, lambda v: 0 <= v <= 60, "0..60 s")
    hold = service.number("hold_time_s", 0.5, lambda v: 0 <= v <= 2.53, "0..2.53 s")
    status_cycle = service.number(
        "status_cycle_ms", 100.0, lambda v: 10 <= v <= 10_000, "10..10000 ms"
    )
    service.finish()

    buses = _buses(root.table("buses", required=True), base, check_permissions)
    output = root.table("output")
    output_bus = output.get("bus", str, next(iter(buses)))
    if output_bus not in buses:
        raise output.error("bus", f"{output_bus!r} is not one of the buses ({', '.join(buses)})")
    status_id = _frame_id(output, "status_id", 0x310)
    status_data_id = output.get("status_data_id", int, status_id)
    if not 0 <= status_data_id <= 0xFFF:
        raise output.error("status_data_id", f"{status_data_id:#x} is not a 12-bit Data ID")
    output.finish()

    filt = root.table("filter")
    cutoff = filt.number("cutoff_hz", 10.0, _positive, "> 0")
    order = filt.get("order", int, 2)
    if not 1 <= order <= 8:
        raise filt.error("order", f"{order} is out of range (1..8)")
    filt.finish()

    est = root.table("estimator")
    trail_form = est.get("trail_form", str, "sign-aware")
    if trail_form not in ("sign-aware", "magnitude"):
        raise est.error("trail_form", f"{trail_form!r}: expected 'sign-aware' or 'magnitude'")
    nt = est.table("noise")
    d = SensorNoise()
    noise = SensorNoise(
        fy=nt.number("fy_n", d.fy, lambda v: v >= 0, ">= 0"),
        mz=nt.number("mz_nm", d.mz, lambda v: v >= 0, ">= 0"),
        fz=nt.number("fz_n", d.fz, lambda v: v >= 0, ">= 0"),
        a_rel=nt.number("a_rel", d.a_rel, lambda v: 0 <= v < 1, "0..1"),
    )
    nt.finish()
    est.finish()

    gates = _gates(root.table("gates"))
    wheels_table = root.table("wheels", required=True)
    wheels = []
    for position in wheels_table.names():
        if position not in WHEELS:
            raise wheels_table.error(
                position, f"unknown wheel position (expected {', '.join(WHEELS)})"
            )
        wheels.append(_wheel(wheels_table.table(position), position, buses, cutoff))
    wheels_table.finish()
    if not wheels:
        raise root.error("wheels", "no wheel is configured")
    ids = [w.estimate_id for w in wheels] + [status_id]
    if len(set(ids)) != len(ids):
        raise root.error("wheels", f"output frame IDs are not unique: {[hex(i) for i in ids]}")
    data_ids = [w.data_id for w in wheels] + [status_data_id]
    if len(set(data_ids)) != len(data_ids):
        raise root.error("wheels", f"E2E Data IDs are not unique: {[hex(i) for i in data_ids]}")
    _check_input_ids(root, wheels, output_bus, set(ids))
    recording = _recording(root.table("recording"), base)
    calibration_file = None
    calibration = None
    if root.has("calibration"):
        calibration_file = base / root.require("calibration", str)
        if not calibration_file.is_file():
            raise root.error("calibration", f"{calibration_file}: no such file")
        if check_permissions:
            _check_not_world_writable(calibration_file, "the calibration file")
        try:
            calibration = load_calibration(calibration_file, required=[w.position for w in wheels])
        except ValueError as err:
            raise ConfigError(str(err)) from None
    root.finish()
    return ServiceConfig(
        source=path,
        buses=buses,
        output_bus=output_bus,
        tick_s=tick_s,
        startup_window_s=startup,
        hold_time_s=hold,
        status_id=status_id,
        status_data_id=status_data_id,
        status_cycle_s=status_cycle / 1000,
        filter_cutoff_hz=cutoff,
        filter_order=order,
        trail_form=trail_form,
        noise=noise,
        gates=gates,
        wheels=tuple(wheels),
        recording=recording,
        calibration=calibration,
        calibration_file=calibration_file,
    )


def _check_input_ids(
    root: Table, wheels: list[WheelConfig], output_bus: str, output_ids: set[int]
) -> None:
    """One input per frame ID and bus; no input on an ID the service itself sends."""
    seen: dict[tuple[str, int, bool], str] = {}
    for w in wheels:
        for i in w.inputs:
            key = (i.bus, i.frame_id, i.extended)
            where = f"wheels.{w.position}.inputs.{i.name}"
            if key in seen:
                raise root.error(
                    where, f"frame {i.frame_id:#x} on bus {i.bus} is already the input {seen[key]}"
                )
            if i.bus == output_bus and not i.extended and i.frame_id in output_ids:
                raise root.error(where, f"frame {i.frame_id:#x} is one the service sends")
            seen[key] = where


def _buses(table: Table, base: Path, check_permissions: bool) -> dict[str, BusConfig]:
    from dbc import reference_dbc_path

    buses = {}
    for name in table.names():
        t = table.table(name)
        files = t.get("dbc", list, ["reference"])
        paths = []
        for item in files:
            if not isinstance(item, str):
                raise t.error("dbc", f"expected a list of file names, got {item!r}")
            p = reference_dbc_path() if item == "reference" else (base / item)
            if not p.is_file():
                raise t.error("dbc", f"{p}: no such file")
            if check_permissions and item != "reference":
                _check_not_world_writable(p, "a DBC file")
            paths.append(p)
        bitrate = t.get("bitrate", int, 0) or None
        buses[name] = BusConfig(
            name=name,
            interface=t.get("interface", str, "socketcan"),
            channel=t.get("channel", str, "can0"),
            fd=t.get("fd", bool, False),
            dbc_files=tuple(paths),
            bitrate=bitrate,
            receive_buffer_bytes=int(
                t.number("receive_buffer_bytes", 4 * 1024 * 1024, _positive, "> 0 bytes")
            ),
        )
        t.finish()
    if not buses:
        raise table.error("", "no bus is configured")
    if len(buses) > 4:
        raise table.error("", f"{len(buses)} buses: the status frame carries the state of 4")
    table.finish()
    return buses


def load_databases(buses: dict[str, BusConfig]) -> dict[str, Database]:
    """One cantools database per bus, with all of its DBC files (strict)."""
    from cantools.database.can import Database

    out = {}
    for name, bus in buses.items():
        db = Database(strict=True)
        for p in bus.dbc_files:
            try:
                db.add_dbc_file(str(p))
            except Exception as err:  # cantools raises several types for bad files
                raise ConfigError(f"{p}: cannot load DBC: {err}") from None
        out[name] = db
    return out


_DB_CACHE: dict[tuple[Path, ...], Any] = {}


def _database(bus: BusConfig) -> Database:
    key = bus.dbc_files
    if key not in _DB_CACHE:
        _DB_CACHE[key] = load_databases({bus.name: bus})[bus.name]
    db: Database = _DB_CACHE[key]
    return db


def _message(db: Database, name_or_id: str | int, t: Table) -> Message:
    try:
        if isinstance(name_or_id, int):
            return db.get_message_by_frame_id(name_or_id)
        return db.get_message_by_name(name_or_id)
    except KeyError:
        raise t.error("message", f"{name_or_id!r} is not in the bus's DBC files") from None


def _wheel(t: Table, position: str, buses: dict[str, BusConfig], cutoff: float) -> WheelConfig:
    from dbc import EST_DATA_IDS, EST_FRAME_IDS

    estimate_id = _frame_id(t, "estimate_id", EST_FRAME_IDS[position])
    data_id = t.get("data_id", int, EST_DATA_IDS[position])
    if not 0 <= data_id <= 0xFFF:
        raise t.error("data_id", f"{data_id:#x} is not a 12-bit Data ID")
    pressure = t.number("nominal_pressure_bar", 2.4, lambda v: 0.5 <= v <= 6, "0.5..6 bar")
    contact = _contact(t.table("contact"), pressure)
    inputs_table = t.table("inputs", required=True)
    inputs = [
        _input(inputs_table.table(name), name, buses, cutoff) for name in inputs_table.names()
    ]
    inputs_table.finish()
    roles = [r for i in inputs for r in i.signals]
    for role in set(roles):
        if roles.count(role) > 1:
            raise inputs_table.error("", f"role {role!r} is mapped by more than one input")
    missing = [r for r in REQUIRED_ROLES if r not in roles]
    if missing:
        raise inputs_table.error("", f"required role(s) {', '.join(missing)} not mapped")
    t.finish()
    return WheelConfig(position, estimate_id, data_id, tuple(inputs), pressure, contact)


def _contact(t: Table, nominal_pressure: float) -> ContactConfig:
    source = t.get("source", str, "table1")
    if source not in ("table1", "fixed"):
        raise t.error("source", f"{source!r}: expected 'table1' or 'fixed'")
    fixed = t.get("half_length_m", float, 0.0) or None
    if source == "fixed" and (fixed is None or not 0.02 <= fixed <= 0.2):
        raise t.error("half_length_m", "a fixed contact half-length of 0.02..0.2 m is required")
    wear_value = t.get("wear", (str, float), "new")
    extrapolate = t.get("extrapolate", bool, False)
    law = t.get("load_law", str, "de-hoogh")
    try:
        load_model = ContactLoadModel(
            law=law,  # type: ignore[arg-type]
            exponent=t.get("load_exponent", float, 0.0) or None,
            reference_load_n=t.get("reference_load_n", float, 4000.0),
        )
    except ValueError as err:
        raise t.error("load_law", f"{err} (laws: {', '.join(LAWS)})") from None
    if source == "table1":
        try:
            contact_half_length(nominal_pressure, wear_value, extrapolate=extrapolate)
        except ValueError as err:
            raise t.error("wear", str(err)) from None
    t.finish()
    return ContactConfig(source, fixed, wear_value, extrapolate, load_model)


def _input(t: Table, name: str, buses: dict[str, BusConfig], cutoff: float) -> InputConfig:
    bus_name = t.get("bus", str, next(iter(buses)))
    if bus_name not in buses:
        raise t.error("bus", f"{bus_name!r} is not one of the buses ({', '.join(buses)})")
    bus = buses[bus_name]
    msg = _message(_database(bus), t.require("message", (str, int)), t)
    st = t.table("signals", required=True)
    signals: dict[str, str] = {}
    for role in st.names():
        if role not in ROLES:
            raise st.error(role, f"unknown role (expected one of {', '.join(ROLES)})")
        sig = st.require(role, str)
        found = next((s for s in msg.signals if s.name == sig), None)
        if found is None:
            raise st.error(role, f"signal {sig!r} is not in message {msg.name}")
        if found.multiplexer_ids or found.is_multiplexer:
            raise st.error(role, f"signal {sig!r} is multiplexed: not supported as an input")
        signals[role] = sig
    st.finish()
    cycle = (msg.cycle_time or 0) / 1000
    rate = t.number(
        "rate_hz", 1 / cycle if cycle else 0.0, _positive, "> 0 (no cycle time in the DBC)"
    )
    if cutoff >= rate / 2 and not set(signals) <= {"pressure", "camber"}:
        raise t.error(
            "rate_hz", f"{rate} Hz is too slow for a {cutoff} Hz low-pass (needs > {2 * cutoff} Hz)"
        )
    default_timeout = max(3.0 / rate, 0.01)
    timeout = t.number("timeout_ms", default_timeout * 1000, _positive, "> 0") / 1000
    axes_name = t.get("axes", str, "iso")
    if axes_name not in CONVENTIONS:
        raise t.error("axes", f"{axes_name!r}: expected one of {', '.join(CONVENTIONS)}")
    overrides = t.table("axis_overrides")
    try:
        axes = AxisMap.from_spec(
            axes_name, {k: overrides.require(k, str) for k in overrides.names()}
        )
    except ValueError as err:
        raise t.error("axis_overrides", str(err)) from None
    overrides.finish()
    t.finish()
    return InputConfig(
        name=name,
        bus=bus_name,
        message=msg.name,
        frame_id=msg.frame_id,
        extended=msg.is_extended_frame,
        length=msg.length,
        fd=bool(getattr(msg, "is_fd", False)),
        signals=signals,
        rate_hz=rate,
        timeout_s=timeout,
        axes=axes,
        required=any(r in REQUIRED_ROLES for r in signals),
    )


def _gates(t: Table) -> GateConfig:
    d = GateConfig()
    g = GateConfig(
        v_min=t.number("v_min", d.v_min, lambda v: v >= 0, ">= 0 m/s"),
        fz_min=t.number("fz_min", d.fz_min, lambda v: v > 0, "> 0 N"),
        fx_max=t.number("fx_max", d.fx_max, lambda v: 0 < v <= 1, "0..1"),
        fy_min=t.number("fy_min", d.fy_min, lambda v: 0 <= v < 1, "0..1"),
        alpha_min_deg=t.number(
            "alpha_min_deg", d.alpha_min_deg, lambda v: 0 <= v < 20, "0..20 deg"
        ),
        alpha_hysteresis_deg=t.number(
            "alpha_hysteresis_deg", d.alpha_hysteresis_deg, lambda v: 0 <= v < 5, "0..5 deg"
        ),
        x_max=t.number("x_max", d.x_max, lambda v: 0 < v < 1 / 3, "0 < x_max < 1/3"),
        std_max=t.number("std_max", d.std_max, lambda v: 0 < v <= 0.506, "0..0.506"),
        mu_max=t.number(
            "mu_max",
            d.mu_max,
            lambda v: 0 < v <= 2.0,
            "0 < mu_max <= 2.0: the frame cannot carry more",
        ),
    )
    if g.alpha_hysteresis_deg >= g.alpha_min_deg and g.alpha_min_deg > 0:
        raise t.error("alpha_hysteresis_deg", "must be smaller than alpha_min_deg")
    t.finish()
    return g


def _recording(t: Table, base: Path) -> RecordingConfig:
    d = RecordingConfig()
    r = RecordingConfig(
        enabled=t.get("enabled", bool, d.enabled),
        directory=base / t.get("directory", str, str(d.directory)),
        max_bytes=int(t.number("max_megabytes", d.max_bytes / 2**20, _positive, "> 0") * 2**20),
        max_seconds=t.number("max_seconds", d.max_seconds, _positive, "> 0"),
        queue_size=int(t.number("queue_size", d.queue_size, lambda v: v >= 1, ">= 1")),
    )
    t.finish()
    return r


def describe(config: ServiceConfig) -> str:
    """The resolved mapping, as ``tiremu check-config`` prints it."""
    ms = 1000
    lines = [
        f"config {config.source}: tick {config.tick_s * ms:g} ms, "
        f"output on bus {config.output_bus!r}"
    ]
    for bus in config.buses.values():
        dbcs = ", ".join(p.name for p in bus.dbc_files)
        fd = " (FD)" if bus.fd else ""
        lines.append(f"bus {bus.name}: {bus.interface} {bus.channel}{fd}; DBC {dbcs}")
    for w in config.wheels:
        lines.append(
            f"wheel {w.position}: estimate {w.estimate_id:#05x} (Data ID {w.data_id:#05x}); "
            f"contact {w.contact.source} (wear {w.contact.wear}, "
            f"load law {w.contact.load_model.law}, nominal {w.nominal_pressure_bar} bar)"
        )
        for i in w.inputs:
            roles = ", ".join(f"{r}={s}" for r, s in i.signals.items())
            need = "required" if i.required else "optional"
            lines.append(
                f"  {i.name}: {i.message} {i.frame_id:#05x} on {i.bus}, {i.rate_hz:g} Hz, "
                f"timeout {i.timeout_s * ms:g} ms, {need}; {roles}"
            )
    chain = config.calibration_file or "none (the transducer reports at the contact patch)"
    lines.append(f"input chain: calibration {chain}")
    lines.append(
        f"status frame {config.status_id:#05x} (Data ID {config.status_data_id:#05x}), "
        f"every {config.status_cycle_s * ms:g} ms"
    )
    return "\n".join(lines)
