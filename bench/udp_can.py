"""A CAN bus between two processes for the service's bench: SocketCAN frames over loopback
UDP, so that the feeder runs in another process (python-can's virtual bus is in-process).

Each datagram is one SocketCAN ``struct can_frame`` (16 bytes, python-can's
``build_can_frame``); the kernel stamps it on arrival (SO_TIMESTAMPNS) and the bus reads
it with python-can's own SocketCAN receive function (``capture_message``: ``recvmsg``, the
kernel timestamp, the frame's fields), after a ``select`` as python-can's SocketCAN bus
does. Like a CAN socket, a full receive buffer drops datagrams and a send never waits for
the reader. Unlike one: no kernel CAN filters (every frame the feeder sends is an input)
and no error frames. python-can does not know it as an interface, so the service gets it
from a bus factory (as the tests' buses), with the receive buffer raised as
daemon.bus.create_bus does on SocketCAN.
"""

from __future__ import annotations

import contextlib
import select
import socket
import time
from multiprocessing.connection import Connection
from typing import Any

import can
from can.interfaces.socketcan.socketcan import build_can_frame, capture_message

SO_TIMESTAMPNS = 35  # <asm-generic/socket.h>; the socket module does not name it


def _socket(port: int, peer: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.connect(("127.0.0.1", peer))
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    return sock


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class UdpCanBus(can.BusABC):
    """Receives on 127.0.0.1:``channel``, sends to 127.0.0.1:``peer``."""

    def __init__(self, channel: Any, peer: int, receive_buffer_bytes: int, **kwargs: Any) -> None:
        self.socket = _socket(int(channel), peer)
        self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer_bytes)
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"udp 127.0.0.1:{channel}"

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        ready, _, _ = select.select([self.socket], [], [], timeout)
        return (capture_message(self.socket) if ready else None), True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        with contextlib.suppress(ConnectionRefusedError):  # the feeder is gone
            self.socket.send(build_can_frame(msg))

    def shutdown(self) -> None:
        super().shutdown()
        self.socket.close()


def feed_udp(
    port: int,
    peer: int,
    frames: list[bytes],
    input_id: int,
    estimate_id: int,
    rate: float,
    burst_s: float,
    conn: Connection,
    sent: Any,
) -> None:
    """The feeder process: waits for a window length on ``conn``, then sends ``frames``
    (cycled) to ``peer`` at ``rate`` per second, those due every ``burst_s`` at once,
    sleeping in between, counting them in ``sent`` (a shared ``multiprocessing.Value``),
    and reads the service's frames meanwhile. Sends back the count, the send times (wall
    ns) of the ``input_id`` frames, the kernel receive stamps of the ``estimate_id``
    frames and its CPU time."""
    sock = _socket(port, peer)
    sock.setblocking(False)
    key = input_id.to_bytes(4, "little")  # struct can_frame's can_id, a standard ID
    seconds = conn.recv()
    sends, estimates = [], []
    cpu0 = time.process_time()
    t0, k, n = time.perf_counter(), 0, len(frames)
    while (elapsed := time.perf_counter() - t0) < seconds:
        for _ in range(int(elapsed * rate) - k):
            frame = frames[k % n]
            # the service's buffer full, or its socket not yet bound: the frame is lost
            with contextlib.suppress(BlockingIOError, ConnectionRefusedError):
                sock.send(frame)
            if frame[:4] == key:
                sends.append(time.time_ns())
            k += 1
        sent.value = k
        while True:
            try:
                got = capture_message(sock)
            except can.CanOperationError:  # nothing waiting (EAGAIN)
                break
            if got is not None and got.arbitration_id == estimate_id:
                estimates.append(round(got.timestamp * 1e9))
        time.sleep(burst_s - (time.perf_counter() - t0) % burst_s)
    conn.send((k, sends, estimates, time.process_time() - cpu0))
