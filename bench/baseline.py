"""The reference users compare decoding with: python-can's LogReader and cantools per frame."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import cantools


def per_frame_decoder(dbcs: Iterable[str]) -> Callable[[Any], tuple[str, dict[str, Any]] | None]:
    """A function giving (message name, values) of one python-can message, or None for error
    and remote frames, unknown IDs and frames cantools cannot decode (too short, or a
    multiplexer value that selects nothing)."""
    db = cantools.database.Database()
    for p in dbcs:
        db.add_dbc_file(str(p))
    by_id = {(m.frame_id, m.is_extended_frame): m for m in db.messages}

    def decode(msg: Any) -> tuple[str, dict[str, Any]] | None:
        if msg.is_error_frame or msg.is_remote_frame:
            return None
        m = by_id.get((msg.arbitration_id, msg.is_extended_id))
        if m is None:
            return None
        try:
            return m.name, m.decode(msg.data, decode_choices=False)
        except Exception:
            return None

    return decode
