"""The service configuration (TOML): strict schema, resolved against the DBC files.

See ``daemon/configs/tiremu.toml`` for a documented example. Every problem is one
:class:`~daemon.schema.ConfigError` line naming the file and the key path (and the line,
where the TOML parser gives one).
"""

from __future__ import annotations

import re
import stat
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tiremu.daemon.bus_keys import RECEIVE_BUFFER_BYTES, BusOption, read_options
from tiremu.daemon.schema import ConfigError, Table
from tiremu.dbc import WHEELS
from tiremu.estimator.axes import CONVENTIONS, AxisMap
from tiremu.estimator.calibration import Calibration, load_calibration
from tiremu.estimator.combined_slip import KCL_OFFSET, KCL_SLOPE
from tiremu.estimator.conditioning import SensorNoise
from tiremu.estimator.contact import contact_half_length
from tiremu.estimator.contact_load import LAWS, ContactLoadModel
from tiremu.estimator.plausibility import C_MAX_REFERENCE, PlausibilityConfig

if TYPE_CHECKING:
    from cantools.database.can import Database, Message

# Roles and their units (docs/can-interface.md section 2). The axis map applies to the first nine.
ROLES: dict[str, str] = {
    "fx": "N", "fy": "N", "fz": "N", "mx": "Nm", "my": "Nm", "mz": "Nm",
    "vx": "m/s", "vy": "m/s", "alpha": "deg",
    "speed": "m/s", "wheel_speed": "rad/s", "pressure": "bar", "camber": "deg",
}  # fmt: skip
REQUIRED_ROLES = ("fx", "fy", "fz", "mx", "my", "mz", "speed", "alpha")
# the filtered inputs offline analysis reports per wheel and tick (Core.wheel_inputs)
ANALYSED_ROLES = ("fx", "fy", "fz", "mz", "alpha", "speed", "pressure")
DEFAULT_CONFIG = Path(__file__).with_name("configs") / "tiremu.toml"


@dataclass(frozen=True)
class BusConfig:
    """One python-can bus and the DBC files that describe its frames.

    ``options`` are the interface-specific keys (daemon.bus_keys), passed to ``can.Bus``
    as they are.
    """

    name: str
    interface: str
    channel: str
    fd: bool
    dbc_files: tuple[Path, ...]
    bitrate: int | None
    data_bitrate: int | None
    receive_buffer_bytes: int
    options: dict[str, BusOption]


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
    c_max: float = C_MAX_REFERENCE  # the tyre's largest cornering stiffness [N/rad] (gate 9)
    # KCL(P) = slope P + offset [N/m] for the combined-slip correction (docs/combined-slip.md)
    kcl_slope: float = KCL_SLOPE
    kcl_offset: float = KCL_OFFSET
    combined_slip: bool = True  # correct Mz for Fx at the carcass offset Fy / KCL


@dataclass(frozen=True)
class GateConfig:
    """The gates of docs/can-interface.md section 3, in their order."""

    v_min: float = 3.0
    fz_min: float = 500.0
    fx_max: float = 0.04  # docs/combined-slip.md: the corrected error within bound
    fx_rel: float = 0.3  # |Fx| <= fx_rel * mu_hat * Fz: beyond it pure side slip fails
    fy_min: float = 0.05
    alpha_min_deg: float = 0.5  # a sensor-noise floor; the conditioning gate adapts to mu
    alpha_hysteresis_deg: float = 0.3
    x_max: float = 0.18  # kappa_x <= 1, lambda <= 0.75 (docs/excitation.md: the envelope's)
    std_max: float = 0.05
    mu_max: float = 2.0


@dataclass(frozen=True)
class RecordingConfig:
    enabled: bool = False
    directory: Path = Path("/var/lib/tiremu")
    max_bytes: int = 512 * 1024 * 1024
    max_seconds: float = 3600.0
    queue_size: int = 100_000
    quota_bytes: int = 8 * 1024 * 2**20  # the directory's; oldest deleted (daemon.retention)


NOISE_MODES = ("estimated", "fixed")
# The floor of the filtered inputs' noise (docs/mu-std.md section 6): below what a good
# transducer delivers after the 10 Hz filter, so that the estimated noise sets mu_std.
NOISE_FLOOR = SensorNoise(fy=0.5, mz=0.02, fz=1.0)
# What mu_std uses before the online estimate has about a second of ticks, and the default
# of mode = "fixed": per-sample figures of a good transducer at 500 Hz, an upper bound of
# the noise after the filter (docs/mu-std.md), so mu_std errs on the large side.
NOISE_PRIOR = SensorNoise()


