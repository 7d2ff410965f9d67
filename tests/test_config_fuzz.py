"""Generated configs: every config ``load_config`` (= ``check-config``) accepts builds the
service and its recorder, starts the core and runs 10 ticks, recorded, without an
exception; every other one is a ConfigError.

The configs are valid ones with random changes: values of random types and at the edges
(0, negative, inf, nan, 1e308, 1e-300, huge integers), removed and unknown keys, nesting,
and damaged or re-encoded bytes. Derandomised under the ``ci`` hypothesis profile.
"""

from __future__ import annotations

import logging
import math
import tempfile
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.daemon_configs import config_text
from tiremu.common.units import NS
from tiremu.daemon import mcap_format as fmt
from tiremu.daemon.config import (
    DEFAULT_CONFIG,
    ServiceConfig,
    describe,
    load_config,
    load_databases,
)
from tiremu.daemon.core import Core
from tiremu.daemon.recording import Recorder
from tiremu.daemon.runner import build_service
from tiremu.daemon.schema import ConfigError
from tiremu.dbc.quality import RecordingState
from tiremu.replay.io import read_log

BASES = (DEFAULT_CONFIG.read_text(), config_text(wheels=("FR", "RL")))
WALL_NS = 1_797_000_000 * NS  # the recording's wall clock: 2026-12-12

EDGE_FLOATS = [0.0, -0.0, -1.0, 1e-300, 5e-324, 1e308, -1e308, math.inf, -math.inf, math.nan]
EDGE_INTS = [0, -1, 1, 0x7FF, 0x800, 0xFFF, 0x1FFFFFFF, 2**31, 2**63 - 1, -(2**63)]
EDGES = st.sampled_from(EDGE_FLOATS + EDGE_INTS)
NAMES = ["", "reference", "/etc/passwd", "../x", "a/b", "..", "meas", "FR", "\u00e9", " "]


def _scalars() -> st.SearchStrategy[Any]:
    return st.one_of(
        st.sampled_from(EDGE_FLOATS),
        st.sampled_from(EDGE_INTS),
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(min_value=-(2**63), max_value=2**63 - 1),
        st.booleans(),
        st.sampled_from(NAMES),
        st.text(max_size=8),
    )


VALUES = st.recursive(
    _scalars(),
    lambda inner: st.one_of(
        st.lists(inner, max_size=3), st.dictionaries(st.sampled_from(NAMES[1:]), inner, max_size=2)
    ),
    max_leaves=6,
)


def _paths(doc: dict[str, Any], prefix: tuple[str, ...] = ()) -> Iterator[tuple[str, ...]]:
    for key, value in doc.items():
        yield (*prefix, key)
        if isinstance(value, dict):
            yield from _paths(value, (*prefix, key))


def _at(doc: dict[str, Any], path: tuple[str, ...]) -> Any:
    for key in path:
        doc = doc[key]
    return doc


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _set(doc: dict[str, Any], path: tuple[str, ...], value: Any) -> None:
    """Set ``path`` in ``doc``, creating tables on the way (a scalar on the way stays)."""
    for key in path[:-1]:
        if not isinstance(doc.setdefault(key, {}), dict):
            return
        doc = doc[key]
    doc[path[-1]] = value


# every leaf of the shipped config: the keys a mutation may add to a config without them
KNOWN = sorted(
    p
    for p in _paths(tomllib.loads(BASES[0]))
    if not isinstance(_at(tomllib.loads(BASES[0]), p), dict)
)
SCALES = [0, -1, 1e-300, 1e-6, 0.01, 0.5, 2, 100, 1e6, 1e300]


def _mutate(doc: dict[str, Any], data: st.DataObject) -> None:
    """1..4 changes; most often to a number, so that near-valid configs reach the core."""
    for _ in range(data.draw(st.integers(1, 4))):
        paths = sorted(_paths(doc))
        numbers = [p for p in paths if _is_number(_at(doc, p))]
        how = data.draw(
            st.sampled_from(["edge", "edge", "scale", "known", "value", "delete", "unknown"])
        )
        if how == "known":
            _set(doc, data.draw(st.sampled_from(KNOWN)), data.draw(st.one_of(EDGES, VALUES)))
            continue
        if how in ("edge", "scale") and numbers:
            path = data.draw(st.sampled_from(numbers))
        elif paths:
            path = data.draw(st.sampled_from(paths))
        else:
            return
        parent = _at(doc, path[:-1])
        old = parent[path[-1]]
        if how == "edge":
            parent[path[-1]] = data.draw(EDGES)
        elif how == "scale" and _is_number(old):
            parent[path[-1]] = old * data.draw(st.sampled_from(SCALES))
        elif how == "value":
            parent[path[-1]] = data.draw(VALUES)
        elif how == "delete":
            del parent[path[-1]]
        elif isinstance(old, dict):
            old[data.draw(st.sampled_from([*NAMES[1:], "tick_ms", "dbc"]))] = data.draw(VALUES)


