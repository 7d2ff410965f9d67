"""The raw-frame recording format (can-interface.md section 7), shared by every tool.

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
- ``/tiremu/estimate/<wheel>``: the decoded estimate frame (``tiremu.Estimate``).
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from typing import Any, Final

import can

from dbc.quality import Quality

FORMAT_VERSION: Final = "tiremu-mcap/1"
MESSAGE_ENCODING: Final = "json"
SCHEMA_ENCODING: Final = "jsonschema"

CAN_PREFIX: Final = "/can/"
TX_SUFFIX: Final = "/tx"
TICK_TOPIC: Final = "/tiremu/tick"
EVENTS_TOPIC: Final = "/tiremu/events"
ESTIMATE_PREFIX: Final = "/tiremu/estimate/"

CAN_FRAME_SCHEMA_NAME: Final = "tiremu.CanFrame"
TICK_SCHEMA_NAME: Final = "tiremu.Tick"
EVENT_SCHEMA_NAME: Final = "tiremu.Event"
ESTIMATE_SCHEMA_NAME: Final = "tiremu.Estimate"

WHEELS: Final = ("FL", "FR", "RL", "RR")
_NAME_RE: Final = re.compile(r"[A-Za-z0-9_.-]+")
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
            "description": "e.g. start, bus_state, send_failed, recording_dropped",
        },
        "t_mono_ns": {**_UINT64, "description": "monotonic time of the event, ns"},
    },
    "required": ["kind", "t_mono_ns"],
    "additionalProperties": True,
}

_OPT_NUMBER: Final[dict[str, Any]] = {
    "oneOf": [{"type": "number"}, {"enum": ["NOT_AVAILABLE", "ERROR"]}],
}

ESTIMATE_SCHEMA: Final[dict[str, Any]] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": ESTIMATE_SCHEMA_NAME,
    "description": (
        "The decoded estimate frame of one wheel; a field holding a reserved raw code "
        "is the string NOT_AVAILABLE or ERROR."
    ),
    "type": "object",
    "properties": {
        "wheel": {"type": "string", "enum": list(WHEELS)},
        "t_mono_ns": {**_UINT64, "description": "monotonic time of the tick that sent it, ns"},
        "mu": {**_OPT_NUMBER, "description": "friction potential"},
        "quality": {"type": "string", "enum": [q.name for q in Quality]},
        "mu_std": {**_OPT_NUMBER, "description": "standard deviation of mu"},
        "age": {**_OPT_NUMBER, "description": "age of the information in mu, s"},
        "slip_angle": {**_OPT_NUMBER, "description": "filtered slip angle, deg (ISO 8855)"},
        "lower_bound": {"type": "boolean", "description": "mu came from full sliding"},
    },
    "required": [
        "wheel",
        "t_mono_ns",
        "mu",
        "quality",
        "mu_std",
        "age",
        "slip_angle",
        "lower_bound",
    ],
    "additionalProperties": True,
}

SCHEMAS: Final[dict[str, dict[str, Any]]] = {
    CAN_FRAME_SCHEMA_NAME: CAN_FRAME_SCHEMA,
    TICK_SCHEMA_NAME: TICK_SCHEMA,
    EVENT_SCHEMA_NAME: EVENT_SCHEMA,
    ESTIMATE_SCHEMA_NAME: ESTIMATE_SCHEMA,
}


def schema_bytes(name: str) -> bytes:
    """The JSON Schema ``name`` as the bytes stored in the MCAP Schema record."""
    return json.dumps(SCHEMAS[name], sort_keys=True, separators=(",", ":")).encode()


def _check_name(kind: str, name: str) -> str:
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        raise ValueError(f"{kind} name must match [A-Za-z0-9_.-]+, got {name!r}")
    return name


def can_topic(bus: str, tx: bool = False) -> str:
    """Topic of the frames received (``tx=False``) or sent on ``bus``."""
    return CAN_PREFIX + _check_name("bus", bus) + (TX_SUFFIX if tx else "")


def estimate_topic(wheel: str) -> str:
    """Topic of the decoded estimate frames of ``wheel`` (FL, FR, RL or RR)."""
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
    return (bus, tx) if _NAME_RE.fullmatch(bus) else None


def schema_name_for_topic(topic: str) -> str:
    """Name of the schema that the channel ``topic`` uses."""
    if topic.startswith(CAN_PREFIX):
        return CAN_FRAME_SCHEMA_NAME
    if topic == TICK_TOPIC:
        return TICK_SCHEMA_NAME
    if topic == EVENTS_TOPIC:
        return EVENT_SCHEMA_NAME
    if topic.startswith(ESTIMATE_PREFIX):
        return ESTIMATE_SCHEMA_NAME
    raise ValueError(f"not a tiremu topic: {topic!r}")


def _json(obj: Mapping[str, Any]) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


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
) -> bytes:
    """The ``tiremu.CanFrame`` JSON of one frame (fast path: no dict, no json module).

    ``bus`` must be a valid bus name (see :func:`can_topic`), so it needs no escaping.
    """
    head = (
        f'{{"bus":"{bus}","id":{int(arbitration_id)},'
        f'"extended":{"true" if extended else "false"},"fd":{"true" if fd else "false"},'
        f'"remote":{"true" if remote else "false"},"error":{"true" if error else "false"},'
        f'"dlc":{int(dlc)},"data":"{data.hex()}"'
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
    if t_mono_ns is not None:
        record["t_mono_ns"] = int(t_mono_ns)
    return record


def frame_from_record(
    record: Mapping[str, Any], log_time_ns: int, tx: bool = False
) -> tuple[can.Message, int | None]:
    """The python-can message and monotonic time (or ``None``) of a ``tiremu.CanFrame``.

    ``msg.timestamp`` is the wall-clock time ``log_time_ns`` in seconds and ``msg.channel``
    the bus name. Raises ``ValueError`` naming the first bad field.
    """
    for key, kind in (
        ("bus", str),
        ("id", int),
        ("extended", bool),
        ("fd", bool),
        ("remote", bool),
        ("error", bool),
        ("dlc", int),
        ("data", str),
    ):
        value = record.get(key)
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise ValueError(f"CanFrame field {key!r} must be {kind.__name__}, got {value!r}")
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


def event_json(kind: str, t_mono_ns: int, fields: Mapping[str, Any]) -> bytes:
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


def estimate_json(wheel: str, t_mono_ns: int, fields: Mapping[str, Any]) -> bytes:
    """The ``tiremu.Estimate`` JSON; the quality may be given as enum, code or name."""
    record: dict[str, Any] = {"wheel": wheel, "t_mono_ns": int(t_mono_ns), **fields}
    if "quality" in record:
        record["quality"] = quality_name(record["quality"])
    return _json(record)
