"""Log I/O, laid out as python-can's ``can.io``: one module per format, one dispatcher.

:func:`read_log` yields :class:`LogFrame` objects from candump ``.log``
(:mod:`replay.io.candump`, own vectorised parser), ``.asc``, ``.trc``, ``.csv``
(python-can's readers: :mod:`~replay.io.asc`, :mod:`~replay.io.trc`, :mod:`~replay.io.csv`),
``.blf`` (:mod:`replay.io.blf`, own parser of Vector's container format), ``.mf4``
(:mod:`replay.io.mf4`, python-can's reader, needs asammdf) and ``.mcap``
(:mod:`replay.io.mcap`, tiremu's raw-frame recordings). :func:`read_log_array` returns the
same frames as numpy arrays (:class:`FrameArray`) for bulk decoding; :func:`write_log`
writes every format but MF4. The dispatcher by suffix is :mod:`replay.io.dispatch`, the
frame types are in :mod:`replay.io.frames`.

Damage (a truncated or corrupt file) stops the reading with one :class:`LogError`
``"{path}: {what} at {position}"`` (``line N`` for text formats, ``byte offset N`` for
BLF and for MF4 blocks, ``record N`` for MCAP, ``frame N`` for MF4 frames) after every
frame before it was yielded; :func:`read_log_array` attaches those frames to the error
as ``partial``. With ``tolerant=True`` damaged lines, containers and records are skipped
and counted in :class:`ReadStats`. A text log whose last line has no newline counts as truncated.

Every frame is checked before it is yielded (ID range per ID type, length per classic or
FD, a finite plausible timestamp: :mod:`replay.io.checks`); one that fails is damage.
Readers stream (lines, 8 MiB candump chunks, BLF objects, MCAP chunks), and the limits
of :mod:`replay.io.checks` (line length, BLF object size, frames per second of log
time) bound memory and work; exceeding one is an error naming it (docs/fuzzing.md).
"""

from tiremu.replay.io.dispatch import (
    SUPPORTED,
    WRITABLE,
    iter_log_arrays,
    read_log,
    read_log_array,
    write_log,
)
from tiremu.replay.io.frames import FrameArray, LogError, LogFrame, ReadStats

__all__ = [
    "SUPPORTED",
    "WRITABLE",
    "FrameArray",
    "LogError",
    "LogFrame",
    "ReadStats",
    "iter_log_arrays",
    "read_log",
    "read_log_array",
    "write_log",
]
