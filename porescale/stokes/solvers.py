"""The direct solves of the Stokes saddle systems and the registry of 3-D back ends.

2-D (flow-through): one sparse direct solve of the assembled saddle matrix
(:func:`solve_saddle_2d`). 3-D (:func:`solve_blocks`): the system is kept in velocity-component
blocks; every back end takes the same arguments and returns ``(x, name)`` with
``x = [u_free; p]``::

    backend(Ab, Bf, Mp, f, free, x0=None, verbose=False)

``Ab`` the three velocity blocks on the free DOFs, ``Bf`` the divergence on them, ``Mp`` the
pressure mass, ``f`` the load on the free DOFs, ``free`` the free scalar-P2 DOFs of each
component (the mesh nodes of the unknowns, for the direct ordering), ``x0`` a start
(iterative back ends). ``BACKENDS``: ``"direct"`` (assembled saddle matrix,
:func:`porescale.stokes.direct.direct_solve`), ``"builtin"`` (GMRES + AMG,
:func:`porescale.stokes.linalg.solve_gmres`) and ``"petsc"`` (:mod:`porescale.stokes.petsc`).
The direct one is tried up to ``DIRECT_MAX_3D`` unknowns; beyond, or where it finds the
matrix singular, the iterative back end the user chose (``SOLVERS``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from chemcompact_core.errors import InputError, require

from . import linalg, petsc
from .assemble import index_complement, submatrix
from .direct import direct_solve
from .dofs import saddle_nodes

__all__ = ["BACKENDS", "DIRECT_MAX_3D", "SOLVERS", "check_solver", "solve_blocks", "solve_builtin", "solve_direct",
           "solve_petsc", "solve_saddle_2d"]

DIRECT_MAX_3D = 12_000      # unknowns up to which 3-D uses the direct solver (SuperLU fill explodes in 3-D)
SOLVERS = ("builtin", "petsc")  # the iterative 3-D back ends a user chooses from


def check_solver(solver: str, what: str | None = None) -> None:
    """A one-line error for an unknown solver name, or ``"petsc"`` without the extra (``what``:
    how the message names the choice, e.g. the config key; default "Stokes solver 'NAME'")."""
    what = f"Stokes solver {solver!r}" if what is None else what
    require(solver in SOLVERS, f"{what} is unknown: use 'builtin' or 'petsc'")
    if solver == "petsc":
        require(petsc.available(), f"{what} needs petsc4py and mpi4py, which are not installed: {petsc.INSTALL_HINT}")


def solve_saddle_2d(A, B, f, g, D, node_u, node_p):
    """2-D: solve [[A, -B^T], [-B, 0]] [u; p] = [f; g] with u[D] = 0 directly (``node_u``,
    ``node_p``: :func:`porescale.stokes.dofs.dof_nodes`, for the ordering). Returns (u, p, solver)."""
    nu = A.shape[0]
    free = index_complement(nu, D)
    K = sp.bmat([[A[free][:, free], -B[:, free].T], [-B[:, free], None]], format="csr")
    node_of, late = saddle_nodes(node_u[free], node_p)
    x, solver = direct_solve(K, np.concatenate([f[free], g]), node_of=node_of, late=late)
    u = np.zeros(nu)
    u[free] = x[: len(free)]
    return u, x[len(free):], solver


def solve_direct(Ab, Bf, Mp, f, free, x0=None, verbose=False):
    """The ``"direct"`` back end: one direct solve of the assembled saddle matrix (raises
    :class:`InputError` where it finds the matrix singular)."""
    K = sp.bmat([[sp.block_diag(Ab), -Bf.T], [-Bf, None]], format="csr")
    node_of, late = saddle_nodes(np.concatenate(free), np.arange(Bf.shape[0]))
    return direct_solve(K, np.concatenate([f, np.zeros(Bf.shape[0])]), node_of=node_of, late=late)


def solve_builtin(Ab, Bf, Mp, f, free, x0=None, verbose=False):
    """The ``"builtin"`` back end: :func:`porescale.stokes.linalg.solve_gmres` (its Schur
    approximation ``porescale.stokes.linalg.SCHUR``: ``"poiseuille"``, or ``"diagA"``; ``free`` lets the
    velocity AMG share its set-up between the blocks, :func:`porescale.stokes.linalg.velocity_cycles`)."""
    return linalg.solve_gmres(Ab, Bf, Mp, f, verbose=verbose, x0=x0, free=free)


def solve_petsc(Ab, Bf, Mp, f, free, x0=None, verbose=False):
    """The ``"petsc"`` back end: :func:`porescale.stokes.petsc.solve_saddle` (the optional extra)."""
    return petsc.solve_saddle(Ab, Bf, Mp, f, x0=x0)


BACKENDS = {"direct": solve_direct, "builtin": solve_builtin, "petsc": solve_petsc}


def solve_blocks(As, Bs, Mp, f, D, verbose=False, guess=None, solver="builtin"):
    """Solve the 3-D Stokes system in component blocks: ``u = (u_0, u_1, u_2)`` on the
    scalar P2 DOFs, ``f`` (3, Ns) the load, ``D`` three arrays of fixed (zero) DOFs.

    Up to ``DIRECT_MAX_3D`` unknowns the ``"direct"`` back end (the iterative one when it
    finds the matrix singular); above, ``BACKENDS[solver]`` on the blocks without assembling
    the saddle matrix. ``guess``: ``(u (3, Ns), p (Np,))``, the iterative start (the previous
    level's field, :mod:`porescale.stokes.transfer`). Returns ``(u (3, Ns), p (Np,), solver)``.
    """
    Ns = As.shape[0]
    free = [index_complement(Ns, d) for d in D]
    Ab = [submatrix(As, fr, fr) for fr in free]
    Bf = sp.hstack([submatrix(Bs[c], np.arange(Bs[c].shape[0]), free[c]) for c in range(3)], format="csr")
    ff = np.concatenate([f[c][free[c]] for c in range(3)])
    n = Bf.shape[1] + Bf.shape[0]
    x = None
    if n <= DIRECT_MAX_3D:
        try:
            x, solver = BACKENDS["direct"](Ab, Bf, Mp, ff, free)
        except InputError:
            # singular (seen on 5-8-grain windows of a 75-sphere cylinder); the system is
            # consistent (k does not depend on the free mode), which GMRES solves; its flux check confirms
            x = None
    if x is None:
        x0 = None if guess is None else np.concatenate([guess[0][c][free[c]] for c in range(3)] + [guess[1]])
        x, solver = BACKENDS[solver](Ab, Bf, Mp, ff, free, x0=x0, verbose=verbose)
        if n <= DIRECT_MAX_3D:
            solver += " (the direct solve found the system singular)"
    u = np.zeros((3, Ns))
    o = 0
    for c in range(3):
        u[c, free[c]] = x[o:o + len(free[c])]
        o += len(free[c])
    return u, x[o:], solver
