"""Send faults of the bus supervisor, on python-can's virtual bus behind a failing proxy:
a full transmit queue (ENOBUFS, as a controller's 10-frame queue gives under a burst) is
the frame's failure, any other send error re-creates the bus (docs/can-interface.md
sections 3 and 6). The same on the kernel's sja1000 driver: tests/vm/test_systemd_guest.py.
"""

from __future__ import annotations

import errno
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any

import can
import pytest

from tests.brush_frames import Point, decode_estimate
from tests.daemon_configs import write_config
from tests.test_daemon_service import LOOSE, Feeder
from tiremu.daemon.config import load_config
from tiremu.daemon.core import SEND_FAULT_S
from tiremu.daemon.notify import Notifier
from tiremu.daemon.service import Service
from tiremu.dbc.e2e import E2EReceiver, E2EStatus

FAILING = 4  # consecutive sends that fail once the wheel is VALID
HOLD_S = 2.5  # the config's hold time: longer than SEND_FAULT_S, so BUS_FAULT shows


class FailingSends:
    """A virtual bus whose sends fail with ``error_code`` ``FAILING`` times in a row once
    the service has sent five VALID estimates; what it sent of FR, with send times."""

    def __init__(self, channel: str, error_code: int, fail: bool = True) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.error_code = error_code
        self.failed_at: list[float] = []  # monotonic times of the failed sends
        self.to_fail = FAILING if fail else 0
        self.est: list[tuple[float, str, bytes]] = []  # (monotonic, quality, data) of 0x301

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.bus.recv(timeout)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        valid = sum(q == "VALID" for _, q, _ in self.est)
        if valid >= 5 and len(self.failed_at) < self.to_fail:
            self.failed_at.append(time.monotonic())
            raise can.CanOperationError("Failed to transmit", error_code=self.error_code)
        self.bus.send(msg, timeout)
        if msg.arbitration_id == 0x301:
            data = bytes(msg.data)
            quality = str(decode_estimate(data)["Quality"])
            self.est.append((time.monotonic(), quality, data))

    def shutdown(self) -> None:
        self.bus.shutdown()


def _run(
    tmp_path: Any, error_code: int, done: Callable[[list[FailingSends]], bool]
) -> tuple[Service, list[FailingSends]]:
    """The service fed at a VALID point until ``done(opened buses)`` (at most 5 min)."""
    channel = uuid.uuid4().hex
    extra = f"[service]\nhold_time_s = {HOLD_S}\n"
    cfg = load_config(write_config(tmp_path, channel=channel, timeouts_ms=LOOSE, extra=extra))
    opened: list[FailingSends] = []

    def factory(config: Any, filters: Any) -> FailingSends:
        opened.append(FailingSends(channel, error_code, fail=not opened))  # a new bus: no fault
        return opened[-1]

    feeder = Feeder(channel, {"FR": Point(4.0, 0.9)}, seconds=300)
    service = Service(cfg, bus_factory=factory, notifier=Notifier(None))
    runner = threading.Thread(target=service.run, kwargs={"duration_s": 300}, daemon=True)
    feeder.start()
    runner.start()
    try:
        deadline = time.monotonic() + 300
        while not done(opened):
            assert runner.is_alive() and time.monotonic() < deadline, "the run never got there"
            time.sleep(0.05)
    finally:
        service.stop()
        runner.join(10)
        feeder.stop_event.set()
        feeder.join(5)
    return service, opened


def _recovered(opened: list[FailingSends]) -> bool:
    """Every send failed, and a VALID estimate went out SEND_FAULT_S after the last."""
    bus = opened[0]
    if len(bus.failed_at) < FAILING:
        return False
    return any(t > bus.failed_at[-1] + SEND_FAULT_S and q == "VALID" for t, q, _ in bus.est)


def test_a_full_transmit_queue_fails_the_frame_not_the_bus(tmp_path):
    service, opened = _run(tmp_path, errno.ENOBUFS, lambda o: bool(o) and _recovered(o))
    assert len(opened) == 1 and service.supervisors["meas"].recreations == 1  # kept open
    (bus,) = opened
    assert service.stats.send_failures == FAILING
    # the counter advanced only for frames that went out: no gap at the failures
    rx = E2EReceiver(0x301)
    states = [rx.receive(data) for _, _, data in bus.est]
    assert states[0] is E2EStatus.INITIAL and set(states[1:]) == {E2EStatus.OK}, states
    # BUS_FAULT while the last failure is less than SEND_FAULT_S old: the value held, then
    # NOT_AVAILABLE once it is older than the hold time; VALID later
    t_first, t_last = bus.failed_at[0], bus.failed_at[-1]
    t_valid = max(t for t, q, _ in bus.est if t < t_first and q == "VALID")
    hold_s = service.config.hold_time_s
    during = [(t, q) for t, q, _ in bus.est if t_first < t < t_last + SEND_FAULT_S]
    assert during and all(q == "BUS_FAULT" for t, q in during if t < t_valid + hold_s), during
    assert {q for _, q in during} <= {"BUS_FAULT", "NOT_AVAILABLE"}, during
    later = [q for t, q, _ in bus.est if t > t_last + SEND_FAULT_S]
    assert "VALID" in later, later


@pytest.mark.parametrize("error_code", [errno.ENETDOWN, errno.EIO])
def test_another_send_error_re_creates_the_bus(tmp_path, error_code):
    service, opened = _run(tmp_path, error_code, lambda o: len(o) >= 2)
    assert service.supervisors["meas"].recreations >= 2
    assert opened[0].failed_at  # that bus failed, and was closed for it
