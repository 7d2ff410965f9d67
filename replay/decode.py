"""Vectorised DBC decoding of whole logs (the engine of ``tiremu decode``).

Frames (:class:`replay.io.FrameArray`) are grouped by (ID, extended flag); the payloads
of a group are viewed as little- and big-endian unsigned 64-bit integers, and every signal
is one shift and mask (a window of nine bytes for signals of longer frames), two's
complement sign extension, an IEEE float view for float signals, then ``raw * scale +
offset``: the same arithmetic as cantools' ``decode(..., decode_choices=False)``, which
the tests check signal by signal.

- Reserved raw codes (docs/can-interface.md section 2): a signal whose ``VAL_`` table
  names only codes of :func:`dbc.quality.reserved_codes` (NOT_AVAILABLE, ERROR) is a
  physical signal; where its raw value is such a code there is no number: the value is
  NaN and :attr:`MessageTable.null` marks the row (the ``VAL_`` text is in
  :meth:`MessageTable.label_codes`). Enumerations (other ``VAL_`` tables) keep their codes
  as values. Genuine NaN float values stay NaN without a null mark. The decoder does not
  range-check.
- A multiplexed signal is decoded only in rows whose multiplexer (and its multiplexer,
  for nested multiplexing) selects it (:attr:`MessageTable.present`); elsewhere its value
  is NaN. Rows with a multiplexer value that selects nothing keep the unmultiplexed
  signals (cantools raises DecodeError on them).
- Signals longer than 53 bits are scaled with Python integers (exact, like cantools; slow).
- Frames shorter than the DBC length are counted as bad length and not decoded (longer
  ones are decoded, as cantools does); so are frames of the other kind than the
  message (a CAN FD frame for a classic message, or the reverse). Error and remote
  frames and unknown IDs (a standard ID above 0x7FF among them) are counted.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiremu.dbc.signals import SignalSpec
from tiremu.replay.io import FrameArray

__all__ = [
    "DecodeResult",
    "Decoder",
    "MessageTable",
]


def _reserved(raw: NDArray[np.uint64], spec: SignalSpec) -> NDArray[np.bool_]:
    """Rows whose raw value is one of ``spec.reserved``: the highest raw values, so one
    comparison when the highest is among them."""
    top = spec.reserved[-1] == (1 << spec.length) - 1  # else only all ones - 1
    codes: NDArray[np.bool_] = (
        raw >= np.uint64(spec.reserved[0]) if top else raw == np.uint64(spec.reserved[0])
    )
    return codes


@dataclass
class MessageTable:
    """Decoded rows of one message: frame times, channels and one column per signal."""

    name: str
    frame_id: int
    extended: bool
    t: NDArray[np.float64]
    channel: NDArray[np.uint16]
    columns: dict[str, NDArray[np.float64]]
    units: dict[str, str] = field(default_factory=dict)
    row: NDArray[np.int64] = field(default_factory=lambda: np.empty(0, np.int64))
    # multiplexed signals: the rows whose multiplexer selects the signal
    present: dict[str, NDArray[np.bool_]] = field(default_factory=dict)
    # signals with a reserved code in some row: those rows (no number there)
    null: dict[str, NDArray[np.bool_]] = field(default_factory=dict)
    # signals with a VAL_ table: the raw codes of every row, and the table
    raw: dict[str, NDArray[np.uint64]] = field(default_factory=dict)
    choices: dict[str, dict[int, str]] = field(default_factory=dict)
    t_mono: NDArray[np.int64] | None = None  # a recording's monotonic receive times [ns]

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def values(self, name: str) -> int:
        """Rows that have signal ``name`` (its multiplexer selects it)."""
        sel = self.present.get(name)
        return len(self) if sel is None else int(np.count_nonzero(sel))

    def label_codes(self, name: str, texts: dict[str, int]) -> NDArray[np.int32] | None:
        """Per row, the index in ``texts`` (added to as needed) of the ``VAL_`` text of the
        row's raw code; -1 where the code has none. None for a signal without a table."""
        table = self.choices.get(name)
        if not table:
            return None
        raw = self.raw[name]
        out = np.full(raw.shape[0], -1, np.int32)
        for code, text in table.items():
            out[raw == np.uint64(code)] = texts.setdefault(text, len(texts))
        return out


