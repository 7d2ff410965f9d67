"""Importing python-can without what a run does not need.

python-can 4.6 imports every log format at ``import can``, MF4 through asammdf (and
pandas) when it is installed: 0.4-1 s of every command's start-up. The ``tiremu``
command imports it with asammdf hidden (:func:`import_can_without_asammdf`), and the one
reader that needs python-can's MF4 support asks for it (:func:`mf4_module`), which then
imports asammdf.
"""

from __future__ import annotations

import importlib
import sys
import threading
from types import ModuleType

_RELOAD = threading.Lock()


def import_can_without_asammdf() -> None:
    """Import ``can`` with asammdf hidden, unless either is imported already (then this
    process keeps what it has). Until :func:`mf4_module`, python-can's MF4 classes say
    "asammdf not installed"; nothing else in python-can changes."""
    if "can" in sys.modules or "asammdf" in sys.modules:
        return
    sys.modules["asammdf"] = None  # type: ignore[assignment]  # import asammdf: ImportError
    try:
        import can  # noqa: F401
    finally:
        del sys.modules["asammdf"]


def mf4_module() -> ModuleType:
    """python-can's ``can.io.mf4`` with asammdf: re-imported if it was imported without
    it (the caller has checked that asammdf is installed)."""
    import can.io.mf4

    with _RELOAD:  # a second caller waits for the module, not a half-reloaded one
        if getattr(can.io.mf4, "asammdf", None) is None:  # imported without it
            return importlib.reload(can.io.mf4)
        return can.io.mf4
