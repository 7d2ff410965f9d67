"""The service's MCAP recorder: never blocks the main loop, survives a kill, stops on a full disk.

The main loop calls :meth:`Recorder.frame`, :meth:`~Recorder.tx`, :meth:`~Recorder.tick`,
:meth:`~Recorder.event` and :meth:`~Recorder.estimate` (``tiremu record`` also
:meth:`~Recorder.decoded`). Each takes a snapshot of its arguments, gives it the next
sequence number (one counter shared by all channels) and puts it into a bounded queue with
``put_nowait``; when the queue is full the record is dropped and counted
(:attr:`Recorder.dropped`; the service feeds that count to the core as an event, and a
dropped record leaves a gap in the sequence numbers). None of these calls does I/O, and
none raises.

One writer thread drains the queue into :class:`daemon.mcap_writer.McapWriter` (JSON
messages, zstd or lz4 chunks of at most ``chunk_size`` bytes) and calls ``flush()`` every
``flush_interval`` seconds, so a SIGKILL loses about that much (``flush`` does not fsync: a
power loss may lose more). The format is :mod:`daemon.mcap_format`.

Files: ``DIR/PREFIX-YYYYmmddTHHMMSSZ-NNNN.mcap`` (or the names a ``namer`` gives each
segment index), written as ``....mcap.part`` and renamed when the segment is finished (on
:meth:`Recorder.close` or rotation by size or time); an unfinished ``.part`` file is
readable with :mod:`replay.mcap_reader` and repairable with ``replay.mcap_reader.recover``.
Every segment is self-contained: the attachments (config, DBC, calibration files, read once
at construction), metadata ``tiremu`` (software version, recording id, segment index, first
sequence, tire state as JSON) and ``tiremu.attachments`` (file name -> SHA-256), and the
schemas. Files are created with mode 0640 (set with ``fchmod``, whatever the umask): the
service's user writes, the operator group (the unit's ``Group=``, or a setgid recording
directory) reads, others get nothing.

The state is a :class:`dbc.quality.RecordingState`, as the status frame reports it. On an
``OSError`` (ENOSPC/EDQUOT: ``STOPPED_DISK_FULL``, else ``STOPPED_ERROR``) the recorder
stops writing for good, leaves the ``.part`` file as it is, and drops and counts every
later record; :attr:`Recorder.error` says why.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import queue
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any, Final, cast

import can

from tiremu.daemon import mcap_format as fmt
from tiremu.daemon.mcap_writer import COMPRESSION, AttachmentFile, Compression, McapWriter
from tiremu.daemon.retention import enforce_quota
from tiremu.dbc.quality import RecordingState

__all__ = ["Namer", "Recorder", "SegmentFile", "create_file"]

Namer = Callable[[int], Path]
"""The final path of the segment with an index (0, 1, ...)."""

_LOG: Final = logging.getLogger("tiremu.recording")
_DISK_FULL: Final = frozenset({errno.ENOSPC, errno.EDQUOT})
_STOP: Final = object()
_STOPPED: Final = (RecordingState.STOPPED_DISK_FULL, RecordingState.STOPPED_ERROR)

# One queued record: (topic, sequence, log_time ns, encoder, encoder arguments).
_Item = tuple[str, int, int, Callable[..., bytes], tuple[Any, ...]]


def create_file(path: Path, mode: int) -> int:
    """A new file's descriptor, open for writing, with ``mode`` whatever the umask;
    ``OSError`` if it exists (a recording never overwrites)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, mode)
    try:
        os.fchmod(fd, mode)
    except OSError:
        os.close(fd)
        raise
    return fd


class SegmentFile:
    """Unbuffered, exclusively created output file of one segment (the MCAP writer batches)."""

    def __init__(self, path: Path, mode: int) -> None:
        self.path = path
        self._fd = create_file(path, mode)
        self._pos = 0

    def write(self, data: bytes | memoryview) -> int:
        """Write all of ``data``."""
        view = memoryview(data).cast("B")
        total = len(view)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        self._pos += total
        return total

    def tell(self) -> int:
        """Bytes written so far."""
        return self._pos

    def flush(self) -> None:
        """Nothing to do: every write goes to the kernel at once."""

    def fsync(self) -> None:
        """Force the file's data to the disk."""
        os.fsync(self._fd)

    def close(self) -> None:
        """Close the file descriptor (once)."""
        if self._fd >= 0:
            fd, self._fd = self._fd, -1
            os.close(fd)