@dataclass(frozen=True)
class NoiseEstimation:
    """[estimator.noise]: "estimated" (online, ``noise`` is a floor) or "fixed" (``noise``
    is the noise), and the window of the online estimate (docs/mu-std.md section 6)."""

    mode: str = "estimated"
    window_s: float = 10.0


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
    max_backlog_s: float = 2.0  # clamp of a frame's queueing delay (daemon.supervisor)
    noise_estimation: NoiseEstimation = field(default_factory=NoiseEstimation)
    plausibility: PlausibilityConfig = field(default_factory=PlausibilityConfig)  # gate 9

    def input_ids(self, bus: str) -> list[tuple[int, bool]]:
        """(frame ID, extended) of every input on ``bus``: the kernel filter list."""
        return sorted(
            {(i.frame_id, i.extended) for w in self.wheels for i in w.inputs if i.bus == bus}
        )


def _check_not_writable_by_others(path: Path, what: str) -> None:
    """Only the owner may change ``path`` or swap it: neither the file nor its directory is
    writable by the group or others (a sticky directory, like /tmp, protects its files)."""
    mode = path.stat().st_mode
    if mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise ConfigError(
            f"{path}: {what} is writable by others (mode {stat.filemode(mode)}); refusing it"
        )
    parent = path.resolve().parent
    dmode = parent.stat().st_mode
    if dmode & (stat.S_IWGRP | stat.S_IWOTH) and not dmode & stat.S_ISVTX:
        raise ConfigError(
            f"{path}: {what} is in a directory others can write to ({parent}, mode "
            f"{stat.filemode(dmode)}); refusing it"
        )


def load_config(
    path: Path, *, check_permissions: bool = True, attached: bool = False
) -> ServiceConfig:
    """Read, validate and resolve a config file; raises ConfigError (one line).

    Everything ``run`` derives from the config is computed and checked here (the DBC files
    with their conflicts, the filter designs, the deadlines in ns, the sizes), so a config
    this accepts starts the service. ``attached``: a config taken from a recording, which
    may name only the DBC and calibration files beside it (its attachments) or
    ``reference``.
    """
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ConfigError(f"{path}: {err.strerror or err}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise ConfigError(
            f"{path}: line {line}: not UTF-8 text (byte {data[err.start]:#04x} at offset "
            f"{err.start}); TOML files are UTF-8"
        ) from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: {err}") from None
    except RecursionError:
        raise ConfigError(f"{path}: arrays or tables nested too deeply") from None
    if check_permissions:
        _check_not_writable_by_others(path, "the config")
    try:
        return _resolve(Table(raw, "", str(path)), path, check_permissions, attached)
    except RecursionError:
        raise ConfigError(f"{path}: arrays or tables nested too deeply") from None


def _frame_id(t: Table, key: str, default: int) -> int:
    value = t.get(key, int, default)
    if not 0 <= value <= 0x7FF:
        raise t.error(key, f"{value:#x} is not a standard 11-bit CAN ID")
    return value


