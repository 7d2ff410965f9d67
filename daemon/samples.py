"""Frames to per-input sample arrays: the first stage of the core, for a batch of frames.

A :class:`FrameBatch` holds received frames as columns with their monotonic receive times
and bus indexes: the frames of one tick (the service, from :meth:`FrameBatch.of_frames`)
or a chunk of a log (``tiremu estimate``). :func:`split` screens and decodes it
(daemon.inputs: :meth:`~daemon.inputs.Screen.reasons`, a bus's inputs together by
:class:`~daemon.inputs.BusDecoder`, the others by
:meth:`~daemon.inputs.InputDecoder.decode_array`; docs/can-interface.md sections 2 and 6)
into :class:`InputSamples` per input and :class:`BusRows` per bus. Invariants: every
array is in batch row order; a row is in exactly one of an input's ``ok_rows`` or
``bad_rows``, a bus's ``rejected`` rows or its ``error_rows``; nothing is counted here (the
core counts rows as it reaches them, tick by tick, so a batch's split does not depend on
where the ticks fall).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tiremu.daemon.inputs import REJECTS, BusDecoder, Frame, InputDecoder, Reject, Screen

log = logging.getLogger("tiremu.core")
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class FrameBatch:
    """Received frames as columns; ``data`` zero padded, ``length`` the payload bytes."""

    t_ns: IntArray  # monotonic receive time
    bus: NDArray[np.intp]  # index of the bus in the config's bus order
    id: NDArray[np.int64]  # arbitration ID (error frames: the error class)
    extended: NDArray[np.bool_]
    error: NDArray[np.bool_]
    remote: NDArray[np.bool_]
    fd: NDArray[np.bool_]
    length: NDArray[np.int64]
    data: NDArray[np.uint8]

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @classmethod
    def of_frames(cls, frames: Sequence[tuple[int, int, Frame]]) -> FrameBatch:
        """(receive time [ns], bus index, frame) of single frames, e.g. those of one tick."""
        n = len(frames)
        fields = np.array(
            [
                (
                    t,
                    b,
                    f.arbitration_id,
                    f.is_extended_id,
                    f.is_error_frame,
                    f.is_remote_frame,
                    f.is_fd,
                    len(f.data),
                )
                for t, b, f in frames
            ],
            np.int64,
        ).reshape(n, 8)
        length = fields[:, 7]
        width = 64 if n and length.max() > 8 else 8
        payloads = b"".join(bytes(f.data).ljust(width, b"\0") for _, _, f in frames)
        flags = fields[:, 3:7].astype(np.bool_)
        return cls(
            t_ns=fields[:, 0],
            bus=fields[:, 1].astype(np.intp),
            id=fields[:, 2],
            extended=flags[:, 0],
            error=flags[:, 1],
            remote=flags[:, 2],
            fd=flags[:, 3],
            length=length,
            data=np.frombuffer(payloads, np.uint8).reshape(n, width),
        )


@dataclass
class InputSamples:
    """One input's samples in a batch: valid ones with their times and values (columns:
    the decoder's roles), and the rows of invalid ones."""

    ok_rows: list[int]
    t_ns: IntArray
    values: NDArray[np.float64]
    t_max: list[int]  # running maximum of t_ns (receive instants may step back)
    bad_rows: list[int]


@dataclass
class BusRows:
    """One bus's frames in a batch that are no input's samples."""

    error_rows: list[int]
    rejected_rows: list[int]
    rejected_codes: NDArray[np.int8]  # per rejected row, its index in daemon.inputs.REJECTS


def split(
    batch: FrameBatch, screens: Sequence[Screen], decoders: Sequence[BusDecoder]
) -> tuple[list[list[InputSamples]], list[BusRows]]:
    """Per bus (config order; ``decoders[b]``'s inputs in ``screens[b].keys`` order): the
    samples of each input and the bus's error and rejected rows."""
    samples: list[list[InputSamples]] = []
    buses: list[BusRows] = []
    for b, screen in enumerate(screens):
        on_bus = np.flatnonzero(batch.bus == b)
        errors = on_bus[batch.error[on_bus]]
        rows = on_bus[~batch.error[on_bus]]
        reason, which = screen.reasons(
            batch.id[rows],
            batch.extended[rows],
            batch.remote[rows],
            batch.fd[rows],
            batch.length[rows],
        )
        bus = decoders[b]
        order = np.argsort(which, kind="stable")  # rows grouped by input, in row order
        bounds = np.searchsorted(which[order], np.arange(-1, len(bus.decoders) + 1)).tolist()
        first = bounds[1]  # the rows before are rejected
        admitted = order[first:]
        together = _decoded_together(batch, bus, rows[admitted], which[admitted])
        # every admitted row decoded together and valid (rows not decoded together: not ok)
        all_ok = together is not None and bool(together[0].all())
        per_input = []
        for k, decoder in enumerate(bus.decoders):
            a, z = bounds[k + 1], bounds[k + 2]
            mine = rows[order[a:z]]
            if not mine.size:
                per_input.append(_no_samples(decoder))
                continue
            if together is not None and bus.together[k]:
                a, z = a - first, z - first
                ok, values = together[0][a:z], together[1][a:z, : len(decoder.roles)]
            else:
                try:
                    ok, values = decoder.decode_array(batch.data[mine])
                except Exception:  # never expected: the frames are dropped, counted, logged
                    log.exception("bus %d: input %s: decoding failed", b, decoder.config.name)
                    reason[which == k] = REJECTS.index(Reject.UNDECODABLE)
                    per_input.append(_no_samples(decoder))
                    continue
            if all_ok or ok.all():
                good, bad = mine, []
            else:
                good, bad, values = mine[ok], mine[~ok].tolist(), values[ok]
            t = batch.t_ns[good]
            t_max = np.maximum.accumulate(t).tolist() if t.size else []
            per_input.append(InputSamples(good.tolist(), t, values, t_max, bad))
        samples.append(per_input)
        rejected = reason >= 0
        buses.append(BusRows(errors.tolist(), rows[rejected].tolist(), reason[rejected]))
    return samples, buses


def _decoded_together(
    batch: FrameBatch, bus: BusDecoder, rows: IntArray, which: NDArray[np.intp]
) -> tuple[NDArray[np.bool_], NDArray[np.float64]] | None:
    """(valid, values) of the rows (grouped by input) whose inputs the bus decodes together
    (rows of the others: unused); None when there are none, or the decoding failed (each
    input then decodes alone, a failure dropping only its own frames)."""
    if not rows.size:
        return None
    mine = bus.together[which]
    try:
        if mine.all():  # the usual case
            return bus.decode(batch.data[rows], which)
        if not mine.any():
            return None
        ok, values = np.zeros(rows.size, np.bool_), np.zeros((rows.size, bus.width))
        ok[mine], values[mine] = bus.decode(batch.data[rows[mine]], which[mine])
    except Exception:  # never expected
        log.exception("the inputs decoded together failed: decoding them one by one")
        return None
    return ok, values


def _no_samples(decoder: InputDecoder) -> InputSamples:
    return _none_of_width(len(decoder.roles))


@functools.cache
def _none_of_width(roles: int) -> InputSamples:
    """An input's samples in a batch without its frames (shared: never changed)."""
    return InputSamples([], np.empty(0, np.int64), np.empty((0, roles)), [], [])