class Recorder:
    """Records frames, ticks, events and estimates to rotating MCAP segments.

    Build it, :meth:`start` it (or use it as a context manager), feed it from the main
    loop, :meth:`close` it. ``rotate_bytes``/``rotate_seconds`` of ``None`` turn that
    rotation off; a segment exceeds ``rotate_bytes`` by at most about one chunk.
    ``namer`` names the segments instead of ``directory`` and ``prefix``; ``channels``
    adds topics with their ``(schema name, JSON Schema)`` (for :meth:`decoded`).
    ``quota_bytes``: the segment directory's quota, kept as each segment opens by deleting
    the oldest finished recordings (daemon.retention); needs ``rotate_bytes``.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        *,
        prefix: str = "tiremu",
        namer: Namer | None = None,
        channels: Mapping[str, tuple[str, bytes]] | None = None,
        attachments: Iterable[str | os.PathLike[str]] = (),
        tire_state: Mapping[str, Any] | None = None,
        rotate_bytes: int | None = 512 * 2**20,
        rotate_seconds: float | None = None,
        quota_bytes: int | None = None,
        queue_size: int = 16384,
        compression: Compression = "zstd",
        chunk_size: int = 256 * 1024,
        flush_interval: float = 0.5,
        file_mode: int = 0o640,
    ) -> None:
        if not fmt.is_name(prefix):
            raise ValueError(f"recording prefix must match [A-Za-z0-9_.-]+, got {prefix!r}")
        if compression not in COMPRESSION:
            raise ValueError(f"compression must be zstd, lz4 or none, got {compression!r}")
        if queue_size < 1 or chunk_size < 1024:
            raise ValueError("queue_size must be >= 1 and chunk_size >= 1024")
        if not 0 < flush_interval <= 1.0:
            raise ValueError(f"flush_interval must be in (0, 1] s, got {flush_interval}")
        if rotate_bytes is not None and rotate_bytes < 4096:
            raise ValueError(f"rotate_bytes must be >= 4096, got {rotate_bytes}")
        if rotate_seconds is not None and rotate_seconds <= 0:
            raise ValueError(f"rotate_seconds must be > 0, got {rotate_seconds}")
        if quota_bytes is not None and (rotate_bytes is None or quota_bytes < 2 * rotate_bytes):
            raise ValueError(f"quota_bytes must be >= 2 * rotate_bytes, got {quota_bytes}")
        self.directory = Path(directory)
        self.prefix = prefix
        self._namer = namer
        self._extra_channels = dict(channels or {})
        self.attachments: tuple[AttachmentFile, ...] = tuple(
            AttachmentFile.read(p) for p in attachments
        )
        names = [a.name for a in self.attachments]
        if len(set(names)) != len(names):
            raise ValueError(f"attachment file names must be unique, got {names}")
        self.tire_state: dict[str, Any] = dict(tire_state or {})
        self._tire_state_json = json.dumps(self.tire_state, sort_keys=True, allow_nan=False)
        self.rotate_bytes = rotate_bytes
        self.rotate_seconds = rotate_seconds
        self.quota_bytes = quota_bytes
        self.flush_interval = flush_interval
        self.file_mode = file_mode
        self.recording_id = uuid.uuid4().hex
        self._compression: Compression = compression
        self._chunk_size = chunk_size
        self._queue: queue.Queue[_Item | object] = queue.Queue(maxsize=queue_size)
        self._lock = threading.Lock()
        self._next_seq = 1
        self._accepting = False
        self._state = RecordingState.OFF
        self._error: str | None = None
        self._dropped_caller = 0  # changed under self._lock only
        self._dropped_writer = 0  # changed by the writer thread only
        self._written = 0
        self._drops_reported = 0
        self._last_written_seq = 0  # the writer thread's
        self._topics: dict[tuple[str, bool], str] = {}
        self._estimate_topics: dict[str, str] = {}
        self._warned: set[str] = set()
        self._thread: threading.Thread | None = None
        self._opened = threading.Event()
        self._closing = threading.Event()
        self._close_deadline = 0.0
        self._segments: list[Path] = []
        self._base = ""
        self._segment_index = 0
        self._file: SegmentFile | None = None
        self._writer: McapWriter | None = None
        self._segment_started = 0.0
        self._segment_records = 0

    # -- the caller's side: never blocks, never raises --------------------------------

    @property
    def state(self) -> RecordingState:
        """OFF, ON, STOPPED_DISK_FULL or STOPPED_ERROR."""
        return self._state

    @property
    def dropped(self) -> int:
        """Records offered while on or stopped that are not in the recording."""
        return self._dropped_caller + self._dropped_writer

    def new_drops(self) -> int:
        """Records dropped since the previous call (call it from one thread only).

        The service feeds a non-zero result to the core (and the recording) as an event,
        e.g. ``recorder.event("recording_drops", t, wall, count=n)``.
        """
        total = self.dropped
        new, self._drops_reported = total - self._drops_reported, total
        return new

    @property
    def written(self) -> int:
        """Records written to the MCAP writer so far (all segments)."""
        return self._written

    @property
    def error(self) -> str | None:
        """Why the recorder stopped, if it did."""
        return self._error

    @property
    def segments(self) -> list[Path]:
        """The finished (renamed) segment files, oldest first."""
        return list(self._segments)

    @property
    def current_path(self) -> Path | None:
        """The ``.part`` file being written, if any."""
        f = self._file
        return f.path if f is not None else None

    def frame(self, bus: str, msg: can.Message, t_mono_ns: int, t_wall_ns: int) -> None:
        """Record a frame received on ``bus`` (topic ``/can/<bus>``)."""
        self._frame(bus, False, msg, t_mono_ns, t_wall_ns)

    def tx(self, bus: str, msg: can.Message, t_mono_ns: int, t_wall_ns: int) -> None:
        """Record a frame the service sent on ``bus`` (topic ``/can/<bus>/tx``)."""
        self._frame(bus, True, msg, t_mono_ns, t_wall_ns)

    def tick(self, t_mono_ns: int, t_wall_ns: int, missed: int) -> None:
        """Record an output tick and the ticks missed before it."""
        self._put(fmt.TICK_TOPIC, t_wall_ns, fmt.tick_json, (t_mono_ns, missed))

    def event(self, kind: fmt.EventKind, t_mono_ns: int, t_wall_ns: int, **fields: Any) -> None:
        """Record an event (bus state, send failure, recording drops, ...) with its fields,
        and the same as ``foxglove.Log`` on ``/tiremu/log`` (the next sequence number)."""
        self._put(fmt.EVENTS_TOPIC, t_wall_ns, fmt.event_json, (kind, t_mono_ns, fields))
        self._put(fmt.LOG_TOPIC, t_wall_ns, fmt.log_json, (kind, t_wall_ns, fields))

    def estimate(
        self, wheel: str, t_mono_ns: int, t_wall_ns: int, fields: Mapping[str, Any]
    ) -> None:
        """Record the content of ``wheel``'s estimate frame (mu, quality, mu_std, age, ...,
        gate) before encoding."""
        topic = self._estimate_topics.get(wheel)
        if topic is None:
            try:
                topic = self._estimate_topics[wheel] = fmt.estimate_topic(wheel)
            except ValueError as exc:
                self._reject(f"estimate: {exc}")
                return
        try:
            args = (wheel, t_mono_ns, dict(fields))
        except Exception as exc:
            self._reject(f"estimate fields: {exc!r}")
            return
        self._put(topic, t_wall_ns, fmt.estimate_json, args)

    def decoded(
        self,
        topic: str,
        bus: str,
        t_mono_ns: int,
        t_wall_ns: int,
        values: Mapping[str, float | None],
        codes: Mapping[str, str],
    ) -> None:
        """Record the decoded signals of one frame on ``topic``, one of the ``channels``
        (a value ``None`` has its reserved code in ``codes``)."""
        if topic not in self._extra_channels:
            self._reject(f"decoded: no channel {topic!r}")
            return
        args = (bus, t_mono_ns, dict(values), dict(codes))
        self._put(topic, t_wall_ns, fmt.decoded_json, args)

    def _frame(self, bus: str, tx: bool, msg: can.Message, t_mono_ns: int, t_wall: int) -> None:
        topic = self._topics.get((bus, tx))
        if topic is None:
            try:
                topic = self._topics[(bus, tx)] = fmt.can_topic(bus, tx)
            except ValueError as exc:
                self._reject(f"frame: {exc}")
                return
        try:
            args = fmt.frame_fields(bus, msg, t_mono_ns)
        except Exception as exc:
            self._reject(f"frame: not a python-can message: {exc!r}")
            return
        self._put(topic, t_wall, fmt.frame_json, args)

    def _put(
        self, topic: str, t_wall_ns: int, encode: Callable[..., bytes], args: tuple[Any, ...]
    ) -> None:
        if not self._accepting:
            if self._state in _STOPPED:
                with self._lock:
                    self._dropped_caller += 1
            return
        with self._lock:
            seq = self._next_seq
            self._next_seq = seq + 1
            try:
                self._queue.put_nowait((topic, seq, t_wall_ns, encode, args))
            except queue.Full:
                self._dropped_caller += 1

    def _reject(self, why: str) -> None:
        """A record that cannot be recorded: counted as dropped, logged once per reason."""
        if not self._accepting and self._state not in _STOPPED:
            return  # off, or closing: ignored
        with self._lock:
            self._dropped_caller += 1
        if why not in self._warned and len(self._warned) < 100:
            self._warned.add(why)
            _LOG.error("recording: dropped a record: %s", why)

    # -- life cycle --------------------------------------------------------------------

    def start(self, timeout: float = 1.0) -> RecordingState:
        """Start the writer thread and open the first segment; returns the state.

        A failure to open the first segment (missing directory, no space) gives state
        STOPPED_ERROR / STOPPED_DISK_FULL, not an exception.
        """
        if self._thread is not None:
            raise RuntimeError("a Recorder is started once")
        self._thread = threading.Thread(target=self._run, name="tiremu-recorder", daemon=True)
        self._thread.start()
        self._opened.wait(timeout)
        return self._state

    def close(self, timeout: float = 1.0) -> None:
        """Finish the current segment (footer, rename) and stop, within about ``timeout`` s.

        Records still queued when the drain time (60 % of ``timeout``) is up are dropped
        and counted; records offered after ``close()`` began are ignored. Idempotent;
        never raises.
        """
        thread = self._thread
        self._accepting = False
        if thread is None or self._closing.is_set():
            if thread is not None:
                thread.join(max(0.0, self._close_deadline - time.monotonic()))
            return
        self._close_deadline = time.monotonic() + timeout
        self._closing.set()
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(_STOP)
        thread.join(timeout)
        if thread.is_alive():
            _LOG.error("recording: writer thread did not finish within %.1f s", timeout)

    def __enter__(self) -> Recorder:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the writer thread ---------------------------------------------------------------

    def _run(self) -> None:
        try:
            self._base = self._choose_base()
            self._open_segment()
        except Exception as exc:
            self._fail(exc)
        finally:
            self._accepting = self._state is RecordingState.ON and not self._closing.is_set()
            self._opened.set()
        next_flush = time.monotonic() + self.flush_interval
        while not self._closing.is_set():
            try:
                item = self._queue.get(timeout=max(0.0, next_flush - time.monotonic()))
            except queue.Empty:
                item = None
            if item is _STOP:
                break
            if item is not None:
                self._safe_handle(cast(_Item, item))
            now = time.monotonic()
            if now >= next_flush:
                next_flush = now + self.flush_interval
                self._guard(self._flush)
                self._guard(self._maybe_rotate_by_time)
        self._drain_and_finish()

    def _drain_and_finish(self) -> None:
        drain_until = self._close_deadline - 0.4 * max(0.0, self._close_deadline - time.monotonic())
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                break
            if item is _STOP:
                continue
            if time.monotonic() < drain_until:
                self._safe_handle(cast(_Item, item))
            else:
                self._dropped_writer += 1
        if self._state is RecordingState.ON:
            self._guard(lambda: self._finish_segment("close"))
        if self._state is RecordingState.ON:
            self._state = RecordingState.OFF

    def _safe_handle(self, item: _Item) -> None:
        self._guard(lambda: self._handle(item))

    def _guard(self, action: Callable[[], None]) -> None:
        """Run ``action``; any exception stops the recorder (the thread itself goes on)."""
        try:
            action()
        except Exception as exc:
            self._fail(exc)

    def _handle(self, item: _Item) -> None:
        topic, seq, t_wall, encode, args = item
        writer = self._writer
        if self._state is not RecordingState.ON or writer is None:
            self._dropped_writer += 1
            return
        try:
            data = encode(*args)
        except (TypeError, ValueError) as exc:
            self._dropped_writer += 1
            why = f"{topic}: {exc}"
            if why not in self._warned and len(self._warned) < 100:
                self._warned.add(why)
                _LOG.error("recording: dropped a record that cannot be encoded: %s", why)
            return
        writer.message(topic, t_wall, data, seq)
        self._written += 1
        self._last_written_seq = seq
        self._segment_records += 1
        if self.rotate_bytes is not None and self._segment_size() >= self.rotate_bytes:
            self._rotate("size")

    def _segment_size(self) -> int:
        f = self._file
        return f.tell() if f is not None else 0

    def _choose_base(self) -> str:
        if self._namer is not None:
            return ""
        self.directory.mkdir(parents=True, exist_ok=True)
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
        existing = {p.name for p in self.directory.iterdir()}
        base = f"{self.prefix}-{stamp}"
        n = 1
        while any(name.startswith(base + "-") for name in existing):
            n += 1
            base = f"{self.prefix}-{stamp}.{n}"
        return base

    def _final_path(self) -> Path:
        if self._namer is not None:
            return self._namer(self._segment_index)
        return self.directory / f"{self._base}-{self._segment_index:04d}.mcap"

    def _open_segment(self) -> None:
        final = self._final_path()
        f = SegmentFile(final.with_name(final.name + ".part"), self.file_mode)
        self._file = f
        if self.quota_bytes is not None and self.rotate_bytes is not None:
            # room for this segment: its cap plus about one chunk (daemon.retention)
            reserve = self.rotate_bytes + self._chunk_size
            enforce_quota(final.parent, self.quota_bytes, reserve, f.path)
        now_wall = time.time_ns()
        header = fmt.header_metadata(
            recording_id=self.recording_id,
            segment=str(self._segment_index),
            first_sequence=str(self._last_written_seq + 1),
            start_wall_ns=str(now_wall),
            start_mono_ns=str(time.monotonic_ns()),
            tire_state=self._tire_state_json,
        )
        writer = McapWriter(
            cast(IO[Any], f),
            header=header,
            channels=self._extra_channels,
            schemas=fmt.SCHEMAS,
            compression=self._compression,
            chunk_size=self._chunk_size,
        )
        for topic in (fmt.TICK_TOPIC, fmt.EVENTS_TOPIC):
            writer.channel(topic)
        writer.metadata("tiremu.attachments", {a.name: a.sha256 for a in self.attachments})
        for a in self.attachments:
            writer.attach(a.name, a.media_type, a.data, a.create_time_ns, now_wall)
        writer.flush()
        self._writer = writer
        self._segment_started = time.monotonic()
        self._segment_records = 0
        self._state = RecordingState.ON

    def _finish_segment(self, reason: str) -> None:
        writer, f = self._writer, self._file
        if writer is None or f is None:
            return
        writer.metadata(
            "tiremu.segment_end",
            {
                "reason": reason,
                "records": str(self._segment_records),
                "dropped_total": str(self.dropped),
                "end_wall_ns": str(time.time_ns()),
            },
        )
        writer.finish()
        f.fsync()
        self._writer = None
        f.close()
        final = self._final_path()
        os.rename(f.path, final)
        self._file = None
        self._segments.append(final)

    def _rotate(self, reason: str) -> None:
        self._finish_segment(reason)
        self._segment_index += 1
        self._open_segment()

    def _maybe_rotate_by_time(self) -> None:
        if (
            self._state is RecordingState.ON
            and self.rotate_seconds is not None
            and time.monotonic() - self._segment_started >= self.rotate_seconds
            and self._segment_records > 0
        ):
            self._rotate("time")

    def _flush(self) -> None:
        if self._state is RecordingState.ON and self._writer is not None:
            self._writer.flush()

    def _fail(self, exc: BaseException) -> None:
        """Stop for good: state, reason, close the file as it is (left as ``.part``)."""
        if self._state in _STOPPED:
            return
        disk_full = isinstance(exc, OSError) and exc.errno in _DISK_FULL
        self._state = (
            RecordingState.STOPPED_DISK_FULL if disk_full else RecordingState.STOPPED_ERROR
        )
        where = self._file.path if self._file is not None else self.directory
        self._error = f"{where}: {exc!r}"
        self._accepting = False
        _LOG.error("recording stopped (%s): %s", self._state.name, self._error)
        self._writer = None
        if self._file is not None:
            with contextlib.suppress(OSError):
                self._file.close()