def _resolve(root: Table, path: Path, check_permissions: bool, attached: bool) -> ServiceConfig:
    base = path.parent
    files = _Files(base, check_permissions, attached)
    service = root.table("service")
    tick_s = service.number("tick_ms", 10.0, lambda v: 1 <= v <= 1000, "1..1000 ms") / 1000
    startup = service.number("startup_window_s", 0.2, lambda v: 0 <= v <= 60, "0..60 s")
    hold = service.number("hold_time_s", 0.5, lambda v: 0 <= v <= 2.53, "0..2.53 s")
    status_cycle = service.number(
        "status_cycle_ms", 100.0, lambda v: 10 <= v <= 10_000, "10..10000 ms"
    )
    max_backlog = service.number("max_backlog_s", 2.0, lambda v: 0 <= v <= 60, "0..60 s")
    service.finish()

    buses = _buses(root.table("buses", required=True), files)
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
    cutoff = filt.number("cutoff_hz", 10.0, lambda v: 0.1 <= v <= 1000, "0.1..1000 Hz")
    order = filt.get("order", int, 2)
    if not 1 <= order <= 8:
        raise filt.error("order", f"{order} is out of range (1..8)")
    filt.finish()
    low_pass = (cutoff, order)

    est = root.table("estimator")
    trail_form = est.get("trail_form", str, "sign-aware")
    if trail_form not in ("sign-aware", "magnitude"):
        raise est.error("trail_form", f"{trail_form!r}: expected 'sign-aware' or 'magnitude'")
    nt = est.table("noise")
    mode = nt.get("mode", str, "estimated")
    if mode not in NOISE_MODES:
        raise nt.error("mode", f"{mode!r}: expected one of {', '.join(NOISE_MODES)}")
    d = NOISE_PRIOR if mode == "fixed" else NOISE_FLOOR
    noise = SensorNoise(
        fy=nt.number("fy_n", d.fy, lambda v: v >= 0, ">= 0"),
        mz=nt.number("mz_nm", d.mz, lambda v: v >= 0, ">= 0"),
        fz=nt.number("fz_n", d.fz, lambda v: v >= 0, ">= 0"),
    )
    estimation = NoiseEstimation(
        mode, nt.number("window_s", NoiseEstimation.window_s, lambda v: 1 <= v <= 600, "1..600 s")
    )
    if nt.has("a_rel"):
        raise nt.error(
            "a_rel", "is model error, not sensor noise: no longer in mu_std (docs/mu-std.md)"
        )
    nt.finish()
    est.finish()

    gates = _gates(root.table("gates"))
    plausibility = _plausibility(root.table("plausibility"))
    wheels_table = root.table("wheels", required=True)
    wheels = []
    for position in wheels_table.names():
        if position not in WHEELS:
            raise wheels_table.error(
                position, f"unknown wheel position (expected {', '.join(WHEELS)})"
            )
        wheels.append(_wheel(wheels_table.table(position), position, buses, low_pass))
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
    _check_output_ids(root, wheels, buses[output_bus], status_id)
    recording = _recording(root.table("recording"), base)
    calibration_file = None
    calibration = None
    if root.has("calibration"):
        calibration_file = files.resolve(root, "calibration", root.require("calibration", str))
        try:
            calibration = load_calibration(calibration_file, required=[w.position for w in wheels])
        except ValueError as err:
            raise ConfigError(str(err)) from None
    dbc_files = {p for bus in buses.values() for p in bus.dbc_files}
    attachments = [path, *sorted(dbc_files), *([calibration_file] if calibration_file else [])]
    names = [p.name for p in attachments]
    if len(set(names)) != len(names):  # a recording attaches them by name (run --record)
        twice = sorted({str(p) for p in attachments if names.count(p.name) > 1})
        raise root.error(
            "buses", f"the config, DBC and calibration file names must differ: {twice}"
        )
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
        noise_estimation=estimation,
        gates=gates,
        plausibility=plausibility,
        wheels=tuple(wheels),
        recording=recording,
        calibration=calibration,
        calibration_file=calibration_file,
        max_backlog_s=max_backlog,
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


def _check_output_ids(
    root: Table, wheels: list[WheelConfig], bus: BusConfig, status_id: int
) -> None:
    """A frame the service sends may have an ID of the output bus's DBC only if the DBC
    defines it as that frame (an estimate frame, or the status frame): the same layout as
    the reference DBC's."""
    from tiremu.dbc import EST_FRAME_IDS, STATUS_FRAME_ID, reference_dbc_path
    from tiremu.dbc.load import frame_layout

    reference = _database((reference_dbc_path(),))
    db = _database(bus.dbc_files)
    sent = [
        (f"wheels.{w.position}.estimate_id", w.estimate_id, EST_FRAME_IDS[w.position])
        for w in wheels
    ]
    sent.append(("output.status_id", status_id, STATUS_FRAME_ID))
    for where, fid, ref_id in sent:
        try:
            defined = db.get_message_by_frame_id(fid)
        except KeyError:
            continue
        if defined.is_extended_frame:
            continue
        if frame_layout(defined) != frame_layout(reference.get_message_by_frame_id(ref_id)):
            raise root.error(
                where, f"{fid:#x} is the frame {defined.name} of the DBC on bus {bus.name}"
            )


