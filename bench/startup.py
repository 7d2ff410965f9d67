"""Start-up of the service: exec of ``tiremu run`` to READY=1, on this host.

``tiremu run`` with the shipped example config on python-can's virtual bus, started with a
``NOTIFY_SOCKET`` that this script binds; the time from exec to the READY=1 datagram (wall)
and the CPU time the process had used by then (user + system, from /proc; less sensitive
to other load on the machine). Compared with the same command with asammdf imported first,
as python-can's ``import can`` does when asammdf is installed and the ``tiremu`` command did
not hide it (tiremu/common/python_can.py): that import path is what the command avoids.

Run: ``.venv/bin/python bench/startup.py`` (writes the "startup" section of BENCHMARKS.md);
``--quick`` (3 runs each, prints only).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.report import update_section  # noqa: E402

CONFIG = ROOT / "daemon" / "configs" / "tiremu.toml"
RUN = ["run", "--config", str(CONFIG), "--interface", "virtual", "--channel", "bench-startup"]
SHIPPED = [sys.executable, "-m", "tiremu.cli", *RUN]
WITH_MF4 = [
    sys.executable,
    "-c",
    "import sys, asammdf; from tiremu.cli import main; sys.exit(main())",
    *RUN,
]


def once(cmd: list[str]) -> tuple[float, float]:
    """(wall s, CPU s) from exec to READY=1."""
    with tempfile.TemporaryDirectory() as tmp:
        address = os.path.join(tmp, "notify")
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        sock.bind(address)
        sock.settimeout(120)
        env = dict(os.environ, NOTIFY_SOCKET=address)
        env.pop("WATCHDOG_USEC", None)
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stderr=subprocess.DEVNULL)
        try:
            while b"READY=1" not in sock.recv(4096):
                pass
            wall = time.monotonic() - t0
            fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
            cpu = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        finally:
            proc.terminate()
            proc.wait()
            sock.close()
    return wall, cpu


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 runs each, print only")
    args = parser.parse_args()
    runs = 3 if args.quick else 10
    variants = [("`tiremu run` (as shipped)", SHIPPED)]
    if importlib.util.find_spec("asammdf") is not None:
        variants.append(("the same with asammdf imported (python-can's MF4 path)", WITH_MF4))
    rows = []
    load_start = os.getloadavg()[0]
    for name, cmd in variants:
        samples = []
        for _ in range(runs):
            samples.append(once(cmd))  # interleaving would not help: one process at a time
        wall = statistics.median(s[0] for s in samples)
        cpu = statistics.median(s[1] for s in samples)
        worst = max(s[0] for s in samples)
        print(f"startup: {name}: median {wall:.2f} s wall (max {worst:.2f}), {cpu:.2f} s CPU")
        rows.append(f"| {name} | {runs} | {wall:.2f} | {worst:.2f} | {cpu:.2f} |")
    load_end = os.getloadavg()[0]
    body = "\n".join(
        [
            "## Start-up: exec to READY=1 (`bench/startup.py`)",
            "",
            "`tiremu run` with daemon/configs/tiremu.toml on python-can's virtual bus, "
            "started with a NOTIFY_SOCKET; wall time from exec to the READY=1 datagram and "
            "the CPU time (user + system) the process had used by then. Goal: READY within "
            "1.5 s. The filters no longer import scipy.signal, which imported scipy.stats, "
            "scipy.interpolate and scipy.optimize (estimator/sos_kernel.py).",
            "",
            "| command | runs | median wall [s] | max wall [s] | median CPU [s] |",
            "|---|---|---|---|---|",
            *rows,
            "",
            f"Load average (1 min) {load_start:.1f} at the start, {load_end:.1f} at the end "
            "(a shared 2-core machine: the CPU column is the steadier figure).",
        ]
    )
    if not args.quick:
        update_section("startup", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
