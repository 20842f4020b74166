"""Thread use of the numerical libraries during a run.

numpy's OpenBLAS starts one thread per core for every matrix product. A run's products are
tall and thin, (100k, 3) x (3, 3) point transforms and the like, where waking the other
threads costs far more than the product: on this project's 2-core machine the whole
pipeline's process CPU is 367.5 ms a sweep with the library's threads and 249.1 ms with one
(`python tools/profile_pipeline.py SIM --objects [--blas-threads library]`, the "process CPU"
line). One BLAS thread leaves the second core to what uses it well: the bag decoding thread
(:mod:`rugslam.io.prefetch`) and small_gicp.
"""

from __future__ import annotations

import os
from contextlib import AbstractContextManager

from threadpoolctl import threadpool_limits


def single_threaded_blas() -> AbstractContextManager:
    """While inside: BLAS (OpenBLAS, MKL) products run on the calling thread alone."""
    return threadpool_limits(limits=1, user_api="blas")


def spare_core() -> bool:
    """Whether this process may run on more than one core (a process beside it can help)."""
    try:
        return len(os.sched_getaffinity(0)) > 1
    except AttributeError:  # no affinity on this platform
        return (os.cpu_count() or 1) > 1
