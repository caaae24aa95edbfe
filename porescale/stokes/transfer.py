"""A P2-P1 flow field carried from one tetrahedral mesh to another (the next refinement level).

Why: :func:`porescale.stokes.converge.converged_permeability` solves the same pack on finer and finer
meshes. The previous level's field, interpolated onto the next mesh, is a GMRES start that
already holds the Darcy-scale pressure and the pore-scale flow: on a 100-sphere pack (0.95 M
unknowns) GMRES needed 31 iterations from it against 55 from zero (docs/stokes.md, "Initial
guess"). Not an exact transfer: the meshes resolve the grain walls differently, so points near
a wall may fall outside the old mesh; they take the nearest old tetrahedron's value (clamped
barycentric coordinates), which the solve corrects like any other error.

Point location: each point tests the old tetrahedra with the nearest centroids (a k-d tree;
more candidates for the few points inside none of the first) and keeps the one it is most
inside; a uniform grid of tetrahedron boxes was 4x slower on these graded meshes (thousands of
tetrahedra in a cell at a neck). Parallel over points, so the result does not depend on the
thread count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

__all__ = ["P2Field", "P2_EDGES", "interpolate", "p2_nodes"]

#: local vertex pairs of skfem's ElementTetP2 edge DOFs 4..9 (its reference doflocs)
P2_EDGES = np.array([[0, 1], [1, 2], [0, 2], [0, 3], [1, 3], [2, 3]], np.int64)


@dataclass
class P2Field:
    """A solved P2-P1 field on a straight tetrahedral mesh (the solver's scaled units).

    ``points`` (3, nv), ``cells`` (4, nt), ``t2e`` (6, nt) the edges of each cell (skfem's
    order), ``u`` (3, nv + n_edges) the velocity on vertices then edge midpoints, ``p`` (nv,)."""
    points: np.ndarray
    cells: np.ndarray
    t2e: np.ndarray
    u: np.ndarray
    p: np.ndarray


@njit(cache=True)
def _barycentric(P, T, e, x, lam):
    """Barycentric coordinates of ``x`` in tetrahedron ``e`` (into ``lam``); their minimum."""
    a0, a1, a2 = P[0, T[0, e]], P[1, T[0, e]], P[2, T[0, e]]
    m = np.empty((3, 3))
    for k in range(3):
        for a in range(3):
            m[a, k] = P[a, T[k + 1, e]] - P[a, T[0, e]]
    det = (m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]) - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
           + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]))
    if det == 0.0:
        return -np.inf
    d0, d1, d2 = x[0] - a0, x[1] - a1, x[2] - a2
    # Cramer's rule
    l1 = (d0 * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]) - m[0, 1] * (d1 * m[2, 2] - m[1, 2] * d2)
          + m[0, 2] * (d1 * m[2, 1] - m[1, 1] * d2)) / det
    l2 = (m[0, 0] * (d1 * m[2, 2] - m[1, 2] * d2) - d0 * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
          + m[0, 2] * (m[1, 0] * d2 - d1 * m[2, 0])) / det
    l3 = (m[0, 0] * (m[1, 1] * d2 - d1 * m[2, 1]) - m[0, 1] * (m[1, 0] * d2 - d1 * m[2, 0])
          + d0 * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])) / det
    lam[0], lam[1], lam[2], lam[3] = 1.0 - l1 - l2 - l3, l1, l2, l3
    return min(lam[0], lam[1], lam[2], lam[3])


@njit(parallel=True, cache=True)
def _locate(P, T, cand, X, tet, lam, best_min):
    """For each point of ``X`` (3, n): of its candidate tetrahedra ``cand`` (n, k), the one it
    is most inside, its clamped and renormalised barycentric coordinates, and the smallest
    unclamped one (``best_min``; >= 0 inside)."""
    n = X.shape[1]
    for q in prange(n):
        x = X[:, q]
        lq = np.empty(4)
        bl = np.full(4, 0.25)
        best, bmin = -1, -np.inf
        for s in range(cand.shape[1]):
            e = cand[q, s]
            if e < 0 or e >= T.shape[1]:
                continue
            mn = _barycentric(P, T, e, x, lq)
            if mn > bmin:
                best, bmin = e, mn
                bl[:] = lq
                if mn >= 0.0:
                    break
        tet[q] = best
        best_min[q] = bmin
        tot = 0.0
        for a in range(4):
            bl[a] = max(bl[a], 0.0)
            tot += bl[a]
        for a in range(4):
            lam[a, q] = bl[a] / tot if tot > 0 else 0.25


@njit(parallel=True, cache=True)
def _evaluate(T, t2e, nv_old, u_old, p_old, edges, tet, lam, nv_new, u_new, p_new):
    """P2 velocity at every point and P1 pressure at the first ``nv_new`` (the vertices)."""
    n = tet.shape[0]
    nc = u_old.shape[0]
    for q in prange(n):
        e = tet[q]
        if e < 0:
            for c in range(nc):
                u_new[c, q] = 0.0
            if q < nv_new:
                p_new[q] = 0.0
            continue
        l0, l1, l2, l3 = lam[0, q], lam[1, q], lam[2, q], lam[3, q]
        ls = (l0, l1, l2, l3)
        for c in range(nc):
            s = 0.0
            for k in range(4):
                s += ls[k] * (2.0 * ls[k] - 1.0) * u_old[c, T[k, e]]
            for k in range(6):
                s += 4.0 * ls[edges[k, 0]] * ls[edges[k, 1]] * u_old[c, nv_old + t2e[k, e]]
            u_new[c, q] = s
        if q < nv_new:
            p_new[q] = l0 * p_old[T[0, e]] + l1 * p_old[T[1, e]] + l2 * p_old[T[2, e]] + l3 * p_old[T[3, e]]


def p2_nodes(points, edges):
    """The P2 nodes of a mesh in skfem's scalar P2 numbering: vertices, then edge midpoints."""
    return np.hstack([points, points[:, edges].mean(axis=1)])


def interpolate(field: P2Field, points, edges, k=(8, 32)):
    """``field`` on a new tetrahedral mesh (``points`` (3, nv), ``edges`` (2, n_edges), skfem's
    numbering): ``(u (3, nv + n_edges), p (nv,))``. Candidates: the ``k[0]`` old tetrahedra
    with the nearest centroids, ``k[1]`` for the points inside none of those."""
    from scipy.spatial import cKDTree
    P = np.ascontiguousarray(field.points, dtype=np.float64)
    T = np.ascontiguousarray(field.cells, dtype=np.int64)
    X = np.ascontiguousarray(p2_nodes(np.asarray(points, float), np.asarray(edges)))
    tree = cKDTree(P[:, T].mean(axis=1).T)
    n = X.shape[1]
    tet = np.empty(n, np.int64)
    lam = np.empty((4, n))
    bmin = np.empty(n)
    _, cand = tree.query(X.T, k=k[0], workers=-1)
    _locate(P, T, np.ascontiguousarray(cand, dtype=np.int64), X, tet, lam, bmin)
    out = np.flatnonzero(bmin < -1e-9)
    if len(out):
        _, cand = tree.query(X[:, out].T, k=min(k[1], T.shape[1]), workers=-1)
        t2, l2, b2 = np.empty(len(out), np.int64), np.empty((4, len(out))), np.empty(len(out))
        _locate(P, T, np.ascontiguousarray(cand, dtype=np.int64), np.ascontiguousarray(X[:, out]), t2, l2, b2)
        better = b2 > bmin[out]
        tet[out[better]], lam[:, out[better]] = t2[better], l2[:, better]
    u = np.empty((field.u.shape[0], n))
    nv = points.shape[1]
    p = np.empty(nv)
    _evaluate(T, np.ascontiguousarray(field.t2e, dtype=np.int64), P.shape[1], np.ascontiguousarray(field.u),
              np.ascontiguousarray(field.p), P2_EDGES, tet, lam, nv, u, p)
    return u, p
