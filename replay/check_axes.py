"""Sign consistency of a drive's inputs: gate 9 over a whole log, and the single sign flips
that would make it consistent (docs/plausibility.md, "tiremu check-axes").

The log is run through the service's own core (replay.offline) once as configured and
once per sign flip of Fy, Mz and the slip angle (on every wheel at once: the wheels are
independent). A wheel is *consistent* when gate 9 never confirmed a contradiction and it
gave VALID estimates for at least :data:`MIN_VALID_S`; *contradicting* when gate 9
confirmed one; otherwise the drive did not excite it enough to tell.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING

from tiremu.daemon.config import ServiceConfig, WheelConfig
from tiremu.estimator.axes import AxisMap
from tiremu.estimator.plausibility import Finding

if TYPE_CHECKING:  # the engine (scipy.signal) is imported by a run, not by --help
    from tiremu.replay.offline import OfflineResult

ROLES = ("fy", "mz", "alpha")  # the signs the rule can tell apart
MIN_VALID_S = 0.5  # VALID estimates needed to call a wheel consistent
CORE_LOGGER = "tiremu.core"  # where the wheels log a confirmation (daemon.wheel)


class Verdict(Enum):
    CONSISTENT = "consistent"
    CONTRADICTION = "contradiction"
    UNDECIDED = "not enough excitation to tell"


@dataclass(frozen=True)
class Flip:
    """One role's sign flipped in one wheel's axis map, as the config override that does it."""

    wheel: str
    role: str
    input: str  # the wheel's input (config table) that carries the role
    term: str  # the override's value, e.g. "-mz"

    def override(self) -> str:
        """The TOML lines that make the flip in the config."""
        table = f"[wheels.{self.wheel}.inputs.{self.input}.axis_overrides]"
        return f'{table}\n{self.role} = "{self.term}"'


@dataclass(frozen=True)
class Outcome:
    """One wheel over the whole log under one axis map."""

    confirmations: tuple[tuple[Finding, int], ...]  # (culprit, tick time [ns])
    valid_s: float

    @property
    def verdict(self) -> Verdict:
        if self.confirmations:
            return Verdict.CONTRADICTION
        return Verdict.CONSISTENT if self.valid_s >= MIN_VALID_S else Verdict.UNDECIDED


@dataclass(frozen=True)
class WheelCheck:
    """A wheel as configured and with each single sign flip."""

    wheel: str
    as_configured: Outcome
    flips: tuple[tuple[Flip, Outcome], ...]

    @property
    def suggestions(self) -> list[Flip]:
        """The single flips that make a contradicting wheel consistent."""
        if self.as_configured.verdict is not Verdict.CONTRADICTION:
            return []
        return [f for f, o in self.flips if o.verdict is Verdict.CONSISTENT]


def flip(wheel: WheelConfig, role: str) -> tuple[WheelConfig, Flip]:
    """The wheel with ``role``'s sign flipped in the axis map of the input that carries it."""
    for k, inp in enumerate(wheel.inputs):
        if role in inp.signals:
            source, sign = inp.axes.terms[role]
            term = f"{'-' if sign > 0 else ''}{source}"
            axes = AxisMap({**inp.axes.terms, role: (source, -sign)})
            inputs = (*wheel.inputs[:k], replace(inp, axes=axes), *wheel.inputs[k + 1 :])
            return replace(wheel, inputs=inputs), Flip(wheel.position, role, inp.name, term)
    raise ValueError(f"wheel {wheel.position}: no input carries {role!r}")


def check_axes(
    config: ServiceConfig, replay: Callable[[ServiceConfig], OfflineResult]
) -> list[WheelCheck]:
    """Per wheel, the outcome as configured and with each single sign flip; ``replay`` runs
    the log through the core with a config (replay.offline)."""
    configured = _outcomes(config, replay)
    flipped: dict[str, list[tuple[Flip, Outcome]]] = {w.position: [] for w in config.wheels}
    for role in ROLES:
        pairs = [flip(w, role) for w in config.wheels]
        outcomes = _outcomes(replace(config, wheels=tuple(w for w, _ in pairs)), replay)
        for _, f in pairs:
            flipped[f.wheel].append((f, outcomes[f.wheel]))
    return [
        WheelCheck(w.position, configured[w.position], tuple(flipped[w.position]))
        for w in config.wheels
    ]


def _outcomes(
    config: ServiceConfig, replay: Callable[[ServiceConfig], OfflineResult]
) -> dict[str, Outcome]:
    with _confirmations() as seen:
        result = replay(config)
    valid = {w.position: 0 for w in config.wheels}
    for row in result.rows:
        if row.fields["quality"] == "VALID":
            valid[row.wheel] += 1
    return {
        w: Outcome(tuple((c, t) for wheel, c, t in seen if wheel == w), n * config.tick_s)
        for w, n in valid.items()
    }


class _Collect(logging.Filter):
    """Takes the wheels' confirmations out of the log (they are reported per wheel)."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[tuple[str, Finding, int]] = []

    def filter(self, record: logging.LogRecord) -> bool:
        event = getattr(record, "plausibility", None)
        if event is None:
            return True
        self.seen.append(event)
        return False


@contextmanager
def _confirmations() -> Iterator[list[tuple[str, Finding, int]]]:
    """The wheels' confirmations (position, culprit, tick time) while the block runs."""
    logger = logging.getLogger(CORE_LOGGER)
    collect = _Collect()
    level = logger.level
    if not logger.isEnabledFor(logging.WARNING):
        logger.setLevel(logging.WARNING)
    logger.addFilter(collect)
    try:
        yield collect.seen
    finally:
        logger.removeFilter(collect)
        logger.setLevel(level)


def log_replayer(
    log: Path, tolerant: bool
) -> tuple[Callable[[ServiceConfig], OfflineResult], str | None]:
    """A function running ``log`` through the core with a config, and the read error that
    ended the reading early (``None``: read whole). A log that gives nothing before its
    error raises that :class:`~replay.mcap_reader.RecordingError` or
    :class:`~replay.io.LogError`."""
    from tiremu.replay.estimate_table import is_recording
    from tiremu.replay.offline import replay_log, replay_recording

    if is_recording(log):
        from tiremu.replay.mcap_reader import RecordingError, read_records

        records = []
        try:
            for rec in read_records(log, tolerant=tolerant):
                records.append(rec)
        except RecordingError as err:
            if not records:
                raise
            return (lambda config: replay_recording(records, config)), str(err)
        return (lambda config: replay_recording(records, config)), None
    from tiremu.replay.io import LogError, read_log

    frames = []
    error = None
    try:
        for f in read_log(log, tolerant=tolerant):
            frames.append((f.t_s, f.channel, f.msg))
    except LogError as err:
        if not frames:
            raise
        error = str(err)
    return (lambda config: replay_log(frames, config)), error
