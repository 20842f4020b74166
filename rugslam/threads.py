"""Thread use of the numerical libraries during a run.

numpy's OpenBLAS starts one thread per core for every matrix product. A run's products are
tall and thin, (100k, 3) x (3, 3) point transforms and the like, where waking the other
threads costs far more than the product: on this project's 2-core machine a sweep's point
transform took 40 ms of CPU with two BLAS threads and 2 ms with one, and the whole pipeline's
process CPU fell from about 360 to 270 ms a sweep (`python tools/profile_pipeline.py SIM
--objects`, the "process CPU" line, with and without). One BLAS thread leaves the second core
to what uses it well: the bag decoding thread (:mod:`rugslam.io.prefetch`) and small_gicp.
"""

from __future__ import annotations

from contextlib import AbstractContextManager

from threadpoolctl import threadpool_limits


def single_threaded_blas() -> AbstractContextManager:
    """While inside: BLAS (OpenBLAS, MKL) products run on the calling thread alone."""
    return threadpool_limits(limits=1, user_api="blas")