def _string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml(value: Any) -> str:
    """A TOML value (inline tables for tables); integers out of TOML's range are written
    as they are, which the parser refuses."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return "{" + ", ".join(f"{_string(k)} = {_toml(v)}" for k, v in value.items()) + "}"


def _document(doc: dict[str, Any]) -> str:
    return "".join(f"{_string(k)} = {_toml(v)}\n" for k, v in doc.items())


class _Errors(logging.Handler):
    """Collects ERROR records: the core logs an exception in a wheel's processing."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


def _accepted_config_runs(content: bytes, frame_bytes: bytes) -> bool:
    """Load ``content`` as a config; if accepted, describe it, build the service with its
    recorder (as ``run --record`` does, into a temporary directory), run a core for 10
    ticks with frames on every input, record them with the ticks and the frames sent,
    and read the finished recording back. False when the config was refused."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "tiremu.toml"
        path.write_bytes(content)
        path.chmod(0o644)
        try:
            cfg = load_config(path)
        except ConfigError as err:
            assert "\n" not in str(err) and str(path) in str(err)
            return False
        errors = _Errors()
        log = logging.getLogger("tiremu")
        log.addHandler(errors)
        try:
            describe(cfg)  # what check-config prints
            service = build_service(cfg, Path(tmp) / "rec")  # its set-up; no thread started
            recorder = service.recorder
            assert isinstance(recorder, Recorder) and recorder.state is RecordingState.ON
            frames = _ten_ticks(cfg, Core(cfg, load_databases(cfg.buses), 0), recorder, frame_bytes)
            recorder.close()
        finally:
            log.removeHandler(errors)
        assert not errors.records, errors.records[0].getMessage()
        assert recorder.error is None and recorder.segments
        recorded = [f for seg in recorder.segments for f in read_log(seg, include_tx=True)]
        # a small queue_size may drop records (counted): then frames may be missing
        assert len(recorded) == frames if recorder.dropped == 0 else len(recorded) <= frames
    return True


def _ten_ticks(cfg: ServiceConfig, core: Core, recorder: Recorder, frame_bytes: bytes) -> int:
    """Run ``core`` for 10 ticks with a frame on every input before each, recording the
    frames, the ticks and what the service would send; the frames recorded."""
    for bus in cfg.buses:
        core.bus_opened(0, bus)
    tick_ns = round(cfg.tick_s * NS)
    inputs = [i for w in cfg.wheels for i in w.inputs]
    recorded = 0
    for k in range(1, 11):
        t = k * tick_ns
        for n, inp in enumerate(inputs):
            data = (frame_bytes * (inp.length // max(len(frame_bytes), 1) + 1))[: inp.length]
            frame = can.Message(
                arbitration_id=inp.frame_id, data=data, is_extended_id=inp.extended, is_fd=inp.fd
            )
            recorder.frame(inp.bus, frame, t - n - 1, WALL_NS + t - n - 1)
            core.frame(t - n - 1, inp.bus, frame)
        recorder.tick(t, WALL_NS + t, 0)
        for out in core.tick(t):
            msg = can.Message(
                arbitration_id=out.arbitration_id, data=out.data, is_extended_id=False
            )
            recorder.tx(cfg.output_bus, msg, t, WALL_NS + t)
            core.send_result(t, out.arbitration_id, True)
            if out.fields is not None and out.wheel is not None:
                recorder.estimate(out.wheel, t, WALL_NS + t, fmt.estimate_record(out.fields))
            recorded += 1
        recorded += len(inputs)
    return recorded


FUZZ = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(st.data(), st.sampled_from(BASES), st.binary(min_size=1, max_size=8))
def test_a_generated_config_is_refused_or_runs(data, base, frame_bytes):
    doc = tomllib.loads(base)
    _mutate(doc, data)
    _accepted_config_runs(_document(doc).encode(), frame_bytes)


@FUZZ
@given(
    st.sampled_from(BASES),
    st.sampled_from(["utf-8", "utf-8-sig", "utf-16", "latin-1", "cp1252"]),
    st.lists(st.tuples(st.integers(0, 10**6), st.binary(max_size=4)), max_size=3),
    st.integers(0, 10**6),
)
def test_damaged_or_reencoded_bytes_are_refused_or_run(base, encoding, inserts, cut):
    raw = (base + "# r\u00e9glage\n").encode(encoding)
    for at, chunk in inserts:
        at %= len(raw) + 1
        raw = raw[:at] + chunk + raw[at:]
    raw = raw[: len(raw) - cut % 40]
    _accepted_config_runs(raw, b"\x00\x80")


def test_the_fuzzer_generates_accepted_configs():
    """The generator is not all noise: unchanged bases are accepted and run."""
    for base in BASES:
        assert _accepted_config_runs(_document(tomllib.loads(base)).encode(), b"\x01")
