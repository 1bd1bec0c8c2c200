"""Dense linear algebra shared by the memory solvers."""
from __future__ import annotations

import functools

import numpy as np
import scipy.linalg
from threadpoolctl import ThreadpoolController


@functools.cache
def _blas() -> ThreadpoolController:
    """The process's BLAS libraries, looked up once: a lookup scans every loaded library (~3 ms),
    which per matrix exponential would cost as much as the exponential itself."""
    return ThreadpoolController()


def one_blas_thread():
    """A context (also usable as a plain call, which keeps the limit for the process) in which BLAS runs
    on one thread: the steppers' matrix-vector products (~100×100) gain nothing from threads, and a
    threaded BLAS spends ~30 µs per product waking them (measured: an FMU step 63 µs on two threads,
    31 µs on one)."""
    return _blas().limit(limits=1, user_api="blas")


def expm(A: np.ndarray) -> np.ndarray:
    """scipy.linalg.expm on one BLAS thread: the ~150×150 products gain nothing from threads, and
    on a busy machine a multi-threaded BLAS makes them ~100× slower (measured 0.42 s against 4 ms)."""
    with one_blas_thread():
        return scipy.linalg.expm(A)
