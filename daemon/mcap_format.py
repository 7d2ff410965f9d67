"""The raw-frame recording format (docs/can-interface.md section 7), shared by every tool.

Topics, one JSON Schema per record kind and the conversions between python-can messages
and the JSON records. Message encoding is ``json``, schema encoding ``jsonschema``. MCAP
``log_time`` (and ``publish_time``) is the wall-clock receive time in ns; every record the
core consumes carries its monotonic time ``t_mono_ns`` in its JSON, and one MCAP
``sequence`` is shared across all channels of a recording (replay orders by it).

Topics:

- ``/can/<bus>``: frames received on ``<bus>`` (schema ``tiremu.CanFrame``);
- ``/can/<bus>/tx``: frames the service sent on ``<bus>`` (same schema);
- ``/tiremu/tick``: output ticks (``tiremu.Tick``);
- ``/tiremu/events``: everything besides frames that changes the core's output
  (``tiremu.Event``: bus state changes, send failures, recording drops, the start);
- ``/tiremu/log``: each event again as ``foxglove.Log`` (for Foxglove's Log panel; an
  output, never read back);
- ``/tiremu/estimate/<wheel>``: the estimate frame's content (``tiremu.Estimate``: numbers
  or null, ``quality``/``quality_code``/``available``, ``gate``; an output, never read back);
- ``/decoded/<message>``: the DBC signals of one frame (``tiremu.decoded.<message>``,
  written by ``tiremu record --dbc`` and ``tiremu decode -o X.mcap``; an output).

Also here: the event kinds (:data:`EventKind`), the estimate record of an estimate frame
(:func:`estimate_record`) and the recording state as the status frame codes it
(:class:`dbc.quality.RecordingState`, the one shape of it). docs/recording-format.md
describes every topic and field; :data:`SCHEMA_VERSION` is the one in the recording's
``tiremu`` metadata (:func:`header_metadata`; its table of versions says what changed).
Files are written by :class:`daemon.mcap_writer.McapWriter`.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from enum import Enum
from typing import Any, Final, Literal, get_args

import can

from tiremu.common.version import __version__
from tiremu.daemon.frames import Code, EstimateFields
from tiremu.dbc import WHEELS
from tiremu.dbc.quality import Gate, Quality, RecordingState

SCHEMA_VERSION: Final = 4
FORMAT_VERSION: Final = f"tiremu-mcap/{SCHEMA_VERSION}"
MESSAGE_ENCODING: Final = "json"
SCHEMA_ENCODING: Final = "jsonschema"

CAN_PREFIX: Final = "/can/"
TX_SUFFIX: Final = "/tx"
TICK_TOPIC: Final = "/tiremu/tick"
EVENTS_TOPIC: Final = "/tiremu/events"
LOG_TOPIC: Final = "/tiremu/log"
ESTIMATE_PREFIX: Final = "/tiremu/estimate/"
DECODED_PREFIX: Final = "/decoded/"

CAN_FRAME_SCHEMA_NAME: Final = "tiremu.CanFrame"
TICK_SCHEMA_NAME: Final = "tiremu.Tick"
EVENT_SCHEMA_NAME: Final = "tiremu.Event"
ESTIMATE_SCHEMA_NAME: Final = "tiremu.Estimate"
LOG_SCHEMA_NAME: Final = "foxglove.Log"
DECODED_SCHEMA_PREFIX: Final = "tiremu.decoded."

EventKind = Literal[
    "start", "bus_opened", "bus_closed", "send_failed", "recording_drops", "recording_state"
]
"""The ``kind`` of a ``tiremu.Event``: everything besides frames that changes the core's output."""
START: Final = "start"  # fields tick_ns, version: the core starts at this t_mono_ns
BUS_OPENED: Final = "bus_opened"  # fields bus, error
BUS_CLOSED: Final = "bus_closed"  # fields bus, error
SEND_FAILED: Final = "send_failed"  # field arbitration_id
RECORDING_DROPS: Final = "recording_drops"  # field count: records the recording dropped
RECORDING_STATE: Final = "recording_state"  # field state: a RecordingState name
BUS_EVENTS: Final[dict[str, EventKind]] = {"opened": BUS_OPENED, "closed": BUS_CLOSED}
"""The event kind of each bus event of daemon.supervisor (besides frames)."""