@dataclass
class DecodeResult:
    """What decoding a log produced and passed over."""

    tables: list[MessageTable]
    channels: tuple[str, ...]
    frames: int = 0  # frames looked at
    decoded: int = 0  # frames decoded
    unknown: dict[tuple[int, bool], int] = field(default_factory=dict)
    error_frames: int = 0
    remote_frames: int = 0
    bad_length: dict[str, int] = field(default_factory=dict)
    wrong_kind: dict[str, int] = field(default_factory=dict)  # FD frame, classic message

    counted_values: int = 0  # values of absorbed results (their tables dropped)
    counted_messages: set[str] = field(default_factory=set)

    counted_nulls: int = 0
    first_t: float | None = None  # the first frame's timestamp [s]
    last_t: float | None = None  # the latest frame timestamp [s]

    @property
    def values(self) -> int:
        """Number of signal values (rows of the long table, nulls and NaN floats included)."""
        return self.counted_values + sum(t.values(c) for t in self.tables for c in t.columns)

    @property
    def nulls(self) -> int:
        """Values that are a reserved raw code (no number)."""
        return self.counted_nulls + sum(
            int(np.count_nonzero(m)) for t in self.tables for m in t.null.values()
        )

    def absorb(self, other: DecodeResult) -> None:
        """Add the counts of ``other`` (a later batch of the log) but not its tables."""
        self.frames += other.frames
        self.decoded += other.decoded
        self.error_frames += other.error_frames
        self.remote_frames += other.remote_frames
        for k, v in other.unknown.items():
            self.unknown[k] = self.unknown.get(k, 0) + v
        for name, v in other.bad_length.items():
            self.bad_length[name] = self.bad_length.get(name, 0) + v
        for name, v in other.wrong_kind.items():
            self.wrong_kind[name] = self.wrong_kind.get(name, 0) + v
        self.counted_values += other.values
        self.counted_nulls += other.nulls
        if self.first_t is None:
            self.first_t = other.first_t
        if other.last_t is not None:
            self.last_t = max(other.last_t, self.last_t or other.last_t)
        self.counted_messages |= {t.name for t in other.tables} | other.counted_messages

    def summary(self) -> str:
        """One line for stderr: decoded, unknown, error, remote and bad-length counts."""
        messages = len(self.counted_messages | {t.name for t in self.tables})
        parts = [f"decoded {self.decoded} of {self.frames} frames into {messages} messages"]
        parts.append(f"{self.nulls} values NOT_AVAILABLE or ERROR (no number)")
        unknown = sum(self.unknown.values())
        parts.append(f"{unknown} frames with unknown IDs ({len(self.unknown)} distinct)")
        parts.append(f"{self.error_frames} error frames")
        parts.append(f"{self.remote_frames} remote frames")
        bad = sum(self.bad_length.values())
        detail = ", ".join(f"{k} {v}" for k, v in sorted(self.bad_length.items()))
        parts.append(f"{bad} too short for the DBC" + (f" ({detail})" if detail else ""))
        if self.wrong_kind:
            detail = ", ".join(f"{k} {v}" for k, v in sorted(self.wrong_kind.items()))
            n = sum(self.wrong_kind.values())
            parts.append(f"{n} CAN FD frames of classic messages or the reverse ({detail})")
        return "; ".join(parts)


@dataclass
class _Plan:
    name: str
    frame_id: int
    extended: bool
    length: int
    fd: bool
    signals: list[SignalSpec]
    wanted: set[str]
    big_endian: bool  # some signal is big endian (Motorola)
    in_word: bool  # every signal lies in the first 8 bytes


