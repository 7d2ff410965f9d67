"""The monitor's Foxglove live view: what it reads, served over the Foxglove WebSocket protocol.

One :class:`FoxgloveLive` per monitor, on the official ``foxglove-sdk`` server (its own
context, so two never share channels). The topics and schemas are those of the MCAP
recordings (:mod:`daemon.mcap_format`, docs/recording-format.md), so a layout saved against
a recording works live: ``/can/<bus>`` (inputs received) and ``/can/<bus>/tx`` (tiremu's
estimate and status frames), ``/tiremu/estimate/<wheel>``, and ``/decoded/<message>`` as
``tiremu record --decode`` writes them. Live only: ``/tiremu/status`` (the status frame
decoded) and ``/tiremu/inputs`` (each input's rate, age and state). Messages are JSON;
``log_time`` is the wall-clock time, ``t_mono_ns`` the monitor's receive time.
"""

from __future__ import annotations

import json
import time
from typing import TYPE_CHECKING, Any, Final

import foxglove

from tiremu.daemon import mcap_format as fmt
from tiremu.replay.decoded import DbcDecoder

if TYPE_CHECKING:
    import can

    from tiremu.daemon.config import ServiceConfig
    from tiremu.replay.monitor import Monitor, Snapshot

DEFAULT_HOST: Final = "127.0.0.1"
STATUS_TOPIC: Final = "/tiremu/status"
INPUTS_TOPIC: Final = "/tiremu/inputs"

STATUS_SCHEMA: Final[dict[str, Any]] = {
    "title": "tiremu.Status",
    "description": "The status frame decoded (both pages, the latest of each; live only).",
    "type": "object",
    "properties": {
        "service": {"type": ["string", "null"]},
        "recording": {"type": ["string", "null"]},
        "buses": {"type": "object", "additionalProperties": {"type": "string"}},
        "gates": {"type": "object", "additionalProperties": {"type": "string"}},
        "rejected": {"type": ["integer", "null"]},
        "missed": {"type": ["integer", "null"]},
        "e2e": {"type": "object", "additionalProperties": {"type": "integer"}},
    },
}
INPUTS_SCHEMA: Final[dict[str, Any]] = {
    "title": "tiremu.Inputs",
    "description": "Each configured input's measured rate, age and state (live only).",
    "type": "object",
    "properties": {
        "inputs": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "name": {"type": "string"},
                    "id": {"type": "integer"},
                    "rate_hz": {"type": "number"},
                    "expected_hz": {"type": "number"},
                    "age_s": {"type": ["number", "null"]},
                    "state": {"type": "string", "enum": ["OK", "SLOW", "MISSING", "NEVER"]},
                },
            },
        }
    },
}


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); the host defaults to 127.0.0.1, port 0 is any free."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]") if sep else DEFAULT_HOST
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"expected [HOST:]PORT with a port 0..65535, got {text!r}")
    return host or DEFAULT_HOST, int(port)


