"""The distributed 3-D Stokes solve through PETSc: each MPI rank assembles and holds only its part.

Where :func:`porescale.stokes.petsc.solve_saddle` lets rank 0 assemble the whole system and
send each rank a block of rows, :func:`solve_distributed` runs on every rank of
``PETSc.COMM_WORLD`` at once:

1. **Serial part** (every rank): the pore mesh (points, tets, boundary facets), its
   scikit-fem form and the global degree-of-freedom (DOF) numbering, the element partition
   and the inlet/outlet load vectors. Memory ``O(mesh)`` on every rank: it does not divide.
2. **Partition**: recursive coordinate bisection of the element centroids
   (:func:`partition_elements`): sub-boxes with equal element counts (within one element).
3. **Numbering** (:func:`global_numbering`): each free DOF belongs to one rank among its
   elements' (the lowest or the highest, alternating with the DOF number); rank ``r`` owns one contiguous block of the global unknowns, its velocity
   unknowns (component 0, 1, 2) then its pressures, so its fieldsplit index sets are strides.
   Fixed DOFs (no-slip on grains and walls, the tangential velocity on inlet and outlet)
   are numbered -1 and never enter the matrix: the Dirichlet rows and columns (zero data) are
   removed on every rank at insertion, which leaves the same unknowns as the serial solve
   (:func:`porescale.stokes.solvers.solve_blocks`), in another order.
4. **Assembly**: each rank assembles its own elements only
   (:func:`porescale.stokes.assemble.stokes_blocks` on the element subset) and adds them into
   the distributed AIJ matrix ``[[A, -B^T], [B, 0]]``: the entries of rows owned by another
   rank (its DOFs on the partition interfaces) are sent there (:func:`send_to_owners`, one
   ``Alltoallv``: what ``MatSetValues`` with ``ADD_VALUES`` and ``MatAssembly`` do for off-rank
   rows, done once so that each rank's rows are preallocated exactly) and summed with the
   owner's (:func:`owned_rows_matrix`). petsc4py 3.18 has no ``MatSetPreallocationCOO``.
5. **Solve**: the pressure Laplacian ``B D^-1 B^T`` (with the serial solve's small mass shift,
   :func:`porescale.stokes.linalg.pressure_laplacian`) by a distributed product, then
   :func:`porescale.stokes.petsc.fieldsplit_solve` (GMRES + fieldsplit + GAMG, the serial back
   end's preconditioner and stopping rule).

``k`` is Darcy's law on the outlet flux (:func:`porescale.stokes.solve.solve_on_mesh`'s
scaling); no field is gathered.

From a process outside MPI (a study, the refinement study of :mod:`porescale.stokes.converge`),
:func:`solve_on_ranks` runs the serial part itself, writes one share per rank and starts
``mpiexec -n R python -m porescale.stokes.petsc_main --distributed --parts PREFIX``, each rank
reading only its own share. The memory model of the path (:func:`rank_memory`,
:func:`ranks_needed`: ``RANK_CONSTANT_BYTES + RANK_BYTES_PER_UNKNOWN N / R`` per rank, the serial
part ``SERIAL_BYTES_PER_UNKNOWN N`` in one process) is the one the study's checks and
``benchmarks/petsc_ranks.py`` use.
"""

from __future__ import annotations

import functools
import json
import math
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from chemcompact_core.errors import (
    ChemcompactError,
    ConvergenceError,
    InputError,
    require,
)

from . import linalg
from .affine import reference_blocks
from .assemble import index_complement, stokes_blocks
from .dofs import component_fixed_dofs
from .forms import ChunkSum
from .petsc import INSTALL_HINT, fieldsplit_solve, load_petsc

__all__ = ["PART_KEYS", "RANK_BYTES_PER_UNKNOWN", "RANK_CONSTANT_BYTES", "SERIAL_BYTES_PER_UNKNOWN", "global_numbering",
           "mpiexec_command", "owned_rows_matrix", "partition_elements", "prepare_parts", "rank_memory", "ranks_needed",
           "read_part", "send_to_owners", "serial_memory", "solve_distributed", "solve_on_ranks", "solve_part",
           "triplets", "write_parts"]

