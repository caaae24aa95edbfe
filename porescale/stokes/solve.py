"""The directional Stokes solve on a pore mesh (Zheng & Elsworth 2012, sec. 4.4, Eq. 32).

A pressure drop across the box along ``axis`` (traction ``-p_ext n``, ``p = 1`` on the
inlet and ``0`` on the outlet), no flow through the other sides, and Darcy's law
``k = Q mu L / (A dP)`` with ``Q`` the flux through the outlet. The system is solved in units
of the sample length with mu = dP = 1 and scaled back (``k = s^2 k_hat``,
``u = dP s / mu u_hat``). 2-D: a sparse direct solve on a quadratic (curved-wall) mesh
(:func:`porescale.stokes.solvers.solve_saddle_2d`). 3-D: component blocks
(:func:`porescale.stokes.forms.assemble_blocks`) solved by :func:`porescale.stokes.solvers.solve_blocks`.
"""

from __future__ import annotations

import time

import numpy as np

from chemcompact_core.errors import require

from ..poremesh import PoreMesh
from .dofs import component_fixed_dofs, dof_nodes, fixed_dofs, nodal_velocity, velocity_dofs
from .linalg import blas_threads
from .result import StokesResult
from .solvers import check_solver, solve_blocks, solve_saddle_2d
from .transfer import P2Field, interpolate

__all__ = ["solve_on_mesh", "solve_on_mesh_2d", "solve_on_mesh_3d"]


def solve_on_mesh(pm: PoreMesh, axis, mu=1e-3, dp=1.0, side_bc="free-slip", io_bc="normal-flow",
                  thickness=1.0, keep_fields=True, verbose=False, guess: P2Field | None = None,
                  keep_solution: bool = False, solver: str = "builtin") -> StokesResult:
    """Directional Stokes solve on a :class:`PoreMesh` built for ``axis``.

    ``solver``: ``"builtin"`` or ``"petsc"`` (3-D iterative solves through PETSc,
    :mod:`porescale.stokes.petsc`; 2-D is always the direct solve).

    ``mesh_stats`` gains ``t_assemble``, ``t_linear`` (the linear solve) and ``t_solve``
    (everything here) [s]. 3-D: ``guess`` (a previous level's ``solution`` on the same box) is
    interpolated onto this mesh as GMRES's start (``t_guess`` [s]); ``keep_solution`` keeps
    this level's field in ``solution`` for the next.
    """
    t0 = time.perf_counter()
    require(side_bc in ("free-slip", "no-slip"), f"side_bc {side_bc!r} is unknown: use 'free-slip' or 'no-slip'")
    require(io_bc in ("normal-flow", "traction"), f"io_bc {io_bc!r} is unknown: use 'normal-flow' or 'traction'")
    require(mu > 0 and dp > 0, f"mu {mu} and dp {dp} must be positive: give mu > 0 and dp > 0")
    check_solver(solver)
    dim = pm.dim
    lo, hi = pm.lo, pm.hi
    ext = hi - lo
    s = float(ext[axis])                          # length scale
    pm_s = pm.scaled(lo, s)
    mesh = pm_s.to_skfem()
    nb = mesh.boundaries
    if dim == 3:
        t_g = time.perf_counter()
        start = None
        if guess is not None:
            start = interpolate(guess, mesh.p, mesh.edges)
        t_g = time.perf_counter() - t_g
        u, p, solver, n_unk, q_in, q_out, t_asm, t_lin = solve_on_mesh_3d(mesh, nb, axis, side_bc, io_bc, verbose,
                                                                         start, solver)
        u_nodal = u[:, :mesh.nvertices].T
    else:
        # inlet/outlet integrals on the straight-sided twin (same topology and DOFs): the box
        # faces are flat, so the traces and normals are identical, and skfem's facet basis
        # needs the inverse map, whose Newton iteration can fail in a strongly curved element
        # where a grain meets the face
        mesh_io = pm_s.to_skfem(curved=False) if type(mesh).__name__.endswith("2") else mesh
        u, p, solver, n_unk, q_in, q_out, t_asm, t_lin, u_nodal = solve_on_mesh_2d(
            mesh, mesh_io, nb, axis, side_bc, io_bc, keep_fields)
    A_hat = (pm.stats["cross_section"] / s ** 2 if pm.cylinder is not None
             else float(np.prod(np.delete(ext / s, axis))))
    k_hat = q_out * 1.0 / (A_hat * 1.0)          # L_hat = 1, mu = dP = 1
    U = dp * s / mu
    qscale = U * s ** (dim - 1) * (thickness if dim == 2 else 1.0)
    res = StokesResult(
        k=float(k_hat * s * s), Q_in=float(q_in * qscale), Q_out=float(q_out * qscale),
        n_unknowns=int(n_unk), n_elements=int(mesh.t.shape[1]), percolates=True,
        message=pm.message, axis=axis, mesh_stats=dict(pm.stats), solver=solver,
    )
    if keep_fields:
        nv = mesh.nvertices
        res.points, res.cells = pm.points, pm.cells
        res.velocity = U * u_nodal
        res.pressure = dp * p[:nv] if len(p) >= nv else None
    if dim == 3:
        res.mesh_stats["t_guess"] = t_g
        if keep_solution:
            res.solution = P2Field(mesh.p, mesh.t, mesh.t2e, u, p)
    res.mesh_stats.update(t_assemble=t_asm, t_linear=t_lin, t_solve=time.perf_counter() - t0)
    return res