class Decoder:
    """Decodes :class:`FrameArray` objects with the messages of cantools databases.

    ``signals``: a regex; only signals whose name (or ``Message.Signal``) matches it are
    output (multiplexers they depend on are still decoded). ``ValueError`` if it matches
    nothing.
    """

    def __init__(self, databases: Iterable[Any], signals: str | None = None) -> None:
        pattern = re.compile(signals) if signals is not None else None
        self.plans: dict[tuple[int, bool], _Plan] = {}
        for db in databases:
            for m in db.messages:
                key = (int(m.frame_id), bool(m.is_extended_frame))
                if key in self.plans:
                    raise ValueError(
                        f"message {m.name} has the ID {m.frame_id:#x} of {self.plans[key].name}"
                    )
                specs = [SignalSpec.from_cantools(s) for s in m.signals]
                wanted = {
                    s.name
                    for s in specs
                    if pattern is None
                    or pattern.search(s.name)
                    or pattern.search(f"{m.name}.{s.name}")
                }
                fd = bool(m.is_fd)
                big = any(s.big_endian for s in specs)
                in_word = int(m.length) <= 8 and all(
                    (s.first_bit() if s.big_endian else s.start) + s.length <= 64 for s in specs
                )
                self.plans[key] = _Plan(
                    m.name, key[0], key[1], int(m.length), fd, specs, wanted, big, in_word
                )
        if pattern is not None and not any(p.wanted for p in self.plans.values()):
            raise ValueError(f"--signals {signals!r} matches no signal of the DBC")
        self.plans = {k: p for k, p in self.plans.items() if p.wanted}

    def decode(
        self, frames: FrameArray, progress: Callable[[int, int], None] | None = None
    ) -> DecodeResult:
        """Decode every frame of a known message; count the rest."""
        result = DecodeResult([], frames.channels, frames=len(frames))
        if len(frames):
            result.first_t, result.last_t = float(frames.t[0]), float(frames.t.max())
        special = frames.error | frames.remote
        result.error_frames = int(np.count_nonzero(frames.error))
        result.remote_frames = int(np.count_nonzero(frames.remote & ~frames.error))
        out_of_range = ~special & ~frames.extended & (frames.id > 0x7FF)
        if out_of_range.any():  # no reader emits these; never decoded
            ids, counts = np.unique(frames.id[out_of_range], return_counts=True)
            result.unknown.update(
                {(int(i), False): int(c) for i, c in zip(ids, counts, strict=True)}
            )
            special = special | out_of_range
        order, uniq, bounds = _group(frames, special)
        words = _words(frames.data)
        tables: dict[tuple[int, bool], MessageTable] = {}
        for i, k in enumerate(uniq):
            if k < 0:
                continue
            rows = order[bounds[i] : bounds[i + 1]]
            ident = (k & 0xFFFFFFFF, bool(k >> 32))
            plan = self.plans.get(ident)
            if plan is None:
                result.unknown[ident] = len(rows)
                continue
            other = frames.fd[rows] != plan.fd
            if other.any():
                result.wrong_kind[plan.name] = int(np.count_nonzero(other))
                rows = rows[~other]
            short = frames.dlc[rows] < plan.length
            if short.any():
                result.bad_length[plan.name] = int(np.count_nonzero(short))
                rows = rows[~short]
            if rows.size:
                tables[ident] = self._decode_group(plan, frames, words, rows)
                result.decoded += int(rows.size)
            if progress is not None:
                progress(bounds[i + 1], len(order))
        result.tables = [tables[k] for k in self.plans if k in tables]
        return result

    def _decode_group(
        self, plan: _Plan, frames: FrameArray, words: NDArray[np.uint64], rows: NDArray[Any]
    ) -> MessageTable:
        """The rows of one message; ``words``: the first 8 payload bytes of every frame as
        one little-endian word (classic messages are decoded from those alone)."""
        le: NDArray[np.uint64] | None = None
        be: NDArray[np.uint64] | None = None
        if plan.in_word:
            word = words[rows]
            le = word.astype(np.uint64, copy=False)
            if plan.big_endian:
                be = word.view(">u8").astype(np.uint64)
            data = np.empty((rows.size, 0), np.uint8)  # not read
        else:
            width = max(plan.length, 8) + 8  # a 9-byte window stays inside
            data = np.zeros((rows.size, width), np.uint8)
            cols = min(frames.data.shape[1], width - 8)
            data[:, :cols] = frames.data[rows, :cols]
        raws: dict[str, NDArray[np.uint64]] = {}
        active: dict[str, NDArray[np.bool_] | None] = {}
        columns: dict[str, NDArray[np.float64]] = {}
        present: dict[str, NDArray[np.bool_]] = {}
        null: dict[str, NDArray[np.bool_]] = {}
        needed = _needed(plan)
        for s in plan.signals:
            if s.name not in needed:
                continue
            raw = s.extract(data, le, be)
            raws[s.name] = raw
            sel: NDArray[np.bool_] | None = None
            if s.multiplexer_signal is not None:
                mux = s.multiplexer_signal
                sel = _selected(raws[mux], s.multiplexer_ids)
                parent = active.get(mux)
                if parent is not None:
                    sel &= parent
            active[s.name] = sel
            if s.name in plan.wanted:
                value = s.physical(raw)
                if s.reserved:
                    codes = _reserved(raw, s)
                    if sel is not None:
                        codes &= sel
                    if codes.any():
                        np.copyto(value, np.nan, where=codes)
                        null[s.name] = codes
                if sel is not None:
                    value[~sel] = np.nan
                    present[s.name] = sel
                columns[s.name] = value
        return MessageTable(
            name=plan.name,
            frame_id=plan.frame_id,
            extended=plan.extended,
            t=frames.t[rows],
            t_mono=None if frames.t_mono is None else frames.t_mono[rows],
            channel=frames.channel[rows],
            columns=columns,
            units={s.name: s.unit for s in plan.signals if s.name in columns},
            row=rows.astype(np.int64, copy=False),
            present=present,
            null=null,
            raw={s.name: raws[s.name] for s in plan.signals if s.name in columns and s.choices},
            choices={
                s.name: dict(s.choices) for s in plan.signals if s.name in columns and s.choices
            },
        )


