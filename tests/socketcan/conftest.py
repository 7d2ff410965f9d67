"""The SocketCAN suite: kernel vcan, can-utils and ``tiremu run`` as separate processes.

Every test here is marked ``socketcan``. ``make test-socketcan`` (tests/vm/vm.py) runs them
all in one pytest process, on the host where it has vcan, else in a QEMU VM. A plain
``pytest`` on a host without vcan skips them with the reason; under the harness
(``TIREMU_SOCKETCAN`` set) a missing vcan is an error, not a skip.

One ``tiremu run`` (the session's ``service``) serves every test that can share it. It is
started before the interface exists (test_started_before_interface_exists checks what it
did then), and a sensor sender (:class:`Feeder`) keeps it fed; a test that disturbs it
leaves it fed and VALID again.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.socketcan import harness as h

_REASON: list[str | None] = []


def _unavailable() -> str | None:
    if not _REASON:
        _REASON.append(h.socketcan_unavailable())
    return _REASON[0]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    del config
    here = Path(__file__).parent
    mine = [i for i in items if here in Path(str(i.fspath)).parents]
    for item in mine:
        item.add_marker(pytest.mark.socketcan)
    marked = [i for i in items if i.get_closest_marker("socketcan") is not None]
    if not marked or os.environ.get("TIREMU_SOCKETCAN"):
        return  # under the harness: a missing vcan fails the session fixture loudly
    reason = _unavailable()
    if reason is not None:
        skip = pytest.mark.skip(reason=f"{reason}; run `make test-socketcan` (uses a VM)")
        for item in marked:
            item.add_marker(skip)


@dataclass
class Service:
    """The shared ``tiremu run`` and what it did before the interface existed."""

    daemon: h.Daemon
    feeder: h.Feeder
    workdir: Path
    timing: h.FilterTiming  # of its config's input filters
    startup_s: float  # exec -> READY=1
    before: dict[str, object] = field(default_factory=dict)
    first_frame_after_add_s: float = 0.0
    exec_to_first_frame_s: float = 0.0

    def wait_valid(self, timeout: float = 60.0) -> None:
        """Until the service's latest estimate frame is VALID (fed, bus up)."""
        with h.Candump(self.workdir / "wait.log", "301:7FF") as cap:
            try:
                h.wait_for(
                    lambda: (f := h.of_id(cap.frames(), h.EST_FR)) and h.quality(f[-1]) == "VALID",
                    timeout,
                    "a VALID estimate",
                    step=0.3,
                )
            except AssertionError as err:
                said = [s for _, s in self.daemon.notify.statuses[-3:]]
                raise AssertionError(
                    f"{err}; the service said {said}; the feeder sent {self.feeder.sent} frames"
                ) from None


@pytest.fixture(scope="session")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Service]:
    from tests.brush_frames import Point

    reason = _unavailable()
    if reason is not None:
        pytest.fail(f"SocketCAN is not usable here: {reason}")
    work = tmp_path_factory.mktemp("service")
    cfg = work / "tiremu.toml"
    cfg.write_text(h.service_config())
    h.vcan_del()  # the service starts before the interface exists
    daemon = h.Daemon(cfg, work)
    feeder = None
    try:
        startup = daemon.wait_ready(timeout=300)
        print(f"\n[socketcan] tiremu run: exec -> READY=1 in {startup:.1f} s")
        t_ready = time.monotonic()
        # it must keep running, retrying, and say that the bus is not open
        h.wait_for(
            lambda: any("not open" in s for _, s in daemon.notify.statuses) or not daemon.alive(),
            60,
            "a status line while the interface is missing",
        )
        time.sleep(2.0)
        before = {
            "alive": daemon.alive(),
            "statuses": [s for _, s in daemon.notify.statuses],
            "log": daemon.log(),
            "waited_s": time.monotonic() - t_ready,
        }
        h.vcan_add()
        t_add = time.monotonic()
        feeder = h.Feeder(Point(4.0, 0.9))
        feeder.start()
        with h.Candump(work / "first.log", "300:7F0,310:7FF") as cap:
            h.wait_for(lambda: h.of_id(cap.frames(), h.EST_FR), 60, "the first estimate frame")
        first = time.monotonic()
        svc = Service(
            daemon,
            feeder,
            work,
            h.filter_timing(cfg),
            startup,
            before,
            first - t_add,
            first - daemon.t_exec,
        )
        print(
            f"[socketcan] first estimate frame {svc.first_frame_after_add_s:.1f} s after "
            f"{h.IFACE} appeared ({svc.exec_to_first_frame_s:.1f} s after exec)"
        )
        svc.wait_valid()
        yield svc
    finally:
        if feeder is not None:
            feeder.stop()
        rc = daemon.stop()
        print(
            f"[socketcan] tiremu run stopped with {rc}; the end of its log:\n{daemon.log()[-1500:]}"
        )
        h.vcan_add()


@pytest.fixture
def fed(service: Service) -> Iterator[Service]:
    """The shared service, VALID before the test and fed and VALID again after it."""
    from tests.brush_frames import Point

    h.vcan_add()
    service.feeder.resume()
    service.feeder.set_point(Point(4.0, 0.9))
    service.wait_valid()
    yield service
    h.vcan_add()
    service.feeder.resume()
    service.feeder.set_point(Point(4.0, 0.9))
    assert service.daemon.alive(), f"tiremu run died:\n{service.daemon.log()[-3000:]}"
