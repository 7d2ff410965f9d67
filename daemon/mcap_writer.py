"""The one writer of tiremu's MCAP files (docs/recording-format.md): every command that
writes MCAP (the service's recorder, ``record``, ``decode``, ``estimate``, log conversion,
``recover``) writes through :class:`McapWriter`.

It writes JSON messages by topic: a channel is registered the first time its topic is
written, with the schema :func:`daemon.mcap_format.schema_name_for_topic` names, or the
one given for it (the hooks: ``channels`` at construction, or :meth:`McapWriter.channel`;
the decoded-signal topics come so). Each channel is also named in a ``tiremu.channel``
metadata record outside the chunks, so a reader of a damaged file still knows it. The
``tiremu`` metadata record (:func:`daemon.mcap_format.header_metadata`) comes first.
Segment files and their names are the caller's (:class:`daemon.recording.Recorder` has
a namer for them).
"""

from __future__ import annotations

import hashlib
import mimetypes
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Final, Literal

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from tiremu.common.version import __version__
from tiremu.daemon import mcap_format as fmt

__all__ = ["AttachmentFile", "Compression", "McapWriter"]

Compression = Literal["zstd", "lz4", "none"]
COMPRESSION: Final[dict[str, CompressionType]] = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
LIBRARY: Final = f"tiremu/{__version__} {LIBRARY_IDENTIFIER}"
_SEQ_MASK: Final = 0xFFFFFFFF  # MCAP's sequence field is 32 bits


@dataclass(frozen=True)
class AttachmentFile:
    """A file attached to a recording (config, DBC, calibration), read once."""

    name: str
    media_type: str
    data: bytes
    sha256: str
    create_time_ns: int

    @classmethod
    def read(cls, path: str | os.PathLike[str]) -> AttachmentFile:
        """Read ``path``; a missing or unreadable file raises ``OSError`` naming it."""
        p = Path(path)
        data = p.read_bytes()
        media_type = {
            ".dbc": "text/plain",
            ".toml": "application/toml",
            ".json": "application/json",
            ".yaml": "application/yaml",
            ".yml": "application/yaml",
        }.get(p.suffix.lower()) or mimetypes.guess_type(p.name)[0]
        return cls(
            name=p.name,
            media_type=media_type or "application/octet-stream",
            data=data,
            sha256=hashlib.sha256(data).hexdigest(),
            create_time_ns=p.stat().st_mtime_ns,
        )


class McapWriter:
    """One MCAP file in tiremu's format, written to ``stream`` until :meth:`finish`.

    ``header`` is the ``tiremu`` metadata record (``None``: none, as ``recover`` copies
    the source's); ``channels`` maps extra topics to their ``(schema name, JSON Schema
    bytes)``. ``schemas`` are registered at once (the others when first used).
    """

    def __init__(
        self,
        stream: IO[Any],
        *,
        header: Mapping[str, str] | None,
        channels: Mapping[str, tuple[str, bytes]] | None = None,
        schemas: Iterable[str] = (),
        compression: Compression = "zstd",
        chunk_size: int = 256 * 1024,
        library: str = LIBRARY,
    ) -> None:
        self._writer = Writer(stream, chunk_size=chunk_size, compression=COMPRESSION[compression])
        self._writer.start(profile="", library=library)
        self._extra: dict[str, tuple[str, bytes]] = dict(channels or {})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        for name in schemas:
            self.schema(name)
        if header is not None:
            self._writer.add_metadata("tiremu", dict(header))

    def schema(
        self, name: str, data: bytes | None = None, encoding: str = fmt.SCHEMA_ENCODING
    ) -> int:
        """The id of schema ``name`` (one of :data:`daemon.mcap_format.SCHEMAS` unless
        ``data`` is given), registered the first time."""
        schema_id = self._schemas.get(name)
        if schema_id is None:
            body = fmt.schema_bytes(name) if data is None else data
            schema_id = self._schemas[name] = self._writer.register_schema(name, encoding, body)
        return schema_id

    def channel(
        self,
        topic: str,
        schema: tuple[str, bytes] | None = None,
        *,
        schema_encoding: str = fmt.SCHEMA_ENCODING,
        message_encoding: str = fmt.MESSAGE_ENCODING,
        metadata: Mapping[str, str] | None = None,
    ) -> int:
        """The id of ``topic``'s channel, registered the first time: with ``schema`` (name
        and data), else the one given at construction, else the topic's tiremu schema
        (none, id 0, for a topic that has none). ``/can/`` channels get the metadata
        ``bus`` and ``direction`` unless ``metadata`` is given."""
        channel_id = self._channels.get(topic)
        if channel_id is not None:
            return channel_id
        given = schema or self._extra.get(topic)
        name: str | None
        if given is not None:
            name, schema_id = given[0], self.schema(*given, schema_encoding)
        else:
            try:
                name = fmt.schema_name_for_topic(topic)
            except ValueError:
                name, schema_id = None, 0
            else:
                schema_id = self.schema(name)
        if metadata is None:
            parsed = fmt.parse_can_topic(topic)
            metadata = {}
            if parsed is not None:
                metadata = {"bus": parsed[0], "direction": "tx" if parsed[1] else "rx"}
        channel_id = self._channels[topic] = self._writer.register_channel(
            topic, message_encoding, schema_id, dict(metadata)
        )
        named = {"id": str(channel_id), "topic": topic}
        if name is not None:
            named["schema"] = name
        self._writer.add_metadata("tiremu.channel", named)
        return channel_id

    def message(
        self, topic: str, log_time: int, data: bytes, sequence: int, publish_time: int | None = None
    ) -> None:
        """Write one message on ``topic`` (``publish_time`` defaults to ``log_time``)."""
        channel_id = self._channels.get(topic)
        if channel_id is None:
            channel_id = self.channel(topic)
        published = log_time if publish_time is None else publish_time
        self._writer.add_message(channel_id, log_time, data, published, sequence & _SEQ_MASK)

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write a metadata record."""
        self._writer.add_metadata(name, dict(data))

    def attach(
        self, name: str, media_type: str, data: bytes, create_time: int, log_time: int
    ) -> None:
        """Write an attachment."""
        self._writer.add_attachment(
            create_time=create_time, log_time=log_time, name=name, media_type=media_type, data=data
        )

    def flush(self) -> None:
        """Write out the current chunk."""
        self._writer.flush()  # type: ignore[no-untyped-call]

    def finish(self) -> None:
        """Write the summary and the footer (the stream stays open)."""
        self._writer.finish()  # type: ignore[no-untyped-call]
