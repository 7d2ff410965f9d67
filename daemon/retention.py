"""The recording directory's quota: the oldest finished recordings go first.

When a segment is opened, the recordings in its directory (finished ``*.mcap`` and
unfinished ``*.mcap.part`` files, not counting the one just opened) plus room for that
segment to grow to its size cap must fit in the quota; the oldest finished recordings are
deleted until they do, each deletion logged. The segment being written and unfinished
files (``tiremu recover`` may still want them) are never deleted; when the quota cannot be
met without them, that is logged once per segment. The segment being written counts at its
cap (the recorder passes ``max_megabytes`` plus one chunk); its closing summary may add a
few kilobytes to that.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

log = logging.getLogger("tiremu.recording")


def recordings(directory: Path) -> list[tuple[Path, os.stat_result]]:
    """The recording files in ``directory`` (not below it), oldest first (mtime, name)."""
    found = []
    for path in directory.iterdir():
        if path.name.endswith((".mcap", ".mcap.part")) and path.is_file():
            found.append((path, path.stat()))
    return sorted(found, key=lambda ps: (ps[1].st_mtime_ns, ps[0].name))


def enforce_quota(
    directory: Path, quota_bytes: int, reserve_bytes: int, writing: Path
) -> list[Path]:
    """Delete the oldest finished recordings until the others plus ``reserve_bytes`` fit in
    ``quota_bytes``; never ``writing``. Returns what was deleted, oldest first."""
    files = [(p, st) for p, st in recordings(directory) if p != writing]
    used = sum(st.st_size for _, st in files) + reserve_bytes
    deleted = []
    for path, st in files:
        if used <= quota_bytes:
            break
        if not path.name.endswith(".mcap"):
            continue  # unfinished: kept for tiremu recover
        try:
            path.unlink()
        except FileNotFoundError:
            pass  # gone already (an operator)
        except OSError as err:
            log.warning("recording: cannot delete %s for the quota: %s", path.name, err)
            continue
        used -= st.st_size
        deleted.append(path)
        log.info(
            "recording: deleted %s (%d bytes, the oldest) to stay under the quota of %d bytes",
            path.name,
            st.st_size,
            quota_bytes,
        )
    if used > quota_bytes:
        log.warning(
            "recording: %d bytes in %s with room for the segment being written, over the "
            "quota of %d bytes: only unfinished recordings are left to delete (tiremu "
            "recover them, or delete them)",
            used,
            directory,
            quota_bytes,
        )
    return deleted
