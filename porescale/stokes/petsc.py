"""The 3-D Stokes solve through PETSc: GMRES + fieldsplit (Schur, upper) + GAMG, over MPI.

An optional back end (``solver="petsc"``, config ``[permeability] stokes_solver``; install
with ``make petsc``, docs/install.md "Optional: PETSc") for the system and preconditioner of
:func:`porescale.stokes.linalg.solve_gmres`, for users who outgrow one machine. The default install
and the test suite never need it.

The system is the component-block Taylor-Hood system of :func:`porescale.stokes.solvers.solve_blocks`
with the continuity rows negated, so that its Schur complement ``S = B A^-1 B^T`` is
positive definite, as GAMG wants (the solution is the same)::

    [[A, -B^T], [B, 0]] [u; p] = [f; 0]

PETSc's ``PCFIELDSPLIT`` (Schur, upper factorisation; Elman, Silvester & Wathen 2014,
sec. 9.2) applies ``[[A, -B^T], [0, S~]]^-1`` with

* velocity (split ``u``): one GAMG V-cycle on ``A = diag(A_0, A_1, A_2)``, the three scalar
  P2 Laplacians;
* Schur (split ``p``): ``S~^-1 = diag(Mp)^-1 + GAMG(B D^-1 B^T)`` (``D = diag A``), Cahouet &
  Chabard's (1988) mass-plus-Laplacian form with the SIMPLE pressure Laplacian; why the
  Laplacian is needed in a porous medium: :func:`porescale.stokes.linalg.solve_gmres`.

GMRES (right preconditioning, unpreconditioned residual, restart 30) runs to ``res_tol``;
then the mass balance ``|Q_in - Q_out| / Q_in`` is checked against ``flux_tol`` and, where
it is not met, GMRES goes on from its iterate with a tenfold tighter tolerance (at most
``MAX_TIGHTEN`` times): the built-in solver's stopping rule, read after the fact.

MPI (``mpiexec -n N python -m porescale.stokes.petsc_main ...``, :mod:`porescale.stokes.petsc_main`): rank 0 meshes and
assembles (gmsh and scikit-fem are serial), then sends each rank its block of rows; the
Krylov solve, the GAMG set-ups and cycles are distributed, and the other ranks wait in
:func:`serve` between solves. Rank 0 therefore holds the whole assembled system
(docs/stokes.md, "PETSc back end"); in :mod:`porescale.stokes.petsc_dist` each rank assembles
and holds only its own elements and rows, through the same :func:`fieldsplit_solve`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from chemcompact_core.errors import ConvergenceError, InputError

from . import linalg

__all__ = ["INSTALL_HINT", "MAX_TIGHTEN", "available", "fieldsplit_solve", "finalize", "load_petsc", "row_blocks",
           "serve", "solve_saddle", "stop_workers"]

MAX_TIGHTEN = 3          # tenfold tightenings of the GMRES tolerance to meet the mass balance
INSTALL_HINT = ("install the PETSc extra with `make petsc` (docs/install.md, 'Optional: PETSc') "
                "or use the built-in solver (stokes_solver = 'builtin')")


def available() -> bool:
    """Whether petsc4py and mpi4py import (the extra is installed)."""
    try:
        import mpi4py  # noqa: F401
        import petsc4py  # noqa: F401
    except ImportError:
        return False
    return True


def load_petsc():
    """petsc4py's ``PETSc`` (initialised after mpi4py), or a one-line error naming the extra."""
    try:
        import petsc4py
        from mpi4py import MPI  # noqa: F401  (first: MPI is initialised, and finalised last, by mpi4py)
        petsc4py.init()
        from petsc4py import PETSc
    except ImportError as e:
        raise InputError(f"the PETSc Stokes solver needs petsc4py and mpi4py ({e}): {INSTALL_HINT}") from None
    return PETSc