def solve_on_mesh_2d(mesh, mesh_io, nb, axis, side_bc, io_bc, keep_fields=True):
    """2-D solve on the scaled mesh (``mesh_io``: its straight-sided twin for the inlet/outlet
    integrals). Returns ``(u, p, solver, n_unknowns, Q_in, Q_out, t_assemble, t_linear,
    vertex velocity or None)``."""
    from skfem import FacetBasis, asm

    from .forms import assemble_2d, normal_flux, traction_load
    dim = 2
    t_a = time.perf_counter()
    bu, bp, A, B, _ = assemble_2d(mesh, dim)
    t_asm = time.perf_counter() - t_a
    # traction on inlet (p = 1) and outlet (p = 0): rhs = -p_ext (v . n)
    f = np.zeros(bu.N)
    f += asm(traction_load, FacetBasis(mesh_io, bu.elem, facets=nb["inlet"], intorder=2)) * 1.0
    g = np.zeros(bp.N)
    D = fixed_dofs(nb, mesh, dim, axis, side_bc, io_bc, lambda fc, cs: velocity_dofs(bu, fc, cs))
    D = np.unique(np.concatenate(D))
    t_l = time.perf_counter()
    with blas_threads(1):
        u, p, solver = solve_saddle_2d(A, B, f, g, D, *dof_nodes(bu, bp))
    t_lin = time.perf_counter() - t_l
    fb_out = FacetBasis(mesh_io, bu.elem, facets=nb["outlet"], intorder=3)
    fb_in = FacetBasis(mesh_io, bu.elem, facets=nb["inlet"], intorder=3)
    q_out = asm(normal_flux, fb_out, u=fb_out.interpolate(u))
    q_in = -asm(normal_flux, fb_in, u=fb_in.interpolate(u))
    n_unk = int(bu.N + bp.N - len(D))
    u_nodal = nodal_velocity(bu, u, dim, mesh.nvertices) if keep_fields else None
    return u, p, solver, n_unk, q_in, q_out, t_asm, t_lin, u_nodal


def solve_on_mesh_3d(mesh, nb, axis, side_bc, io_bc, verbose=False, guess=None, solver="builtin"):
    """3-D solve in component blocks (:func:`porescale.stokes.forms.assemble_blocks`,
    :func:`porescale.stokes.solvers.solve_blocks`) on the scaled mesh. Returns
    ``(u (3, Ns), p, solver, n_unknowns, Q_in, Q_out, t_assemble, t_linear)``."""
    from skfem import FacetBasis, asm

    from .forms import assemble_blocks, elements, normal_load
    t_a = time.perf_counter()
    ds, _, As, Bs, Mp = assemble_blocks(mesh)
    es = elements(3)[0].elem

    def normal_forms(facets, sign):
        fb = FacetBasis(mesh, es, facets=facets, intorder=2, dofs=ds, disable_doflocs=True)
        return np.array([asm(normal_load(c, sign), fb) for c in range(3)])     # (3, Ns)

    # traction on inlet (p = 1) and outlet (p = 0): rhs = -p_ext (v . n)
    f = normal_forms(nb["inlet"], -1.0)
    D = component_fixed_dofs(ds, nb, mesh, axis, side_bc, io_bc)
    t_asm = time.perf_counter() - t_a
    t_l = time.perf_counter()
    with blas_threads(1):
        u, p, solver = solve_blocks(As, Bs, Mp, f, D, verbose=verbose, guess=guess, solver=solver)
    t_lin = time.perf_counter() - t_l
    q_in = float(np.sum(f * u))                      # = -int_inlet u.n (f is -int v.n)
    q_out = float(np.sum(normal_forms(nb["outlet"], 1.0) * u))
    n_unk = int(sum(As.shape[0] - len(d) for d in D) + Bs[0].shape[0])
    return u, p, solver, n_unk, q_in, q_out, t_asm, t_lin
