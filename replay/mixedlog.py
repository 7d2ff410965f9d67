"""Generators of test and benchmark logs: a "mixed" bus and a regular one.

:func:`mixed` imitates a messy real bus: the DBC messages at uneven, jittered rates on two
channels, IDs the DBC does not know (standard and extended), some frames of some IDs
shorter than the DBC length (and some longer), error frames and remote frames.
:func:`regular` sends every DBC message at its ``GenMsgCycleTime`` (10 ms if none) with
the DBC length, like the feeder. Payloads are uniformly random bytes, so every bit
pattern of every signal occurs (including VAL_ codes and multiplexer values that select
nothing). Both return a :class:`replay.io.FrameArray` (``write_log`` takes
``frames.messages()``).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from tiremu.replay.io import FrameArray

__all__ = ["UNKNOWN_IDS", "mixed", "regular"]

T0 = 1_700_000_000.0
UNKNOWN_IDS: tuple[tuple[int, bool], ...] = (
    (0x7DF, False),
    (0x555, False),
    (0x001, False),
    (0x18DAF110, True),
    (0x000001A3, True),  # the number of a standard ID of the test DBC, but extended
)


def _messages(databases: Iterable[Any]) -> list[Any]:
    return [m for db in databases for m in db.messages]


def _cycle(m: Any) -> float | None:
    try:
        value = m.dbc.attributes["GenMsgCycleTime"].value
    except (AttributeError, KeyError, TypeError):
        return None
    return float(value) / 1000.0 if value else None


def _assemble(
    t: list[Any], ids: list[Any], ext: list[Any], dlc: list[Any], err: list[Any],
    rem: list[Any], chan: list[Any], n: int, rng: np.random.Generator,
) -> FrameArray:  # fmt: skip
    tt = np.concatenate(t)
    order = np.argsort(tt, kind="stable")[:n]
    dlcs = np.concatenate(dlc)[order].astype(np.uint8)
    data = rng.integers(0, 256, (order.size, 8), dtype=np.uint8)
    remote = np.concatenate(rem)[order]
    data[(np.arange(8) >= dlcs[:, None]) | remote[:, None]] = 0
    return FrameArray(
        t=np.round(T0 + tt[order], 6),
        id=np.concatenate(ids)[order].astype(np.uint32),
        extended=np.concatenate(ext)[order],
        dlc=dlcs,
        data=data,
        error=np.concatenate(err)[order],
        remote=remote,
        fd=np.zeros(order.size, np.bool_),
        brs=np.zeros(order.size, np.bool_),
        esi=np.zeros(order.size, np.bool_),
        channel=np.concatenate(chan)[order].astype(np.uint16),
        channels=("can0", "can1"),
    )


def mixed(databases: Iterable[Any], n_frames: int, seed: int = 0) -> FrameArray:
    """About ``n_frames`` frames of a messy bus carrying the messages of ``databases``."""
    rng = np.random.default_rng(seed)
    msgs = _messages(databases)
    streams: list[tuple[int, bool, int, float, bool]] = []  # id, ext, length, period, short
    for m in msgs:
        period = _cycle(m) or float(rng.choice([0.001, 0.002, 0.005, 0.01, 0.05, 0.1]))
        period *= float(rng.uniform(0.7, 1.3))  # uneven rates, not multiples of each other
        streams.append((m.frame_id, m.is_extended_frame, m.length, period, rng.random() < 0.4))
    for ident, ext in UNKNOWN_IDS:
        streams.append((ident, ext, -1, float(rng.uniform(0.003, 0.05)), False))
    rate = sum(1 / s[3] for s in streams)
    duration = n_frames / rate / 0.99 + 0.01
    t, ids, ext_l, dlc, err, rem, chan = [], [], [], [], [], [], []
    for ident, ext, length, period, short in streams:
        k = int(duration / period) + 1
        ts = rng.uniform(0, period) + period * np.arange(k)
        ts += rng.normal(0, 0.03 * period, k)
        if length < 0:
            lengths = rng.integers(0, 9, k)
        else:
            lengths = np.full(k, length)
            if short:
                bad = rng.random(k) < 0.03
                lengths[bad] = rng.integers(0, max(length, 1), int(bad.sum()))
            longer = rng.random(k) < 0.01
            lengths[longer] = 8
        remote = (rng.random(k) < 0.002) & (length >= 0)
        t.append(ts)
        ids.append(np.full(k, ident))
        ext_l.append(np.full(k, ext))
        dlc.append(lengths)
        err.append(np.zeros(k, np.bool_))
        rem.append(remote)
        chan.append(np.full(k, int(rng.integers(0, 2))))
    k = max(int(n_frames * 0.002), 1)
    t.append(rng.uniform(0, duration, k))
    ids.append(rng.choice([0x004, 0x040, 0x080, 0x020], k))  # error classes
    ext_l.append(np.zeros(k, np.bool_))
    dlc.append(np.full(k, 8))
    err.append(np.ones(k, np.bool_))
    rem.append(np.zeros(k, np.bool_))
    chan.append(rng.integers(0, 2, k))
    return _assemble(t, ids, ext_l, dlc, err, rem, chan, n_frames, rng)


def regular(databases: Iterable[Any], n_frames: int, seed: int = 0) -> FrameArray:
    """``n_frames`` frames: every message at its cycle time, DBC length, one channel."""
    rng = np.random.default_rng(seed)
    msgs = _messages(databases)
    periods = [(_cycle(m) or 0.01) for m in msgs]
    duration = n_frames / sum(1 / p for p in periods) + max(periods)
    t, ids, ext, dlc, err, rem, chan = [], [], [], [], [], [], []
    for i, (m, p) in enumerate(zip(msgs, periods, strict=True)):
        k = int(duration / p) + 1
        t.append(p * np.arange(k) + i * 1e-5)
        ids.append(np.full(k, m.frame_id))
        ext.append(np.full(k, m.is_extended_frame))
        dlc.append(np.full(k, m.length))
        err.append(np.zeros(k, np.bool_))
        rem.append(np.zeros(k, np.bool_))
        chan.append(np.zeros(k, np.int64))
    frames = _assemble(t, ids, ext, dlc, err, rem, chan, n_frames, rng)
    frames.channels = ("can0",)
    return frames
