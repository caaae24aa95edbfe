"""Sparse direct solves of the Stokes saddle systems (2-D flow-through, periodic cells, small 3-D).

MKL PARDISO (``pypardiso``, x86_64 only) where installed, else SciPy SuperLU (COLAMD).

A Taylor-Hood system has two or three unknowns on every mesh node (velocity components, and
the pressure on vertices). Given the node of each unknown (``node_of``), the fill-reducing
ordering is computed on the node graph, about half the size of the matrix graph, and the
unknowns of a node are kept together, the pressure last; the matrix is then factored as
symmetric indefinite (Bunch-Kaufman pivots inside supernodes, tiny pivots perturbed and
repaired by iterative refinement). On a 1 M-unknown 2-D system this took 4-6 s against
17-26 s for PARDISO's default (unsymmetric, METIS on the matrix graph plus a weighted
matching): the ordering of the matrix graph was 2/3 of that time (docs/stokes.md, Solvers).
Every result is checked by its residual; a failed check falls back to the next, safer method.
"""

from __future__ import annotations

import glob
import os
import sys

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from chemcompact_core.errors import require

__all__ = ["PIVOT_PERTURBATION", "direct_solve", "node_graph", "node_order", "unknown_order"]

_PARDISO = None

PIVOT_PERTURBATION = 12   # symmetric path: tiny pivots are replaced by 10^-12 |A| (PARDISO iparm[9])


def _pardiso():
    """pypardiso's shared solver (one instance: several make MKL crash), or None.

    Its constructor searches ``sys.prefix`` recursively for ``mkl_rt`` (1.3 s per
    instance here); the pip ``mkl`` wheel puts it in ``sys.prefix/lib``, so look there first.
    """
    global _PARDISO
    if _PARDISO is None:
        _PARDISO = False
        if "PYPARDISO_MKL_RT" not in os.environ:
            cand = sorted(glob.glob(os.path.join(sys.prefix, "lib", "libmkl_rt.so*")), key=len)
            if cand:
                os.environ["PYPARDISO_MKL_RT"] = cand[0]
        try:
            from pypardiso.scipy_aliases import pypardiso_solver
            _PARDISO = pypardiso_solver
        except (ImportError, OSError):   # not installed, or no MKL for this platform
            pass
    return _PARDISO or None


def node_graph(K, node_of):
    """Upper triangle (with the diagonal) of the node adjacency of ``K``: nodes ``i, j`` are
    adjacent where an unknown of ``i`` couples with one of ``j``. ``node_of``: (n,) node of
    each row of ``K``, ``0 .. n_nodes - 1``."""
    n = K.shape[0]
    node_of = np.asarray(node_of, np.int64)
    nn = int(node_of.max()) + 1
    S = sp.csr_matrix((np.ones(n), (node_of, np.arange(n))), shape=(nn, n))
    P = sp.csr_matrix((np.ones(K.nnz), K.indices, K.indptr), shape=K.shape)
    return _upper_with_diagonal(S @ P @ S.T)


def _upper_with_diagonal(M, diag=None):
    """Upper triangle of ``M`` as sorted CSR with every diagonal entry stored (``diag``,
    default the matrix's own; explicit zeros kept): PARDISO's symmetric types need them."""
    U = sp.triu(M, k=1, format="coo")
    n = M.shape[0]
    d = M.diagonal() if diag is None else diag
    i = np.arange(n)
    out = sp.csr_matrix((np.concatenate([U.data, d]), (np.concatenate([U.row, i]), np.concatenate([U.col, i]))),
                        shape=M.shape)
    out.sort_indices()
    return out


def _run(ps, mtype, iparm, A, b, phase, perm=None):
    """One PARDISO ``phase`` (13: analysis, factorisation, solve) of ``A x = b`` (``A`` sorted
    CSR), matrix type ``mtype``, ``iparm`` entries (0-based) set over zeros with
    ``iparm[0] = 1`` (no defaults); PARDISO's memory is released afterwards."""
    b = np.asfortranarray(b)
    ps.mtype = mtype
    ps.iparm[:] = 0
    ps.iparm[0] = 1
    for k, v in iparm.items():
        ps.iparm[k] = v
    ps.perm = np.zeros(0, np.int32) if perm is None else perm
    try:
        ps.set_phase(phase)
        return ps._call_pardiso(A, b)
    finally:
        ps.set_phase(-1)
        ps._call_pardiso(A, b)
        ps.mtype, ps.perm = 11, np.zeros(0, np.int32)
        ps.iparm[:] = 0


