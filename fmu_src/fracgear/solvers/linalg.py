"""Dense linear algebra shared by the memory solvers."""
from __future__ import annotations

import scipy.linalg
from threadpoolctl import threadpool_limits


def expm(A):
    """scipy.linalg.expm on one BLAS thread: the ~150×150 products gain nothing from threads, and
    on a busy machine a multi-threaded BLAS makes them ~100× slower (measured 0.42 s against 4 ms)."""
    with threadpool_limits(1, user_api="blas"):
        return scipy.linalg.expm(A)

