"""Dot products whose bits do not depend on the machine.

``np.dot`` of two vectors calls BLAS, whose ``ddot`` splits long vectors over its threads (OpenBLAS:
above 10,000 entries) and so sums in an order that depends on the thread count of the machine. The
mass in solution enters the pore concentration of the next chemical step, so a compaction run's
path would follow the number of cores. :func:`dot` sums in index order, on one thread.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["dot"]


@njit(cache=True)
def _dot(a, b):
    s = 0.0
    for k in range(a.size):
        s += a[k] * b[k]
    return s


def dot(a, b) -> float:
    """Σ a_k b_k of two equal-length vectors, summed in index order (same bits on any machine with
    IEEE doubles, whatever its BLAS and core count)."""
    a = np.ascontiguousarray(a, dtype=np.float64).ravel()
    b = np.ascontiguousarray(b, dtype=np.float64).ravel()
    if a.size != b.size:
        raise ValueError(f"dot of vectors of {a.size} and {b.size} entries")
    return float(_dot(a, b))