_NAME_RE: Final = re.compile(r"[A-Za-z0-9_.-]+")
_NOT_NAME: Final = re.compile(r"[^A-Za-z0-9_.-]")
_UINT64: Final[dict[str, Any]] = {"type": "integer", "minimum": 0}

CAN_FRAME_SCHEMA: Final[dict[str, Any]] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": CAN_FRAME_SCHEMA_NAME,
    "description": "One raw CAN frame; MCAP log_time is the wall-clock receive time in ns.",
    "type": "object",
    "properties": {
        "bus": {"type": "string", "description": "configured bus name"},
        "id": {"type": "integer", "minimum": 0, "maximum": 0x1FFFFFFF},
        "extended": {"type": "boolean", "description": "29-bit identifier"},
        "fd": {"type": "boolean", "description": "CAN FD frame"},
        "remote": {"type": "boolean", "description": "remote transmission request"},
        "error": {"type": "boolean", "description": "error frame (error class in id)"},
        "dlc": {"type": "integer", "minimum": 0, "maximum": 64},
        "data": {"type": "string", "pattern": "^([0-9a-f]{2})*$", "description": "payload, hex"},
        "brs": {"type": "boolean", "description": "CAN FD bit-rate switch; absent: false"},
        "esi": {"type": "boolean", "description": "CAN FD error state indicator; absent: false"},
        "t_mono_ns": {
            **_UINT64,
            "description": "monotonic receive time, ns; absent in converted logs",
        },
    },
    "required": ["bus", "id", "extended", "fd", "remote", "error", "dlc", "data"],
    "additionalProperties": False,
}

TICK_SCHEMA: Final[dict[str, Any]] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": TICK_SCHEMA_NAME,
    "description": "One output tick: the frames with t_mono_ns <= this tick's t_mono_ns.",
    "type": "object",
    "properties": {
        "t_mono_ns": {**_UINT64, "description": "monotonic tick time, ns"},
        "missed": {**_UINT64, "description": "ticks missed since the previous tick"},
    },
    "required": ["t_mono_ns", "missed"],
    "additionalProperties": False,
}

EVENT_SCHEMA: Final[dict[str, Any]] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": EVENT_SCHEMA_NAME,
    "description": "Anything besides frames that changes the core's output.",
    "type": "object",
    "properties": {
        "kind": {
            "type": "string",
            "enum": list(get_args(EventKind)),
        },
        "t_mono_ns": {**_UINT64, "description": "monotonic time of the event, ns"},
    },
    "required": ["kind", "t_mono_ns"],
    "additionalProperties": True,
}

_OPT_NUMBER: Final[dict[str, Any]] = {"type": ["number", "null"]}
VALUE_FIELDS: Final = ("mu", "mu_std", "age", "slip_angle")
RESERVED: Final = ("NOT_AVAILABLE", "ERROR")

