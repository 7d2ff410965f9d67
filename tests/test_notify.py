"""daemon.notify against real AF_UNIX datagram sockets (path and abstract)."""

from __future__ import annotations

import os
import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from tiremu.daemon.notify import Notifier

SEC = 1_000_000_000


def _receiver(address: str | bytes) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(address)
    sock.settimeout(2.0)
    return sock


def _pending(sock: socket.socket) -> list[bytes]:
    """Every datagram already queued on ``sock``, without waiting."""
    out = []
    timeout = sock.gettimeout()
    sock.setblocking(False)
    try:
        while True:
            out.append(sock.recv(4096))
    except BlockingIOError:
        return out
    finally:
        sock.settimeout(timeout)


@pytest.fixture
def path_socket(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    path = str(tmp_path / "notify.sock")
    sock = _receiver(path)
    yield path, sock
    sock.close()


@pytest.fixture
def abstract_socket() -> Iterator[tuple[str, socket.socket]]:
    name = f"tiremu-test-{os.getpid()}-{id(object())}"
    sock = _receiver(b"\0" + name.encode())
    yield "@" + name, sock
    sock.close()


@pytest.mark.parametrize("which", ["path_socket", "abstract_socket"])
def test_messages_arrive(which: str, request: pytest.FixtureRequest) -> None:
    address, sock = request.getfixturevalue(which)
    n = Notifier.from_environment({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "5000000"})
    assert n.enabled and n.watchdog_enabled
    assert n.ready()
    assert sock.recv(4096) == b"READY=1"
    assert n.status("running on can0")
    assert sock.recv(4096) == b"STATUS=running on can0"
    assert n.watchdog(10 * SEC)
    assert sock.recv(4096) == b"WATCHDOG=1"
    assert n.stopping("shutting down")
    assert sock.recv(4096) == b"STOPPING=1\nSTATUS=shutting down"
    assert n.send_errors == 0
    n.close()


def test_ready_with_status_and_multiline_status(path_socket: tuple[str, socket.socket]) -> None:
    address, sock = path_socket
    n = Notifier.from_environment({"NOTIFY_SOCKET": address})
    n.ready("listening")
    assert sock.recv(4096) == b"READY=1\nSTATUS=listening"
    # A newline would start a new assignment (e.g. a forged READY=1): it must not survive.
    n.status("bus-off\nREADY=1")
    assert sock.recv(4096) == b"STATUS=bus-off READY=1"


def test_watchdog_interval_with_injected_time(path_socket: tuple[str, socket.socket]) -> None:
    address, sock = path_socket
    n = Notifier.from_environment({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "5000000"})
    assert n.watchdog_interval_ns == SEC * 5 // 2
    t0 = 100 * SEC
    assert n.watchdog_due(t0)
    assert n.watchdog(t0)
    assert not n.watchdog_due(t0 + SEC * 5 // 2 - 1)
    assert not n.watchdog(t0 + 2 * SEC)
    assert n.watchdog_due(t0 + SEC * 5 // 2)
    assert n.watchdog(t0 + 3 * SEC)
    # The interval counts from the last ping sent (t0 + 3 s), not from t0.
    assert not n.watchdog(t0 + 5 * SEC)
    assert n.watchdog(t0 + 5 * SEC + SEC // 2)
    assert _pending(sock) == [b"WATCHDOG=1"] * 3


def test_watchdog_disabled_without_watchdog_usec(path_socket: tuple[str, socket.socket]) -> None:
    address, sock = path_socket
    n = Notifier.from_environment({"NOTIFY_SOCKET": address})
    assert not n.watchdog_enabled
    assert n.watchdog_interval_ns is None
    assert not n.watchdog_due(0)
    assert not n.watchdog(10 * SEC)
    assert _pending(sock) == []


@pytest.mark.parametrize("usec", ["0", "-5", "five", ""])
def test_watchdog_disabled_by_bad_watchdog_usec(usec: str) -> None:
    n = Notifier.from_environment({"NOTIFY_SOCKET": "@x", "WATCHDOG_USEC": usec})
    assert n.enabled
    assert not n.watchdog_enabled


def test_watchdog_pid_mismatch_disables_watchdog(path_socket: tuple[str, socket.socket]) -> None:
    address, sock = path_socket
    env = {"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "5000000"}
    other = Notifier.from_environment({**env, "WATCHDOG_PID": str(os.getpid() + 1)})
    assert not other.watchdog_enabled
    assert not other.watchdog(10 * SEC)
    assert other.ready()  # only the watchdog is for another process
    assert _pending(sock) == [b"READY=1"]
    mine = Notifier.from_environment({**env, "WATCHDOG_PID": str(os.getpid())})
    assert mine.watchdog_enabled
    assert Notifier.from_environment({**env, "WATCHDOG_PID": "123"}, pid=123).watchdog_enabled
    assert not Notifier.from_environment({**env, "WATCHDOG_PID": "x"}).watchdog_enabled


def test_default_environment_is_os_environ(
    path_socket: tuple[str, socket.socket], monkeypatch: pytest.MonkeyPatch
) -> None:
    address, sock = path_socket
    monkeypatch.setenv("NOTIFY_SOCKET", address)
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    n = Notifier.from_environment()
    assert n.watchdog_interval_ns == SEC
    assert n.ready()
    assert sock.recv(4096) == b"READY=1"


@pytest.mark.parametrize(
    "env",
    [{}, {"NOTIFY_SOCKET": ""}, {"NOTIFY_SOCKET": "relative/path"}, {"NOTIFY_SOCKET": "@"}],
)
def test_no_usable_socket_is_a_no_op(env: dict[str, str]) -> None:
    n = Notifier.from_environment({**env, "WATCHDOG_USEC": "5000000"})
    assert not n.enabled
    assert not n.watchdog_enabled
    assert not n.ready()
    assert not n.status("x")
    assert not n.watchdog_due(0)
    assert not n.watchdog(0)
    assert not n.stopping()
    assert n.send_errors == 0  # nothing was attempted


def test_missing_socket_path_does_not_raise_and_is_counted(tmp_path: Path) -> None:
    env = {"NOTIFY_SOCKET": str(tmp_path / "absent.sock"), "WATCHDOG_USEC": "1000000"}
    n = Notifier.from_environment(env)
    assert n.enabled
    assert not n.ready()
    assert not n.status("x")
    assert not n.watchdog(0)
    assert n.send_errors == 3
    assert isinstance(n.last_error, FileNotFoundError)
    # A failed ping is not a ping: it is still due on the next iteration.
    assert n.watchdog_due(1)


def test_socket_appearing_later_is_used(tmp_path: Path) -> None:
    path = tmp_path / "late.sock"
    n = Notifier.from_environment({"NOTIFY_SOCKET": str(path)})
    assert not n.ready()
    sock = _receiver(str(path))
    try:
        assert n.status("up")
        assert sock.recv(4096) == b"STATUS=up"
        assert n.send_errors == 1
    finally:
        sock.close()


def test_unbound_abstract_address_does_not_raise() -> None:
    n = Notifier.from_environment({"NOTIFY_SOCKET": f"@tiremu-nobody-{os.getpid()}"})
    assert not n.ready()
    assert n.send_errors == 1
    assert isinstance(n.last_error, ConnectionRefusedError)


def test_full_receiver_does_not_block(path_socket: tuple[str, socket.socket]) -> None:
    address, _ = path_socket
    n = Notifier.from_environment({"NOTIFY_SOCKET": address})
    # Nobody reads: the receive queue fills up and sends fail instead of blocking.
    results = [n.status("x" * 1000) for _ in range(10_000)]
    assert results[0]
    assert not results[-1]
    assert n.send_errors == results.count(False) > 0
    assert isinstance(n.last_error, BlockingIOError)


def test_watchdog_refuses_side_thread(path_socket: tuple[str, socket.socket]) -> None:
    address, sock = path_socket
    n = Notifier.from_environment({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "5000000"})
    errors: list[BaseException] = []

    def ping() -> None:
        try:
            n.watchdog(10 * SEC)
        except RuntimeError as exc:
            errors.append(exc)

    thread = threading.Thread(target=ping)
    thread.start()
    thread.join()
    assert len(errors) == 1
    assert _pending(sock) == []
    assert n.watchdog(10 * SEC)  # the owning thread may


def test_disabled_watchdog_is_a_no_op_on_any_thread(tmp_path: Path) -> None:
    n = Notifier.from_environment({"NOTIFY_SOCKET": str(tmp_path / "absent.sock")})
    results: list[bool] = []
    thread = threading.Thread(target=lambda: results.append(n.watchdog(10 * SEC)))
    thread.start()
    thread.join()
    assert results == [False]
    assert n.send_errors == 0