#: memory model of the distributed path, peak RSS of each rank: ``RANK_CONSTANT_BYTES +
#: RANK_BYTES_PER_UNKNOWN N / R`` for N unknowns on R ranks (docs/stokes.md, "Memory model";
#: ``benchmarks/petsc_ranks.py`` measures both). The constant: an 8-sphere pack's solve on one
#: rank (interpreter, numpy, Numba, PETSc), 241 MB; per owned unknown the largest measured from
#: 2 ranks on (PETSc's parallel matrices and GAMG; 300-sphere pack, 527 k unknowns: 1,901-2,005
#: bytes on 2 ranks, 1,979 on 4; 1,521-1,585 on one rank, its sequential ones)
RANK_CONSTANT_BYTES = 241 * 2 ** 20
RANK_BYTES_PER_UNKNOWN = 2005.0
#: the serial part above the constant, in one process whatever R: the meshing (gmsh; 593 bytes
#: per unknown on a box pack, 608 on a whole cylinder), larger than the partition step's 264
SERIAL_BYTES_PER_UNKNOWN = 608.0


def rank_memory(n_unknowns: float, ranks: int, constant: float = RANK_CONSTANT_BYTES,
                per_unknown: float = RANK_BYTES_PER_UNKNOWN) -> float:
    """Peak memory [bytes] of each of ``ranks`` ranks solving ``n_unknowns`` (the model above)."""
    return float(constant + per_unknown * n_unknowns / ranks)


def serial_memory(n_unknowns: float, constant: float = RANK_CONSTANT_BYTES,
                  per_unknown: float = SERIAL_BYTES_PER_UNKNOWN) -> float:
    """Peak memory [bytes] of the serial part (meshing, partition) of a solve of ``n_unknowns``."""
    return float(constant + per_unknown * n_unknowns)


def ranks_needed(n_unknowns: float, memory: float, constant: float = RANK_CONSTANT_BYTES,
                 per_unknown: float = RANK_BYTES_PER_UNKNOWN,
                 serial: float = SERIAL_BYTES_PER_UNKNOWN) -> int | None:
    """The fewest ranks, each with ``memory`` bytes, whose :func:`rank_memory` fits; None where
    the serial part (:func:`serial_memory`, one process) does not fit ``memory``: no rank count
    helps then."""
    if serial_memory(n_unknowns, constant, serial) > memory:
        return None
    return max(1, math.ceil(per_unknown * n_unknowns / (memory - constant)))


def partition_elements(centroids: np.ndarray, nparts: int) -> np.ndarray:
    """Part of each element (``centroids`` (3, ne)): recursive coordinate bisection, each cut
    normal to the longest extent of its sub-box and placed so that the two halves hold
    element counts in proportion to their part counts."""
    ne = centroids.shape[1]
    part = np.zeros(ne, np.int64)
    stack = [(np.arange(ne), 0, nparts)]
    while stack:
        idx, first, k = stack.pop()
        if k == 1 or len(idx) == 0:
            part[idx] = first
            continue
        x = centroids[:, idx]
        ax = int(np.argmax(x.max(axis=1) - x.min(axis=1)))
        k0 = k // 2
        m = int(round(len(idx) * k0 / k))
        order = np.argpartition(x[ax], m - 1) if 0 < m < len(idx) else np.argsort(x[ax])
        stack.append((idx[order[:m]], first, k0))
        stack.append((idx[order[m:]], first + k0, k - k0))
    return part


def _owners(edofs: np.ndarray, part: np.ndarray, n: int) -> np.ndarray:
    """Per DOF, the part that owns it (``edofs`` (nloc, ne)): of the parts of the elements
    holding it, the lowest for an even DOF and the highest for an odd one, so that the rows
    on a partition interface are split between its two sides."""
    flat, parts = edofs.ravel(), np.broadcast_to(part, edofs.shape).ravel()
    lo = np.full(n, np.iinfo(np.int64).max)
    hi = np.full(n, -1)
    np.minimum.at(lo, flat, parts)
    np.maximum.at(hi, flat, parts)
    return np.where(np.arange(n) % 2 == 0, lo, hi)


