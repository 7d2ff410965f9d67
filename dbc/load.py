"""The one DBC loader: every command that reads DBC files (the service config, ``decode``,
``record``, ``tare``) loads them here, strictly, into one cantools database per bus.

Invariants of the result: every (frame ID, extended) and every message name is defined
once. A message defined identically (same name, ID, layout, scaling and cycle time) in
two files is kept once; any other redefinition is a :class:`DbcError` naming both files.
cantools alone would let the later file silently replace the earlier one's message.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cantools.database.can import Database, Message


class DbcError(ValueError):
    """A DBC file that cannot be used, as one line naming the file."""


def load_dbc_files(paths: Sequence[Path]) -> Database:
    """All messages of ``paths``, in one strict database (see the module docstring)."""
    from cantools.database.can import Database

    merged = Database(strict=True)
    by_key: dict[tuple[int, bool], tuple[Path, Message]] = {}
    by_name: dict[str, tuple[Path, Message]] = {}
    for path in paths:
        for message in _load_one(path).messages:
            key = (int(message.frame_id), bool(message.is_extended_frame))
            first = by_key.get(key) or by_name.get(message.name)
            if first is not None:
                if layout(first[1]) == layout(message):
                    continue
                raise DbcError(
                    f"{path}: message {message.name} ({_ident(message)}) conflicts with "
                    f"{first[1].name} ({_ident(first[1])}) of {first[0]}"
                )
            by_key[key] = by_name[message.name] = (path, message)
            merged.messages.append(message)
    try:
        merged.refresh()
    except Exception as err:  # cantools raises several types for bad matrices
        raise DbcError(f"{', '.join(map(str, paths))}: {_one_line(err)}") from None
    return merged


def layout(message: Message) -> tuple[Any, ...]:
    """Everything decoding and the service depend on (not comments, senders or receivers)."""
    return (message.name, int(message.frame_id), message.cycle_time, frame_layout(message))


def frame_layout(message: Message) -> tuple[Any, ...]:
    """The frame's type, length and signals: what its bytes mean, whatever its name and ID."""
    signals = tuple(
        (
            s.name, s.start, s.length, s.byte_order, s.is_signed, s.is_float, s.scale,
            s.offset, s.minimum, s.maximum, s.is_multiplexer, s.multiplexer_signal,
            tuple(s.multiplexer_ids or ()),
            tuple(sorted((int(k), str(v)) for k, v in (s.choices or {}).items())),
        )
        for s in message.signals
    )  # fmt: skip
    return (
        bool(message.is_extended_frame),
        int(message.length),
        bool(getattr(message, "is_fd", False)),
        signals,
    )


def _load_one(path: Path) -> Database:
    from cantools.database.can import Database

    db = Database(strict=True)
    try:
        db.add_dbc_file(str(path))
    except OSError as err:
        raise DbcError(f"{path}: {err.strerror or err}") from None
    except RecursionError:
        raise DbcError(f"{path}: not a valid DBC: nested too deeply") from None
    except Exception as err:  # cantools raises several types for bad files
        raise DbcError(f"{path}: not a valid DBC: {_one_line(err)}") from None
    return db


def _ident(message: Message) -> str:
    kind = "extended" if message.is_extended_frame else "standard"
    return f"{kind} ID {message.frame_id:#x}"


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    return text[:300]