class _Files:
    """Resolves the file names a config gives (DBC, calibration) against its directory."""

    def __init__(self, base: Path, check_permissions: bool, attached: bool) -> None:
        self.base = base
        self.check_permissions = check_permissions
        self.attached = attached

    def resolve(self, t: Table, key: str, name: str) -> Path:
        """The file ``name``; an attached config may name only a file beside it."""
        if self.attached and (not name or Path(name).name != name or name in (".", "..")):
            raise t.error(key, f"{name!r}: a recording's config may name only its attachments")
        p = self.base / name
        if not p.is_file():
            raise t.error(key, f"{p}: no such file")
        if self.check_permissions:
            _check_not_writable_by_others(p, f"the file {key} names")
        return p


_BUS_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_-]{0,31}")
_RCVBUF_MAX = 2**30  # SO_RCVBUF is a C int, and the kernel doubles it


def _buses(table: Table, files: _Files) -> dict[str, BusConfig]:
    from tiremu.dbc import REFERENCE, reference_dbc_path

    buses = {}
    for name in table.names():
        if not _BUS_NAME.fullmatch(name):
            raise table.error(
                name, "a bus name is 1..32 letters, digits, '_' or '-' (it names files and topics)"
            )
        t = table.table(name)
        items = t.get("dbc", list, [REFERENCE])
        paths = []
        for item in items:
            if not isinstance(item, str):
                raise t.error("dbc", "expected a list of file names")
            paths.append(
                reference_dbc_path() if item == REFERENCE else files.resolve(t, "dbc", item)
            )
        bitrate, data_bitrate = (_bit_rate(t, key) for key in ("bitrate", "data_bitrate"))
        interface = t.get("interface", str, "socketcan")
        channel = t.get("channel", str, "can0")
        for key, value in (("interface", interface), ("channel", channel)):
            if not value or not value.isprintable():
                raise t.error(key, f"{value!r}: expected a non-empty printable name")
        fd = t.get("fd", bool, False)
        buses[name] = BusConfig(
            name=name,
            interface=interface,
            channel=channel,
            fd=fd,
            dbc_files=tuple(paths),
            bitrate=bitrate,
            data_bitrate=data_bitrate,
            receive_buffer_bytes=int(
                t.number(
                    "receive_buffer_bytes",
                    RECEIVE_BUFFER_BYTES,
                    lambda v: 1024 <= v <= _RCVBUF_MAX,
                    f"1024..{_RCVBUF_MAX} bytes",
                )
            ),
            options=read_options(
                t,
                interface,
                channel,
                fd=fd,
                bitrate=bitrate,
                data_bitrate=data_bitrate,
                check_interface=not files.attached,
            ),
        )
        t.finish()
        try:
            _database(buses[name].dbc_files)
        except ConfigError as err:
            raise t.error("dbc", str(err)) from None
    if not buses:
        raise table.error("", "no bus is configured")
    if len(buses) > 4:
        raise table.error("", f"{len(buses)} buses: the status frame carries the state of 4")
    table.finish()
    return buses


def _bit_rate(t: Table, key: str) -> int | None:
    """A bit rate in bit/s (0 or absent: none)."""
    value = t.get(key, int, 0)
    if value and not 1_000 <= value <= 10_000_000:
        raise t.error(key, f"{value} is out of range (1000..10000000 bit/s, or 0)")
    return value or None


def load_databases(buses: dict[str, BusConfig]) -> dict[str, Database]:
    """One cantools database per bus, with all of its DBC files (dbc.load: strict, with
    the conflict checks)."""
    from tiremu.dbc.load import DbcError, load_dbc_files

    out = {}
    for name, bus in buses.items():
        try:
            out[name] = load_dbc_files(bus.dbc_files)
        except DbcError as err:
            raise ConfigError(str(err)) from None
    return out


_DB_CACHE: dict[tuple[Path, ...], Any] = {}


def _database(files: tuple[Path, ...]) -> Database:
    """The database of ``files`` (dbc.load), loaded once per process."""
    from tiremu.dbc.load import DbcError, load_dbc_files

    if files not in _DB_CACHE:
        try:
            _DB_CACHE[files] = load_dbc_files(files)
        except DbcError as err:
            raise ConfigError(str(err)) from None
    db: Database = _DB_CACHE[files]
    return db


def _message(db: Database, name_or_id: str | int, t: Table) -> Message:
    try:
        if isinstance(name_or_id, int):
            return db.get_message_by_frame_id(name_or_id)
        return db.get_message_by_name(name_or_id)
    except KeyError:
        raise t.error("message", f"{name_or_id!r} is not in the bus's DBC files") from None


