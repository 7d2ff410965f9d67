"""``tiremu record`` (a bus into MCAP or a candump log) and ``tiremu recover`` (repair MCAP).

``tiremu record -o OUT.mcap`` writes raw frames in the section 7 format through
:class:`daemon.recording.Recorder` (never blocks the receive loop, flushed every 0.5 s,
finished segments renamed from ``.part``), each frame with its monotonic receive time and
its wall time. ``--dbc FILE...`` adds one JSON topic per DBC message,
``/decoded/<message>``, with a JSON Schema of its signals (physical values, choices not
applied), in the same file and the same sequence as the frames; the DBC files are attached.

``tiremu record -o OUT.log`` writes a candump log (``(sec.usec) bus ID#DATA``), flushed at
least every 0.5 s. With ``--rotate-mb``/``--rotate-s`` the files are ``OUT-0000.mcap``,
``OUT-0001.mcap``, ...; without, exactly ``OUT``. Existing files are never overwritten.
SIGINT/SIGTERM or ``--duration`` stop cleanly with finished files; a SIGKILL loses at most
about a second (an MCAP ``.part`` file is then repaired with ``tiremu recover``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import FrameType
from typing import IO, Any, Final

import can
from mcap.writer import Writer

from daemon import mcap_format as fmt
from daemon.recording import Recorder
from replay.bus_options import BusOpenError, add_bus_arguments, bus_settings, describe, open_bus
from replay.mcap_reader import RecordingError, recover
from tiremu.cli import UsageError
from tiremu.outputs import add_force_argument, check_output

__all__ = [
    "DECODED_PREFIX",
    "CandumpWriter",
    "DbcDecoder",
    "McapRecorder",
    "add_arguments",
    "add_recover_arguments",
    "candump_line",
    "record",
    "run",
    "run_recover",
]

DECODED_PREFIX: Final = "/decoded/"
FLUSH_S: Final = 0.5  # candump logs are flushed at least this often
LOG_FILE_MODE: Final = 0o640  # candump logs: as the MCAP recordings
RCVBUF: Final = 4 * 2**20  # asked for on SocketCAN; the kernel caps it at net.core.rmem_max
CAN_ERR_FLAG: Final = 0x20000000
CANFD_BRS: Final = 0x01
CANFD_ESI: Final = 0x02
_BAD_NAME: Final = re.compile(r"[^A-Za-z0-9_.-]")


# -- decoded signals ---------------------------------------------------------------------


def _signal_schema(sig: Any) -> dict[str, Any]:
    parts = [str(sig.comment)] if getattr(sig, "comment", None) else []
    if sig.unit:
        parts.append(f"unit {sig.unit}")
    if sig.minimum is not None or sig.maximum is not None:
        parts.append(f"DBC range [{sig.minimum}, {sig.maximum}] (not checked)")
    schema: dict[str, Any] = {"type": "number"}
    if parts:
        schema["description"] = "; ".join(parts)
    return schema


class DbcDecoder:
    """Frame -> ``(topic, fields)`` for the messages of DBC files, with their JSON Schemas."""

    def __init__(self, paths: Sequence[Path]) -> None:
        from dbc.load import DbcError, load_dbc_files

        self.messages: dict[tuple[int, bool], tuple[Any, str]] = {}
        self.schemas: dict[str, bytes] = {}  # topic -> JSON Schema bytes
        self.undecodable = 0
        try:
            db = load_dbc_files(paths)
        except DbcError as exc:
            raise UsageError(str(exc)) from None
        names = ", ".join(p.name for p in paths)
        for message in db.messages:
            key = (int(message.frame_id), bool(message.is_extended_frame))
            topic = DECODED_PREFIX + _BAD_NAME.sub("_", message.name)
            if topic in self.schemas:
                raise UsageError(
                    f"{names}: message {message.name} and another have the topic {topic}"
                )
            self.messages[key] = (message, topic)
            self.schemas[topic] = json.dumps(
                self._schema(message, names), sort_keys=True, separators=(",", ":")
            ).encode()

    @staticmethod
    def _schema(message: Any, source: str) -> dict[str, Any]:
        props: dict[str, Any] = {
            "bus": {"type": "string", "description": "configured bus name"},
            "t_mono_ns": {
                "type": "integer",
                "minimum": 0,
                "description": "monotonic receive time, ns",
            },
        }
        for sig in message.signals:
            props[sig.name] = _signal_schema(sig)
        ident = f"0x{message.frame_id:X}{' (extended)' if message.is_extended_frame else ''}"
        return {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": f"tiremu.decoded.{message.name}",
            "description": f"DBC message {message.name}, ID {ident}, from {source}",
            "type": "object",
            "properties": props,
            "required": ["bus", "t_mono_ns"],
            "additionalProperties": False,
        }

    def decode(self, msg: can.Message) -> tuple[str, dict[str, float]] | None:
        """The topic and physical values of ``msg``, ``None`` if no DBC message (or bad length)."""
        if msg.is_error_frame or msg.is_remote_frame:
            return None
        found = self.messages.get((msg.arbitration_id, bool(msg.is_extended_id)))
        if found is None:
            return None
        message, topic = found
        try:
            values = message.decode(bytes(msg.data), decode_choices=False, scaling=True)
        except Exception:
            self.undecodable += 1
            return None
        return topic, {k: float(v) for k, v in values.items()}


def _decoded_json(bus: str, t_mono_ns: int, fields: Mapping[str, float]) -> bytes:
    record: dict[str, Any] = {"bus": bus, "t_mono_ns": int(t_mono_ns), **fields}
    return json.dumps(record, separators=(",", ":"), allow_nan=False).encode()


# -- MCAP ----------------------------------------------------------------------------------


def _segment_path(output: Path, rotating: bool, index: int) -> Path:
    if not rotating:
        return output
    return output.with_name(f"{output.stem}-{index:04d}{output.suffix}")


class McapRecorder(Recorder):
    """:class:`~daemon.recording.Recorder` with ``/decoded/<message>`` topics and fixed names.

    A small subclass instead of a second writer: decoded records then share the file,
    the chunking, the flushing and the one sequence counter with the frames. It overrides
    two internal hooks of ``Recorder`` (channel registration and the segment file name).
    """

    def __init__(
        self,
        output: Path,
        *,
        rotating: bool,
        decoded_schemas: Mapping[str, bytes] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(output.parent, prefix="tiremu-record", **kwargs)
        self.output = output
        self.rotating = rotating
        self.decoded_schemas = dict(decoded_schemas or {})

    def decoded(
        self, topic: str, bus: str, t_mono_ns: int, t_wall_ns: int, fields: Mapping[str, float]
    ) -> None:
        """Record the decoded signals of one frame (never blocks, never raises)."""
        self._put(topic, t_wall_ns, _decoded_json, (bus, t_mono_ns, dict(fields)))

    def _register_channel(self, writer: Writer, topic: str) -> int:
        schema = self.decoded_schemas.get(topic)
        if schema is None:
            return super()._register_channel(writer, topic)
        name = "tiremu.decoded." + topic[len(DECODED_PREFIX) :]
        schema_id: int = writer.register_schema(
            name=name, encoding=fmt.SCHEMA_ENCODING, data=schema
        )
        channel_id: int = writer.register_channel(
            topic=topic, message_encoding=fmt.MESSAGE_ENCODING, schema_id=schema_id, metadata={}
        )
        self._channels[topic] = channel_id
        writer.add_metadata(
            "tiremu.channel", {"id": str(channel_id), "topic": topic, "schema": name}
        )
        return channel_id

    def _final_path(self) -> Path:
        return _segment_path(self.output, self.rotating, self._segment_index)


# -- candump log -----------------------------------------------------------------------------


def candump_line(msg: can.Message, t_wall_ns: int, channel: str) -> str:
    """One ``candump -L`` line: ``(sec.usec) channel ID#DATA`` (``ID##F...`` for CAN FD)."""
    sec, ns = divmod(int(t_wall_ns), 1_000_000_000)
    arb = int(msg.arbitration_id)
    if msg.is_error_frame:
        ident = f"{CAN_ERR_FLAG | (arb & 0x1FFFFFFF):08X}"
    elif msg.is_extended_id:
        ident = f"{arb:08X}"
    else:
        ident = f"{arb:03X}"
    data = bytes(msg.data or b"")
    if msg.is_remote_frame:
        body = "R" + (f"{msg.dlc:X}" if 0 < msg.dlc <= 8 else "")
    elif msg.is_fd:
        flags = (CANFD_BRS if msg.bitrate_switch else 0) | (
            CANFD_ESI if msg.error_state_indicator else 0
        )
        body = f"#{flags:X}{data.hex().upper()}"
    else:
        body = data.hex().upper()
    return f"({sec:010d}.{ns // 1000:06d}) {channel} {ident}#{body}\n"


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
        path = _segment_path(self.output, self.rotating, self._index)
        # mode 0640 whatever the umask, as the MCAP recordings (daemon/recording.py)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, LOG_FILE_MODE)
        try:
            os.fchmod(fd, LOG_FILE_MODE)
        except OSError:
            os.close(fd)
            raise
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


