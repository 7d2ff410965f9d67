"""What ``tiremu monitor`` knows of a bus: the estimates, the status and the inputs' health.

:class:`Monitor` is fed received frames with their receive time (any monotonic seconds; the
caller's clock) and answers :meth:`Monitor.snapshot` at any time. It only reads: it decodes
the estimate frames (docs/can-interface.md section 3) and the status frame (section 4) with the
reference DBC, checks their E2E protection (section 5) with one :class:`dbc.e2e.E2EReceiver`
per frame, and counts the input frames the config names against their configured rates.
No bus, no clock, no printing here (``replay.monitor_cli`` renders a snapshot).
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Final

from tiremu.dbc.e2e import E2EReceiver, E2EStatus
from tiremu.dbc.quality import BusState, Gate, Quality, RecordingState, ServiceState

if TYPE_CHECKING:
    import can
    from cantools.database.can import Message

    from tiremu.daemon.config import InputConfig, ServiceConfig

SPARK: Final = "▁▂▃▄▅▆▇█"
ESTIMATE_FIELDS: Final = {
    "mu": "Mu",
    "mu_std": "MuStd",
    "age": "Age",
    "slip_angle": "SlipAngle",
}
SLOW_SHARE: Final = 0.5  # an input below this share of its configured rate is slow


@dataclass
class WheelView:
    """The last estimate frame of one wheel and its E2E counts (every status counted)."""

    position: str
    estimate_id: int
    receiver: E2EReceiver
    e2e: Counter[E2EStatus] = field(default_factory=Counter)
    fields: dict[str, Any] | None = None  # estimate record: mcap_format.estimate_json fields
    last_t: float | None = None
    history: deque[tuple[float, float | None]] = field(default_factory=deque)


@dataclass
class InputView:
    """Receive times of one configured input (times within the rate window only)."""

    config: InputConfig
    times: deque[float] = field(default_factory=deque)
    last_t: float | None = None
    count: int = 0


@dataclass(frozen=True)
class InputHealth:
    """One input's health at a snapshot: ``state`` is OK, SLOW, MISSING or NEVER."""

    name: str
    frame_id: int
    rate_hz: float
    expected_hz: float
    age_s: float | None
    state: str


@dataclass(frozen=True)
class StatusView:
    """The status frame decoded (both pages, the latest of each) and its E2E counts."""

    service: str | None
    recording: str | None
    buses: dict[str, str]
    gates: dict[str, str]
    rejected: int | None
    missed: int | None
    e2e: dict[str, int]
    age_s: float | None


@dataclass(frozen=True)
class WheelSnapshot:
    """One wheel at a snapshot; ``fields`` is ``None`` before its first estimate frame."""

    position: str
    fields: dict[str, Any] | None
    age_s: float | None
    e2e: dict[str, int]
    mu_history: tuple[float | None, ...]


@dataclass(frozen=True)
class Snapshot:
    """Everything the monitor shows at time ``t``."""

    t: float
    wheels: tuple[WheelSnapshot, ...]
    status: StatusView
    inputs: tuple[InputHealth, ...]
    other_frames: int


def e2e_counts(counts: Counter[E2EStatus]) -> dict[str, int]:
    """The four counts shown: ok (incl. initial), lost (frames skipped), sequence, crc."""
    return {
        "ok": counts[E2EStatus.OK] + counts[E2EStatus.INITIAL] + counts[E2EStatus.OK_SOME_LOST],
        "lost": counts[E2EStatus.OK_SOME_LOST],
        "sequence": counts[E2EStatus.WRONG_SEQUENCE] + counts[E2EStatus.REPEATED],
        "crc": counts[E2EStatus.ERROR],
    }


def estimate_fields(decoded: dict[str, Any]) -> dict[str, Any]:
    """The estimate record (mcap_format's field names) of a DBC-decoded estimate frame.

    A value field holding a reserved code (decoded as its choice name) keeps that name.
    """
    out: dict[str, Any] = {}
    for key, signal in ESTIMATE_FIELDS.items():
        v = decoded[signal]
        out[key] = float(v) if isinstance(v, int | float) else str(v)
    quality = decoded["Quality"]
    out["quality"] = _enum_name(Quality, quality)
    out["lower_bound"] = bool(int(decoded["MuLowerBound"]))
    return out


