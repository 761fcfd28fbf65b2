"""
One BLAS thread per process.

The package's matrices are 2x2 to 4x4: a BLAS worker thread never pays for itself, and on a
loaded machine OpenBLAS's workers, competing for the cores with every other process, turned the
supervisor's 0.05 s certificate into 45 s (benchmarks/blas_threads.py). numpy and scipy each
bring their own OpenBLAS: threadpoolctl limits those already loaded, and OPENBLAS_NUM_THREADS
those loaded later (OpenBLAS reads it as it loads). So scipy is not loaded here: a process that
never needs it (an agent of the double integrator) starts 0.3 s sooner.
"""

import os

import numpy  # noqa: F401  (loads numpy's OpenBLAS)
from threadpoolctl import threadpool_limits


def one_blas_thread() -> None:
    """Limit every BLAS of the process to one thread, loaded or yet to load, for its rest."""
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    threadpool_limits(limits=1, user_api="blas")
