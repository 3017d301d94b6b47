# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""BLAS held to one thread in every node and verb, set before numpy loads.

The per-step work is many small products: a second BLAS thread per process buys nothing
there and, on a 2-core host, every process's OpenBLAS threads fight the others' (issue
"scale": N = 100, the plant's CPU per step 23.1 ms with BLAS's own threads, 8.1 ms with
one).  Every entry script (``lpv``, ``ros2 run`` of each node) and ``python -m
lpv_core.cli`` call :func:`hold_blas` before anything imports numpy, so hand-run nodes
get it too, and the nodes ``lpv run`` starts inherit it.

Decision: the thread count is forced, not defaulted: an ``OMP_NUM_THREADS`` exported for
other work would otherwise make the nodes fight; ``LPV_BLAS_THREADS=K`` is the one way
to ask for K threads.  No numpy, no other import here.
"""

from __future__ import annotations

import os
import sys

__all__ = ["BLAS_THREAD_VARS", "OVERRIDE", "hold_blas"]

#: The variables the BLAS and OpenMP runtimes numpy and scipy may load read at start.
BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                    "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
#: The user's override: the number of BLAS threads to use instead of 1.
OVERRIDE = "LPV_BLAS_THREADS"


def hold_blas(environ: dict | None = None) -> bool:
    """Set every BLAS thread count to 1 (or ``LPV_BLAS_THREADS``) in ``environ``.

    Parameters
    ----------
    environ : dict, optional
        The environment to set (default ``os.environ``: this process and its children).

    Returns
    -------
    bool
        True if it was in time for this process (numpy not loaded yet); the children
        started from ``environ`` get it either way.
    """
    env = os.environ if environ is None else environ
    text = env.get(OVERRIDE, "1").strip()
    count = text if text.isdigit() and int(text) >= 1 else "1"
    for var in BLAS_THREAD_VARS:
        env[var] = count
    return "numpy" not in sys.modules