def _enum_name(
    enum: type[Quality | Gate | BusState | ServiceState | RecordingState], v: Any
) -> str:
    """The enum member's name of a raw code (or of a cantools choice), else the code."""
    try:
        return enum(int(v)).name
    except (TypeError, ValueError):
        return str(v)


def sparkline(values: tuple[float | None, ...], top: float = 1.2) -> str:
    """One block character per value, 0..``top`` (higher: full); a gap is a space."""
    scale = max(top, max((v for v in values if v is not None), default=0.0))
    out = []
    for v in values:
        if v is None:
            out.append(" ")
        else:
            i = round(max(v, 0.0) / scale * (len(SPARK) - 1)) if scale > 0 else 0
            out.append(SPARK[min(i, len(SPARK) - 1)])
    return "".join(out)


class Monitor:
    """Decodes what tiremu sends and counts what it receives; see the module docstring.

    Invariants: a frame is fed once, with a receive time that never goes back; frames of
    IDs the config does not name are only counted (:attr:`other_frames`).
    """

    def __init__(
        self,
        config: ServiceConfig,
        estimate_message: Message,
        status_message: Message,
        *,
        window_s: float = 1.0,
        history_s: float = 10.0,
        history_points: int = 40,
    ) -> None:
        if not (window_s > 0 and history_s > 0 and history_points > 0):
            raise ValueError("window_s, history_s and history_points must be > 0")
        self.config = config
        self._est_msg = estimate_message
        self._status_msg = status_message
        self.window_s = window_s
        self.history_s = history_s
        self.history_points = history_points
        self.wheels = {
            w.estimate_id: WheelView(w.position, w.estimate_id, E2EReceiver(w.data_id))
            for w in config.wheels
        }
        self.inputs: dict[tuple[int, bool], InputView] = {}
        for w in config.wheels:
            for i in w.inputs:
                self.inputs.setdefault((i.frame_id, i.extended), InputView(i))
        self._status_rx = E2EReceiver(config.status_data_id)
        self._status_e2e: Counter[E2EStatus] = Counter()
        self._pages: dict[int, dict[str, Any]] = {}
        self._status_t: float | None = None
        self.other_frames = 0
        self.other_ids: Counter[tuple[int, bool]] = Counter()  # (ID, extended) of those
        self.last_estimate: tuple[str, dict[str, Any]] | None = None

    def feed(self, t: float, msg: can.Message) -> str | None:
        """Take one frame received at ``t`` [s]; returns ``"estimate"``, ``"status"``,
        ``"input"`` or ``None`` (another frame)."""
        if msg.is_error_frame or msg.is_remote_frame:
            self.other_frames += 1
            return None
        data = bytes(msg.data)
        if not msg.is_extended_id and msg.arbitration_id in self.wheels:
            self._estimate(t, self.wheels[msg.arbitration_id], data)
            return "estimate"
        if not msg.is_extended_id and msg.arbitration_id == self.config.status_id:
            self._status(t, data)
            return "status"
        key = (msg.arbitration_id, msg.is_extended_id)
        view = self.inputs.get(key)
        if view is None:
            self.other_frames += 1
            self.other_ids[key] += 1
            return None
        view.times.append(t)
        view.last_t = t
        view.count += 1
        while view.times and view.times[0] <= t - self.window_s:
            view.times.popleft()
        return "input"

    def _estimate(self, t: float, view: WheelView, data: bytes) -> None:
        status = view.receiver.receive(data)
        view.e2e[status] += 1
        if status is E2EStatus.ERROR or len(data) != self._est_msg.length:
            return
        decoded = self._est_msg.decode(data, decode_choices=True)
        view.fields = estimate_fields(dict(decoded))  # type: ignore[arg-type]
        view.last_t = t
        mu = view.fields["mu"]
        view.history.append((t, mu if isinstance(mu, float) else None))
        while view.history and view.history[0][0] < t - self.history_s:
            view.history.popleft()
        self.last_estimate = (view.position, view.fields)

    def _status(self, t: float, data: bytes) -> None:
        status = self._status_rx.receive(data)
        self._status_e2e[status] += 1
        if status is E2EStatus.ERROR or len(data) != self._status_msg.length:
            return
        decoded: dict[str, Any] = dict(self._status_msg.decode(data, decode_choices=False))  # type: ignore[arg-type]
        self._pages[int(decoded["Page"])] = decoded
        self._status_t = t

    def status_view(self, t: float) -> StatusView:
        """The status frame as last decoded (``None`` fields: that page not seen yet)."""
        p0, p1 = self._pages.get(0), self._pages.get(1)
        buses: dict[str, str] = {}
        gates: dict[str, str] = {}
        if p0 is not None:
            for i, name in enumerate(list(self.config.buses)[:4]):
                buses[name] = _enum_name(BusState, p0[f"BusState{i}"])
        if p1 is not None:
            for w in self.config.wheels:
                gates[w.position] = _enum_name(Gate, p1[f"FirstFailingGate_{w.position}"])
        return StatusView(
            service=None if p0 is None else _enum_name(ServiceState, p0["ServiceState"]),
            recording=None if p0 is None else _enum_name(RecordingState, p0["RecordingState"]),
            buses=buses,
            gates=gates,
            rejected=None if p1 is None else int(p1["RejectedFrames"]),
            missed=None if p1 is None else int(p1["MissedTicks"]),
            e2e=e2e_counts(self._status_e2e),
            age_s=None if self._status_t is None else t - self._status_t,
        )

    def input_health(self, t: float) -> tuple[InputHealth, ...]:
        """Each configured input: measured rate over the window and last-seen age.

        MISSING: none for longer than its timeout; SLOW: below half its configured rate
        over a full window; NEVER: not seen yet.
        """
        out = []
        for view in self.inputs.values():
            cfg = view.config
            while view.times and view.times[0] <= t - self.window_s:
                view.times.popleft()
            rate = len(view.times) / self.window_s
            age = None if view.last_t is None else t - view.last_t
            if age is None:
                state = "NEVER"
            elif age > cfg.timeout_s:
                state = "MISSING"
            elif rate < SLOW_SHARE * cfg.rate_hz and view.count > cfg.rate_hz * self.window_s:
                state = "SLOW"
            else:
                state = "OK"
            out.append(InputHealth(cfg.name, cfg.frame_id, rate, cfg.rate_hz, age, state))
        return tuple(out)

    def never_seen(self) -> str | None:
        """A warning naming the configured inputs never seen and the most frequent other
        IDs, or ``None`` when every input arrived."""
        missing = [v.config for v in self.inputs.values() if v.count == 0]
        if not missing:
            return None
        names = ", ".join(f"{c.name} {c.frame_id:#x}" for c in missing)
        top = ", ".join(
            f"{fid:#x}{'x' if ext else ''} ({n})" for (fid, ext), n in self.other_ids.most_common(5)
        )
        return f"no frame of the config's inputs {names}; most frequent other IDs: {top or 'none'}"

    def _history(self, view: WheelView, t: float) -> tuple[float | None, ...]:
        """mu over the last ``history_s`` in ``history_points`` bins (the last value of
        each bin; ``None``: no frame or no mu in it)."""
        bins: list[float | None] = [None] * self.history_points
        width = self.history_s / self.history_points
        for tt, mu in view.history:
            i = int((tt - (t - self.history_s)) / width)
            if 0 <= i < self.history_points:
                bins[i] = mu
            elif i == self.history_points:
                bins[-1] = mu
        return tuple(bins)

    def snapshot(self, t: float) -> Snapshot:
        """Everything at time ``t`` (not before the last frame fed)."""
        wheels = tuple(
            WheelSnapshot(
                v.position,
                None if v.fields is None else dict(v.fields),
                None if v.last_t is None else t - v.last_t,
                e2e_counts(v.e2e),
                self._history(v, t),
            )
            for v in self.wheels.values()
        )
        return Snapshot(t, wheels, self.status_view(t), self.input_health(t), self.other_frames)


def reference_monitor(config: ServiceConfig) -> Monitor:
    """A monitor decoding tiremu's frames with the reference DBC's layouts."""
    from tiremu.dbc import load_reference

    db = load_reference()
    return Monitor(config, db.get_message_by_name("EST_FL"), db.get_message_by_name("STATUS"))
