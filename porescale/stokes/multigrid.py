"""Multigrid V-cycles in parallel Numba kernels, on a hierarchy set up by pyamg.

Why: in the 3-D Stokes solve (:func:`porescale.stokes.linalg.solve_gmres`) the four V-cycles
per GMRES iteration (one per velocity component, one on the pressure Laplacian) are ~85 % of
the solve when pyamg runs them, on one core (its Gauss-Seidel is sequential by nature).
Here the same smoothed-aggregation hierarchy (pyamg's ``levels[i].A``, ``P``, ``R`` and its
coarse matrix) is cycled by kernels that use every Numba thread:

* the smoother is *hybrid* symmetric Gauss-Seidel (Baker, Falgout, Kolev & Yang 2011, SIAM
  J. Sci. Comput. 33, 2864): the rows are split into ``N_BLOCKS`` contiguous blocks, each
  block is swept forward then backward as in pyamg's symmetric Gauss-Seidel, with the values
  of the other blocks taken from the start of the sweep. With a fixed block count the result
  does not depend on the number of threads (deterministic, bit for bit). Each level is
  renumbered by reverse Cuthill-McKee first, so that a block is a thick slab of the matrix
  graph. Measured on a velocity block of the 3,000-sphere pack (647 k unknowns), CG
  iterations to 1e-8 with one cycle as preconditioner: pyamg's sequential sweep 84 (23 s),
  1 / 2 / 8 / 16 blocks 79 / 79 / 80 / 81 (12.4 s on one thread, 7.1-7.4 s on two); 64
  blocks (slabs ~1 RCM level thick) 206;
* restriction, prolongation and residuals are row-parallel CSR products;
* the coarsest level is solved by its pseudo-inverse, as pyamg's ``coarse_solver="pinv"``.

One cycle from a zero guess is a fixed linear map, so it is a valid (right) preconditioner
for plain GMRES.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit, prange

from chemcompact_core.errors import require

__all__ = ["N_BLOCKS", "SETUP_SEED", "STRENGTHS", "Level", "ParallelCSR", "VCycle", "csr_axpby", "hybrid_sgs",
           "smoothed_aggregation", "vcycle_from_pyamg"]

N_BLOCKS = 8        # hybrid Gauss-Seidel blocks per level (fixed: results independent of threads)


@njit(parallel=True, cache=True)
def csr_axpby(indptr, indices, data, x, y, alpha, beta):
    """``y = alpha A x + beta y`` for CSR ``A``, rows in parallel (``beta = 0``: ``y`` is
    not read, so it may be uninitialised)."""
    for i in prange(len(indptr) - 1):
        s = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            s += data[k] * x[indices[k]]
        y[i] = alpha * s + (beta * y[i] if beta != 0.0 else 0.0)


@njit(cache=True, inline="always")
def _relax_row(i, lo, hi, indptr, indices, data, dinv, x, b, x0):
    """Gauss-Seidel update of row ``i`` of the block ``lo:hi`` (other blocks read from ``x0``)."""
    s = b[i]
    for k in range(indptr[i], indptr[i + 1]):
        j = indices[k]
        if j != i:
            s -= data[k] * (x[j] if lo <= j < hi else x0[j])
    x[i] = s * dinv[i]


@njit(parallel=True, cache=True)
def hybrid_sgs(indptr, indices, data, dinv, starts, x, b, x0):
    """One symmetric hybrid Gauss-Seidel sweep on ``A x = b``, in place: each block of rows
    ``starts[k]:starts[k + 1]`` forward then backward, with the other blocks' values frozen
    at ``x0`` (a copy of ``x`` at entry)."""
    for blk in prange(len(starts) - 1):
        lo, hi = starts[blk], starts[blk + 1]
        for i in range(lo, hi):
            _relax_row(i, lo, hi, indptr, indices, data, dinv, x, b, x0)
        for i in range(hi - 1, lo - 1, -1):
            _relax_row(i, lo, hi, indptr, indices, data, dinv, x, b, x0)


def _csr(a):
    """CSR arrays with 32-bit column indices (a sweep is memory-bound: 22 % faster than
    64-bit on the 647 k-row block; float32 values gained nothing more), sharing the
    indices and values of a sorted SciPy CSR matrix that has them already."""
    a = sp.csr_matrix(a)
    a.sort_indices()
    return (a.indptr.astype(np.int64), a.indices.astype(np.int32, copy=False),
            a.data.astype(np.float64, copy=False))


class ParallelCSR:
    """A CSR matrix whose product with a vector runs in :func:`csr_axpby` (every Numba
    thread, 32-bit indices); ``a @ x`` as for a SciPy matrix."""

    def __init__(self, a):
        self.shape = a.shape
        self.indptr, self.indices, self.data = _csr(a)

    def __matmul__(self, x):
        y = np.empty(self.shape[0])
        csr_axpby(self.indptr, self.indices, self.data, np.ascontiguousarray(x, dtype=np.float64), y, 1.0, 0.0)
        return y


@dataclass
class Level:
    """One level of the hierarchy: its operator, inverse diagonal, smoother blocks and the
    transfers to the next coarser level (CSR arrays)."""
    A: tuple
    dinv: np.ndarray
    starts: np.ndarray
    P: tuple
    R: tuple


@dataclass
class VCycle:
    """A V-cycle with one symmetric hybrid Gauss-Seidel sweep before and after the coarse
    correction (pyamg's smoothed-aggregation default), the coarsest level by pseudo-inverse.
    Call it on a right-hand side; it returns the cycle's approximation to ``A^-1 b``."""
    levels: list
    coarse_pinv: np.ndarray
    perm: np.ndarray            # the finest level's renumbering: row k of the cycle is perm[k]

    def __call__(self, b):
        x = np.empty(len(b))
        x[self.perm] = self._cycle(0, np.ascontiguousarray(b[self.perm], dtype=np.float64))
        return x

    def _cycle(self, i, b):
        if i == len(self.levels):
            return self.coarse_pinv @ b
        lv = self.levels[i]
        x = np.zeros_like(b)
        hybrid_sgs(*lv.A, lv.dinv, lv.starts, x, b, x.copy())
        r = b.copy()
        csr_axpby(*lv.A, x, r, -1.0, 1.0)                 # r = b - A x
        bc = np.empty(len(lv.R[0]) - 1)
        csr_axpby(*lv.R, r, bc, 1.0, 0.0)
        csr_axpby(*lv.P, self._cycle(i + 1, bc), x, 1.0, 1.0)
        hybrid_sgs(*lv.A, lv.dinv, lv.starts, x, b, x.copy())
        return x


def vcycle_from_pyamg(ml, n_blocks=N_BLOCKS, renumber=True) -> VCycle:
    """The :class:`VCycle` of a pyamg ``MultilevelSolver`` (its operators, P and R), each
    level renumbered by reverse Cuthill-McKee (``renumber``) so that contiguous row blocks
    are compact in the matrix graph (a P2 numbering puts vertex and edge unknowns far apart,
    and blocks of it would cut most couplings, leaving the smoother close to undamped
    Jacobi). With ``n_blocks=1, renumber=False`` it is pyamg's own cycle."""
    import scipy.linalg
    from scipy.sparse.csgraph import reverse_cuthill_mckee
    mats = [sp.csr_matrix(lv.A) for lv in ml.levels[:-1]]
    perms = [reverse_cuthill_mckee(a, symmetric_mode=True).astype(np.int64) if renumber
             else np.arange(a.shape[0]) for a in mats]
    perms.append(np.arange(ml.levels[-1].A.shape[0]))
    levels = []
    for i, lv in enumerate(ml.levels[:-1]):
        p, pc = perms[i], perms[i + 1]
        A = mats[i][p][:, p]
        d = A.diagonal()
        n = A.shape[0]
        nb = max(1, min(n_blocks, n // 256))
        starts = np.linspace(0, n, nb + 1).round().astype(np.int64)
        levels.append(Level(_csr(A), np.where(d != 0, 1.0 / np.where(d != 0, d, 1.0), 0.0),
                            starts, _csr(sp.csr_matrix(lv.P)[p][:, pc]), _csr(sp.csr_matrix(lv.R)[pc][:, p])))
    Ac = ml.levels[-1].A.toarray()
    return VCycle(levels, scipy.linalg.pinv(Ac), perms[0])


#: seed of numpy's global generator during pyamg's set-up (restored after)
SETUP_SEED = 20121

#: strength-of-connection measures of :func:`smoothed_aggregation`, as pyamg spells them
STRENGTHS = {"symmetric": ("symmetric", {"theta": 0.0}), "evolution": ("evolution", {"k": 2, "epsilon": 4.0}),
             "evolution-finest": [("evolution", {"k": 2, "epsilon": 4.0}), ("symmetric", {"theta": 0.0})]}


def smoothed_aggregation(a, max_coarse=1000, strength="symmetric", finest=None) -> VCycle:
    """pyamg's smoothed-aggregation hierarchy of the symmetric positive (semi)definite ``a``,
    cycled in parallel (:class:`VCycle`).

    ``strength`` (a key of ``STRENGTHS``) picks which couplings aggregate: ``"symmetric"``
    (pyamg's default, ``|a_ij| >= theta sqrt(a_ii a_jj)`` with ``theta = 0``: every coupling)
    or ``"evolution"`` (Olson, Schroder & Tuminaro 2010, SIAM J. Sci. Comput. 32, 1607: how
    strongly ``j`` feeds ``i`` under a few Jacobi-weighted steps ``(I - D^-1 A / rho)^k`` from
    a point source, compared with the near-null vector). Why the choice matters: a P2 Laplacian
    on an unstructured pore mesh has positive off-diagonals (edge-vertex couplings) and flat
    sliver tetrahedra in the necks, so with every coupling strong the aggregates grow over walls
    and throats (coarsening ratio ~20 per level) and one V-cycle stops being
    size-independent: CG iterations to 1e-6 on a velocity block of the random packs at
    resolution 1, one V-cycle as preconditioner, 100 / 300 / 1,000 spheres: ``"symmetric"``
    14 / 29 / 30, ``"evolution"`` 10 / 14 / 13 (operator complexity 1.07-1.09 against
    1.50-1.75, set-up ~4x longer). A threshold on the symmetric measure (theta 0.05, 0.25)
    or energy-minimising prolongation left 28-29 at 300 spheres.

    pyamg starts its spectral-radius estimates (the Jacobi weight of the prolongation smoother)
    from ``np.random.rand`` vectors, so unseeded the hierarchy, the GMRES count and k change from
    run to run (k by 2e-9-1e-8 on a 12-sphere pack). The set-up runs with the global generator
    seeded (``SETUP_SEED``) and its state restored after: the same matrix gives the same
    hierarchy, and a 3-D solve of the same mesh the same k, bit for bit.

    ``finest``: a strength matrix computed elsewhere for the finest level of a per-level
    ``strength`` (``"evolution-finest"``), used in place of its finest-level measure
    (:func:`porescale.stokes.linalg.velocity_cycles` shares one between the velocity blocks)."""
    import pyamg
    require(strength in STRENGTHS, f"AMG strength {strength!r} is unknown: use one of {', '.join(STRENGTHS)}")
    spec = copy.deepcopy(STRENGTHS[strength])
    if finest is not None:
        require(isinstance(spec, list), f"AMG strength {strength!r} has no finest level of its own: give finest=None")
        spec[0] = ("predefined", {"C": finest})
    state = np.random.get_state()
    np.random.seed(SETUP_SEED)
    try:
        ml = pyamg.smoothed_aggregation_solver(a, symmetry="hermitian", max_coarse=max_coarse, strength=spec)
    finally:
        np.random.set_state(state)
    return vcycle_from_pyamg(ml)