ESTIMATE_SCHEMA: Final[dict[str, Any]] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": ESTIMATE_SCHEMA_NAME,
    "description": (
        "The estimate of one wheel at one tick: its estimate frame's content, in full "
        "precision in recordings and tiremu estimate's output (the frame rounds mu to 0.001 "
        "and mu_std up to 0.002), decoded from the frame in tiremu monitor's live view; a "
        "field the frame holds as a reserved raw code is null, and codes names the code."
    ),
    "type": "object",
    "properties": {
        "wheel": {"type": "string", "enum": list(WHEELS)},
        "t_mono_ns": {**_UINT64, "description": "monotonic time of the tick that sent it, ns"},
        "mu": {**_OPT_NUMBER, "description": "friction potential"},
        "quality": {"type": "string", "enum": [q.name for q in Quality]},
        "quality_code": {"type": "integer", "enum": [int(q) for q in Quality]},
        "available": {"type": "boolean", "description": "mu is a number"},
        "mu_std": {**_OPT_NUMBER, "description": "standard deviation of mu"},
        "age": {**_OPT_NUMBER, "description": "age of the information in mu, s"},
        "slip_angle": {**_OPT_NUMBER, "description": "filtered slip angle, deg (ISO 8855)"},
        "lower_bound": {"type": "boolean", "description": "mu came from full sliding"},
        "gate": {
            "type": "string",
            "enum": [g.name for g in Gate],
            "description": (
                "the tick's first failing gate (NONE: none failed, or none was evaluated "
                "because the tick had no estimate); recordings and tiremu estimate only"
            ),
        },
        "inputs": {
            "type": "object",
            "description": (
                "tiremu estimate --inputs: the filtered inputs of the tick, internal axes "
                "after the axis map (docs/input-chain.md); null where an input had none or was "
                "not healthy at the tick"
            ),
            "additionalProperties": _OPT_NUMBER,
        },
        "codes": {
            "type": "object",
            "description": "the reserved code of each null value field",
            "additionalProperties": {"enum": list(RESERVED)},
        },
    },
    "required": [
        "wheel",
        "t_mono_ns",
        "mu",
        "quality",
        "quality_code",
        "available",
        "mu_std",
        "age",
        "slip_angle",
        "lower_bound",
    ],
    "additionalProperties": True,
}

_TIME: Final[dict[str, Any]] = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}

LOG_SCHEMA: Final[dict[str, Any]] = {
    "title": LOG_SCHEMA_NAME,
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "Timestamp of log message"},
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [
                {"title": name, "const": i}
                for i, name in enumerate(("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))
            ],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
}

LOG_INFO: Final = 2
LOG_WARNING: Final = 3
LOG_ERROR: Final = 4
_EVENT_LEVELS: Final = {
    "bus_closed": LOG_ERROR,
    "send_failed": LOG_WARNING,
    "recording_drops": LOG_WARNING,
}

SCHEMAS: Final[dict[str, dict[str, Any]]] = {
    CAN_FRAME_SCHEMA_NAME: CAN_FRAME_SCHEMA,
    TICK_SCHEMA_NAME: TICK_SCHEMA,
    EVENT_SCHEMA_NAME: EVENT_SCHEMA,
    ESTIMATE_SCHEMA_NAME: ESTIMATE_SCHEMA,
    LOG_SCHEMA_NAME: LOG_SCHEMA,
}


def schema_bytes(name: str) -> bytes:
    """The JSON Schema ``name`` as the bytes stored in the MCAP Schema record."""
    return json.dumps(SCHEMAS[name], sort_keys=True, separators=(",", ":")).encode()


def is_name(name: str) -> bool:
    """Whether ``name`` may be a bus name or a file prefix: ``[A-Za-z0-9_.-]+``."""
    return isinstance(name, str) and _NAME_RE.fullmatch(name) is not None


def _check_name(kind: str, name: str) -> str:
    if not is_name(name):
        raise ValueError(f"{kind} name must match [A-Za-z0-9_.-]+, got {name!r}")
    return name


def header_metadata(**fields: str) -> dict[str, str]:
    """The ``tiremu`` metadata record of a file: versions first, then ``fields``."""
    return {
        "software_version": __version__,
        "format": FORMAT_VERSION,
        "schema_version": str(SCHEMA_VERSION),
        **fields,
    }


def can_topic(bus: str, tx: bool = False) -> str:
    """Topic of the frames received (``tx=False``) or sent on ``bus``."""
    return CAN_PREFIX + _check_name("bus", bus) + (TX_SUFFIX if tx else "")


def estimate_topic(wheel: str) -> str:
    """Topic of the estimates of ``wheel`` (FL, FR, RL or RR)."""
    if wheel not in WHEELS:
        raise ValueError(f"wheel must be one of {', '.join(WHEELS)}, got {wheel!r}")
    return ESTIMATE_PREFIX + wheel


def parse_can_topic(topic: str) -> tuple[str, bool] | None:
    """``(bus, tx)`` for a ``/can/...`` topic, ``None`` for any other topic."""
    if not topic.startswith(CAN_PREFIX):
        return None
    rest = topic[len(CAN_PREFIX) :]
    tx = rest.endswith(TX_SUFFIX)
    bus = rest[: -len(TX_SUFFIX)] if tx else rest
    return (bus, tx) if is_name(bus) else None


def decoded_topic(message: str) -> str:
    """Topic of the decoded signals of the DBC message ``message`` (other characters: ``_``)."""
    return DECODED_PREFIX + _NOT_NAME.sub("_", message)


def decoded_schema_name(topic: str) -> str:
    """Schema name of a ``/decoded/<message>`` topic: ``tiremu.decoded.<message>``."""
    return DECODED_SCHEMA_PREFIX + topic.removeprefix(DECODED_PREFIX)


def decoded_schema(topic: str, description: str, signals: Mapping[str, Mapping[str, Any]]) -> bytes:
    """The JSON Schema bytes of a ``/decoded/<message>`` topic: ``bus``, ``t_mono_ns``
    (absent when decoded from a log), each signal's physical value (``signals`` adds to
    its property, e.g. a description; null for a reserved code), ``codes`` and ``labels``."""
    texts = {"type": "object", "additionalProperties": {"type": "string"}}
    props: dict[str, Any] = {
        "bus": {"type": "string", "description": "bus (or log channel) name"},
        "t_mono_ns": {
            **_UINT64,
            "description": "monotonic receive time, ns; absent when decoded from a log",
        },
        **{name: {**_OPT_NUMBER, **prop} for name, prop in signals.items()},
        "codes": {**texts, "description": "signal -> NOT_AVAILABLE or ERROR, for nulls"},
        "labels": {**texts, "description": "signal -> its VAL_ text"},
    }
    schema = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": decoded_schema_name(topic),
        "description": description,
        "type": "object",
        "properties": props,
        "required": ["bus"],
        "additionalProperties": False,
    }
    return json.dumps(schema, sort_keys=True, separators=(",", ":")).encode()


