"""The samples ``tiremu tare`` tares: a wheel's transducer frames in a stretch of a log,
decoded exactly as the service decodes them (daemon.inputs.InputDecoder: reserved codes
and out-of-range values make a sample invalid, the input's axis map is applied), by the
role mapping of a service config or from the DBC's ``WFT_F_<wheel>`` and ``WFT_M_<wheel>``
frames (signals Fx ... Mz, ISO axes). The math is :mod:`estimator.tare`.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cantools.database.can import Database, Message

    from tiremu.daemon.config import InputConfig

__all__ = ["collect", "config_inputs", "reference_inputs", "stretch_frames"]

READ_PAST_S = 5.0  # stop reading this long past the stretch (logs are in time order)


def reference_inputs(wheel: str, dbc: Sequence[Path] | None) -> list[tuple[InputConfig, Message]]:
    """The WFT_F_/WFT_M_ frames of ``wheel`` from the DBC files (default: the reference
    DBC), as service inputs (ISO axes); ``ValueError`` (a :class:`dbc.load.DbcError` for a
    bad file) naming what is missing."""
    from tiremu.daemon.config import InputConfig
    from tiremu.dbc import reference_dbc_path
    from tiremu.dbc.load import load_dbc_files
    from tiremu.estimator.axes import AxisMap

    db = load_dbc_files(list(dbc) if dbc else [reference_dbc_path()])
    out = []
    for kind, roles in (("F", ("fx", "fy", "fz")), ("M", ("mx", "my", "mz"))):
        name = f"WFT_{kind}_{wheel}"
        try:
            msg = db.get_message_by_name(name)
        except KeyError:
            raise ValueError(f"{name} is not in the DBC files (use --config to map)") from None
        signals = {r: r.capitalize() for r in roles}
        missing = [s for s in signals.values() if s not in [x.name for x in msg.signals]]
        if missing:
            raise ValueError(f"{name} has no signal(s) {', '.join(missing)}")
        cfg = InputConfig(
            name=name.lower(),
            bus="log",
            message=name,
            frame_id=msg.frame_id,
            extended=msg.is_extended_frame,
            length=msg.length,
            fd=bool(getattr(msg, "is_fd", False)),
            signals=signals,
            rate_hz=1.0,
            timeout_s=1.0,
            axes=AxisMap.named("iso"),
            required=True,
        )
        out.append((cfg, msg))
    return out


def config_inputs(path: Path, wheel: str) -> list[tuple[InputConfig, Message]]:
    """The inputs of ``wheel`` in a service config that carry transducer channels;
    ``ValueError`` (a :class:`daemon.schema.ConfigError` for a bad config) else."""
    from tiremu.daemon.config import load_config, load_databases
    from tiremu.estimator.chain import CHANNELS

    cfg = load_config(path, check_permissions=False)
    dbs: dict[str, Database] = load_databases(cfg.buses)
    wc = next((w for w in cfg.wheels if w.position == wheel), None)
    if wc is None:
        configured = ", ".join(w.position for w in cfg.wheels)
        raise ValueError(f"{path}: wheel {wheel} is not configured (it has {configured})")
    inputs = [i for i in wc.inputs if set(i.signals) & set(CHANNELS)]
    return [(i, dbs[i.bus].get_message_by_name(i.message)) for i in inputs]


def stretch_frames(
    log: Path, t_from: float, t_to: float, channel: str | None, tolerant: bool
) -> Iterator[tuple[float, Any]]:
    """(seconds from the first frame, message) of the log inside ``[t_from, t_to]``, of
    log channel ``channel`` (``None``: all); the log's read errors propagate."""
    from tiremu.replay.io import read_log

    t0: float | None = None
    for frame in read_log(log, tolerant=tolerant):
        if t0 is None:
            t0 = frame.t_s
        t = frame.t_s - t0
        if t > t_to + READ_PAST_S:
            return
        if channel is not None and frame.channel != channel:
            continue
        if t_from <= t <= t_to:
            yield t, frame.msg


def collect(
    frames: Iterable[tuple[float, Any]], inputs: list[tuple[InputConfig, Message]]
) -> tuple[dict[str, list[float]], str]:
    """Decoded channel samples of ``frames`` (:func:`stretch_frames`), and what was
    dropped (for the messages)."""
    from tiremu.daemon.inputs import InputDecoder, Reject, Sample, Screen
    from tiremu.estimator.chain import CHANNELS

    decoders = {(c.frame_id, c.extended): InputDecoder(c, m) for c, m in inputs}
    screen = Screen({(c.frame_id, c.extended): c for c, _ in inputs}, bus_fd=True)
    values: dict[str, list[float]] = {q: [] for q in CHANNELS}
    invalid = 0
    for _t, msg in frames:
        if msg.is_error_frame:
            continue
        cfg = screen.admit(msg)
        if cfg is None:
            continue
        dec = decoders[(cfg.frame_id, cfg.extended)]
        status, out = dec.decode(msg.data)
        if status is Sample.INVALID:
            invalid += 1
            continue
        for role, v in zip(dec.roles, out, strict=True):
            if role in values:
                values[role].append(v)
    dropped = [f"{invalid} invalid samples"] if invalid else []
    dropped += [
        f"{n} frames of wrong {r.value.replace('_', ' ')}"
        for r, n in screen.rejected.items()
        if n and r is not Reject.UNKNOWN_ID
    ]
    return values, ", ".join(dropped) or "nothing"