# -- the command -------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``tiremu record``."""
    add_bus_arguments(parser, interface="socketcan", channel="vcan0")
    parser.add_argument(
        "--bus-name", default=None, help="bus name in the recording (default: channel)"
    )
    parser.add_argument(
        "-o", "--output", type=Path, required=True, help="OUT.mcap or OUT.log (candump)"
    )
    add_force_argument(parser)
    parser.add_argument(
        "--dbc",
        nargs="+",
        action="extend",
        default=[],
        type=Path,
        metavar="FILE",
        help="MCAP only: add /decoded/<message> topics decoded with these DBC files",
    )
    parser.add_argument("--rotate-mb", type=float, default=None, help="new file every MB megabytes")
    parser.add_argument("--rotate-s", type=float, default=None, help="new file every S seconds")
    parser.add_argument("--duration", type=float, default=None, help="stop after S seconds")


def _wall_ns(msg: can.Message) -> int:
    """The frame's wall-clock time: the bus timestamp if it is a wall time, else now."""
    now = time.time_ns()
    ts = msg.timestamp
    if ts and abs(ts * 1e9 - now) < 86_400e9:  # hardware timestamps on another base: use now
        return round(ts * 1e9)
    return now


def _raise_rcvbuf(bus: can.BusABC) -> None:
    sock = getattr(bus, "socket", None)
    if isinstance(sock, socket.socket):
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)