def global_numbering(owner_u: np.ndarray, free: list, owner_p: np.ndarray, size: int):
    """Global unknown of each DOF: ``(umap (3, Ns), pmap (Np,), starts (size + 1,), nu_rank (size,))``.

    ``free[c]``: the sorted free scalar-P2 DOFs of velocity component ``c``; ``umap[c, i]``
    is -1 for a fixed DOF. Rank ``r`` owns ``starts[r]:starts[r + 1]``, first its
    ``nu_rank[r]`` velocity unknowns (components in order, DOFs ascending), then its pressures."""
    ns, npr = len(owner_u), len(owner_p)
    owner = np.concatenate([owner_u[f] for f in free] + [owner_p])
    field = np.concatenate([np.full(len(f), c) for c, f in enumerate(free)] + [np.full(npr, 3)])
    order = np.argsort(owner * 4 + field, kind="stable")   # stable: DOFs ascending within a group
    new = np.empty(len(order), np.int64)
    new[order] = np.arange(len(order))
    counts = np.bincount(owner, minlength=size)
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    nu_rank = np.bincount(owner[field < 3], minlength=size)
    umap = np.full((3, ns), -1, np.int64)
    o = 0
    for c, f in enumerate(free):
        umap[c, f] = new[o:o + len(f)]
        o += len(f)
    return umap, new[o:], starts, nu_rank


def triplets(As, Bs, umap, pmap, r0, r1):
    """COO triplets of ``[[A, -B^T], [B, 0]]`` in the global numbering from this rank's
    (partial) blocks ``As``, ``Bs`` (its elements' DOFs, ``umap``, ``pmap`` their global
    unknowns, -1 where fixed: those entries are dropped), split by row: ``(own, off)``, own a
    list of one ``(i - r0, j, v)`` per block (int32 local rows and columns) in the rows
    ``r0:r1``, off ``(i, j, v)`` of the rows other ranks own."""
    a, bs = As.tocoo(), [b.tocoo() for b in Bs]

    def block(k):
        """Block ``k``: A of component k (0-2), B of component k - 3 (3-5), -B^T of k - 6 (6-8)."""
        if k < 3:
            return umap[k][a.row], umap[k][a.col], a.data
        b, c = bs[k % 3], k % 3
        p, q = pmap[b.row], umap[c][b.col]
        return (p, q, b.data) if k < 6 else (q, p, -b.data)

    own, off = [], ([], [], [])
    for k in range(9):
        i, j, v = block(k)
        keep = (i >= 0) & (j >= 0)
        i, j, v = i[keep], j[keep], v[keep]
        mine = (i >= r0) & (i < r1)
        own.append(((i[mine] - r0).astype(np.int32), j[mine].astype(np.int32), v[mine]))
        for k, x in enumerate((i, j, v)):
            off[k].append(x[~mine])
    return own, tuple(np.concatenate(x) for x in off)


def send_to_owners(mpi, I, J, V, starts):
    """The triplets ``(I, J, V)`` this rank computed for rows other ranks own (its elements on
    the partition interfaces) sent to their owners, in one ``Alltoallv``; returns those the
    other ranks computed for this rank's rows (rank ``r`` owns ``starts[r]:starts[r + 1]``)."""
    from mpi4py import MPI
    size = mpi.Get_size()
    dest = np.searchsorted(starts, I, side="right") - 1
    order = np.argsort(dest, kind="stable")
    counts = np.bincount(dest, minlength=size).astype(np.int64)
    recv = np.array(mpi.alltoall(counts.tolist()), np.int64)
    sd = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rd = np.concatenate([[0], np.cumsum(recv)[:-1]])
    out = []
    for a, t in ((I, MPI.INT64_T), (J, MPI.INT64_T), (V, MPI.DOUBLE)):
        buf = np.empty(int(recv.sum()), a.dtype)
        mpi.Alltoallv([np.ascontiguousarray(a[order]), (counts, sd), t], [buf, (recv, rd), t])
        out.append(buf)
    return out