def decoded_json(
    bus: str,
    t_mono_ns: int | None,
    values: Mapping[str, float | None],
    codes: Mapping[str, str] | None = None,
) -> bytes:
    """The JSON of one frame's decoded signals: a value ``None`` (null) has its reserved
    code in ``codes``; ``ValueError`` for a non-finite value."""
    record: dict[str, Any] = {"bus": bus}
    if t_mono_ns is not None:
        record["t_mono_ns"] = int(t_mono_ns)
    record.update(values)
    if codes:
        record["codes"] = dict(codes)
    return _json(record)


def schema_name_for_topic(topic: str) -> str:
    """Name of the schema that the channel ``topic`` uses."""
    if topic.startswith(CAN_PREFIX):
        return CAN_FRAME_SCHEMA_NAME
    if topic == TICK_TOPIC:
        return TICK_SCHEMA_NAME
    if topic == EVENTS_TOPIC:
        return EVENT_SCHEMA_NAME
    if topic == LOG_TOPIC:
        return LOG_SCHEMA_NAME
    if topic.startswith(ESTIMATE_PREFIX):
        return ESTIMATE_SCHEMA_NAME
    raise ValueError(f"not a tiremu topic: {topic!r}")


def _json(obj: Mapping[str, Any]) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def frame_fields(bus: str, msg: can.Message, t_mono_ns: int | None) -> tuple[Any, ...]:
    """The :func:`frame_json` arguments of a python-can message (the CAN FD flags too)."""
    return (
        bus, msg.arbitration_id, msg.is_extended_id, msg.is_fd, msg.is_remote_frame,
        msg.is_error_frame, msg.dlc, bytes(msg.data or b""), t_mono_ns, msg.bitrate_switch,
        msg.error_state_indicator,
    )  # fmt: skip


def frame_json(
    bus: str,
    arbitration_id: int,
    extended: bool,
    fd: bool,
    remote: bool,
    error: bool,
    dlc: int,
    data: bytes,
    t_mono_ns: int | None,
    brs: bool = False,
    esi: bool = False,
) -> bytes:
    """The ``tiremu.CanFrame`` JSON of one frame (fast path: no dict, no json module).

    ``bus`` must be a valid bus name (see :func:`can_topic`), so it needs no escaping. The
    CAN FD flags ``brs``/``esi`` are written only when set (on FD frames).
    """
    head = (
        f'{{"bus":"{bus}","id":{int(arbitration_id)},'
        f'"extended":{"true" if extended else "false"},"fd":{"true" if fd else "false"},'
        f'"remote":{"true" if remote else "false"},"error":{"true" if error else "false"},'
        f'"dlc":{int(dlc)},"data":"{data.hex()}"'
        + (',"brs":true' if fd and brs else "")
        + (',"esi":true' if fd and esi else "")
    )
    tail = "}" if t_mono_ns is None else f',"t_mono_ns":{int(t_mono_ns)}}}'
    return (head + tail).encode()


