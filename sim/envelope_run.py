"""A sampled drive through the service's deterministic core, as ``tiremu feed`` +
``tiremu estimate`` run it: the sensor streams encoded with the reference DBC, fed in time
order to ``daemon.core.Core`` (by ``replay.offline.replay_log``), and the estimate and
status frames it sends decoded again with the DBC (docs/envelope.md, "The path").

Configurations are the shipped example config with overrides on dotted field paths, so
"old behaviour" and "new defaults" differ by config only. No clock, bus or file but the
config and the DBC.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, is_dataclass, replace
from functools import lru_cache
from typing import TYPE_CHECKING, Any, cast

import can
import numpy as np
from numpy.typing import NDArray

from tiremu.common.units import NS
from tiremu.daemon.config import DEFAULT_CONFIG, ServiceConfig, load_config, load_databases
from tiremu.daemon.core import Core
from tiremu.daemon.frames import Code, Field
from tiremu.dbc import load_reference
from tiremu.dbc.quality import Quality
from tiremu.sim.vehicle_frames import merge, scenario_blocks

if TYPE_CHECKING:
    from cantools.database.can import Database, Message

    from tiremu.daemon.inputs import Frame
    from tiremu.sim.scenarios import ScenarioResult

FloatArray = NDArray[np.float64]
FRESH = (int(Quality.VALID), int(Quality.FULL_SLIDING))

# "old behaviour": the paper's fixed 2 deg gate and conditioning gate (x_max = 0.21,
# kappa_x <= 1.5), the former absolute Fx gate (0.1) with no relative one, and no
# combined-slip correction (docs/combined-slip.md)
OLD_BEHAVIOUR: dict[str, Any] = {
    "gates.alpha_min_deg": 2.0,
    "gates.x_max": 0.21,
    "gates.fx_max": 0.1,
    "gates.fx_rel": math.inf,
    "wheels.*.combined_slip": False,
}


@lru_cache(maxsize=1)
def reference() -> Database:
    """The reference DBC, loaded once."""
    return load_reference()


@lru_cache(maxsize=1)
def _databases() -> dict[str, Database]:
    return load_databases(shipped_config().buses)


@lru_cache(maxsize=1)
def shipped_config() -> ServiceConfig:
    """The shipped example config (one instrumented wheel, FR)."""
    return load_config(DEFAULT_CONFIG, check_permissions=False)


def _set(obj: Any, path: list[str], value: Any) -> tuple[Any, bool]:
    """``obj`` with the field at ``path`` replaced ('*' maps over a tuple); found or not."""
    if not path:
        return value, True
    head, rest = path[0], path[1:]
    if head == "*" and isinstance(obj, tuple):
        done = [_set(x, rest, value) for x in obj]
        return tuple(x for x, _ in done), bool(done) and all(ok for _, ok in done)
    if not is_dataclass(obj) or head not in {f.name for f in fields(obj)}:
        return obj, False
    new, ok = _set(getattr(obj, head), rest, value)
    return (replace(obj, **{head: new}) if ok else obj), ok  # type: ignore[type-var]


def configured(overrides: Mapping[str, Any]) -> tuple[ServiceConfig, list[str]]:
    """The shipped config with ``overrides`` applied, and the paths it does not have."""
    cfg: Any = shipped_config()
    missing = []
    for path, value in overrides.items():
        cfg, ok = _set(cfg, path.split("."), value)
        if not ok:
            missing.append(path)
    return cfg, missing


@dataclass(frozen=True)
class Ticks:
    """The decoded estimate frames of one wheel, one per tick, and its reported gate."""

    t: FloatArray  # s, tick time
    mu: FloatArray  # NaN where not available
    mu_std: FloatArray
    age: FloatArray  # s
    quality: NDArray[np.int64]
    gate: NDArray[np.int64]  # first failing gate of the last status page 1 (0 before one)
    # what the core computed before encoding (EstimateFields): the unrounded mu and mu_std
    # the frame carries in steps of 0.001 and 0.002 (rounded up); NaN where no value
    mu_raw: FloatArray
    mu_std_raw: FloatArray

    def take(self, m: NDArray[np.bool_]) -> Ticks:
        """The ticks where ``m`` holds."""
        return Ticks(
            self.t[m],
            self.mu[m],
            self.mu_std[m],
            self.age[m],
            self.quality[m],
            self.gate[m],
            self.mu_raw[m],
            self.mu_std_raw[m],
        )

    @property
    def fresh(self) -> NDArray[np.bool_]:
        """VALID or FULL_SLIDING ticks."""
        return np.asarray(np.isin(self.quality, FRESH), dtype=bool)

    @property
    def valid(self) -> NDArray[np.bool_]:
        return np.asarray(self.quality == int(Quality.VALID), dtype=bool)


def encode(result: ScenarioResult) -> list[can.Message]:
    """The scenario's sensor frames in time order (reference DBC)."""
    t, ids, payloads = merge(scenario_blocks(result, reference()))
    return [
        can.Message(timestamp=float(ti), arbitration_id=int(i), data=p, is_extended_id=False)
        for ti, i, p in zip(t, ids, payloads, strict=True)
    ]