def _wheel(
    t: Table, position: str, buses: dict[str, BusConfig], low_pass: tuple[float, int]
) -> WheelConfig:
    from tiremu.dbc import EST_DATA_IDS, EST_FRAME_IDS

    estimate_id = _frame_id(t, "estimate_id", EST_FRAME_IDS[position])
    data_id = t.get("data_id", int, EST_DATA_IDS[position])
    if not 0 <= data_id <= 0xFFF:
        raise t.error("data_id", f"{data_id:#x} is not a 12-bit Data ID")
    pressure = t.number("nominal_pressure_bar", 2.4, lambda v: 0.5 <= v <= 6, "0.5..6 bar")
    contact = _contact(t.table("contact"), pressure)
    inputs_table = t.table("inputs", required=True)
    inputs = [
        _input(inputs_table.table(name), name, buses, low_pass) for name in inputs_table.names()
    ]
    inputs_table.finish()
    roles = [r for i in inputs for r in i.signals]
    for role in set(roles):
        if roles.count(role) > 1:
            raise inputs_table.error("", f"role {role!r} is mapped by more than one input")
    missing = [r for r in REQUIRED_ROLES if r not in roles]
    if missing:
        raise inputs_table.error("", f"required role(s) {', '.join(missing)} not mapped")
    tyre = t.table("tyre")
    c_max = tyre.number(
        "c_max_n_per_rad", C_MAX_REFERENCE, lambda v: 1e3 <= v <= 1e7, "1e3..1e7 N/rad"
    )
    kcl_slope = tyre.number(
        "kcl_slope_n_per_m_bar", KCL_SLOPE, lambda v: -1e6 <= v <= 1e6, "-1e6..1e6 N/m/bar"
    )
    kcl_offset = tyre.number(
        "kcl_offset_n_per_m", KCL_OFFSET, lambda v: -1e7 <= v <= 1e7, "-1e7..1e7 N/m"
    )
    for p_bar in (0.5, 6.0):  # the pressures a config or a TPMS may give (nominal_pressure_bar)
        if not kcl_slope * p_bar + kcl_offset >= 1e3:
            raise tyre.error(
                "kcl_offset_n_per_m",
                f"KCL = {kcl_slope:g} P + {kcl_offset:g} N/m falls below 1e3 N/m at {p_bar} bar",
            )
    combined_slip = tyre.get("combined_slip", bool, True)
    tyre.finish()
    t.finish()
    return WheelConfig(
        position, estimate_id, data_id, tuple(inputs), pressure, contact, c_max,
        kcl_slope, kcl_offset, combined_slip,
    )  # fmt: skip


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


def _input(
    t: Table, name: str, buses: dict[str, BusConfig], low_pass: tuple[float, int]
) -> InputConfig:
    bus_name = t.get("bus", str, next(iter(buses)))
    if bus_name not in buses:
        raise t.error("bus", f"{bus_name!r} is not one of the buses ({', '.join(buses)})")
    bus = buses[bus_name]
    msg = _message(_database(bus.dbc_files), t.require("message", (str, int)), t)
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
        "rate_hz",
        1 / cycle if cycle else 0.0,
        lambda v: 0 < v <= MAX_RATE_HZ,
        f"0 < rate <= {MAX_RATE_HZ:g} Hz (the DBC has no cycle time, or an impossible one)",
    )
    if not set(signals) <= {"pressure", "camber"}:  # slow inputs are not filtered
        _check_low_pass(t, low_pass, rate)
    default_timeout_ms = max(3000.0 / rate, 10.0)
    timeout = (
        t.number(
            "timeout_ms",
            min(default_timeout_ms, MAX_TIMEOUT_MS),
            lambda v: 0 < v <= MAX_TIMEOUT_MS,
            f"0 < timeout <= {MAX_TIMEOUT_MS:g} ms",
        )
        / 1000
    )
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


MAX_RATE_HZ = 20_000.0  # more frames per second than a CAN FD bus carries for one ID
MAX_TIMEOUT_MS = 60_000.0
MAX_GROUP_DELAY_S = 1.0  # the estimate is aligned on the filters' delay (docs/input-chain.md)


