"""One BLAS thread for the ``tiremu`` command.

tiremu's linear algebra is on stacks of tiny matrices (the noise estimate's 3x3
eigendecompositions, estimator.noise): OpenBLAS's worker threads only add to its cost
there. With OpenBLAS's default threads on the 2-core bench machine, ``tiremu estimate`` of
a 250,000-frame log took about 0.25 s more CPU time (of 2.9 s) than with one. OpenBLAS
reads its thread count when numpy loads it, so the command asks for one before anything
imports numpy; a count the user set in any variable OpenBLAS reads is kept, and a process
that has numpy already (``main`` called from Python) is left as it is
(docs/can-interface.md section 6).
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping

BLAS_THREADS = "OPENBLAS_NUM_THREADS"
# what OpenBLAS reads for its thread count, in its order
COUNT_VARIABLES = (BLAS_THREADS, "GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def one_blas_thread(environ: MutableMapping[str, str] = os.environ) -> None:
    """Ask OpenBLAS for one thread, unless ``environ`` names a count or numpy (and so
    OpenBLAS) is loaded already."""
    if "numpy" in sys.modules or any(environ.get(v) for v in COUNT_VARIABLES):
        return
    environ[BLAS_THREADS] = "1"