def owned_rows_matrix(PETSc, comm, own, got, r0, r1, n):
    """The distributed AIJ matrix (global ``n x n``) whose rows ``r0:r1`` on this rank are the
    sums of this rank's triplet blocks ``own`` (local rows; the list is emptied) and of those
    received, ``got`` (global rows), preallocated exactly from their pattern (PETSc's
    ``MatCreateMPIAIJWithArrays``). Each block becomes CSR on its own and the sum grows
    pairwise (:class:`porescale.stokes.forms.ChunkSum`): the triplets of one block at a time."""
    import scipy.sparse as sp
    m, shape = ChunkSum(), (r1 - r0, n)
    own.append(((got[0] - r0).astype(np.int32), got[1].astype(np.int32), got[2]))
    del got
    while own:
        i, j, v = own.pop(0)
        m.add(sp.csr_matrix((v, (i, j)), shape=shape))
        del i, j, v
    m = m.total()
    m.sum_duplicates()
    m.sort_indices()
    A = PETSc.Mat().createAIJ(size=((r1 - r0, n), (r1 - r0, n)), comm=comm,
                              csr=(m.indptr.astype(PETSc.IntType), m.indices.astype(PETSc.IntType), m.data))
    A.assemble()
    return A


def _scaled_mesh(pm, axis):
    """The skfem mesh in units of the sample length along ``axis``, and that length."""
    s = float((pm.hi - pm.lo)[axis])
    return pm.scaled(pm.lo, s).to_skfem(), s


def _dofs_and_loads(mesh, axis, side_bc, io_bc):
    """Serial part: scalar P2 / P1 DOFs, fixed DOFs per component, inlet load and outlet form (3, Ns)."""
    from skfem import ElementTetP1, ElementTetP2, FacetBasis, asm
    from skfem.assembly import Dofs

    from .forms import normal_load
    es = ElementTetP2()
    ds, dp_ = Dofs(mesh, es), Dofs(mesh, ElementTetP1())
    nb = mesh.boundaries

    def normal_forms(facets, sign):
        fb = FacetBasis(mesh, es, facets=facets, intorder=2, dofs=ds, disable_doflocs=True)
        return np.array([asm(normal_load(c, sign), fb) for c in range(3)])

    D = component_fixed_dofs(ds, nb, mesh, axis, side_bc, io_bc)
    return ds, dp_, D, normal_forms(nb["inlet"], -1.0), normal_forms(nb["outlet"], 1.0)


def _owned(vals, free, umap, r0, nu_loc):
    """This rank's velocity slice (length ``nu_loc``) of a (3, Ns) DOF array."""
    out = np.empty(nu_loc)
    for c, f in enumerate(free):
        g = umap[c, f] - r0
        k = (g >= 0) & (g < nu_loc)
        out[g[k]] = vals[c][f[k]]
    return out


def _pressure_laplacian(PETSc, mpi, K, is_u, is_p, mp_loc, shift=1e-6):
    """``L = B D^-1 B^T + shift median(L_ii / m_ii) diag(m_p)`` (``D = diag A``), distributed:
    :func:`porescale.stokes.linalg.pressure_laplacian` of the serial back ends."""
    B = K.createSubMatrix(is_p, is_u)                   # +B
    Bt = K.createSubMatrix(is_u, is_p)                  # -B^T
    A = K.createSubMatrix(is_u, is_u)
    w = A.getDiagonal()
    A.destroy()
    w.reciprocal()
    w.scale(-1.0)
    Bt.diagonalScale(L=w)                               # D^-1 B^T
    L = B.matMult(Bt)
    d = L.getDiagonal()
    ratio = np.concatenate(mpi.allgather(d.array_r / mp_loc))
    d.array[:] = shift * float(np.median(ratio)) * mp_loc
    L.setDiagonal(d, addv=PETSc.InsertMode.ADD_VALUES)
    for o in (B, Bt, w, d):
        o.destroy()
    return L


PART_KEYS = ("p", "t", "eu", "ep", "umap", "pmap", "starts", "nu_loc", "b", "gout", "s", "a_hat")


