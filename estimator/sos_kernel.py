"""scipy's compiled second-order-section recursion, without importing ``scipy.signal``.

Importing ``scipy.signal`` imports most of scipy (stats, interpolate, optimize, ...): about
1 s of every start of the service and of every ``tiremu estimate`` (``python -X
importtime``), for one small loop. That loop is scipy's compiled extension
``scipy.signal._sosfilt``, which needs none of it: :func:`sosfilt` loads that extension on
its own, registered under its own name (a later ``import scipy.signal`` finds it and uses
the same module), and calls it as ``scipy.signal.sosfilt`` does, so the numbers are
scipy's. Where the installed scipy has no such file or it does not load (another scipy
layout), :func:`sosfilt` is ``scipy.signal.sosfilt``: the same numbers, the import paid.
tests/test_filters.py holds it to ``scipy.signal.sosfilt`` bit for bit and checks that the
installed scipy takes the fast path (docs/can-interface.md section 6).
"""

from __future__ import annotations

import functools
import importlib.machinery
import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
KERNEL_MODULE = "scipy.signal._sosfilt"
Kernel = Callable[[FloatArray, FloatArray, FloatArray], None]


def sosfilt(sos: FloatArray, x: FloatArray, zi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``scipy.signal.sosfilt(sos, x, axis=0, zi=zi)``: ``x`` (samples, columns), ``zi``
    (sections, 2, columns); returns the outputs (samples, columns) and the final state
    (sections, 2, columns). Neither argument is changed."""
    kernel = load_kernel()
    if kernel is None:
        from scipy import signal

        y, zf = signal.sosfilt(sos, x, axis=0, zi=zi)
        return np.asarray(y), np.asarray(zf)
    fits = sos.ndim == 2 and sos.shape[1] == 6 and x.ndim == 2
    if not fits or zi.shape != (sos.shape[0], 2, x.shape[1]):
        raise ValueError(f"sos {sos.shape}, x {x.shape} and zi {zi.shape} do not fit")
    # the kernel filters in place along the last axis: copies, one row per column
    out = np.array(x.T, dtype=np.float64, order="C")  # (columns, samples)
    state = np.array(np.transpose(zi, (2, 0, 1)), dtype=np.float64, order="C")
    kernel(np.ascontiguousarray(sos, dtype=np.float64), out, state)
    return out.T, np.transpose(state, (1, 2, 0))


@functools.cache
def load_kernel() -> Kernel | None:
    """scipy's ``_sosfilt`` function, its module loaded without ``scipy.signal`` (None:
    this scipy has no such module file, or it did not load)."""
    module = sys.modules.get(KERNEL_MODULE)
    if module is None:
        module = _load_extension()
    kernel = getattr(module, "_sosfilt", None)
    return kernel if callable(kernel) else None


def _load_extension() -> ModuleType | None:
    import scipy

    folder = Path(scipy.__file__).parent / "signal"
    paths = [folder / f"_sosfilt{s}" for s in importlib.machinery.EXTENSION_SUFFIXES]
    path = next((p for p in paths if p.is_file()), None)
    if path is None:
        return None
    loader = importlib.machinery.ExtensionFileLoader(KERNEL_MODULE, str(path))
    spec = importlib.util.spec_from_file_location(KERNEL_MODULE, path, loader=loader)
    if spec is None:
        return None
    try:  # creating the module loads the file; running it initialises it
        module = importlib.util.module_from_spec(spec)
        sys.modules[KERNEL_MODULE] = module  # one module: scipy.signal imports this one later
        loader.exec_module(module)
    except (ImportError, OSError, RuntimeError, ValueError):  # ValueError: numpy ABI checks
        sys.modules.pop(KERNEL_MODULE, None)
        return None
    return module