def _check_args(args: argparse.Namespace) -> tuple[str, str, int | None, float | None]:
    out: Path = args.output
    kind = out.suffix.lower()
    if kind not in (".mcap", ".log"):
        raise UsageError(f"{out}: the output must end in .mcap or .log")
    if args.dbc and kind != ".mcap":
        raise UsageError("--dbc needs an .mcap output (a candump log holds raw frames only)")
    channel = bus_settings(args).get("channel")
    bus_name = args.bus_name if args.bus_name is not None else str(channel)
    if not fmt._NAME_RE.fullmatch(bus_name):
        raise UsageError(f"bus name must match [A-Za-z0-9_.-]+, got {bus_name!r} (use --bus-name)")
    for name, value in (("--rotate-mb", args.rotate_mb), ("--rotate-s", args.rotate_s),
                        ("--duration", args.duration)):  # fmt: skip
        if value is not None and not (value > 0 and math.isfinite(value)):
            raise UsageError(f"{name} must be a positive number, got {value:g}")
    rotate_bytes = None if args.rotate_mb is None else max(4096, int(args.rotate_mb * 2**20))
    rotating = args.rotate_mb is not None or args.rotate_s is not None
    first = _segment_path(out, rotating, 0)
    if not out.parent.is_dir():
        raise UsageError(f"{out.parent}: no such directory")
    check_output(first, list(args.dbc), force=args.force)
    part = first.with_name(first.name + ".part")
    if part.exists() or part.is_symlink():
        raise UsageError(
            f"{part}: an unfinished recording exists (tiremu recover it, or remove it)"
        )
    if rotating and any(
        out.parent.glob(f"{glob_escape(out.stem)}-[0-9][0-9][0-9][0-9]{out.suffix}")
    ):
        raise UsageError(f"{out.parent}: has segments named {out.stem}-NNNN{out.suffix} already")
    return kind, bus_name, rotate_bytes, args.rotate_s


def glob_escape(text: str) -> str:
    """``text`` with glob metacharacters escaped."""
    return re.sub(r"([*?\[])", r"[\1]", text)