def _check_low_pass(t: Table, low_pass: tuple[float, int], rate: float) -> None:
    """The input's Butterworth low-pass, designed as the service will (estimator.filters)."""
    from tiremu.estimator.filters import StreamingLowPass

    cutoff, order = low_pass
    if cutoff >= rate / 2:
        raise t.error(
            "rate_hz", f"{rate} Hz is too slow for a {cutoff} Hz low-pass (needs > {2 * cutoff} Hz)"
        )
    try:
        with np.errstate(all="ignore"):
            delay = StreamingLowPass(cutoff, rate, order).group_delay_s
    except (ValueError, ArithmeticError) as err:  # numpy's LinAlgError is a ValueError
        raise t.error("rate_hz", f"no {cutoff} Hz low-pass at {rate} Hz: {err}") from None
    if not 0 <= delay <= MAX_GROUP_DELAY_S:
        raise t.error(
            "rate_hz",
            f"a {cutoff} Hz low-pass at {rate} Hz delays by {delay:.3g} s "
            f"(at most {MAX_GROUP_DELAY_S:g} s)",
        )


def _gates(t: Table) -> GateConfig:
    d = GateConfig()
    g = GateConfig(
        v_min=t.number("v_min", d.v_min, lambda v: v >= 0, ">= 0 m/s"),
        fz_min=t.number("fz_min", d.fz_min, lambda v: v > 0, "> 0 N"),
        fx_max=t.number("fx_max", d.fx_max, lambda v: 0 < v <= 1, "0..1"),
        fx_rel=t.number("fx_rel", d.fx_rel, lambda v: 0 < v <= 1, "0 < fx_rel <= 1"),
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


# a recording directory may not be, or be inside, one of these
_SYSTEM_DIRS = ("/bin", "/boot", "/dev", "/etc", "/lib", "/proc", "/sbin", "/sys", "/usr")


def _plausibility(t: Table) -> PlausibilityConfig:
    """Gate 9 (docs/plausibility.md); the tyre's C_max is a wheel key."""
    d = PlausibilityConfig()
    p = PlausibilityConfig(
        detection_time_s=t.number(
            "detection_time_s", d.detection_time_s, lambda v: 0 < v <= 1, "0 < time <= 1 s"
        ),
        mz_offset_uncertainty_nm=t.number(
            "mz_offset_uncertainty_nm",
            d.mz_offset_uncertainty_nm,
            lambda v: 0 <= v <= 100,
            "0..100 Nm",
        ),
        lever_uncertainty_m=t.number(
            "lever_uncertainty_m", d.lever_uncertainty_m, lambda v: 0 <= v <= 0.1, "0..0.1 m"
        ),
    )
    t.finish()
    return p


def _recording(t: Table, base: Path) -> RecordingConfig:
    d = RecordingConfig()
    name = t.get("directory", str, str(d.directory))
    directory = base / name
    if not name or ".." in Path(name).parts:
        raise t.error("directory", f"{name!r}: expected a path without '..'")
    resolved = str(directory.resolve())
    if resolved == "/" or any(resolved == s or resolved.startswith(s + "/") for s in _SYSTEM_DIRS):
        raise t.error("directory", f"{resolved}: not a directory for recordings")
    r = RecordingConfig(
        enabled=t.get("enabled", bool, d.enabled),
        directory=directory,
        max_bytes=int(
            t.number("max_megabytes", d.max_bytes / 2**20, lambda v: 1 <= v <= 2**20, "1..2^20")
            * 2**20
        ),
        max_seconds=t.number("max_seconds", d.max_seconds, lambda v: 1 <= v <= 86400, "1..86400 s"),
        queue_size=int(
            t.number("queue_size", d.queue_size, lambda v: 1 <= v <= 10_000_000, "1..10^7")
        ),
        quota_bytes=int(
            t.number("quota_megabytes", d.quota_bytes / 2**20, lambda v: 2 <= v <= 2**30, "2..2^30")
            * 2**20
        ),
    )
    if r.quota_bytes < 2 * r.max_bytes:
        raise t.error(
            "quota_megabytes",
            f"{r.quota_bytes / 2**20:g}: at least twice max_megabytes "
            f"({r.max_bytes / 2**20:g}), room for a finished segment and the one being written",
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
        keys = [f"bitrate {bus.bitrate}"] if bus.bitrate else []
        keys += [f"data_bitrate {bus.data_bitrate}"] if bus.data_bitrate else []
        keys += [
            f"{k} {str(v).lower() if isinstance(v, bool) else repr(v)}"
            for k, v in bus.options.items()
        ]
        shown = f", {', '.join(keys)}" if keys else ""
        lines.append(f"bus {bus.name}: {bus.interface} {bus.channel}{fd}{shown}; DBC {dbcs}")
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
