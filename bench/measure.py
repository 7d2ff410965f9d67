"""One command as its own process: its wall time, CPU time and peak memory.

Through GNU time (``/usr/bin/time``), which forks the command from its own small process:
Linux carries a process's peak RSS over fork and exec, so a command forked straight from
a benchmark that holds a large log in memory would report at least the benchmark's RSS
(bench/offline.py once reported 1,070 MB for an estimate that peaked at 708 MB).
"""

from __future__ import annotations

import contextlib
import subprocess
import tempfile
import time
from pathlib import Path


def measure_process(
    cmd: list[str],
    stdin: Path | None = None,
    stdout: Path | None = None,
    env: dict[str, str] | None = None,
    cwd: Path | None = None,
) -> dict[str, float]:
    """Run ``cmd``: ``wall`` and ``cpu`` (user + system) [s], ``rss_mib`` its peak RSS;
    a failing command raises RuntimeError with the end of its stderr."""
    with contextlib.ExitStack() as stack:
        fin = stack.enter_context(open(stdin, "rb")) if stdin else subprocess.DEVNULL
        fout = stack.enter_context(open(stdout, "wb")) if stdout else subprocess.DEVNULL
        stats = stack.enter_context(tempfile.NamedTemporaryFile("r", suffix=".time"))
        timed = ["/usr/bin/time", "-o", stats.name, "-f", "%M %U %S", *cmd]
        t0 = time.perf_counter()
        proc = subprocess.run(
            timed, stdin=fin, stdout=fout, stderr=subprocess.PIPE, env=env, cwd=cwd
        )
        wall = time.perf_counter() - t0
        fields = Path(stats.name).read_text().split()
    if proc.returncode != 0:
        err = proc.stderr.decode(errors="replace")[-2000:]
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}: {err}")
    rss_kib, user, system = int(fields[-3]), float(fields[-2]), float(fields[-1])
    return {"wall": wall, "rss_mib": rss_kib / 1024, "cpu": user + system}