def run_core(frames: list[can.Message], config: ServiceConfig, wheel: str = "FR") -> Ticks:
    """Feed the frames to a fresh core, as ``replay.offline.replay_log`` does (the log's
    times are the time base, ticks on the configured cycle from the first frame, every
    send succeeds), with the DBCs loaded once; decode what it sends for ``wheel``."""
    tick_ns = round(config.tick_s * NS)
    bus = next(iter(config.buses))
    start = round(frames[0].timestamp * NS)
    core = Core(config, _databases(), start)
    core.bus_opened(start, bus)
    next_tick = start + tick_ns
    sent: list[tuple[int, int, bytes]] = []
    computed: list[tuple[float, float]] = []  # (mu, mu_std) of each estimate frame of ``wheel``

    def tick(t: int) -> None:
        for f in core.tick(t):
            core.send_result(t, f.arbitration_id, True)
            sent.append((t, f.arbitration_id, f.data))
            if f.kind == "estimate" and f.wheel == wheel and f.fields is not None:
                computed.append((_number(f.fields.mu), _number(f.fields.mu_std)))

    for m in frames:
        t = round(m.timestamp * NS)
        while t > next_tick:
            tick(next_tick)
            next_tick += tick_ns
        core.frame(t, bus, cast("Frame", m))
    tick(next_tick)
    ticks = _decode(sent, wheel)
    raw = np.array(computed, dtype=np.float64).reshape(-1, 2)
    has = ticks.fresh | np.isin(ticks.quality, HELD)  # a value the frame carries
    mu_raw = np.where(has & np.isfinite(ticks.mu), raw[:, 0], np.nan)
    std_raw = np.where(has & np.isfinite(ticks.mu_std), raw[:, 1], np.nan)
    return replace(ticks, mu_raw=mu_raw, mu_std_raw=std_raw)


def _number(value: Field) -> float:
    """A field's physical value, NaN for a reserved code."""
    return math.nan if isinstance(value, Code) else float(value)


VALUES = ("Mu", "MuStd", "Age")
HELD = (
    int(Quality.HELD_LOW_EXCITATION),
    int(Quality.HELD_INPUT_TIMEOUT),
    int(Quality.HELD_INPUT_INVALID),
)


def _raw(message: Message, data: bytes) -> dict[str, int]:
    """The raw (unscaled) signal values of one frame."""
    decoded = message.decode(data, decode_choices=False, scaling=False)
    return {k: int(cast(int, v)) for k, v in cast(dict[str, object], decoded).items()}


def _value(message: Message, raw: dict[str, int], name: str, has_value: bool) -> float:
    """A signal's physical value, NaN for a reserved code (the top two raw codes) or where
    the quality carries no value."""
    sig = message.get_signal_by_name(name)
    r = int(raw[name])
    if not has_value or r >= (1 << sig.length) - 2:
        return math.nan
    return float(r * sig.scale + sig.offset)


def _decode(sent: list[tuple[int, int, bytes]], wheel: str) -> Ticks:
    """The estimate frames of ``wheel`` (one per tick) and the gate of each status page 1."""
    db = reference()
    est = db.get_message_by_name(f"EST_{wheel}")
    status = db.get_message_by_name("STATUS")
    rows: list[tuple[float, float, float, float, int]] = []
    gates: list[int] = []
    gate = 0
    for t_ns, fid, data in sent:
        if fid == est.frame_id:
            raw = _raw(est, data)
            q = int(raw["Quality"])
            held = q in FRESH or q in HELD
            mu, std, age = (_value(est, raw, k, held) for k in VALUES)
            rows.append((t_ns / NS, mu, std, age, q))
            gates.append(gate)
        elif fid == status.frame_id:
            d = _raw(status, data)
            if d["Page"] == 1:
                gate = d[f"FirstFailingGate_{wheel}"]
                if gates:
                    gates[-1] = gate  # the status frame goes out in the same tick
    a = np.array(rows, dtype=np.float64).reshape(-1, 5)
    nan = np.full(a.shape[0], np.nan)
    return Ticks(
        a[:, 0],
        a[:, 1],
        a[:, 2],
        a[:, 3],
        a[:, 4].astype(np.int64),
        np.asarray(gates, dtype=np.int64),
        nan,
        nan,
    )
