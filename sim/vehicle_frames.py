"""The frames a simulated vehicle sends: scenario streams encoded through a DBC, vectorised.

Pure: arrays in, (time, frame) arrays out; no bus, file or clock. The feeder (``tiremu
feed``) schedules or writes them. Values are saturated to each signal's DBC range before
encoding, so a value never turns into a reserved raw code (docs/can-interface.md section 6).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from cantools.database.can import Database, Message

    from tiremu.sim.scenarios import ScenarioResult

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FrameBlock:
    """Frames of one message: times [s], the ID and the payloads (n x length bytes)."""

    t: FloatArray
    frame_id: int
    data: NDArray[np.uint8]


def encode_many(message: Message, values: Mapping[str, FloatArray]) -> NDArray[np.uint8]:
    """Encode n frames of ``message`` at once; equals cantools ``encode`` frame by frame.

    Little-endian (Intel) signals are packed with integer shifts; a message with a
    big-endian signal is encoded frame by frame with cantools.
    """
    n = len(next(iter(values.values())))
    if any(s.byte_order != "little_endian" for s in message.signals):
        rows = [message.encode({k: float(v[i]) for k, v in values.items()}) for i in range(n)]
        return np.frombuffer(b"".join(rows), dtype=np.uint8).reshape(n, message.length)
    word = np.zeros(n, dtype=np.uint64)
    for sig in message.signals:
        v = np.asarray(values.get(sig.name, np.zeros(n)), dtype=np.float64)
        lo = sig.minimum if sig.minimum is not None else -np.inf
        hi = sig.maximum if sig.maximum is not None else np.inf
        raw = np.round((np.clip(v, lo, hi) - sig.offset) / sig.scale).astype(np.int64)
        mask = (1 << sig.length) - 1
        word |= (raw.astype(np.uint64) & np.uint64(mask)) << np.uint64(sig.start)
    out = word.astype("<u8").view(np.uint8).reshape(n, 8)
    return np.ascontiguousarray(out[:, : message.length])


def scenario_blocks(result: ScenarioResult, db: Database) -> list[FrameBlock]:
    """The reference matrix's sensor frames for every instrumented wheel of a scenario.

    The transducer reports at the contact patch, in ISO wheel axes (until the input-chain
    faults are configured, Mx = My = 0); dropped-out samples are not sent.
    """
    blocks = []
    for s in result.streams:
        keep = s.valid
        t = s.t[keep]
        ch = {k: v[keep] for k, v in s.channels.items()}
        w = s.wheel
        if s.sensor == "transducer":
            zero = np.zeros(t.size)
            forces = {"Fx": ch.get("fx", zero), "Fy": ch["fy"], "Fz": ch["fz"]}
            moments = {"Mx": ch.get("mx", zero), "My": ch.get("my", zero), "Mz": ch["mz"]}
            for name, vals in ((f"WFT_F_{w}", forces), (f"WFT_M_{w}", moments)):
                m = db.get_message_by_name(name)
                blocks.append(FrameBlock(t, m.frame_id, encode_many(m, vals)))
        elif s.sensor == "slip":
            alpha = ch["slip_angle"]
            speed = ch["speed"]
            m = db.get_message_by_name(f"SLIP_{w}")
            vals = {
                "Speed": speed,
                "Vx": speed * np.cos(alpha),
                "Vy": speed * np.sin(alpha),
                "SlipAngle": np.degrees(alpha),
            }
            blocks.append(FrameBlock(t, m.frame_id, encode_many(m, vals)))
        elif s.sensor == "pressure":
            m = db.get_message_by_name(f"PRES_{w}")
            blocks.append(FrameBlock(t, m.frame_id, encode_many(m, {"Pressure": ch["pressure"]})))
    return blocks


def merge(blocks: list[FrameBlock]) -> tuple[FloatArray, NDArray[np.uint32], list[bytes]]:
    """All frames in time order (stable: at equal times, in block order)."""
    if not blocks:
        return np.zeros(0), np.zeros(0, dtype=np.uint32), []
    t = np.concatenate([b.t for b in blocks])
    ids = np.concatenate([np.full(b.t.size, b.frame_id, dtype=np.uint32) for b in blocks])
    payloads = [bytes(row) for b in blocks for row in b.data]
    order = np.argsort(t, kind="stable")
    return t[order], ids[order], [payloads[i] for i in order]


def truth_rows(result: ScenarioResult) -> dict[str, dict[str, FloatArray]]:
    """The ground truth per instrumented wheel at the truth sensor's rate."""
    out = {}
    for s in result.streams:
        if s.sensor == "truth":
            out[s.wheel] = {"t": s.t, **s.channels}
    return out