def row_blocks(n: int, size: int) -> np.ndarray:
    """Start of each rank's contiguous block of ``n`` rows (``size + 1`` offsets, PETSc's split)."""
    counts = np.full(size, n // size) + (np.arange(size) < n % size)
    return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)


def _aij(PETSc, comm, rows, n):
    """A distributed AIJ matrix of global size n x n from this rank's CSR rows."""
    rows = sp.csr_matrix(rows)
    rows.sort_indices()
    m = rows.shape[0]
    A = PETSc.Mat().createAIJ(size=((m, n), (m, n)), comm=comm,
                              csr=(rows.indptr.astype(PETSc.IntType), rows.indices.astype(PETSc.IntType),
                                   rows.data))
    A.assemble()
    return A


class _SchurApprox:
    """``S~^-1 r = r / m_p + GAMG(L) r`` on this rank's pressure rows (a petsc4py Python PC)."""

    def __init__(self, inv_mp, lap_ksp):
        self.inv_mp, self.lap = inv_mp, lap_ksp

    def apply(self, pc, x, y):
        self.lap.solve(x, y)
        y.array += self.inv_mp * x.array_r


def fieldsplit_solve(PETSc, comm, Kp, Lp, is_u, is_p, inv_mp, b, x, g_bal, res_tol, flux_tol, maxiter,
                     options=None, restart=None):
    """GMRES + fieldsplit (Schur, upper; GAMG velocity, ``S~^-1 = diag(Mp)^-1 + GAMG(Lp)``) on the
    distributed ``Kp x = b`` from ``x`` (a nonzero start where ``x`` is not zero), split by the
    index sets ``is_u``, ``is_p`` (this rank's velocity and pressure rows), tightened tenfold
    until ``|g_bal . x| <= flux_tol |b . x|`` (the mass balance; at most ``MAX_TIGHTEN`` times).
    ``inv_mp``: ``1 / m_p`` on this rank's pressure rows. Collective; the caller owns ``Kp``,
    ``Lp``, the index sets and vectors, every other object is destroyed here.
    Returns ``(iterations, PETSc reason, Q_in = b . x, g_bal . x)``."""
    options = dict(options or {})
    opts = PETSc.Options()
    for key, val in options.items():
        opts[key] = val
    ksp = PETSc.KSP().create(comm=comm)
    ksp.setOperators(Kp)
    ksp.setType("gmres")
    ksp.setGMRESRestart(linalg.GMRES_RESTART if restart is None else restart)
    ksp.setPCSide(PETSc.PC.Side.RIGHT)
    ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
    pc = ksp.getPC()
    pc.setType("fieldsplit")
    pc.setFieldSplitIS(("u", is_u), ("p", is_p))
    pc.setFieldSplitType(PETSc.PC.CompositeType.SCHUR)
    pc.setFieldSplitSchurFactType(PETSc.PC.SchurFactType.UPPER)
    pc.setFieldSplitSchurPreType(PETSc.PC.SchurPreType.USER, Lp)
    ksp.setFromOptions()
    ksp.setUp()
    ku, kp = pc.getFieldSplitSubKSP()
    ku.setType("preonly")
    pu = ku.getPC()
    pu.setType("gamg")
    ku.setFromOptions()
    lap = PETSc.KSP().create(comm=comm)
    lap.setOptionsPrefix("schur_lap_")
    lap.setOperators(Lp)
    lap.setType("preonly")
    pl = lap.getPC()
    pl.setType("gamg")
    lap.setFromOptions()
    lap.setUp()
    kp.setType("preonly")
    ps = kp.getPC()
    ps.setType("python")
    ps.setPythonContext(_SchurApprox(inv_mp, lap))
    kp.setFromOptions()
    if x.norm() > 0:
        ksp.setInitialGuessNonzero(True)
    rtol, its = res_tol, 0
    for _ in range(MAX_TIGHTEN + 1):
        ksp.setTolerances(rtol=rtol, atol=0.0, max_it=max(1, maxiter - its))
        ksp.solve(b, x)
        its += ksp.getIterationNumber()
        reason = ksp.getConvergedReason()
        q, mis = b.dot(x), g_bal.dot(x)
        if reason < 0 or abs(mis) <= flux_tol * abs(q):
            break
        rtol /= 10.0
        ksp.setInitialGuessNonzero(True)
    # every wrapper destroyed here, by every rank: a wrapper left to Python's collector is
    # freed later through PETSc's deferred (collective) clean-up
    ps.setPythonContext(None)
    for o in (pu, ps, pl, ku, kp, pc, ksp, lap):
        o.destroy()
    for key in options:                              # the next solve starts from the defaults
        opts.delValue(key)
    return its, reason, q, mis


