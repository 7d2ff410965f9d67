"""DBC-decoded signals of single frames, as the ``/decoded/<message>`` topics hold them
(docs/recording-format.md): used by ``tiremu record --dbc`` and the monitor's Foxglove view.

A signal holding a reserved raw code (docs/can-interface.md section 2; the rule of
:class:`replay.decode.SignalSpec`, as ``tiremu decode`` applies it) has no number: its
value is ``None`` and the code's ``VAL_`` text is in the codes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import can

from tiremu.daemon import mcap_format as fmt
from tiremu.dbc.load import DbcError, load_dbc_files
from tiremu.dbc.signals import SignalSpec

__all__ = ["DbcDecoder"]


def _signal_schema(sig: Any) -> dict[str, Any]:
    """A signal's JSON Schema property: its comment, unit and DBC range as description."""
    parts = [str(sig.comment)] if getattr(sig, "comment", None) else []
    if sig.unit:
        parts.append(f"unit {sig.unit}")
    if sig.minimum is not None or sig.maximum is not None:
        parts.append(f"DBC range [{sig.minimum}, {sig.maximum}] (not checked)")
    return {"description": "; ".join(parts)} if parts else {}


class DbcDecoder:
    """Frame -> ``(topic, values)`` for the messages of DBC files, with their JSON Schemas.

    The files are loaded by :func:`dbc.load.load_dbc_files`; a bad file, or two messages
    whose names give the same topic, raise :class:`dbc.load.DbcError`.
    """

    def __init__(self, paths: Sequence[Path]) -> None:
        self.messages: dict[tuple[int, bool], tuple[Any, str]] = {}
        self.reserved: dict[str, dict[str, dict[int, str]]] = {}  # topic -> signal -> code -> text
        self.channels: dict[str, tuple[str, bytes]] = {}  # topic -> (schema name, JSON Schema)
        self.undecodable = 0
        db = load_dbc_files(paths)
        names = ", ".join(p.name for p in paths)
        for message in db.messages:
            key = (int(message.frame_id), bool(message.is_extended_frame))
            topic = fmt.decoded_topic(message.name)
            if topic in self.channels:
                raise DbcError(
                    f"{names}: message {message.name} and another have the topic {topic}"
                )
            self.messages[key] = (message, topic)
            specs = [SignalSpec.from_cantools(sig) for sig in message.signals]
            reserved = {spec.name: dict(spec.choices) for spec in specs if spec.reserved}
            if reserved:
                self.reserved[topic] = reserved
            ident = f"0x{message.frame_id:X}{' (extended)' if message.is_extended_frame else ''}"
            self.channels[topic] = (
                fmt.decoded_schema_name(topic),
                fmt.decoded_schema(
                    topic,
                    f"DBC message {message.name}, ID {ident}, from {names}",
                    {sig.name: _signal_schema(sig) for sig in message.signals},
                ),
            )

    def decode(
        self, msg: can.Message
    ) -> tuple[str, dict[str, float | None], dict[str, str]] | None:
        """The topic, physical values and reserved codes (signal -> ``VAL_`` text) of
        ``msg``; ``None`` if no DBC message (or bad length)."""
        if msg.is_error_frame or msg.is_remote_frame:
            return None
        found = self.messages.get((msg.arbitration_id, bool(msg.is_extended_id)))
        if found is None:
            return None
        message, topic = found
        data = bytes(msg.data)
        try:
            scaled = message.decode(data, decode_choices=False, scaling=True)
            reserved = self.reserved.get(topic)
            raw = message.decode(data, decode_choices=False, scaling=False) if reserved else {}
        except Exception:
            self.undecodable += 1
            return None
        values: dict[str, float | None] = {k: float(v) for k, v in scaled.items()}
        codes: dict[str, str] = {}
        for name, texts in (reserved or {}).items():
            text = texts.get(int(raw[name])) if name in raw else None
            if text is not None:
                values[name] = None
                codes[name] = text
        return topic, values, codes