def prepare_parts(pm, axis: int, nparts: int, side_bc: str = "free-slip", io_bc: str = "normal-flow",
                  only: int | None = None) -> list:
    """The serial part: mesh, DOFs, fixed DOFs, loads, partition and global numbering of the
    pore mesh ``pm`` for ``nparts`` ranks, and each rank's share (``only``: that rank's
    alone), a dict of ``PART_KEYS``: its elements' vertices ``p`` and tets ``t``, scalar P2 /
    P1 element DOFs ``eu``, ``ep`` on a compact local numbering, their global unknowns
    ``umap`` (3, n_local; -1 fixed) and ``pmap``, the ownership ``starts``, its velocity
    row count ``nu_loc``, its slices of the inlet load ``b`` and outlet form ``gout``, the
    length scale ``s`` and the scaled cross-section ``a_hat``."""
    mesh, s = _scaled_mesh(pm, axis)
    ds, dp_, D, f_in, g_out = _dofs_and_loads(mesh, axis, side_bc, io_bc)
    ns, npr = ds.N, dp_.N
    free = [index_complement(ns, d) for d in D]
    del D
    part = partition_elements(mesh.p[:, mesh.t].mean(axis=1), nparts)
    eu, ep = ds.element_dofs, dp_.element_dofs
    umap, pmap, starts, nu_rank = global_numbering(_owners(eu, part, ns), free, _owners(ep, part, npr), nparts)
    ext = pm.hi - pm.lo
    a_hat = (pm.stats["cross_section"] / s ** 2 if pm.cylinder is not None
             else float(np.prod(np.delete(ext / s, axis))))
    out = []
    for r in range(nparts) if only is None else [only]:
        r0, nu_loc = int(starts[r]), int(nu_rank[r])
        mine = np.flatnonzero(part == r)
        # this rank's elements on a compact local numbering of their vertices and DOFs
        vt, t_loc = np.unique(mesh.t[:, mine], return_inverse=True)
        uu, eu_loc = np.unique(eu[:, mine], return_inverse=True)
        up, ep_loc = np.unique(ep[:, mine], return_inverse=True)
        shape = lambda a: a.ravel().reshape(-1, len(mine)).astype(np.int64)   # noqa: E731
        out.append(dict(p=np.ascontiguousarray(mesh.p[:, vt]), t=shape(t_loc), eu=shape(eu_loc), ep=shape(ep_loc),
                        umap=umap[:, uu], pmap=pmap[up], starts=starts, nu_loc=nu_loc,
                        b=_owned(f_in, free, umap, r0, nu_loc), gout=_owned(g_out, free, umap, r0, nu_loc),
                        s=s, a_hat=a_hat))
    return out


def write_parts(parts: list, prefix: str) -> list:
    """Each rank's share in its own file ``PREFIX.rank{r}.npz`` (what that rank reads)."""
    paths = []
    for r, part in enumerate(parts):
        paths.append(f"{prefix}.rank{r}.npz")
        np.savez(paths[-1], **part)
    return paths


def read_part(prefix: str, rank: int, size: int) -> dict:
    """This rank's share written by :func:`write_parts`; a one-line error where the files
    were written for another rank count."""
    import os

    from chemcompact_core.errors import require
    path = f"{prefix}.rank{rank}.npz"
    require(os.path.exists(path), f"{path} is missing: write the parts with --partition {size} --parts {prefix}")
    with np.load(path) as z:
        part = {k: z[k] for k in PART_KEYS}
    require(len(part["starts"]) == size + 1, f"{prefix} holds {len(part['starts']) - 1} parts, not {size}: "
                                             f"run mpiexec -n {len(part['starts']) - 1} or partition again")
    part.update(nu_loc=int(part["nu_loc"]), s=float(part["s"]), a_hat=float(part["a_hat"]))
    return part


def solve_distributed(pm, axis: int, side_bc: str = "free-slip", io_bc: str = "normal-flow", **kw) -> dict:
    """Stokes permeability of the pore mesh ``pm`` along ``axis``: every rank runs the serial
    part (:func:`prepare_parts`, its own share only) and then :func:`solve_part`. Collective:
    call on every rank with the same mesh; ``kw``: :func:`solve_part`'s tolerances."""
    PETSc = load_petsc()
    comm = PETSc.COMM_WORLD
    t0 = time.perf_counter()
    part = prepare_parts(pm, axis, comm.getSize(), side_bc, io_bc, only=comm.getRank())[0]
    return solve_part(part, t_setup=time.perf_counter() - t0, **kw)


