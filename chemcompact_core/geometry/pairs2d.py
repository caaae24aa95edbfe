"""Overlapping pairs of disks by a uniform cell grid, in O(n): the neighbour search of the exact 2-D
union area (:mod:`.union2d`) for large disk counts, where a sweep in x costs O(n^1.5) (every disk
scans the strip of all disks whose x-extent starts inside its own, ~√n of them in a square pack).

The pair set is the sweep's to the bit: disks i, j (both alive) are a pair when, in floating point,
``dx² + dy² < (r_i + r_j)²`` and their x-extents overlap, ``max(x_i − r_i, x_j − r_j) <
min(x_i + r_i, x_j + r_j)`` (the sweep's stopping test ``x_j − r_j ≥ x_i + r_i``). The union area
depends only on that set, not on the order of the neighbours, so both searches give the same bits.

Each disk is entered in every cell its bounding box (widened by a round-off margin) meets; a pair is
tested only in the cell holding the lower-left corner of the intersection of the two boxes, so each
pair is tested once and none is missed, however the radii are spread (a disk much larger than the
others sits in many cells and costs O(cells), not O(n) per disk).

With ``grow > 0`` the search returns the candidates of disks inflated by ``grow``: every pair that is
a pair for radii within ``grow`` of the given ones (:mod:`.prepared2d` builds these once per set of
centres and filters them per call).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from chemcompact_core.cells import sort_segment

__all__ = ["GRID_MIN_DISKS", "is_pair", "overlap_pairs_grid", "pairs_to_rows"]

#: alive-disk count from which the union area searches its pairs on the grid: below it the sweep in x,
#: which allocates nothing, is as fast or faster (measured: 5 % faster at 96-192 disks, 6 % slower at
#: 400; the tetrahedron slices and triangle domains hold ~10 disks)
GRID_MIN_DISKS = 256

# candidate pairs of inflated disks: distance below (r_i + r_j + 2 grow) × (1 + _SLACK), far above the
# relative round-off (~1e-16) of the exact test at any radii within grow
_SLACK = 1e-9


@njit(cache=True)
def is_pair(xi, yi, ri, xj, yj, rj):
    """The exact pair test (see the module docstring): the same floating-point operations as the
    sweep of :mod:`.union2d`, symmetric in i and j."""
    dx = xj - xi
    dy = yj - yi
    s = ri + rj
    if dx * dx + dy * dy >= s * s:
        return False
    return max(xi - ri, xj - rj) < min(xi + ri, xj + rj)


@njit(cache=True)
def _cell(v, v0, h, g):
    c = int((v - v0) / h)
    if c < 0:
        return 0
    if c >= g:
        return g - 1
    return c


@njit(cache=True)
def overlap_pairs_grid(x, y, r, alive, grow):
    """Pairs (pi, pj) of alive disks, pi < pj: the exact pairs (``grow`` = 0) or the candidates of
    the disks inflated by ``grow`` > 0 (a superset of the exact pairs at any radii within ``grow``)."""
    n = r.shape[0]
    na = 0
    x0 = math.inf
    y0 = math.inf
    x1 = -math.inf
    y1 = -math.inf
    rsum = 0.0
    for i in range(n):
        if alive[i]:
            na += 1
            ri = r[i] + grow
            rsum += ri
            x0 = min(x0, x[i] - ri)
            y0 = min(y0, y[i] - ri)
            x1 = max(x1, x[i] + ri)
            y1 = max(y1, y[i] + ri)
    if na < 2:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    span = max(x1 - x0, y1 - y0)
    # margin: a pair whose (inflated) boxes meet only to round-off is still entered in a common cell
    marg = 1e-12 * (span + abs(x0) + abs(y0) + abs(x1) + abs(y1))
    x0 -= 2.0 * marg
    y0 -= 2.0 * marg
    h = 2.0 * rsum / na   # a mean diameter: each box meets ~4 cells, ~4 boxes per cell
    cells = ((x1 - x0) / h + 1.0) * ((y1 - y0) / h + 1.0)
    if cells > 4.0 * na + 16.0:   # at most ~4 cells per disk (sparse or very unequal disks)
        h *= math.sqrt(cells / (4.0 * na + 16.0))
    gx = int((x1 - x0) / h) + 1
    gy = int((y1 - y0) / h) + 1
    ncell = gx * gy
    start = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        if alive[i]:
            ri = r[i] + grow + marg
            for cx in range(_cell(x[i] - ri, x0, h, gx), _cell(x[i] + ri, x0, h, gx) + 1):
                for cy in range(_cell(y[i] - ri, y0, h, gy), _cell(y[i] + ri, y0, h, gy) + 1):
                    start[cx * gy + cy + 1] += 1
    ntest = 0
    for c in range(ncell):
        k = start[c + 1]
        ntest += k * (k - 1) // 2
        start[c + 1] += start[c]
    items = np.empty(start[ncell], np.int64)
    fill = start[:-1].copy()
    for i in range(n):
        if alive[i]:
            ri = r[i] + grow + marg
            for cx in range(_cell(x[i] - ri, x0, h, gx), _cell(x[i] + ri, x0, h, gx) + 1):
                for cy in range(_cell(y[i] - ri, y0, h, gy), _cell(y[i] + ri, y0, h, gy) + 1):
                    c = cx * gy + cy
                    items[fill[c]] = i
                    fill[c] += 1
    pi = np.empty(ntest, np.int64)
    pj = np.empty(ntest, np.int64)
    m = 0
    for cx in range(gx):
        for cy in range(gy):
            c = cx * gy + cy
            for a in range(start[c], start[c + 1]):
                i = items[a]
                ri = r[i] + grow
                for b in range(a + 1, start[c + 1]):
                    j = items[b]   # items of a cell are in increasing index order: i < j
                    rj = r[j] + grow
                    # the one cell of the lower-left corner of the two boxes' intersection
                    if _cell(max(x[i] - ri, x[j] - rj), x0, h, gx) != cx:
                        continue
                    if _cell(max(y[i] - ri, y[j] - rj), y0, h, gy) != cy:
                        continue
                    if grow > 0.0:
                        dx = x[j] - x[i]
                        dy = y[j] - y[i]
                        s = (ri + rj) * (1.0 + _SLACK)
                        ok = dx * dx + dy * dy < s * s
                    else:
                        ok = is_pair(x[i], y[i], r[i], x[j], y[j], r[j])
                    if ok:
                        pi[m] = i
                        pj[m] = j
                        m += 1
    return pi[:m], pj[:m]


@njit(cache=True)
def pairs_to_rows(n, pi, pj, deg):
    """Compressed rows of the pairs: the neighbours of i are ``nbr[deg[i]:deg[i + 1]]``, in increasing
    index order (``deg`` (n + 1,) is filled)."""
    for i in range(n + 1):
        deg[i] = 0
    m = pi.shape[0]
    for p in range(m):
        deg[pi[p] + 1] += 1
        deg[pj[p] + 1] += 1
    for i in range(n):
        deg[i + 1] += deg[i]
    fill = deg[:n].copy()
    nbr = np.empty(deg[n], np.int64)
    # pairs come cell by cell: sort each row (rows are short), so that the rows do not depend on the grid
    for p in range(m):
        i = pi[p]
        j = pj[p]
        nbr[fill[i]] = j
        fill[i] += 1
        nbr[fill[j]] = i
        fill[j] += 1
    for i in range(n):
        sort_segment(nbr, deg[i], deg[i + 1])
    return nbr
