"""Row-parallel Numba assembly of the 3-D Taylor-Hood (P2-P1) Stokes blocks on straight tets.

Why: built as chunks of COO triplets (10 x 10 per tet for the P2 Laplacian) that scipy
sorts, sums and merges, the blocks of a 1,000-sphere pack took ~7 s of a 9-s assembly per
million unknowns, on one core. Here the sparsity pattern comes from the DOF-to-element incidence, and every row is summed by
one thread from the elements that hold its DOF: no triplets, no sort, no races, so the
rows run in parallel and the result does not depend on the thread count (each row adds
its elements in element order). The matrices come out in canonical CSR (sorted, unique
columns).

Local matrices are those of :func:`porescale.stokes.affine.affine_blocks` (the reference
integrals ``S``, ``R``, ``M`` and each element's Jacobian): ``|J| sum_ab G_ab S_ab`` with
``G = J^-1 J^-T``, ``|J| sum_a (J^-1)_ac R_a`` and ``|J| M``.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit, prange

__all__ = ["N_CHUNKS", "divergence_values", "incidence", "index_complement", "index_union", "jacobian_forms",
           "pattern", "stokes_blocks", "submatrix", "weighted_values"]


@njit(cache=True)
def incidence(edofs, n):
    """DOF-to-element incidence of ``edofs`` (nloc, ne): CSR ``(ptr, elem, local)`` with,
    for DOF ``i``, the elements holding it in element order and its local index there."""
    nloc, ne = edofs.shape
    ptr = np.zeros(n + 1, np.int64)
    for e in range(ne):
        for a in range(nloc):
            ptr[edofs[a, e] + 1] += 1
    for i in range(n):
        ptr[i + 1] += ptr[i]
    fill = ptr[:-1].copy()
    elem = np.empty(ptr[n], np.int64)
    local = np.empty(ptr[n], np.int8)
    for e in range(ne):
        for a in range(nloc):
            i = edofs[a, e]
            elem[fill[i]] = e
            local[fill[i]] = a
            fill[i] += 1
    return ptr, elem, local


N_CHUNKS = 16      # row ranges of the pattern build, each with its own marker array


@njit(parallel=True, cache=True)
def jacobian_forms(p, t):
    """Per tet: ``|J|``, ``G = |J| J^-1 J^-T`` (9 values) and ``H = |J| J^-1`` (3, 3), with
    ``J[:, k] = x_{k+1} - x_0`` (the inverse by cofactors: ``|J| J^-1 = sign(det) adj(J)``)."""
    ne = t.shape[1]
    det = np.empty(ne)
    G = np.empty((ne, 9))
    H = np.empty((ne, 3, 3))
    for e in prange(ne):
        J = np.empty((3, 3))
        for k in range(3):
            for d in range(3):
                J[d, k] = p[d, t[k + 1, e]] - p[d, t[0, e]]
        a = np.empty((3, 3))                 # adjugate: J^-1 = a / det
        a[0, 0] = J[1, 1] * J[2, 2] - J[1, 2] * J[2, 1]
        a[0, 1] = J[0, 2] * J[2, 1] - J[0, 1] * J[2, 2]
        a[0, 2] = J[0, 1] * J[1, 2] - J[0, 2] * J[1, 1]
        a[1, 0] = J[1, 2] * J[2, 0] - J[1, 0] * J[2, 2]
        a[1, 1] = J[0, 0] * J[2, 2] - J[0, 2] * J[2, 0]
        a[1, 2] = J[0, 2] * J[1, 0] - J[0, 0] * J[1, 2]
        a[2, 0] = J[1, 0] * J[2, 1] - J[1, 1] * J[2, 0]
        a[2, 1] = J[0, 1] * J[2, 0] - J[0, 0] * J[2, 1]
        a[2, 2] = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
        dt = J[0, 0] * a[0, 0] + J[0, 1] * a[1, 0] + J[0, 2] * a[2, 0]
        sgn = 1.0 if dt > 0 else -1.0
        det[e] = abs(dt)
        for i in range(3):
            for j in range(3):
                H[e, i, j] = sgn * a[i, j]
        for i in range(3):
            for j in range(3):
                v = 0.0
                for k in range(3):
                    v += a[i, k] * a[j, k]
                G[e, 3 * i + j] = v / det[e]
    return det, G, H


@njit(parallel=True, cache=True)
def pattern(ptr, elem, cdofs, ncols):
    """CSR pattern (sorted unique columns) of the rows of an incidence ``(ptr, elem)``
    against the column DOFs ``cdofs`` (ncol, ne) of the same elements: each row's columns
    are collected once through a marker array (one per range of rows), then sorted."""
    n = len(ptr) - 1
    nloc = cdofs.shape[0]
    bounds = np.linspace(0, n, N_CHUNKS + 1).astype(np.int64)
    counts = np.zeros(n + 1, np.int64)
    for ch in prange(N_CHUNKS):
        mark = np.full(ncols, -1, np.int64)
        for i in range(bounds[ch], bounds[ch + 1]):
            u = 0
            for k in range(ptr[i], ptr[i + 1]):
                for b in range(nloc):
                    c = cdofs[b, elem[k]]
                    if mark[c] != i:
                        mark[c] = i
                        u += 1
            counts[i + 1] = u
    indptr = np.cumsum(counts)
    indices = np.empty(indptr[n], np.int32)
    for ch in prange(N_CHUNKS):
        mark = np.full(ncols, -1, np.int64)
        for i in range(bounds[ch], bounds[ch + 1]):
            o = indptr[i]
            for k in range(ptr[i], ptr[i + 1]):
                for b in range(nloc):
                    c = cdofs[b, elem[k]]
                    if mark[c] != i:
                        mark[c] = i
                        indices[o] = c
                        o += 1
            indices[indptr[i]:o] = np.sort(indices[indptr[i]:o])
    return indptr, indices


@njit(cache=True, inline="always")
def _find(indices, lo, hi, c):
    """Position of column ``c`` in the sorted ``indices[lo:hi]`` (binary search)."""
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if indices[mid] <= c:
            lo = mid
        else:
            hi = mid
    return lo


@njit(parallel=True, cache=True)
def weighted_values(ptr, elem, local, cdofs, indptr, indices, W, ref):
    """Values on a pattern of local matrices ``K_e = sum_k W[e, k] ref[k]`` (``ref[k]`` the
    row-major local matrix, rows the incidence's local index, columns ``cdofs``): row ``i``
    adds row ``li`` of ``K_e`` of each element ``e`` holding it. The P2 Laplacian is
    ``W = G``, ``ref = S``; the P1 mass ``W = |J|``, ``ref = M``."""
    n = len(ptr) - 1
    ncol = cdofs.shape[0]
    nw = W.shape[1]
    data = np.zeros(len(indices))
    for i in prange(n):
        lo, hi = indptr[i], indptr[i + 1]
        for k in range(ptr[i], ptr[i + 1]):
            e, li = elem[k], local[k]
            for j in range(ncol):
                v = 0.0
                for q in range(nw):
                    v += W[e, q] * ref[q, li * ncol + j]
                data[_find(indices, lo, hi, cdofs[j, e])] += v
    return data


@njit(parallel=True, cache=True)
def divergence_values(ptr, elem, local, udofs, indptr, indices, H, R):
    """The three divergence blocks' values on one pattern (P1 rows, P2 columns): row ``p``
    adds ``sum_a H[e, a, c] R[a, lp, j]`` (``H = |J| J^-1``) of each element holding it."""
    n = len(ptr) - 1
    nloc = udofs.shape[0]
    data = np.zeros((3, len(indices)))
    for i in prange(n):
        lo, hi = indptr[i], indptr[i + 1]
        for k in range(ptr[i], ptr[i + 1]):
            e, lp = elem[k], local[k]
            for j in range(nloc):
                pos = _find(indices, lo, hi, udofs[j, e])
                for c in range(3):
                    v = 0.0
                    for a in range(3):
                        v += H[e, a, c] * R[a, lp * nloc + j]
                    data[c, pos] += v
    return data


def stokes_blocks(p, t, edofs_u, edofs_p, nu, npr, S, R, M):
    """``As`` (nu x nu), ``[B_0, B_1, B_2]`` (npr x nu) and ``Mp`` (npr x npr) of the straight
    tet mesh ``(p, t)``, from the reference integrals ``S`` (9, 100), ``R`` (3, 40), ``M`` (16,)."""
    det, G, H = jacobian_forms(np.ascontiguousarray(p, dtype=np.float64), np.ascontiguousarray(t, dtype=np.int64))
    eu = np.ascontiguousarray(edofs_u, dtype=np.int64)
    ep = np.ascontiguousarray(edofs_p, dtype=np.int64)
    S, R, M = (np.ascontiguousarray(a, dtype=np.float64) for a in (S, R, M))

    inc = incidence(eu, nu)
    ip, ix = pattern(inc[0], inc[1], eu, nu)
    As = _csr(weighted_values(*inc, eu, ip, ix, G, S), ip, ix, (nu, nu))
    del inc, G
    inc = incidence(ep, npr)
    ip, ix = pattern(inc[0], inc[1], eu, nu)
    bd = divergence_values(*inc, eu, ip, ix, H, R)
    Bs = [_csr(bd[c], ip, ix, (npr, nu)) for c in range(3)]
    ip, ix = pattern(inc[0], inc[1], ep, npr)
    Mp = _csr(weighted_values(*inc, ep, ip, ix, det[:, None].copy(), M[None, :].copy()), ip, ix, (npr, npr))
    return As, Bs, Mp


def _csr(data, indptr, indices, shape):
    """A canonical CSR matrix on its own copy of the pattern, in scipy's index dtype."""
    dt = np.int32 if indptr[-1] < np.iinfo(np.int32).max and max(shape) < np.iinfo(np.int32).max else np.int64
    m = sp.csr_matrix((data, indices.astype(dt), indptr.astype(dt)), shape=shape)
    m.has_sorted_indices = True
    m.has_canonical_format = True
    return m


@njit(parallel=True, cache=True)
def _take(indptr, indices, data, rows, colmap):
    """CSR arrays of ``a[rows][:, cols]`` with ``colmap[j]`` the new index of column ``j``
    (-1: dropped); increasing ``colmap`` keeps each row's columns sorted."""
    n = len(rows)
    counts = np.zeros(n + 1, np.int64)
    for i in prange(n):
        r = rows[i]
        u = 0
        for k in range(indptr[r], indptr[r + 1]):
            if colmap[indices[k]] >= 0:
                u += 1
        counts[i + 1] = u
    ptr = np.cumsum(counts)
    ind = np.empty(ptr[n], np.int32)
    val = np.empty(ptr[n])
    for i in prange(n):
        r = rows[i]
        o = ptr[i]
        for k in range(indptr[r], indptr[r + 1]):
            j = colmap[indices[k]]
            if j >= 0:
                ind[o] = j
                val[o] = data[k]
                o += 1
    return ptr, ind, val


def submatrix(a, rows, cols):
    """``a[rows][:, cols]`` of a canonical CSR matrix for sorted index arrays ``rows`` and
    ``cols``, in one parallel pass (scipy's row then column indexing took ~8 s for the
    three velocity blocks of 4.45 M unknowns)."""
    if not a.has_canonical_format:
        a = a.copy()
        a.sum_duplicates()
    colmap = np.full(a.shape[1], -1, np.int64)
    colmap[cols] = np.arange(len(cols))
    ptr, ind, val = _take(a.indptr.astype(np.int64), a.indices, a.data, np.asarray(rows, np.int64), colmap)
    return _csr(val, ptr, ind, (len(rows), len(cols)))


def index_complement(n, d):
    """Sorted indices of ``range(n)`` not in ``d`` (a mask: ``np.setdiff1d`` sorts, ~1 s a
    velocity component at a million unknowns)."""
    keep = np.ones(n, bool)
    keep[d] = False
    return np.flatnonzero(keep)


def index_union(n, parts):
    """Sorted unique indices of ``range(n)`` in any of the arrays ``parts`` (a mask, not a sort)."""
    mask = np.zeros(n, bool)
    for p in parts:
        mask[p] = True
    return np.flatnonzero(mask)