def frame_record(bus: str, msg: can.Message, t_mono_ns: int | None) -> dict[str, Any]:
    """The ``tiremu.CanFrame`` record of a python-can message received on ``bus``."""
    record: dict[str, Any] = {
        "bus": bus,
        "id": int(msg.arbitration_id),
        "extended": bool(msg.is_extended_id),
        "fd": bool(msg.is_fd),
        "remote": bool(msg.is_remote_frame),
        "error": bool(msg.is_error_frame),
        "dlc": int(msg.dlc),
        "data": bytes(msg.data).hex(),
    }
    if msg.is_fd and msg.bitrate_switch:
        record["brs"] = True
    if msg.is_fd and msg.error_state_indicator:
        record["esi"] = True
    if t_mono_ns is not None:
        record["t_mono_ns"] = int(t_mono_ns)
    return record


FRAME_FIELDS: Final = (
    ("bus", str),
    ("id", int),
    ("extended", bool),
    ("fd", bool),
    ("remote", bool),
    ("error", bool),
    ("dlc", int),
    ("data", str),
)  # the required fields of a tiremu.CanFrame and their kinds
_FRAME_TYPES: Final = tuple(kind for _, kind in FRAME_FIELDS)


def frame_from_record(
    record: Mapping[str, Any], log_time_ns: int, tx: bool = False
) -> tuple[can.Message, int | None]:
    """The python-can message and monotonic time (or ``None``) of a ``tiremu.CanFrame``.

    ``msg.timestamp`` is the wall-clock time ``log_time_ns`` in seconds and ``msg.channel``
    the bus name. Raises ``ValueError`` naming the first bad field.
    """
    if tuple(type(record.get(key)) for key, _ in FRAME_FIELDS) != _FRAME_TYPES:
        # a usual record has exactly these types (one comparison); any other: the first
        # field that is not of its kind raises (a subclass of the kind passes, as before)
        for key, kind in FRAME_FIELDS:
            value = record.get(key)
            if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
                raise ValueError(f"CanFrame field {key!r} must be {kind.__name__}, got {value!r}")
    for key in ("brs", "esi"):  # optional: absent in older recordings and classic frames
        if not isinstance(record.get(key, False), bool):
            raise ValueError(f"CanFrame field {key!r} must be bool, got {record[key]!r}")
    t_mono = record.get("t_mono_ns")
    if t_mono is not None and (not isinstance(t_mono, int) or isinstance(t_mono, bool)):
        raise ValueError(f"CanFrame field 't_mono_ns' must be int, got {t_mono!r}")
    try:
        data = bytes.fromhex(record["data"])
    except ValueError:
        raise ValueError(f"CanFrame field 'data' is not hex: {record['data']!r}") from None
    msg = can.Message(
        timestamp=log_time_ns / 1e9,
        arbitration_id=record["id"],
        is_extended_id=record["extended"],
        is_fd=record["fd"],
        bitrate_switch=record["fd"] and record.get("brs", False),
        error_state_indicator=record["fd"] and record.get("esi", False),
        is_remote_frame=record["remote"],
        is_error_frame=record["error"],
        dlc=record["dlc"],
        data=data,
        channel=record["bus"],
        is_rx=not tx,
        check=False,
    )
    return msg, t_mono


def tick_json(t_mono_ns: int, missed: int) -> bytes:
    """The ``tiremu.Tick`` JSON of one tick."""
    return f'{{"t_mono_ns":{int(t_mono_ns)},"missed":{int(missed)}}}'.encode()


