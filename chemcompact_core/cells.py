"""Uniform cell grids for neighbour search: which cell a point lies in, and a counting sort of
points into cells.

A grid has its lower corner at ``lo`` (dim,), square cells of edge ``h`` and ``ncell`` (dim,)
cells per axis; points outside fall into the nearest border cell. Cells are numbered row-major
(the last axis fastest): ``c = (i0 * n1 + i1) * n2 + i2``. The DEM neighbour list, the random
packing and the batched geometry kernels share this numbering.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["cell_index", "bin_points", "sort_segment"]


@njit(cache=True)
def cell_index(x, lo, h, ncell):
    """Row-major index of the cell holding point ``x`` (dim,) (clamped to the grid)."""
    c = 0
    for a in range(ncell.size):
        ia = int((x[a] - lo[a]) / h)
        if ia < 0:
            ia = 0
        if ia >= ncell[a]:
            ia = ncell[a] - 1
        c = c * ncell[a] + ia
    return c


@njit(cache=True)
def bin_points(x, lo, h, ncell):
    """Counting sort of the points ``x`` (n, dim) into cells.

    Returns ``(start, order, cell)``: the points of cell ``c`` are ``order[start[c]:start[c + 1]]``
    in increasing index order, and ``cell[p]`` is the cell of point ``p``.
    """
    n, dim = x.shape
    ntot = 1
    for a in range(dim):
        ntot *= ncell[a]
    cell = np.empty(n, np.int64)
    start = np.zeros(ntot + 1, np.int64)
    for p in range(n):
        c = 0
        for a in range(dim):
            ia = int((x[p, a] - lo[a]) / h)
            if ia < 0:
                ia = 0
            if ia >= ncell[a]:
                ia = ncell[a] - 1
            c = c * ncell[a] + ia
        cell[p] = c
        start[c + 1] += 1
    for c in range(ntot):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for p in range(n):
        c = cell[p]
        order[fill[c]] = p
        fill[c] += 1
    return start, order, cell


@njit(cache=True, inline="always")
def sort_segment(a, lo, hi):
    """Insertion sort of ``a[lo:hi]`` in place: the neighbour rows are short, and a sorted row does
    not depend on the order in which a grid visited its cells."""
    for k in range(lo + 1, hi):
        v = a[k]
        q = k - 1
        while q >= lo and a[q] > v:
            a[q + 1] = a[q]
            q -= 1
        a[q + 1] = v
