"""
One BLAS thread per process.

The package's matrices are 2x2 to 4x4: a BLAS worker thread never pays for itself, and on a
loaded machine OpenBLAS's workers, competing for the cores with every other process, turned the
supervisor's 0.05 s certificate into 45 s (benchmarks/blas_threads.py). numpy and scipy each
bring their own OpenBLAS; both are loaded here first, as threadpoolctl limits only the libraries
already loaded.
"""

import numpy  # noqa: F401  (loads numpy's OpenBLAS)
import scipy.linalg  # noqa: F401  (loads scipy's)
from threadpoolctl import threadpool_limits


def one_blas_thread() -> None:
    """Limit every loaded BLAS to one thread, for the rest of the process."""
    threadpool_limits(limits=1, user_api="blas")