def solve_part(part: dict, res_tol=None, flux_tol=None, maxiter=3000, options: dict | None = None,
               t_setup: float = 0.0) -> dict:
    """Assemble this rank's elements into its rows and solve, with every rank assembling and
    holding only its own elements and rows (module docstring). Collective: every rank with
    its share ``part`` (:func:`prepare_parts` or :func:`read_part`). Returns on every rank a dict
    with ``k`` [m^2], ``Q_in``, ``Q_out`` (units of the scaled problem), ``mass_balance``,
    ``n_unknowns``, ``iterations``, ``ranks``, this rank's ``n_elements_rank``,
    ``n_rows_rank``, the times ``t_setup`` (given), ``t_assemble``, ``t_linear`` [s] and this
    rank's peak RSS before assembly, ``peak_mb_setup``, and up to the assembled matrix,
    ``peak_mb_assembly``."""
    PETSc = load_petsc()
    comm = PETSc.COMM_WORLD
    mpi = comm.tompi4py()
    rank, size = comm.getRank(), comm.getSize()
    res_tol = linalg.RES_TOL if res_tol is None else res_tol
    flux_tol = linalg.FLUX_TOL if flux_tol is None else flux_tol
    peak_setup = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    starts, nu_loc, umap, pmap = part["starts"], part["nu_loc"], part["umap"], part["pmap"]
    r0, r1, n = int(starts[rank]), int(starts[rank + 1]), int(starts[-1])
    n_elem = part["t"].shape[1]
    b_loc, gout_loc, s, a_hat = part["b"], part["gout"], part["s"], part["a_hat"]

    t1 = time.perf_counter()
    As, Bs, Mp = stokes_blocks(part["p"], part["t"], part["eu"], part["ep"], len(umap[0]), len(pmap),
                               *reference_blocks())
    mp_all = np.asarray(Mp.sum(axis=1)).ravel()       # this rank's share of the lumped pressure mass
    del Mp
    part.clear()
    own, off = triplets(As, Bs, umap, pmap, r0, r1)
    del As, Bs
    got = send_to_owners(mpi, *off, starts)
    del off
    K = owned_rows_matrix(PETSc, comm, own, got, r0, r1, n)
    del own, got
    peak_assembly = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    mpv = K.createVecLeft()
    nz = np.flatnonzero(mp_all)
    mpv.setValues(pmap[nz].astype(PETSc.IntType), mp_all[nz], addv=PETSc.InsertMode.ADD_VALUES)
    mpv.assemble()
    mp_loc = mpv.array_r[nu_loc:].copy()
    mpv.destroy()
    del mp_all, umap, pmap
    is_u = PETSc.IS().createStride(nu_loc, first=r0, step=1, comm=comm)
    is_p = PETSc.IS().createStride(r1 - r0 - nu_loc, first=r0 + nu_loc, step=1, comm=comm)
    L = _pressure_laplacian(PETSc, mpi, K, is_u, is_p, mp_loc)
    b, x = K.createVecs()
    b.array[:] = 0.0
    b.array[:nu_loc] = b_loc
    ep_vec, g_bal, gout = b.duplicate(), b.duplicate(), b.duplicate()
    ep_vec.array[:] = 0.0
    ep_vec.array[nu_loc:] = 1.0
    K.multTranspose(ep_vec, g_bal)                      # B^T 1: the net outflow functional
    gout.array[:] = 0.0
    gout.array[:nu_loc] = gout_loc
    x.set(0.0)
    t_asm = time.perf_counter() - t1

    t2 = time.perf_counter()
    its, reason, q_in, mis = fieldsplit_solve(PETSc, comm, K, L, is_u, is_p, 1.0 / mp_loc, b, x, g_bal, res_tol,
                                              flux_tol, maxiter, options)
    q_out = gout.dot(x)
    t_lin = time.perf_counter() - t2
    for o in (K, L, b, x, ep_vec, g_bal, gout, is_u, is_p):
        o.destroy()
    if reason < 0 or abs(mis) > flux_tol * abs(q_in):
        why = (f"stopped (PETSc reason {reason})" if reason < 0
               else f"did not reach |Q_in - Q_out|/Q < {flux_tol:g} (at {abs(mis / q_in):.1e})")
        raise ConvergenceError(f"distributed PETSc GMRES {why} after {its} iterations: lower the resolution or "
                               "report the pack")
    return dict(k=float(q_out / a_hat * s * s), Q_in=float(q_in), Q_out=float(q_out),
                mass_balance=float(abs(mis / q_in)), n_unknowns=n, iterations=int(its), ranks=size,
                n_elements_rank=int(n_elem), n_rows_rank=r1 - r0,
                t_setup=t_setup, t_assemble=t_asm, t_linear=t_lin, peak_mb_setup=peak_setup,
                peak_mb_assembly=peak_assembly)