def _local_solve(PETSc, comm, job: dict):
    """This rank's part of one solve: ``job`` holds the global sizes ``n``, ``nuf``, this
    rank's rows ``r0:r1`` of K (``K``) and of the pressure Laplacian (``L``, its rows
    ``max(r0, nuf) - nuf : max(r1, nuf) - nuf``), and its slices of the load ``f``, the start
    ``x0``, ``1 / m_p`` and of the mass-balance functional ``g_bal`` (``Q_in = f^T x``).
    Returns ``(x on rank 0 else None, iterations, ok, (PETSc reason, |Q_in - Q_out| / Q_in))``."""
    n, nuf, r0, r1 = job["n"], job["nuf"], job["r0"], job["r1"]
    Kp = _aij(PETSc, comm, job.pop("K"), n)              # PETSc's copy; the SciPy rows are let go
    Lp = _aij(PETSc, comm, job.pop("L"), n - nuf)
    nu_loc = max(0, min(r1, nuf) - r0)
    is_u = PETSc.IS().createStride(nu_loc, first=r0, step=1, comm=comm)
    is_p = PETSc.IS().createStride(r1 - r0 - nu_loc, first=r0 + nu_loc, step=1, comm=comm)
    b, x = Kp.createVecs()
    b.array[:] = job["f"]
    if job["x0"] is not None:
        x.array[:] = job["x0"]
    g_bal = b.duplicate()
    g_bal.array[:] = job["g_bal"]
    its, reason, q, mis = fieldsplit_solve(PETSc, comm, Kp, Lp, is_u, is_p, job["inv_mp"], b, x, g_bal,
                                           job["res_tol"], job["flux_tol"], job["maxiter"], job["options"],
                                           job["restart"])
    scatter, full = PETSc.Scatter.toZero(x)
    scatter.scatter(x, full, addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
    out = full.getArray().copy() if comm.getRank() == 0 else None
    for o in (scatter, full, Kp, Lp, b, x, g_bal, is_u, is_p):
        o.destroy()
    ok = reason >= 0 and abs(mis) <= job["flux_tol"] * abs(q)
    return out, its, ok, (reason, abs(mis / q) if q else np.inf)


def solve_saddle(Ab, Bf, Mp, f, x0=None, res_tol=None, flux_tol=None, maxiter=3000,
                 options: dict | None = None):
    """GMRES + fieldsplit/GAMG on ``[[diag(A_c), -B^T], [-B, 0]] [u; p] = [f; 0]``, the
    system of :func:`porescale.stokes.linalg.solve_gmres` (its arguments; the pressure Laplacian
    ``B D^-1 B^T`` is :func:`porescale.linalg.pressure_laplacian`), with its tolerances
    (``RES_TOL``, ``FLUX_TOL``) and GMRES restart unless given. Called on rank 0; the other ranks of
    ``PETSc.COMM_WORLD`` must be in :func:`serve`. ``options``: extra PETSc options, without
    the leading dash (e.g. ``{"fieldsplit_u_pc_gamg_threshold": 0.02}``).

    Returns ``(x, name)``, ``x = [u_free; p]``."""
    PETSc = load_petsc()
    comm = PETSc.COMM_WORLD
    mpi = comm.tompi4py()
    size = comm.getSize()
    res_tol = linalg.RES_TOL if res_tol is None else res_tol
    flux_tol = linalg.FLUX_TOL if flux_tol is None else flux_tol
    if comm.getRank() != 0:
        raise InputError(f"solve_saddle was called on MPI rank {comm.getRank()}: under mpiexec only rank 0 assembles "
                         "and calls it, the others wait in serve(); use `mpiexec -n N python -m porescale.stokes.petsc_main "
                         "SNAPSHOT.npz`")
    A = sp.block_diag(Ab, format="csr")
    nuf, npp = A.shape[0], Bf.shape[0]
    n = nuf + npp
    K = sp.bmat([[A, -Bf.T], [Bf, None]], format="csr")
    del A
    ff = np.concatenate([f, np.zeros(npp)])
    g_bal = np.concatenate([np.asarray(Bf.sum(axis=0)).ravel(), np.zeros(npp)])
    mp = np.asarray(Mp.sum(axis=1)).ravel()
    L = linalg.pressure_laplacian(Ab, Bf, mp)
    starts = row_blocks(n, size)
    common = dict(n=n, nuf=nuf, res_tol=res_tol, flux_tol=flux_tol, maxiter=maxiter, restart=linalg.GMRES_RESTART,
                  options=dict(options or {}))

    def job(r, K, L):
        """Rank ``r``'s rows of ``K`` and ``L``; one rank takes them whole (no copy)."""
        r0, r1 = int(starts[r]), int(starts[r + 1])
        p0, p1 = max(r0, nuf) - nuf, max(r1, nuf) - nuf
        whole = size == 1
        return dict(common, r0=r0, r1=r1, K=K if whole else K[r0:r1], L=L if whole else L[p0:p1], f=ff[r0:r1],
                    g_bal=g_bal[r0:r1], x0=None if x0 is None else np.asarray(x0[r0:r1], float),
                    inv_mp=1.0 / mp[p0:p1])

    if size > 1:
        mpi.bcast("solve", root=0)
        for r in range(1, size):                        # sent one at a time: one rank's copy at most
            mpi.send(job(r, K, L), dest=r, tag=11)
    own = job(0, K, L)
    del K, L
    x, its, ok, (reason, mis) = _local_solve(PETSc, comm, own)
    if not ok:
        why = (f"stopped (PETSc reason {reason})" if reason < 0
               else f"did not reach |Q_in - Q_out|/Q < {flux_tol:g} (at {mis:.1e})")
        raise ConvergenceError(f"PETSc GMRES {why} after {its} iterations: lower the resolution or report the pack")
    name = (f"PETSc GMRES + fieldsplit Schur-upper: GAMG velocity / lumped Mp + GAMG(B D^-1 B^T) "
            f"({its} it, {size} MPI rank{'s' if size > 1 else ''})")
    return x, name


def serve() -> None:
    """Ranks > 0: take part in every solve rank 0 starts, until it says stop."""
    PETSc = load_petsc()
    comm = PETSc.COMM_WORLD
    mpi = comm.tompi4py()
    while mpi.bcast(None, root=0) == "solve":
        _local_solve(PETSc, comm, mpi.recv(source=0, tag=11))


def stop_workers() -> None:
    """Rank 0: tell the ranks waiting in :func:`serve` to return."""
    PETSc = load_petsc()
    if PETSc.COMM_WORLD.getSize() > 1:
        PETSc.COMM_WORLD.tompi4py().bcast("stop", root=0)


def finalize() -> None:
    """End PETSc on every rank together (call on all ranks after the last solve).

    Left to petsc4py's exit hook, its deferred clean-up of parallel objects is a collective
    that ranks enter or skip depending on what each rank's garbage collector has freed by
    then; seen here (PETSc 3.18): rank 0 waited in it at exit for a rank already gone."""
    PETSc = load_petsc()
    PETSc.COMM_WORLD.barrier()
    PETSc._finalize()