def node_order(G, ps=None):
    """Elimination order of the nodes of ``G`` (from :func:`node_graph`): METIS nested
    dissection as PARDISO's analysis computes it (``iparm[4] = 2`` returns it), or ``None``
    without PARDISO."""
    ps = ps or _pardiso()
    if ps is None:
        return None
    nn = G.shape[0]
    A = _upper_with_diagonal(sp.csr_matrix((-np.ones(G.nnz), G.indices, G.indptr), shape=G.shape), np.full(nn, float(nn)))
    perm = np.zeros(nn, np.int32)
    _run(ps, 2, {1: 2, 4: 2}, A, np.zeros(nn), 11, perm=perm)   # only the pattern is used
    order = perm.astype(np.int64) - 1
    require(bool(np.array_equal(np.sort(order), np.arange(nn))), "PARDISO returned no node ordering: report this as a bug")
    return order


def unknown_order(node_of, node_rank, late=None):
    """Order of the unknowns: by the elimination rank of their node, ``late`` ones (the
    pressures) after the others of the same node."""
    late = np.zeros(len(node_of), bool) if late is None else np.asarray(late, bool)
    return np.lexsort((late, np.asarray(node_rank)[node_of]))


def _residual_ok(K, x, b, rtol):
    if x is None or not np.all(np.isfinite(x)):
        return False
    x = x.reshape(b.shape)
    res = np.linalg.norm((K @ x - b).reshape(len(b), -1), axis=0)
    return bool(np.all(res <= rtol * np.maximum(np.linalg.norm(b.reshape(len(b), -1), axis=0), 1e-300)))


def _pardiso_methods(ps, K, b, node_of, late):
    """``(name, solve)`` pairs to try in turn, fastest first."""
    U = _upper_with_diagonal(K) if node_of is not None else None    # both symmetric methods' matrix

    def on_nodes():
        order = node_order(node_graph(K, node_of), ps)
        rank = np.empty(len(order), np.int64)
        rank[order] = np.arange(len(order))
        perm = (unknown_order(node_of, rank, late) + 1).astype(np.int32)
        # user ordering, tiny pivots perturbed, 2 refinement steps, Bunch-Kaufman in supernodes
        return _run(ps, -2, {4: 1, 7: 2, 9: PIVOT_PERTURBATION, 20: 1}, U, b, 13, perm)

    def matching():     # safer: weighted matching and scaling (an analysis of the matrix graph)
        return _run(ps, -2, {1: 2, 9: 8, 10: 1, 12: 1, 20: 1}, U, b, 13)

    def default():      # PARDISO's defaults for unsymmetric matrices
        try:
            return ps.solve(K, b)
        finally:
            ps.free_memory(everything=True)

    if node_of is not None:
        yield "PARDISO (MKL, pypardiso; symmetric indefinite, node-graph METIS)", on_nodes
        yield "PARDISO (MKL, pypardiso; symmetric indefinite, matching)", matching
    yield "PARDISO (MKL, pypardiso)", default


def direct_solve(K, b, rtol=1e-8, node_of=None, late=None):
    """Sparse direct solve of ``K x = b`` (``b``: (n,) or (n, m), one factorisation for
    all columns). Returns ``(x, solver name)``.

    ``node_of`` (n,): the mesh node of each unknown, for a symmetric ``K`` (the saddle
    systems here); ``late`` (n,) bool: unknowns eliminated after the others of their node
    (the pressures). With ``node_of`` and PARDISO: the symmetric indefinite factorisation on
    the node ordering (module docstring); without, PARDISO's unsymmetric default (on a
    0.2 M-unknown 2-D Taylor-Hood system 3.5 s CPU against SuperLU's 5.7 s). A result is
    accepted only if every column's relative residual is below ``rtol`` (PARDISO perturbs
    tiny pivots); otherwise the next method, last SciPy ``spsolve`` (SuperLU, COLAMD ordering).
    """
    b = np.asarray(b, float)
    ps = _pardiso()
    if ps is not None:
        K = sp.csr_matrix(K)
        K.sort_indices()
        node_of = None if node_of is None else np.asarray(node_of, np.int64)
        for name, solve in _pardiso_methods(ps, K, b, node_of, late):
            try:
                x = solve()
            except Exception:            # noqa: BLE001 -- any PARDISO failure: the next method
                x = None
            if _residual_ok(K, x, b, rtol):
                return x.reshape(b.shape), name
    x = spsolve(sp.csc_matrix(K), b)
    x = np.asarray(x.toarray() if sp.issparse(x) else x).reshape(b.shape)
    require(bool(np.all(np.isfinite(x))), "Stokes system is singular: report this geometry as a bug")
    return x, "spsolve (SuperLU, COLAMD)"
