"""What ``tiremu record`` writes to: MCAP through :class:`daemon.recording.Recorder`
(with the decoded signals of :class:`replay.decoded.DbcDecoder`), or candump logs.

A candump log (``(sec.usec) bus ID#DATA``) is flushed at least every ``FLUSH_S`` seconds
and created with mode 0640 whatever the umask, as the MCAP recordings. With rotation the
files are ``OUT-0000.ext``, ``OUT-0001.ext``, ...; without, exactly ``OUT``.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Final

import can

from tiremu.daemon.recording import Recorder, create_file
from tiremu.dbc.quality import RecordingState
from tiremu.replay.decoded import DbcDecoder
from tiremu.replay.io.candump import candump_line

__all__ = ["FLUSH_S", "CandumpWriter", "RecordSink", "segment_path"]

FLUSH_S: Final = 0.5  # candump logs are flushed at least this often
LOG_FILE_MODE: Final = 0o640  # candump logs: as the MCAP recordings


def segment_path(output: Path, rotating: bool, index: int) -> Path:
    """The file of segment ``index``: ``output`` itself, or ``OUT-NNNN.ext`` when rotating."""
    if not rotating:
        return output
    return output.with_name(f"{output.stem}-{index:04d}{output.suffix}")


class CandumpWriter:
    """Writes candump log files with rotation, flushed at least every ``FLUSH_S`` seconds.

    ``rotate_bytes``/``rotate_s`` of ``None`` turn that rotation off. An ``OSError`` (disk
    full) stops writing; :attr:`error` says why and what was written stays.
    """

    def __init__(
        self,
        output: Path,
        channel: str,
        *,
        rotate_bytes: int | None = None,
        rotate_s: float | None = None,
    ) -> None:
        self.output = output
        self.channel = channel
        self.rotate_bytes = rotate_bytes
        self.rotate_s = rotate_s
        self.rotating = rotate_bytes is not None or rotate_s is not None
        self.files: list[Path] = []
        self.written = 0
        self.error: str | None = None
        self._index = 0
        self._f: IO[str] | None = None
        self._size = 0
        self._lines = 0
        self._opened = 0.0
        self._next_flush = 0.0

    def start(self) -> None:
        """Open the first file (``OSError`` if it exists or cannot be created)."""
        self._open()

    def _open(self) -> None:
        path = segment_path(self.output, self.rotating, self._index)
        fd = create_file(path, LOG_FILE_MODE)
        self._f = os.fdopen(fd, "w", encoding="ascii", buffering=1 << 16)
        self.files.append(path)
        self._size = self._lines = 0
        self._opened = time.monotonic()
        self._next_flush = self._opened + FLUSH_S

    def frame(self, msg: can.Message, t_wall_ns: int) -> None:
        """Write one frame (a stopped writer ignores it)."""
        f = self._f
        if f is None:
            return
        line = candump_line(msg, t_wall_ns, self.channel)
        try:
            f.write(line)
            self._size += len(line)
            self._lines += 1
            self.written += 1
            if self.rotate_bytes is not None and self._size >= self.rotate_bytes:
                self._rotate()
        except OSError as exc:
            self._fail(exc)

    def poll(self) -> None:
        """Flush and rotate by time when due; call it at least every few hundred ms."""
        f = self._f
        if f is None:
            return
        now = time.monotonic()
        try:
            if now >= self._next_flush:
                f.flush()
                self._next_flush = now + FLUSH_S
            if self.rotate_s is not None and now - self._opened >= self.rotate_s and self._lines:
                self._rotate()
        except OSError as exc:
            self._fail(exc)

    def _rotate(self) -> None:
        self._finish()
        self._index += 1
        self._open()

    def _finish(self) -> None:
        f, self._f = self._f, None
        if f is not None:
            try:
                f.flush()
                os.fsync(f.fileno())
            finally:
                f.close()

    def _fail(self, exc: OSError) -> None:
        self.error = f"{self.files[-1] if self.files else self.output}: {exc.strerror or exc}"
        f, self._f = self._f, None
        if f is not None:
            with contextlib.suppress(OSError):
                f.close()

    def close(self) -> None:
        """Flush, fsync and close the current file (idempotent)."""
        try:
            self._finish()
        except OSError as exc:
            self._fail(exc)


class RecordSink:
    """What ``tiremu record`` writes to: an MCAP recorder (frames, and the decoded signals
    with ``decoder``) or a candump writer, behind one interface."""

    def __init__(
        self,
        kind: str,
        output: Path,
        bus_name: str,
        rotate_bytes: int | None,
        rotate_s: float | None,
        dbc: Sequence[Path],
    ) -> None:
        self.bus_name = bus_name
        self.decoder = DbcDecoder(dbc) if dbc else None
        self.mcap: Recorder | None = None
        self.log: CandumpWriter | None = None
        rotating = rotate_bytes is not None or rotate_s is not None
        if kind == ".mcap":
            self.mcap = Recorder(
                output.parent,
                namer=lambda index: segment_path(output, rotating, index),
                channels=self.decoder.channels if self.decoder else None,
                attachments=dbc,
                rotate_bytes=rotate_bytes,
                rotate_seconds=rotate_s,
            )
        else:
            self.log = CandumpWriter(output, bus_name, rotate_bytes=rotate_bytes, rotate_s=rotate_s)

    def start(self) -> str | None:
        """Open the output; an error line or ``None``."""
        if self.mcap is not None:
            state = self.mcap.start()
            if state is RecordingState.ON:
                return None
            return f"cannot record: {self.mcap.error or state.name}"
        assert self.log is not None
        try:
            self.log.start()
        except OSError as exc:
            return f"{self.log.output}: cannot create: {exc.strerror or exc}"
        return None

    def frame(self, msg: can.Message, t_mono_ns: int, t_wall_ns: int) -> None:
        if self.mcap is not None:
            self.mcap.frame(self.bus_name, msg, t_mono_ns, t_wall_ns)
            if self.decoder is not None:
                decoded = self.decoder.decode(msg)
                if decoded is not None:
                    topic, values, codes = decoded
                    self.mcap.decoded(topic, self.bus_name, t_mono_ns, t_wall_ns, values, codes)
        elif self.log is not None:
            self.log.frame(msg, t_wall_ns)

    def poll(self) -> None:
        if self.log is not None:
            self.log.poll()

    @property
    def error(self) -> str | None:
        if self.mcap is not None:
            return None if self.mcap.state is RecordingState.ON else self.mcap.error
        return self.log.error if self.log is not None else None

    def close(self) -> tuple[list[Path], int, int]:
        """Finish the output; ``(files, records written, records dropped)``."""
        if self.mcap is not None:
            self.mcap.close(timeout=5.0)
            files = self.mcap.segments
            part = self.mcap.current_path
            if part is not None and part.exists():
                files.append(part)
            return files, self.mcap.written, self.mcap.dropped
        assert self.log is not None
        self.log.close()
        return list(self.log.files), self.log.written, 0