class FoxgloveLive:
    """A Foxglove WebSocket server fed by the monitor loop (:meth:`frame`, :meth:`snapshot`)."""

    def __init__(self, config: ServiceConfig, monitor: Monitor, bus: str, host: str, port: int):
        self._monitor = monitor
        self._bus = fmt.can_topic(bus).removeprefix(fmt.CAN_PREFIX)
        self._context = foxglove.Context()
        self._server = foxglove.start_server(
            name="tiremu monitor", host=host, port=port, context=self._context
        )
        self._channels: dict[str, foxglove.Channel] = {}
        files = config.buses[config.output_bus].dbc_files
        self._decoder = DbcDecoder(files) if files else None
        self._states: dict[str, str] = {}  # last quality per wheel, "service": service state
        self._advertise(config)

    def _advertise(self, config: ServiceConfig) -> None:
        """Every channel this configuration can fill, at once (a client sees them all)."""
        frame, est = fmt.CAN_FRAME_SCHEMA_NAME, fmt.ESTIMATE_SCHEMA_NAME
        for tx in (False, True):
            self._channel(fmt.can_topic(self._bus, tx=tx), frame, fmt.schema_bytes(frame))
        for w in config.wheels:
            self._channel(fmt.estimate_topic(w.position), est, fmt.schema_bytes(est))
        decoder = self._decoder
        if decoder is not None:
            for i in (i for w in config.wheels for i in w.inputs):
                found = decoder.messages.get((i.frame_id, i.extended))
                if found is not None:
                    topic = found[1]
                    self._channel(topic, *decoder.channels[topic])
        self._channel(fmt.LOG_TOPIC, fmt.LOG_SCHEMA_NAME, fmt.schema_bytes(fmt.LOG_SCHEMA_NAME))
        self._channel(STATUS_TOPIC, "tiremu.Status", _schema(STATUS_SCHEMA))
        self._channel(INPUTS_TOPIC, "tiremu.Inputs", _schema(INPUTS_SCHEMA))

    def has_subscribers(self, topic: str) -> bool:
        """A client subscribed to ``topic``."""
        channel = self._channels.get(topic)
        return channel is not None and bool(channel.has_sinks())

    def _change(self, key: str, value: str, kind: str, **fields: Any) -> None:
        """A ``foxglove.Log`` on ``/tiremu/log`` when ``key``'s value changes."""
        before = self._states.get(key)
        if before == value:
            return
        self._states[key] = value
        data = fmt.log_json(kind, time.time_ns(), {**fields, "from": before, "to": value})
        self._channels[fmt.LOG_TOPIC].log(data, log_time=time.time_ns())

    @property
    def port(self) -> int:
        """The port the server listens on (the one chosen when 0 was asked for)."""
        return int(self._server.port)

    def _channel(self, topic: str, name: str, schema: bytes) -> foxglove.Channel:
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channels[topic] = foxglove.Channel(
                topic,
                schema=foxglove.Schema(name=name, encoding=fmt.SCHEMA_ENCODING, data=schema),
                message_encoding=fmt.MESSAGE_ENCODING,
                context=self._context,
            )
        return channel

    def _log(self, topic: str, name: str, schema: bytes, data: bytes) -> None:
        self._channel(topic, name, schema).log(data, log_time=time.time_ns())

    def frame(self, t: float, msg: can.Message, kind: str | None) -> None:
        """Publish one frame the monitor was fed (``kind`` is what ``Monitor.feed`` said)."""
        t_ns = round(t * 1e9)
        tx = kind in ("estimate", "status")
        topic = fmt.can_topic(self._bus, tx=tx)
        raw = fmt.frame_json(*fmt.frame_fields(self._bus, msg, t_ns))
        name = fmt.CAN_FRAME_SCHEMA_NAME
        self._log(topic, name, fmt.schema_bytes(name), raw)
        if kind == "estimate" and self._monitor.last_estimate is not None:
            wheel, fields = self._monitor.last_estimate
            name = fmt.ESTIMATE_SCHEMA_NAME
            data = fmt.estimate_json(wheel, t_ns, fields)
            self._log(fmt.estimate_topic(wheel), name, fmt.schema_bytes(name), data)
            self._change(wheel, str(fields["quality"]), "quality", wheel=wheel)
        elif kind == "status":
            s = self._monitor.status_view(t)
            if s.service is not None:
                self._change("service", s.service, "service_state")
            record = {k: v for k, v in vars(s).items() if k != "age_s"}
            self._log(STATUS_TOPIC, "tiremu.Status", _schema(STATUS_SCHEMA), _json(record))
        elif kind == "input" and self._decoder is not None:
            decoded = self._decoder.decode(msg)
            if decoded is not None:
                topic, values, codes = decoded
                data = fmt.decoded_json(self._bus, t_ns, values, codes)
                self._log(topic, *self._decoder.channels[topic], data)

    def snapshot(self, snap: Snapshot) -> None:
        """Publish the inputs' health at one monitor interval."""
        inputs = [
            {
                "name": i.name,
                "id": i.frame_id,
                "rate_hz": i.rate_hz,
                "expected_hz": i.expected_hz,
                "age_s": i.age_s,
                "state": i.state,
            }
            for i in snap.inputs
        ]
        data = _json({"inputs": inputs})
        self._log(INPUTS_TOPIC, "tiremu.Inputs", _schema(INPUTS_SCHEMA), data)

    def close(self) -> None:
        """Stop the server (idempotent)."""
        self._server.stop()


def _schema(schema: dict[str, Any]) -> bytes:
    return json.dumps(schema, sort_keys=True, separators=(",", ":")).encode()


def _json(record: dict[str, Any]) -> bytes:
    return json.dumps(record, separators=(",", ":"), allow_nan=False).encode()