def event_json(kind: EventKind, t_mono_ns: int, fields: Mapping[str, Any]) -> bytes:
    """The ``tiremu.Event`` JSON; ``fields`` must be JSON-serialisable (``TypeError`` else)."""
    return _json({"kind": str(kind), "t_mono_ns": int(t_mono_ns), **fields})


def quality_name(quality: object) -> str:
    """The quality's name from a :class:`Quality`, its code or its name."""
    if isinstance(quality, Quality):
        return quality.name
    if isinstance(quality, int) and not isinstance(quality, bool):
        return Quality(quality).name
    if isinstance(quality, str) and quality in Quality.__members__:
        return quality
    raise ValueError(f"not a quality: {quality!r}")


def recording_state(name: str) -> RecordingState:
    """The state a ``recording_state`` event names; one it does not name is STOPPED_ERROR."""
    return RecordingState.__members__.get(str(name).upper(), RecordingState.STOPPED_ERROR)


def event_level(kind: str, fields: Mapping[str, Any]) -> int:
    """The ``foxglove.Log`` level of an event: ERROR for a closed bus or a stopped
    recording, WARNING for losses, else INFO."""
    if kind == RECORDING_STATE and str(fields.get("state", "")).upper().startswith("STOPPED"):
        return LOG_ERROR
    return _EVENT_LEVELS.get(kind, LOG_INFO)


def log_json(kind: str, t_wall_ns: int, fields: Mapping[str, Any]) -> bytes:
    """The ``foxglove.Log`` JSON of an event: ``kind`` and ``key=value`` fields as message
    (values as JSON unless text: ``TypeError`` for one that is not JSON-serialisable)."""
    t = int(t_wall_ns)
    values = (v if isinstance(v, str) else json.dumps(v, allow_nan=False) for v in fields.values())
    text = " ".join([str(kind), *(f"{k}={v}" for k, v in zip(fields, values, strict=True))])
    return _json(
        {
            "timestamp": {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000},
            "level": event_level(kind, fields),
            "message": text,
            "name": "tiremu",
            "file": "",
            "line": 0,
        }
    )


def _value(v: object) -> tuple[float | None, str | None]:
    """A value field as (number or None, reserved code or None); NaN/inf is ERROR."""
    if isinstance(v, Enum):
        v = v.name
    if isinstance(v, str):
        if v.upper() not in RESERVED:
            raise ValueError(f"not a value or reserved code: {v!r}")
        return None, v.upper()
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ValueError(f"not a number: {v!r}")
    return (float(v), None) if math.isfinite(v) else (None, "ERROR")


def estimate_json(wheel: str, t_mono_ns: int, fields: Mapping[str, Any]) -> bytes:
    """The ``tiremu.Estimate`` JSON (schema version 4) of an estimate record.

    The quality may be given as enum, code or name; a value field as a number, or as a
    reserved code (``Code``, its name) or a non-finite float, which become null with the
    code in ``codes``. ``quality_code`` and ``available`` (mu is a number) are added.
    """
    record: dict[str, Any] = {"wheel": wheel, "t_mono_ns": int(t_mono_ns), **fields}
    if "quality" in record:
        name = quality_name(record["quality"])
        record["quality"] = name
        record["quality_code"] = int(Quality[name])
    codes: dict[str, str] = dict(record.get("codes") or {})
    for key in VALUE_FIELDS:
        if key in record:
            record[key], code = _value(record[key])
            if code is not None:
                codes[key] = code
    if "mu" in record:
        record["available"] = record["mu"] is not None
    if codes:
        record["codes"] = codes
    return _json(record)


def estimate_record(fields: EstimateFields) -> dict[str, Any]:
    """The estimate record of an estimate frame's content, as :func:`estimate_json` takes
    it: reserved codes by name (docs/recording-format.md, ``tiremu.Estimate``)."""

    def value(v: float | Code) -> float | str:
        return v.name if isinstance(v, Code) else v

    return {
        "mu": value(fields.mu),
        "quality": fields.quality.name,
        "mu_std": value(fields.mu_std),
        "age": value(fields.age_s),
        "slip_angle": value(fields.slip_deg),
        "lower_bound": fields.lower_bound,
    }