@functools.lru_cache(maxsize=4)
def _open_mpi(exe: str) -> bool:
    """Whether ``exe`` is Open MPI's launcher (its options differ from MPICH's)."""
    try:
        run = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return False
    return "open mpi" in (run.stdout + run.stderr).lower() or "openrte" in (run.stdout + run.stderr).lower()


def mpiexec_command(ranks: int) -> list:
    """``mpiexec -n ranks`` of this machine (Open MPI: also as root, and more ranks than cores),
    or a one-line error where there is no ``mpiexec``."""
    exe = shutil.which("mpiexec")
    require(exe is not None, f"the distributed PETSc solve on {ranks} MPI ranks needs mpiexec on the PATH (Open MPI "
                             f"or MPICH, installed with the extra): {INSTALL_HINT}")
    flags = ["--allow-run-as-root", "--oversubscribe"] if _open_mpi(exe) else []
    return [exe, *flags, "-n", str(int(ranks))]


def solve_on_ranks(pm, axis: int, ranks: int, side_bc: str = "free-slip", io_bc: str = "normal-flow",
                   timeout: float | None = None, workdir: str | None = None) -> dict:
    """The distributed solve of the pore mesh ``pm`` along ``axis`` on ``ranks`` MPI ranks,
    started from this process (which is not under MPI and does not import PETSc): the serial part
    here (:func:`prepare_parts`), one share per rank in a temporary folder (in ``workdir``), then
    ``mpiexec -n ranks python -m porescale.stokes.petsc_main --distributed --parts PREFIX``, each
    rank reading only its own share. Returns the ranks' JSON row (``k_m2``, ``n_unknowns``,
    ``Q_in_hat``, ``Q_out_hat`` in the scaled units, ``mass_balance``, ``iterations``,
    ``peak_mb_per_rank``, ``t_setup_s``, ``t_assemble_s``, ``t_linear_s``, ``solver``, ...) with
    ``t_partition_s`` and ``wall_s`` [s] of this call. A solve that fails on the ranks raises
    :class:`ConvergenceError` (GMRES) or :class:`ChemcompactError` with the ranks' error line."""
    require(isinstance(ranks, (int, np.integer)) and not isinstance(ranks, bool) and ranks >= 1,
            f"ranks = {ranks!r}: give a whole number of MPI ranks >= 1")
    cmd = mpiexec_command(int(ranks))
    t0 = time.perf_counter()
    tmp = tempfile.mkdtemp(prefix="petsc-ranks-", dir=workdir)
    try:
        prefix, out = os.path.join(tmp, "part"), os.path.join(tmp, "row.json")
        parts = prepare_parts(pm, axis, int(ranks), side_bc, io_bc)
        write_parts(parts, prefix)
        del parts
        t_part = time.perf_counter() - t0
        env = dict(os.environ)
        for key in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            env.setdefault(key, "1")
        run = subprocess.run(cmd + [sys.executable, "-m", "porescale.stokes.petsc_main", "--distributed", "--parts",
                                    prefix, "--axis", "xyz"[axis], "--out", out],
                             capture_output=True, text=True, timeout=timeout, env=env)
        if run.returncode != 0 or not os.path.exists(out):
            lines = [ln for ln in run.stderr.strip().splitlines() if ln.strip()] or ["no error output"]
            said = next((ln[len("error: "):] for ln in reversed(lines) if ln.startswith("error: ")), None)
            if said is not None:
                raise (ConvergenceError if "GMRES" in said else InputError)(f"{said} (on {ranks} MPI ranks)")
            raise ChemcompactError(f"the distributed PETSc solve on {ranks} MPI ranks stopped (exit code "
                                   f"{run.returncode}): {lines[-1][:300]}")
        with open(out) as fh:
            row = json.loads(fh.readline())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    row.update(t_partition_s=t_part, wall_s=time.perf_counter() - t0)
    return row