class _Sink:
    """What ``record`` writes to: an MCAP recorder or a candump writer, one interface."""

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
        self.mcap: McapRecorder | None = None
        self.log: CandumpWriter | None = None
        rotating = rotate_bytes is not None or rotate_s is not None
        if kind == ".mcap":
            self.mcap = McapRecorder(
                output,
                rotating=rotating,
                decoded_schemas=self.decoder.schemas if self.decoder else None,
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
            return None if state == "on" else f"cannot record: {self.mcap.error or state}"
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
                    self.mcap.decoded(decoded[0], self.bus_name, t_mono_ns, t_wall_ns, decoded[1])
        elif self.log is not None:
            self.log.frame(msg, t_wall_ns)

    def poll(self) -> None:
        if self.log is not None:
            self.log.poll()

    @property
    def error(self) -> str | None:
        if self.mcap is not None:
            return self.mcap.error if self.mcap.state.startswith("stopped") else None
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


def _open_bus(args: argparse.Namespace) -> can.BusABC:
    bus = open_bus(args)
    _raise_rcvbuf(bus)
    return bus


def record(
    args: argparse.Namespace,
    *,
    stop: threading.Event | None = None,
    ready: threading.Event | None = None,
) -> int:
    """Record until ``stop`` is set, SIGINT/SIGTERM (main thread only) or ``--duration``."""
    kind, bus_name, rotate_bytes, rotate_s = _check_args(args)
    stop = stop if stop is not None else threading.Event()
    sink = _Sink(kind, args.output, bus_name, rotate_bytes, rotate_s, args.dbc)
    where = describe(bus_settings(args))
    try:
        bus: can.BusABC | None = _open_bus(args)
    except BusOpenError as exc:
        print(f"tiremu record: error: {exc}", file=sys.stderr)
        return 1
    problem = sink.start()
    if problem is not None:
        assert bus is not None
        bus.shutdown()
        sink.close()
        print(f"tiremu record: error: {problem}", file=sys.stderr)
        return 1
    restore = _install_signals(stop)
    print(f"tiremu record: recording {where} as {bus_name} into {args.output}", file=sys.stderr)
    frames = bus_errors = 0
    began = time.monotonic()
    end = None if args.duration is None else began + args.duration
    backoff = 0.1
    if ready is not None:
        ready.set()
    try:
        while not stop.is_set():
            now = time.monotonic()
            if end is not None and now >= end:
                break
            if bus is None:  # lost: re-create with backoff
                try:
                    bus = _open_bus(args)
                    backoff = 0.1
                except (can.CanError, OSError) as exc:
                    print(f"tiremu record: cannot reopen bus {where}: {exc}", file=sys.stderr)
                    stop.wait(backoff)
                    backoff = min(backoff * 2, 2.0)
                    continue
            timeout = 0.2 if end is None else max(0.0, min(0.2, end - now))
            try:
                msg = bus.recv(timeout)
            except can.CanError as exc:
                bus_errors += 1
                print(f"tiremu record: receive error on {where}: {exc}", file=sys.stderr)
                with contextlib.suppress(Exception):
                    bus.shutdown()
                bus = None
                continue
            if msg is not None:
                sink.frame(msg, time.monotonic_ns(), _wall_ns(msg))
                frames += 1
            sink.poll()
            if sink.error is not None:
                break
        frames += _drain(bus, sink)
    except KeyboardInterrupt:
        pass
    finally:
        restore()
        if bus is not None:
            with contextlib.suppress(Exception):
                bus.shutdown()
        files, written, dropped = sink.close()
    elapsed = time.monotonic() - began
    names = ", ".join(str(p) for p in files) or "no file"
    extra = f"; {dropped:,} records dropped" if dropped else ""
    if sink.decoder is not None:
        extra += f"; {sink.decoder.undecodable:,} frames not decodable with the DBC"
    if bus_errors:
        extra += f"; {bus_errors:,} receive errors"
    print(
        f"tiremu record: {frames:,} frames in {elapsed:,.1f} s ({written:,} records) into "
        f"{names}{extra}",
        file=sys.stderr,
    )
    if sink.error is not None:
        print(f"tiremu record: error: {sink.error}", file=sys.stderr)
        return 1
    return 0


def _drain(bus: can.BusABC | None, sink: _Sink, limit_s: float = 0.5) -> int:
    """Record the frames already received when stopping (up to ``limit_s`` seconds)."""
    n = 0
    end = time.monotonic() + limit_s
    with contextlib.suppress(can.CanError):
        while bus is not None and time.monotonic() < end:
            msg = bus.recv(0)
            if msg is None:
                break
            sink.frame(msg, time.monotonic_ns(), _wall_ns(msg))
            n += 1
    return n


def _install_signals(stop: threading.Event) -> Callable[[], None]:
    """SIGINT/SIGTERM set ``stop`` (main thread only); returns the undo function."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for s, h in old.items():
            signal.signal(s, h)

    return restore


def run(args: argparse.Namespace) -> int:
    """Run ``tiremu record``; returns the exit status."""
    return record(args)


# -- recover ----------------------------------------------------------------------------------


def add_recover_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``tiremu recover``."""
    parser.add_argument("file", type=Path, help="a damaged or unfinished (.part) MCAP file")
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        help="the repaired file (default: FILE without .part, else FILE.recovered.mcap)",
    )
    add_force_argument(parser)