def _selected(raw: NDArray[np.uint64], ids: tuple[int, ...]) -> NDArray[np.bool_]:
    """Rows whose multiplexer value is one of ``ids`` (a comparison each for a few ids:
    cheaper than ``np.isin`` on a small table)."""
    if not ids or len(ids) > 4:  # none: a DBC range like 5-3 selects no value
        return np.isin(raw, np.array(ids, np.uint64))
    sel: NDArray[np.bool_] = raw == np.uint64(ids[0])
    for i in ids[1:]:
        sel |= raw == np.uint64(i)
    return sel


def _group(
    frames: FrameArray, special: NDArray[np.bool_]
) -> tuple[NDArray[np.intp], list[int], list[int]]:
    """Frame indexes grouped by key (ID | extended << 32, -1 for error and remote frames),
    frame order within a group; the sorted keys and the group bounds in the index.

    Standard IDs are their own small codes and the rest are numbered, so the stable sort
    is numpy's O(n) radix sort of 16-bit codes.
    """
    n = len(frames)
    std = ~(special | frames.extended)
    codes = np.empty(n, np.int64)
    codes[std] = frames.id[std]
    other = np.flatnonzero(~std)
    key_other = frames.id[other].astype(np.int64) | (1 << 32)
    key_other[special[other]] = -1
    extra, inverse = np.unique(key_other, return_inverse=True)
    if extra.size > 65536 - 2048:
        key = frames.id.astype(np.int64) | (frames.extended.astype(np.int64) << 32)
        key[special] = -1
        order = np.argsort(key, kind="stable")
        uniq, first = np.unique(key[order], return_index=True)
        return order, uniq.tolist(), [*first.tolist(), n]
    codes[other] = 2048 + inverse.reshape(-1)
    small = codes.astype(np.uint16)
    order = np.argsort(small, kind="stable")
    counts = np.bincount(small, minlength=2048 + extra.size)
    present = np.flatnonzero(counts)
    ends = np.cumsum(counts)[present]
    keys = [c if c < 2048 else int(extra[c - 2048]) for c in present.tolist()]
    pairs = sorted(zip(keys, (ends - counts[present]).tolist(), ends.tolist(), strict=True))
    # regroup in key order (-1 first): one index per group, bounds recomputed
    parts = [order[a:b] for _, a, b in pairs]
    lengths = [b - a for _, a, b in pairs]
    bounds = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64).tolist() if pairs else [0]
    joined = np.concatenate(parts) if parts else np.empty(0, np.intp)
    return joined, [k for k, _, _ in pairs], bounds


def _words(data: NDArray[np.uint8]) -> NDArray[np.uint64]:
    """The first 8 bytes of every row of a payload matrix as a little-endian word (a view
    when the matrix is 8 bytes wide)."""
    head = data if data.shape[1] == 8 else data[:, :8]
    words: NDArray[np.uint64] = np.ascontiguousarray(head).view("<u8").reshape(-1)
    return words


def _needed(plan: _Plan) -> set[str]:
    """The wanted signals and every multiplexer they depend on."""
    by_name = {s.name: s for s in plan.signals}
    needed: set[str] = set()
    for name in plan.wanted:
        s: SignalSpec | None = by_name[name]
        while s is not None and s.name not in needed:
            needed.add(s.name)
            s = by_name.get(s.multiplexer_signal) if s.multiplexer_signal else None
    return needed
