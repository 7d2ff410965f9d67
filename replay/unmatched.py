"""What a command's mappings, DBC or config expected and a log did not have.

``estimate``, ``decode`` and ``replay`` warn when their channel mappings, DBC messages or
the config's required inputs matched no frame of the log, naming what they expected (e.g.
``WFT_F_FR 0x101``) and what the log has most. With ``--strict`` the warning also makes
the exit status ``NO_MATCH``; without it the command exits as it would have.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Final

from tiremu.common.exit_codes import NO_MATCH

if TYPE_CHECKING:
    from tiremu.daemon.config import ServiceConfig

SHOWN: Final = 5
"""How many of the log's most frequent IDs or channels a warning lists."""


def add_strict_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """``--strict``: exit status NO_MATCH when ``what`` matched nothing in the log."""
    parser.add_argument(
        "--strict",
        action="store_true",
        help=f"exit status {NO_MATCH} (not 0) when {what} matched no frame of the log "
        "(the warning comes either way)",
    )


def frame_id(ident: int, extended: bool = False) -> str:
    """``0x101``; an extended ID has eight digits (``0x00000101``)."""
    return f"{ident:#010x}" if extended else f"{ident:#x}"


def most_frequent(counts: Mapping[tuple[int, bool], int], n: int = SHOWN) -> str:
    """The log's ``n`` most frequent (ID, extended), with their frame counts."""
    if not counts:
        return "none (no frames)"
    top = Counter(counts).most_common(n)
    more = f", and {len(counts) - n} more" if len(counts) > n else ""
    return ", ".join(f"{frame_id(i, x)} ({_frames(c)})" for (i, x), c in top) + more


def missing_inputs(config: ServiceConfig, counts: Mapping[tuple[str, int, bool], int]) -> list[str]:
    """The config's required inputs that no frame matched, as ``WFT_F_FR 0x101 on meas``;
    ``counts`` are frames by (bus, ID, extended) as the core saw them."""
    return [
        f"{i.message} {frame_id(i.frame_id, i.extended)} on {i.bus}"
        for w in config.wheels
        for i in w.inputs
        if i.required and not counts.get((i.bus, i.frame_id, i.extended))
    ]


def frames_by_bus(
    config: ServiceConfig, frames: Iterable[tuple[str | None, int, bool]]
) -> Counter[tuple[str, int, bool]]:
    """Frames by (bus, ID, extended) from (log channel, ID, extended), with the offline
    core's channel rule: a channel that names a configured bus goes there, any other to
    the first bus (replay.offline)."""
    first = next(iter(config.buses))
    return Counter((ch if ch in config.buses else first, i, x) for ch, i, x in frames)


def no_dbc_message(
    log: object,
    messages: Sequence[tuple[str, int, bool]],
    counts: Mapping[tuple[int, bool], int],
) -> str:
    """The warning for a log none of whose frames has the ID of one of ``messages``
    ((name, ID, extended) of the DBC); ``counts``: the log's frames by (ID, extended)."""
    names = [f"{name} {frame_id(i, x)}" for name, i, x in messages[:SHOWN]]
    more = f" and {len(messages) - SHOWN} more" if len(messages) > SHOWN else ""
    return (
        f"{log}: no frame has the ID of a DBC message ({', '.join(names)}{more}); "
        f"the log's most frequent IDs: {most_frequent(counts)}"
    )


def unmatched_mappings(mapping: Mapping[str, str], channels: Mapping[str | None, int]) -> list[str]:
    """The ``LOGCH=BUS`` mappings whose log channel had no frame."""
    return [f"{src}={dst}" for src, dst in mapping.items() if not channels.get(src)]


def channel_list(channels: Mapping[str | None, int], n: int = SHOWN) -> str:
    """The log's ``n`` busiest channels with their frame counts."""
    named = Counter({ch: c for ch, c in channels.items() if ch is not None})
    if not named:
        return "none named" if channels else "none (no frames)"
    top = named.most_common(n)
    more = f", and {len(named) - n} more" if len(named) > n else ""
    return ", ".join(f"{ch} ({_frames(c)})" for ch, c in top) + more


def _frames(n: int) -> str:
    return f"{n:,} frame" if n == 1 else f"{n:,} frames"


def report(command: str, problems: Sequence[str], strict: bool) -> int | None:
    """Print each problem as a warning; ``NO_MATCH`` if there are any and ``strict``,
    else ``None`` (the command's own status stands)."""
    for line in problems:
        print(f"tiremu {command}: warning: {line}", file=sys.stderr)
    return NO_MATCH if problems and strict else None