def _default_output(src: Path) -> Path:
    if src.name.endswith(".mcap.part"):
        plain = src.with_name(src.name[: -len(".part")])
        if not plain.exists():
            return plain
    stem = src.name.removesuffix(".part").removesuffix(".mcap")
    return src.with_name(f"{stem}.recovered.mcap")


def run_recover(args: argparse.Namespace) -> int:
    """Run ``tiremu recover``: 0 if something was recovered, 1 if nothing could be."""
    src: Path = args.file
    dst: Path = args.output if args.output is not None else _default_output(src)
    if not src.is_file():
        raise UsageError(f"{src}: no such file")
    check_output(dst, [src], force=args.force)
    # recover() writes DST.part first: for SRC = X.mcap.part and DST = X.mcap that would be
    # the source itself, so go through a temporary name and rename at the end.
    tmp = dst.with_name(f".{dst.name}.recovering")
    if src.resolve() in (tmp.resolve(), tmp.with_name(tmp.name + ".part").resolve(), dst.resolve()):
        raise UsageError(f"{dst}: would overwrite the source (give another -o)")
    for leftover in (tmp, tmp.with_name(tmp.name + ".part")):
        leftover.unlink(missing_ok=True)
    try:
        report = recover(src, tmp)
    except (RecordingError, OSError) as exc:  # OSError: writing DST (a full disk)
        for leftover in (tmp, tmp.with_name(tmp.name + ".part")):
            leftover.unlink(missing_ok=True)
        text = f"{dst}: {exc.strerror or exc}" if isinstance(exc, OSError) else str(exc)
        print(f"tiremu recover: error: {text}".replace(str(tmp), str(dst)), file=sys.stderr)
        return 1
    out = sys.stderr
    if report.kept == 0:
        tmp.unlink(missing_ok=True)
        kept = (
            f" (only the attachments {', '.join(report.attachments)})" if report.attachments else ""
        )
        print(
            f"tiremu recover: error: {src}: nothing to recover: no complete message{kept}", file=out
        )
        return 1
    if dst.exists() and not args.force:  # appeared meanwhile: never overwrite
        print(f"tiremu recover: error: {dst}: exists already; the result is in {tmp}", file=out)
        return 1
    os.rename(tmp, dst)
    total = "" if report.expected is None else f" of the {report.expected:,} the source holds"
    lost = [f"at least {report.lost_at_least:,} messages lost{total}"]
    if report.dropped:
        lost.append(f"{report.dropped:,} in corrupt chunks")
    if report.corrupt_chunks:
        lost.append(f"{report.corrupt_chunks:,} corrupt chunks")
    if report.damaged_ranges:
        lost.append(
            f"{report.skipped_bytes:,} damaged bytes skipped in {report.damaged_ranges:,} places"
        )
    if report.truncated_at is not None:
        lost.append(f"truncated at byte {report.truncated_at:,} (what follows is unknown)")
    if report.sequence_gaps:
        lost.append(f"{report.sequence_gaps:,} sequence numbers missing")
    source = "indexed" if report.indexed else "no index, read sequentially"
    print(f"tiremu recover: {src} ({source}) -> {dst}", file=out)
    print(
        f"tiremu recover: kept {report.kept:,} messages, {len(report.attachments)} attachments"
        f" ({', '.join(report.attachments) or 'none'}), {len(report.metadata)} metadata records",
        file=out,
    )
    print(f"tiremu recover: dropped: {'; '.join(lost)}", file=out)
    for problem in report.problems[:20]:
        print(f"tiremu recover:   {problem}", file=out)
    if len(report.problems) > 20:
        print(f"tiremu recover:   ... and {len(report.problems) - 20} more problems", file=out)
    return 0
