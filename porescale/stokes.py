"""Stokes permeability on the real pore space (scikit-fem, Taylor-Hood P2-P1).

The numerical flow-through experiment of Zheng & Elsworth (2012, sec. 4.4, Eq. 32)
done on the resolved pore geometry instead of the capillary network: a pressure drop
``p_in - p_out`` across the sample along ``axis``, no flow through the other sides,
and Darcy's law ``k = Q mu L / (A dP)`` with ``Q`` the flux through the outlet.

Weak form (gradient form, "do-nothing" traction ``-p_ext n`` on inlet/outlet)::

    mu (grad u, grad v) - (p, div v) - (div u, q) = -p_ext (v.n)_inlet,outlet

Boundary conditions: no-slip on grains; on the side faces zero normal velocity
(``side_bc="free-slip"``, default) or no-slip; on inlet/outlet the pressure and, by
default (``io_bc="normal-flow"``), zero tangential velocity, which makes ``p = p_ext``
exact on the faces; ``io_bc="traction"`` leaves the tangential velocity free.

The system is solved in units of the sample length with mu = dP = 1 and scaled back
(``k = s^2 k_hat``, ``u = dP s / mu u_hat``). 2-D: a sparse direct solve (MKL PARDISO via
pypardiso where installed, else SciPy SuperLU with COLAMD), on a quadratic (curved-wall) mesh.
3-D: assembled in velocity-component blocks (scalar P2 Laplacian, one divergence block
per component, element chunks: memory linear in unknowns); ``direct_solve`` up to
``DIRECT_MAX_3D`` unknowns, else GMRES on the blocks with a block-triangular preconditioner
(SA-AMG per velocity component: pyamg's hierarchy, cycled in parallel by ``multigrid``, if pyamg
is installed, else exact LU; on the Schur block the
lumped pressure mass plus the pressure Laplacian ``B D^-1 B^T``, which carries the Darcy
behaviour across grains), stopped on mass balance -- see docs/stokes.md.
"""

from __future__ import annotations

import contextlib
import ctypes
import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

from chemcompact_core.errors import ConvergenceError, InputError, require

from .multigrid import ParallelCSR, smoothed_aggregation
from .direct import direct_solve
from .poremesh import PoreMesh, build_pore_mesh
from .snapshot import Snapshot
from .transfer import P2Field

DIRECT_MAX_3D = 12_000      # unknowns up to which 3-D uses the direct solver (SuperLU fill explodes in 3-D)


@dataclass
class StokesResult:
    """Outcome of one directional Stokes permeability solve (SI units)."""

    k: float                       # permeability [m^2]
    Q_in: float                    # volumetric flux in through the inlet [m^3/s] (2-D: x thickness)
    Q_out: float                   # flux out through the outlet [m^3/s]
    n_unknowns: int
    n_elements: int
    percolates: bool
    message: str
    axis: int
    mesh_stats: dict = field(default_factory=dict)
    wall_time: float = 0.0
    solver: str = ""
    hydraulic_factor: float = 1.0           # the grains the flow saw: radii x this factor
    # fields (None when the pore space does not percolate)
    points: np.ndarray | None = None        # (dim, n_nodes) mesh vertices [m]
    cells: np.ndarray | None = None         # (dim+1, n_cells)
    velocity: np.ndarray | None = None      # (n_nodes, dim) [m/s] at the vertices
    pressure: np.ndarray | None = None      # (n_nodes,) [Pa]
    # 3-D, on request: the P2-P1 field in the solver's scaled units, the next level's GMRES start
    solution: P2Field | None = None

    def __repr__(self) -> str:
        return (f"StokesResult(k={self.k:.6g} m^2, axis={self.axis}, hydraulic_factor={self.hydraulic_factor:g}, "
                f"percolates={self.percolates}, n_unknowns={self.n_unknowns}, flux_mismatch={self.flux_mismatch:.1e}, "
                f"solver={self.solver!r}, message={self.message!r})")

    @property
    def flux_mismatch(self) -> float:
        """|Q_in - Q_out| / |Q_out| (mass conservation check)."""
        return abs(self.Q_in - self.Q_out) / max(abs(self.Q_out), 1e-300)


@contextlib.contextmanager
def blas_threads(n=1):
    """Limit OpenBLAS threads inside the block (best effort, via ctypes).

    The iterative solve does many small BLAS-1 calls (norms, dots); with OpenBLAS
    threading on a loaded 2-core machine each took ~8 ms instead of ~10 us (3-D solve
    26 s -> 6.6 s with one thread). Restores the previous count on exit.
    """
    setters = []
    try:
        libs = {ln.split()[-1] for ln in open("/proc/self/maps") if "openblas" in ln.lower() and ln.rstrip().endswith(".so")}
    except OSError:
        libs = set()
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for suffix in ("64_", ""):
            set_, get_ = (getattr(lib, f"{p}openblas_{w}_num_threads{suffix}", None)
                          for p in ("scipy_",) for w in ("set", "get"))
            if set_ is None:
                set_, get_ = (getattr(lib, f"openblas_{w}_num_threads{suffix}", None) for w in ("set", "get"))
            if set_ is not None and get_ is not None:
                setters.append((set_, int(get_())))
                break
    for set_, _ in setters:
        set_(int(n))
    try:
        yield
    finally:
        for set_, old in setters:
            set_(old)


def _elements(dim):
    from skfem import ElementTetP1, ElementTetP2, ElementTriP1, ElementTriP2, ElementVector
    if dim == 2:
        return ElementVector(ElementTriP2()), ElementTriP1()
    return ElementVector(ElementTetP2()), ElementTetP1()


def _assemble(mesh, dim):
    """Return (basis_u, basis_p, A (vector Laplacian), B (divergence), Mp).

    The vector Laplacian is block-diagonal by component, so A and B are assembled from
    the scalar P2 basis (10x10 instead of 30x30 local pairs in 3-D, ~5x faster) and
    scattered into the vector numbering given by ``basis_u.split_indices()``.
    """
    from skfem import Basis, BilinearForm, asm
    from skfem.helpers import dot, grad
    eu, ep = _elements(dim)
    bu = Basis(mesh, eu, intorder=2)
    bs = bu.with_element(eu.elem)
    bp = bu.with_element(ep)

    @BilinearForm
    def lap(u, v, w):
        return dot(grad(u), grad(v))

    @BilinearForm
    def mass(p, q, w):
        return p * q

    As = asm(lap, bs).tocoo()
    split = bu.split_indices()
    rows, cols, vals = [], [], []
    brows, bcols, bvals = [], [], []
    for c, ix in enumerate(split):
        rows.append(ix[As.row])
        cols.append(ix[As.col])
        vals.append(As.data)

        @BilinearForm
        def dvc(u, q, w, c=c):
            return u.grad[c] * q

        Bc = asm(dvc, bs, bp).tocoo()
        brows.append(Bc.row)
        bcols.append(ix[Bc.col])
        bvals.append(Bc.data)
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(bu.N, bu.N))
    B = sp.csr_matrix((np.concatenate(bvals), (np.concatenate(brows), np.concatenate(bcols))), shape=(bp.N, bu.N))
    Mp = asm(mass, bp)
    return bu, bp, A, B, Mp.tocsr()


def _assemble_vector(mesh, dim):
    """Reference assembly with the vector element (used by the tests)."""
    from skfem import Basis, BilinearForm, asm
    from skfem.helpers import ddot, div, grad
    eu, ep = _elements(dim)
    bu = Basis(mesh, eu, intorder=2)
    bp = bu.with_element(ep)

    @BilinearForm
    def lap(u, v, w):
        return ddot(grad(u), grad(v))

    @BilinearForm
    def dvg(u, q, w):
        return div(u) * q

    return asm(lap, bu).tocsr(), asm(dvg, bu, bp).tocsr()


def _facet_axis(mesh, facets, lo, hi):
    """For axis-aligned planar box facets: the axis their normal points along."""
    x = mesh.p[:, mesh.facets[:, facets]]            # (dim, nv, nf)
    spread = x.max(axis=1) - x.min(axis=1)           # (dim, nf)
    return np.argmin(spread, axis=0)


def _velocity_dofs(bu, facets, comps):
    names = [f"u^{c + 1}" for c in comps]
    return bu.get_dofs(facets).all(names)


def _dof_nodes(bu, bp):
    """Mesh node (scalar P2 DOF) of each velocity and each pressure DOF: skfem numbers the
    vertex DOFs first, by vertex, so P1 DOF ``i`` and scalar P2 DOF ``i`` sit on vertex ``i``."""
    node_u = np.empty(bu.N, np.int64)
    for ix in bu.split_indices():
        node_u[ix] = np.arange(len(ix))
    return node_u, np.arange(bp.N)


def _saddle_nodes(node_u, node_p):
    """``(node_of, late)`` of :func:`porescale.direct.direct_solve` for ``[u; p]``: pressures late."""
    return (np.concatenate([node_u, node_p]),
            np.concatenate([np.zeros(len(node_u), bool), np.ones(len(node_p), bool)]))


def _solve_saddle(A, B, f, g, D, node_u, node_p):
    """2-D: solve [[A, -B^T], [-B, 0]] [u; p] = [f; g] with u[D] = 0 directly (``node_u``,
    ``node_p``: :func:`_dof_nodes`, for the ordering). Returns (u, p, solver)."""
    from .assembly import index_complement
    nu = A.shape[0]
    free = index_complement(nu, D)
    K = sp.bmat([[A[free][:, free], -B[:, free].T], [-B[:, free], None]], format="csr")
    node_of, late = _saddle_nodes(node_u[free], node_p)
    x, solver = direct_solve(K, np.concatenate([f[free], g]), node_of=node_of, late=late)
    u = np.zeros(nu)
    u[free] = x[: len(free)]
    return u, x[len(free):], solver


FLUX_TOL = 1e-5     # 3-D GMRES: relative mass-balance error |Q_in - Q_out| / Q it is driven below
RES_TOL = 1e-6      # 3-D GMRES: and relative residual |K x - b| / |b| below this
GMRES_RESTART = 30  # 3-D GMRES: basis vectors kept (31 x 8 bytes per unknown; 50: 1.5x the memory, same time)
ASM_CHUNK = 100_000  # 3-D assembly: elements per chunk (bounds the quadrature/COO transient)


def _assemble_blocks(mesh, chunk=ASM_CHUNK):
    """3-D: scalar P2 Laplacian ``As``, divergence blocks ``B_c`` (P1 x P2, one per
    component), P1 mass ``Mp`` and the scalar P2 / P1 ``Dofs``.

    The vector Laplacian of Stokes in gradient form is ``diag(As, As, As)``, so only the
    scalar matrix is built, and each velocity component is a block of its own. Straight tets
    (the 3-D default) take :func:`_affine_blocks`; curved ones are assembled by skfem in
    element chunks of ``chunk`` with only the scalar bases: the vector P2 basis that
    ``_assemble`` evaluates holds 30 functions x 12 values per quadrature point
    (1.7 GB at 0.5 M unknowns, kept through the solve); here the transient is bounded by the
    chunk and what stays is the matrices.
    """
    from skfem import Basis, BilinearForm, MeshTet, asm
    from skfem.assembly import Dofs
    eu, ep = _elements(3)
    es = eu.elem
    ds, dp_ = Dofs(mesh, es), Dofs(mesh, ep)
    if type(mesh) is MeshTet:                   # straight-sided tets: the affine fast path
        As, Bs, Mp = _affine_blocks(mesh, ds.element_dofs, dp_.element_dofs, ds.N, dp_.N)
        return ds, dp_, As, Bs, Mp

    @BilinearForm
    def lap(u, v, w):
        return u.grad[0] * v.grad[0] + u.grad[1] * v.grad[1] + u.grad[2] * v.grad[2]

    @BilinearForm
    def mass(p, q, w):
        return p * q

    forms = []
    for c in range(3):
        @BilinearForm
        def dvc(u, q, w, c=c):
            return u.grad[c] * q
        forms.append(dvc)
    As, Mp, Bs = _ChunkSum(), _ChunkSum(), [_ChunkSum() for _ in range(3)]
    for start in range(0, mesh.nelements, chunk):
        el = np.arange(start, min(start + chunk, mesh.nelements))
        bs = Basis(mesh, es, intorder=2, elements=el, dofs=ds, disable_doflocs=True)
        bp = Basis(mesh, ep, quadrature=bs.quadrature, elements=el, dofs=dp_, disable_doflocs=True)
        As.add(asm(lap, bs).tocsr())
        Mp.add(asm(mass, bp).tocsr())
        for c in range(3):
            Bs[c].add(asm(forms[c], bs, bp).tocsr())
        del bs, bp
    return ds, dp_, As.total(), [b.total() for b in Bs], Mp.total()


@lru_cache(maxsize=1)
def _reference_blocks():
    """P2-P1 reference-tetrahedron integrals (quadrature order 2, exact for these products):
    ``S[a, b, i, j] = int d_a phi_i d_b phi_j``, ``R[a, p, i] = int psi_p d_a phi_i``,
    ``M[p, q] = int psi_p psi_q`` (``phi`` P2, ``psi`` P1, skfem's local numbering)."""
    from skfem import ElementTetP1, ElementTetP2
    from skfem.quadrature import get_quadrature
    from skfem.refdom import RefTet
    X, W = get_quadrature(RefTet, 2)
    e2, e1 = ElementTetP2(), ElementTetP1()
    g2 = np.array([e2.lbasis(X, i)[1] for i in range(10)])            # (10, 3, nq)
    v1 = np.array([e1.lbasis(X, i)[0] for i in range(4)])             # (4, nq)
    S = np.einsum("iaq,jbq,q->abij", g2, g2, W)
    R = np.einsum("pq,iaq,q->api", v1, g2, W)
    M = np.einsum("pq,rq,q->pr", v1, v1, W)
    return S.reshape(9, 100), R.reshape(3, 40), M.ravel()


def _affine_blocks(mesh, edofs_u, edofs_p, nu, npr):
    """``As``, ``Bs``, ``Mp`` of :func:`_assemble_blocks` on a straight-sided tet mesh, from the
    reference integrals and each element's Jacobian (the local matrices are
    ``|J| sum_ab (J^-1 J^-T)_ab S_ab``, ``|J| sum_a (J^-1)_ac R_a``, ``|J| M``), summed row by
    row in parallel Numba kernels (:func:`porescale.assembly.stokes_blocks`; 1 M tets of a
    tensor mesh: 5.7 s against 13.9 s for the COO chunks before). The same sums as skfem's,
    to round-off (tested)."""
    from porescale.assembly import stokes_blocks
    S, R, M = _reference_blocks()
    return stokes_blocks(mesh.p, mesh.t, edofs_u, edofs_p, nu, npr, S, R, M)


class _ChunkSum:
    """Sum of per-chunk sparse matrices, merged like a binary counter (a partial sum is
    added to one of equal weight only): O(nnz log chunks) work instead of the O(nnz chunks)
    of adding each chunk to the running total, whose every ``+`` copies the whole sum (on
    4.45 M unknowns, 15 chunks, that made assembly grow faster than the mesh)."""

    def __init__(self):
        self.stack = []

    def add(self, m):
        w = 1
        while self.stack and self.stack[-1][1] <= w:
            prev, pw = self.stack.pop()
            m, w = prev + m, w + pw
        self.stack.append((m, w))

    def total(self):
        out = None
        while self.stack:
            m = self.stack.pop()[0]
            out = m if out is None else out + m
        return out


def _solve_3d(As, Bs, Mp, f, D, verbose=False, guess=None, solver="builtin"):
    """Solve the 3-D Stokes system in component blocks: ``u = (u_0, u_1, u_2)`` on the
    scalar P2 DOFs, ``f`` (3, Ns) the load, ``D`` three arrays of fixed (zero) DOFs.

    Up to ``DIRECT_MAX_3D`` unknowns one direct solve of the assembled saddle matrix (GMRES
    when it finds the matrix singular); above, GMRES (:func:`_solve_gmres`) on the blocks without assembling the saddle
    matrix. ``guess``: ``(u (3, Ns), p (Np,))``, GMRES's start (the previous level's field,
    :mod:`porescale.transfer`). ``solver="petsc"``: the iterative solve through PETSc
    (:mod:`porescale.petsc_stokes`, same system and preconditioner). Returns ``(u (3, Ns), p (Np,), solver)``.
    """
    from .assembly import index_complement, submatrix
    Ns = As.shape[0]
    free = [index_complement(Ns, d) for d in D]
    Ab = [submatrix(As, fr, fr) for fr in free]
    Bf = sp.hstack([submatrix(Bs[c], np.arange(Bs[c].shape[0]), free[c]) for c in range(3)], format="csr")
    ff = np.concatenate([f[c][free[c]] for c in range(3)])
    n = Bf.shape[1] + Bf.shape[0]
    x = None
    if n <= DIRECT_MAX_3D:
        K = sp.bmat([[sp.block_diag(Ab), -Bf.T], [-Bf, None]], format="csr")
        try:
            node_of, late = _saddle_nodes(np.concatenate(free), np.arange(Bf.shape[0]))
            x, solver = direct_solve(K, np.concatenate([ff, np.zeros(Bf.shape[0])]), node_of=node_of, late=late)
        except InputError:
            # singular (seen on 5-8-grain windows of a 75-sphere cylinder); the system is
            # consistent (k does not depend on the free mode), which GMRES solves; its flux check confirms
            x = None
    if x is None:
        x0 = None if guess is None else np.concatenate([guess[0][c][free[c]] for c in range(3)] + [guess[1]])
        if solver == "petsc":
            from .petsc_stokes import solve_saddle
            x, solver = solve_saddle(Ab, Bf, Mp, ff, x0=x0)
        else:
            x, solver = _solve_gmres(Ab, Bf, Mp, ff, verbose=verbose, x0=x0)
        if n <= DIRECT_MAX_3D:
            solver += " (the direct solve found the system singular)"
    u = np.zeros((3, Ns))
    o = 0
    for c in range(3):
        u[c, free[c]] = x[o:o + len(free[c])]
        o += len(free[c])
    return u, x[o:], solver


def block_saddle(Ab, Bf):
    """The 3-D Stokes operator on component blocks, never assembled: ``(kmv, amv, B^T, off)``
    with ``kmv(x) = [[diag(A_c), -B^T], [-B, 0]] x``, ``amv(u) = diag(A_c) u`` and ``off`` the
    offsets of the velocity components in ``x`` (the pressure starts at ``off[-1]``)."""
    off = np.concatenate([[0], np.cumsum([a.shape[0] for a in Ab])])
    nuf = int(off[-1])
    BT = ParallelCSR(Bf.T.tocsr())
    Ab, Bf = [ParallelCSR(a) for a in Ab], ParallelCSR(Bf)

    def amv(u):
        y = np.empty_like(u)
        for c, a in enumerate(Ab):
            y[off[c]:off[c + 1]] = a @ u[off[c]:off[c + 1]]
        return y

    def kmv(x):
        u, p = x[:nuf], x[nuf:]
        y = np.empty_like(x)
        y[:nuf] = amv(u) - BT @ p
        y[nuf:] = -(Bf @ u)
        return y

    return kmv, amv, BT, off


def pressure_laplacian(Ab, Bf, mp, shift=1e-6):
    """``B D^-1 B^T`` (``D = diag A``, the SIMPLE pressure Laplacian) plus ``shift`` x the
    median ``L_ii / m_ii`` times the lumped pressure mass ``mp``: a pressure node with a
    round-off B row (one on a 400-sphere pack: ``L_ii`` 1e-32 of the median) leaves L
    singular and the AMG smoother dividing by it."""
    L = (Bf @ sp.diags(1.0 / np.concatenate([a.diagonal() for a in Ab])) @ Bf.T).tocsr()
    return (L + sp.diags(shift * np.median(L.diagonal() / mp) * mp)).tocsr()


def _solve_gmres(Ab, Bf, Mp, f, flux_tol=None, maxiter=3000, verbose=False, x0=None):
    """GMRES on ``[[diag(A_c), -B^T], [-B, 0]] [u; p] = [f; 0]``, right-preconditioned by
    the block upper-triangular ``[[A, -B^T], [0, -S~]]`` with ``S~^-1 = diag(Mp)^-1 +
    (B D^-1 B^T)^-1`` (``D = diag(A)``).

    Why: in a porous medium the Schur complement ``S = B A^-1 B^T`` (mu = 1 in scaled
    units) is like the pressure mass matrix only at the pore scale; across grains it is a
    Darcy Laplacian ``-div(k grad p)``, which the mass matrix misses (Lanczos on 100 spheres:
    eig(Mp^-1 S) down to 1.2e-3, condition 713), so MINRES with ``diag(AMG, Mp)`` needed
    many iterations on the larger packs (224 on 100 spheres, 661 on 400, 535 on 1,000).
    ``B D^-1 B^T`` (the SIMPLE pressure Laplacian: P1 pressures, zero flux through the grains)
    carries that large-scale part; the sum of inverses is Cahouet & Chabard's (1988, Int. J.
    Numer. Methods Fluids 8, 869) form for a mass plus a Laplacian (condition 49). The
    triangular form (Elman, Silvester & Wathen 2014, Finite Elements and Fast Iterative
    Solvers, sec. 9.2) clusters the velocity part at 1. Measured (docs/stokes.md,
    benchmarks/precond_experiment.py): 224 -> 44 iterations on 100 spheres, 661 -> 75 on 400
    (solve 59 -> 10 s), 535 -> 42 on 1,000 (1.01 M unknowns, 162 -> 21 s).

    The operator is applied block by block (the saddle matrix is never assembled). Each
    velocity component block and ``B D^-1 B^T`` get a scalar smoothed-aggregation hierarchy
    (pyamg's set-up; one V-cycle each, run in parallel by :mod:`porescale.multigrid`); without
    pyamg, exact LUs (SuperLU, symmetric minimum-degree ordering). The preconditioner is a fixed linear map, so plain right-preconditioned GMRES
    (restart ``GMRES_RESTART``: only the Arnoldi basis is stored) is enough.

    Stopping: what the user sees is mass balance, ``Q_in - Q_out = -1^T B u`` (P1 holds
    the constants) against ``Q_in = f^T u``. GMRES runs until the mismatch is below
    ``flux_tol`` and ``Q_in`` changed by less than ``flux_tol`` over the last 10
    iterations and the relative residual is below ``RES_TOL`` (the Arnoldi residual, then
    the true one). Both functionals are followed every iteration from their values on the
    preconditioned basis vectors, without forming the iterate.
    """
    from scipy.sparse.linalg import splu
    kmv, _, BT, off = block_saddle(Ab, Bf)
    nuf, npp = int(off[-1]), Bf.shape[0]
    n = nuf + npp
    mp = np.asarray(Mp.sum(axis=1)).ravel()
    L = pressure_laplacian(Ab, Bf, mp)
    try:
        import pyamg  # noqa: F401  (the hierarchies are pyamg's, cycled by porescale.multigrid)
        inv = [smoothed_aggregation(a) for a in (*Ab, L)]
        name = ("GMRES + block-triangular SA-AMG (pyamg set-up, parallel V-cycles) per velocity component "
                "/ Schur lumped Mp + AMG(B D^-1 B^T)")
    except ImportError:
        inv = [splu(a.tocsc(), permc_spec="MMD_AT_PLUS_A").solve for a in (*Ab, L)]
        name = ("GMRES + block-triangular LU per velocity component / Schur lumped Mp + LU(B D^-1 B^T) "
                "(install pyamg for speed)")
    vel, lap = inv[:3], inv[3]
    del L

    def prec(r):                                    # [[A, -B^T], [0, -S~]]^-1 r
        y = np.empty_like(r)
        p = -(r[nuf:] / mp + lap(r[nuf:]))
        y[nuf:] = p
        ru = r[:nuf] + BT @ p
        for c, M_ in enumerate(vel):
            y[off[c]:off[c + 1]] = M_(ru[off[c]:off[c + 1]])
        return y

    rhs = np.concatenate([f, np.zeros(npp)])
    bn = np.linalg.norm(rhs)
    G = np.zeros((2, n))                            # Q_in = f^T u and the mass balance 1^T B u
    G[0, :nuf], G[1, :nuf] = f, np.asarray(Bf.sum(axis=0)).ravel()
    flux_tol = FLUX_TOL if flux_tol is None else flux_tol
    out = _gmres_flux(kmv, prec, rhs, G, flux_tol, maxiter, x0=x0)
    if out is None:
        raise ConvergenceError(f"GMRES did not reach |Q_in - Q_out|/Q < {flux_tol:g} in {maxiter} "
                               "iterations: lower the resolution or report the pack")
    x, it = out
    res = np.linalg.norm(kmv(x) - rhs) / bn
    if verbose:
        print(f"GMRES: {it} iterations, relative residual {res:.1e}")
    return x, f"{name} ({it} it, residual {res:.0e})"


def _gmres_flux(kmv, prec, b, G, flux_tol, maxiter, m=None, flexible=False, x0=None):
    """Right-preconditioned GMRES(m) (Saad & Schultz 1986; Givens rotations, classical
    Gram-Schmidt applied twice) stopped by the flux rule of :func:`_solve_gmres` on the
    functionals ``G x``: ``(Q_in, 1^T B u)``. Returns ``(x, iterations)`` or None.
    ``flexible``: keep the preconditioned vectors (FGMRES, Saad 1993; twice the memory), for a
    preconditioner that changes between iterations (benchmarks/precond_experiment.py)."""
    from scipy.linalg import solve_triangular
    m = GMRES_RESTART if m is None else m
    n, bn = len(b), np.linalg.norm(b)
    x = np.zeros(n) if x0 is None else np.array(x0, float)
    hist = []
    V = np.empty((m + 1, n))
    Z = np.empty((m, n)) if flexible else None

    def update(y):                                  # x_m - x_0 = M^-1 V y, or Z y (flexible)
        return Z[:len(y)].T @ y if flexible else prec(V[:len(y)].T @ y)

    while len(hist) < maxiter:
        r = b - kmv(x)
        beta = np.linalg.norm(r)
        if beta == 0:
            return x, len(hist)
        V[0] = r / beta
        R = np.zeros((m + 1, m))
        cs, sn, g = np.zeros(m), np.zeros(m), np.zeros(m + 1)
        g[0] = beta
        GZ, gx = np.zeros((G.shape[0], m)), G @ x
        y = np.zeros(0)
        for j in range(m):
            z = prec(V[j])
            if flexible:
                Z[j] = z
            GZ[:, j] = G @ z
            w = kmv(z)
            del z
            h = V[:j + 1] @ w
            w -= V[:j + 1].T @ h
            h2 = V[:j + 1] @ w
            w -= V[:j + 1].T @ h2
            col = np.append(h + h2, np.linalg.norm(w))
            V[j + 1] = w / col[-1] if col[-1] > 0 else 0.0
            for i in range(j):
                col[i], col[i + 1] = cs[i] * col[i] + sn[i] * col[i + 1], -sn[i] * col[i] + cs[i] * col[i + 1]
            d = np.hypot(col[j], col[j + 1])
            if d == 0:                                  # K z = 0: no progress from this basis
                break
            cs[j], sn[j] = col[j] / d, col[j + 1] / d
            col[j], col[j + 1] = d, 0.0
            g[j], g[j + 1] = cs[j] * g[j], -sn[j] * g[j]
            R[:j + 1, j] = col[:j + 1]
            y = solve_triangular(R[:j + 1, :j + 1], g[:j + 1])
            q, mis = gx + GZ[:, :j + 1] @ y
            hist.append(float(q))
            if (len(hist) > 10 and abs(q) > 0 and abs(mis) <= flux_tol * abs(q)
                    and abs(q - hist[-11]) <= flux_tol * abs(q) and abs(g[j + 1]) <= RES_TOL * bn):
                xt = x + update(y)
                if np.linalg.norm(kmv(xt) - b) <= RES_TOL * bn:
                    return xt, len(hist)
            if len(hist) >= maxiter or g[j + 1] == 0:
                break
        if d == 0 and j == 0:
            return None
        x = x + update(y)
    return None


def _nodal_velocity(bu, u, dim, nverts):
    """Vertex values of the P2 velocity, (nverts, dim)."""
    return np.column_stack([u[bu.nodal_dofs[c]] for c in range(dim)])[:nverts]


def _fixed_dofs(nb, mesh, lo, hi, dim, axis, side_bc, io_bc, dofs_of):
    """Per velocity component, the DOFs fixed to zero: grains (all), side walls (no-slip:
    all; free-slip: the normal component), inlet/outlet (normal-flow: the tangential ones).
    ``dofs_of(facets, comps)`` gives the DOFs of those components on those facets."""
    D = [np.zeros(0, dtype=np.int64)]
    if "grains" in nb and len(nb["grains"]):
        D.append(dofs_of(nb["grains"], range(dim)))
    if "walls" in nb and len(nb["walls"]):
        wf = np.asarray(nb["walls"])
        if side_bc == "no-slip":
            D.append(dofs_of(wf, range(dim)))
        else:
            ax = _facet_axis(mesh, wf, lo, hi)
            for a in range(dim):
                if np.any(ax == a):
                    D.append(dofs_of(wf[ax == a], [a]))
    if io_bc == "normal-flow":
        tang = [a for a in range(dim) if a != axis]
        for name in ("inlet", "outlet"):
            D.append(dofs_of(nb[name], tang))
    return D


def solve_on_mesh(pm: PoreMesh, axis, mu=1e-3, dp=1.0, side_bc="free-slip", io_bc="normal-flow",
                  thickness=1.0, keep_fields=True, verbose=False, guess: P2Field | None = None,
                  keep_solution: bool = False, solver: str = "builtin") -> StokesResult:
    """Directional Stokes solve on a :class:`PoreMesh` built for ``axis``.

    ``solver``: ``"builtin"`` or ``"petsc"`` (3-D iterative solves through PETSc,
    :mod:`porescale.petsc_stokes`; 2-D is always the direct solve).

    ``mesh_stats`` gains ``t_assemble``, ``t_linear`` (the linear solve) and ``t_solve``
    (everything here) [s]. 3-D: ``guess`` (a previous level's ``solution`` on the same box) is
    interpolated onto this mesh as GMRES's start (``t_guess`` [s]); ``keep_solution`` keeps
    this level's field in ``solution`` for the next.
    """
    from skfem import FacetBasis, Functional, LinearForm, asm
    from skfem.helpers import dot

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
    # inlet/outlet integrals on the straight-sided twin (same topology and DOFs): the box
    # faces are flat, so the traces and normals are identical, and skfem's facet basis
    # needs the inverse map, whose Newton iteration can fail in a strongly curved element
    # where a grain meets the face
    mesh_io = pm_s.to_skfem(curved=False) if type(mesh).__name__.endswith("2") else mesh
    if dim == 3:
        t_g = time.perf_counter()
        start = None
        if guess is not None:
            from .transfer import interpolate
            start = interpolate(guess, mesh.p, mesh.edges)
        t_g = time.perf_counter() - t_g
        u, p, solver, n_unk, q_in, q_out, t_asm, t_lin = _solve_on_mesh_3d(mesh, nb, lo / s, hi / s, axis,
                                                                          side_bc, io_bc, verbose, start, solver)
        u_nodal = u[:, :mesh.nvertices].T
    else:
        t_a = time.perf_counter()
        bu, bp, A, B, _ = _assemble(mesh, dim)
        t_asm = time.perf_counter() - t_a

        # traction on inlet (p = 1) and outlet (p = 0): rhs = -p_ext (v . n)
        @LinearForm
        def trac(v, w):
            return -dot(v, w.n)

        f = np.zeros(bu.N)
        f += asm(trac, FacetBasis(mesh_io, bu.elem, facets=nb["inlet"], intorder=2)) * 1.0
        g = np.zeros(bp.N)
        D = _fixed_dofs(nb, mesh, lo, hi, dim, axis, side_bc, io_bc, lambda fc, cs: _velocity_dofs(bu, fc, cs))
        D = np.unique(np.concatenate(D))
        t_l = time.perf_counter()
        with blas_threads(1):
            u, p, solver = _solve_saddle(A, B, f, g, D, *_dof_nodes(bu, bp))
        t_lin = time.perf_counter() - t_l

        @Functional
        def flux(w):
            return dot(w["u"], w.n)

        fb_out = FacetBasis(mesh_io, bu.elem, facets=nb["outlet"], intorder=3)
        fb_in = FacetBasis(mesh_io, bu.elem, facets=nb["inlet"], intorder=3)
        q_out = asm(flux, fb_out, u=fb_out.interpolate(u))
        q_in = -asm(flux, fb_in, u=fb_in.interpolate(u))
        n_unk = int(bu.N + bp.N - len(D))
        u_nodal = _nodal_velocity(bu, u, dim, mesh.nvertices) if keep_fields else None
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


def _solve_on_mesh_3d(mesh, nb, lo, hi, axis, side_bc, io_bc, verbose=False, guess=None, solver="builtin"):
    """3-D solve in component blocks (:func:`_assemble_blocks`, :func:`_solve_3d`) on the
    scaled mesh. Returns ``(u (3, Ns), p, solver, n_unknowns, Q_in, Q_out, t_assemble, t_linear)``."""
    from skfem import FacetBasis, LinearForm, asm

    from .assembly import index_union
    t_a = time.perf_counter()
    ds, _, As, Bs, Mp = _assemble_blocks(mesh)
    es = _elements(3)[0].elem

    def normal_forms(facets, sign):
        fb = FacetBasis(mesh, es, facets=facets, intorder=2, dofs=ds, disable_doflocs=True)
        out = []
        for c in range(3):
            @LinearForm
            def nc(v, w, c=c):
                return sign * v * w.n[c]
            out.append(asm(nc, fb))
        return np.array(out)                          # (3, Ns)

    # traction on inlet (p = 1) and outlet (p = 0): rhs = -p_ext (v . n)
    f = normal_forms(nb["inlet"], -1.0)
    comps = [[] for _ in range(3)]

    def dofs_of(facets, cs):
        d = ds.get_facet_dofs(np.asarray(facets)).all()
        for c in cs:
            comps[c].append(d)
        return d

    _fixed_dofs(nb, mesh, lo, hi, 3, axis, side_bc, io_bc, dofs_of)
    D = [index_union(ds.N, cl) for cl in comps]
    t_asm = time.perf_counter() - t_a
    t_l = time.perf_counter()
    with blas_threads(1):
        u, p, solver = _solve_3d(As, Bs, Mp, f, D, verbose=verbose, guess=guess, solver=solver)
    t_lin = time.perf_counter() - t_l
    q_in = float(np.sum(f * u))                      # = -int_inlet u.n (f is -int v.n)
    q_out = float(np.sum(normal_forms(nb["outlet"], 1.0) * u))
    n_unk = int(sum(As.shape[0] - len(d) for d in D) + Bs[0].shape[0])
    return u, p, solver, n_unk, q_in, q_out, t_asm, t_lin


SOLVERS = ("builtin", "petsc")


def check_solver(solver: str, what: str | None = None) -> None:
    """A one-line error for an unknown solver name, or ``"petsc"`` without the extra (``what``:
    how the message names the choice, e.g. the config key; default "Stokes solver 'NAME'")."""
    what = f"Stokes solver {solver!r}" if what is None else what
    require(solver in SOLVERS, f"{what} is unknown: use 'builtin' or 'petsc'")
    if solver == "petsc":
        from .petsc_stokes import INSTALL_HINT, available
        require(available(), f"{what} needs petsc4py and mpi4py, which are not installed: {INSTALL_HINT}")


def _factor_note(hf) -> str:
    """Message clause when the flow did not see the radii as given (hydraulic factor != 1)."""
    return "" if hf == 1 else f"; grains at {hf:g} x radii (snapshot hydraulic_factor)"


def _window(snap: Snapshot, window, axis: int, side_bc: str = "free-slip"):
    """The box to mesh: the sample box, or ``window`` checked to lie inside the sample
    (a cylinder: every corner of the window's cross-section within the radius). A whole
    cylinder (``window=None``) is meshed only for flow along its axis with a no-slip mantle."""
    if window is None:
        if snap.shape == "cylinder":
            require(axis == snap.loading_axis and side_bc == "no-slip",
                    f"a whole cylinder is solved along its axis ({'xyz'[snap.loading_axis]}) with side_bc='no-slip' "
                    f"(its mantle is a wall); for axis {'xyz'[axis]} / side_bc "
                    f"{side_bc!r} give window=(lo, hi) inside the cylinder (porescale.stokes.cylinder_window)")
        else:
            require(snap.shape == "box", f"snapshot shape {snap.shape!r} needs a window: give window=(lo, hi) "
                                         "inside the sample")
        return snap.lo.copy(), snap.hi.copy()
    wlo, whi = (np.asarray(w, float) for w in window)
    require(wlo.shape == (snap.dim,) and whi.shape == (snap.dim,) and bool(np.all(whi > wlo)),
            "window is invalid: give (lo, hi) with one entry per dimension and lo < hi")
    tol = 1e-9 * float(np.max(snap.hi - snap.lo))
    require(bool(np.all(wlo >= snap.lo - tol) and np.all(whi <= snap.hi + tol)),
            f"window {wlo.tolist()}..{whi.tolist()} leaves the sample box: give a window inside it")
    if snap.shape == "cylinder":
        ax = snap.loading_axis
        perp = [a for a in range(snap.dim) if a != ax]
        mid = 0.5 * (snap.lo + snap.hi)
        corner = np.maximum(np.abs(wlo[perp] - mid[perp]), np.abs(whi[perp] - mid[perp]))
        require(float(np.linalg.norm(corner)) <= snap.cylinder_radius * (1 + 1e-9),
                f"window reaches {np.linalg.norm(corner):.4g} m from the cylinder axis > radius "
                f"{snap.cylinder_radius:.4g} m: give a window inside the cylinder (cylinder_window)")
    return wlo, whi


def cylinder_window(snap: Snapshot, n_grains: int = 500):
    """A window ``(lo, hi)`` inside a cylindrical snapshot holding at least ``n_grains``
    grain centres: a cube on the cylinder axis at mid-height (every axis alike, for k along
    all three), grown until it holds ``n_grains``; where the cube would leave the inscribed
    square cross-section (side ``R sqrt 2``), a square prism of that cross-section grown
    along the cylinder axis. Its faces cut grains: a window k is that of the sub-box with
    the solve's side condition (free-slip: symmetry planes; no-slip: walls) on its faces,
    not the whole sample's. Raises when the whole inscribed prism holds fewer grains.
    """
    require(snap.shape == "cylinder" and snap.dim == 3, "cylinder_window needs a 3-D cylinder snapshot")
    require(n_grains >= 1, f"n_grains {n_grains} must be >= 1")
    ax = snap.loading_axis
    perp = [a for a in range(3) if a != ax]
    mid = 0.5 * (snap.lo + snap.hi)
    half_sq = snap.cylinder_radius / np.sqrt(2.0)
    half_h = 0.5 * float(snap.hi[ax] - snap.lo[ax])
    d = np.abs(snap.centers - mid)

    def count(hs, hh):
        inside = (np.max(d[:, perp], axis=1) <= hs) & (d[:, ax] <= hh)
        return int(np.count_nonzero(inside))

    require(count(half_sq, half_h) >= n_grains,
            f"the inscribed square prism of the cylinder holds {count(half_sq, half_h)} < {n_grains} grains: "
            "ask for fewer grains")
    a_ = np.sort(np.maximum(np.max(d[:, perp], axis=1), d[:, ax]))      # cube half-sides
    h = float(a_[n_grains - 1]) if n_grains <= len(a_) else np.inf
    if h <= min(half_sq, half_h):
        hs = hh = h
    else:
        hs = half_sq
        ok = np.sort(d[np.max(d[:, perp], axis=1) <= hs, ax])
        hh = float(ok[n_grains - 1])
    wl, wh = mid.copy(), mid.copy()
    wl[perp] -= hs
    wh[perp] += hs
    wl[ax] -= hh
    wh[ax] += hh
    return wl, wh


def box_window(snap: Snapshot, n_grains: int):
    """A window ``(lo, hi)`` inside a box snapshot holding at least ``n_grains`` grain centres:
    a cube (square in 2-D) at the box centre, grown until it holds ``n_grains``; an axis the
    cube would leave gets the box's whole extent and the others grow on. Same face caveat as
    :func:`cylinder_window`. Raises when the box holds fewer grains."""
    require(snap.shape == "box", "box_window needs a box snapshot: use cylinder_window for a cylinder")
    require(1 <= n_grains <= len(snap.centers),
            f"the box holds {len(snap.centers)} grains, the window asks for {n_grains}: ask for fewer grains")
    mid, half = 0.5 * (snap.lo + snap.hi), 0.5 * (snap.hi - snap.lo)
    d = np.abs(snap.centers - mid)
    full = np.zeros(snap.dim, bool)                  # axes that already span the box
    while True:
        free = ~full
        h = float(np.sort(np.max(d[:, free], axis=1))[n_grains - 1])
        out = free & (half < h)
        if not out.any():
            break
        full |= out
        if full.all():
            h = 0.0
            break
    hw = np.where(full, half, h)
    return mid - hw, mid + hw


def stokes_permeability(snap: Snapshot, axis: int, resolution: float = 6.0, mu: float = 1e-3,
                        side_bc: str = "free-slip", window=None, dp: float = 1.0,
                        io_bc: str = "normal-flow", g_min: float | None = None,
                        keep_fields: bool = True, solver: str = "builtin") -> StokesResult:
    """Stokes permeability ``k`` [m^2] of ``snap`` along ``axis`` (Eq. 32 on the pore space).

    ``resolution``: elements per median hydraulic grain radius (mesh size ``r_med /
    resolution``, refined on grain surfaces and in narrow necks). If the pore space
    does not connect inlet and outlet, ``k = 0`` and ``percolates = False``.
    """
    check_solver(solver)
    return _mesh_and_solve(snap, axis, resolution, dict(side_bc=side_bc, window=window, g_min=g_min),
                           dict(mu=mu, dp=dp, side_bc=side_bc, io_bc=io_bc, keep_fields=keep_fields, solver=solver))


def _mesh_and_solve(snap: Snapshot, axis: int, resolution: float, mesh_kw: dict, solve_kw: dict) -> StokesResult:
    """Mesh (:func:`_mesh_job` keywords ``mesh_kw``) and solve (:func:`_solve_job` keywords
    ``solve_kw``) in this process; ``wall_time`` counts both."""
    t0 = time.perf_counter()
    args, kwargs = _mesh_job(snap, axis, resolution, **mesh_kw)
    return _solve_job(snap, build_pore_mesh(*args, **kwargs), axis, t0, **solve_kw)


def _mesh_job(snap: Snapshot, axis: int, resolution: float, side_bc: str = "free-slip", window=None,
              g_min: float | None = None):
    """``(args, kwargs)`` of the :func:`build_pore_mesh` call of :func:`stokes_permeability`
    (checked here, so that a helper process gets only valid input)."""
    from .poremesh import G_MIN
    from .snapshot import Cylinder
    if not isinstance(snap, Snapshot):
        raise InputError(f"snap is a {type(snap).__name__}: give a porescale.snapshot.Snapshot")
    require(0 <= axis < snap.dim, f"flow axis {axis} is out of range: use 0..{snap.dim - 1}")
    lo, hi = _window(snap, window, axis, side_bc)
    cyl = Cylinder.of(snap) if (window is None and snap.shape == "cylinder") else None
    return ((snap.centers, snap.hydraulic_radii, lo, hi),
            dict(axis=axis, resolution=resolution, g_min=G_MIN if g_min is None else g_min, side_bc=side_bc,
                 cylinder=cyl))


def _solve_job(snap: Snapshot, pm, axis: int, t0: float, mu=1e-3, dp=1.0, side_bc="free-slip",
               io_bc="normal-flow", keep_fields=True, guess=None, keep_solution=False,
               solver="builtin") -> StokesResult:
    """The solve of :func:`stokes_permeability` on its mesh ``pm`` (``t0``: when it started;
    ``guess``, ``keep_solution``: :func:`solve_on_mesh`)."""
    if not pm.percolates:
        return StokesResult(0.0, 0.0, 0.0, 0, 0, False, pm.message + _factor_note(snap.hydraulic_factor),
                            axis, dict(pm.stats),
                            time.perf_counter() - t0, "none", float(snap.hydraulic_factor))
    res = solve_on_mesh(pm, axis, mu=mu, dp=dp, side_bc=side_bc, io_bc=io_bc,
                        thickness=snap.thickness, keep_fields=keep_fields, guess=guess, keep_solution=keep_solution,
                        solver=solver)
    res.wall_time = time.perf_counter() - t0
    res.hydraulic_factor = float(snap.hydraulic_factor)
    res.message += _factor_note(snap.hydraulic_factor)
    return res


#: unknowns per grain per resolution^dim (measured: 2-D 1,000-disk pack at resolution 2,
#: 0.206 M unknowns; 3-D 100-sphere pack, block MINRES solver, 627-729 at resolution 2.18-1.40
#: (0.65-0.20 M unknowns) and 646 at 1.875: the upper value of the resolutions a default run uses)
UNKNOWNS_PER_GRAIN = {2: 51.0, 3: 700.0}
#: peak memory of the process per unknown [bytes] (measured: 2-D PARDISO 0.21 M unknowns 0.75 GB,
#: SuperLU 0.5 M 2.2 GB; 3-D block MINRES + AMG, meshing included: 100 spheres 2.1-2.6 kB, 1,000
#: spheres 1.8 kB; block-triangular GMRES: 1,000 spheres 1.9 kB) -- upper values, with a margin
#: of 15 % in 3-D
BYTES_PER_UNKNOWN = {2: 4.5e3, 3: 3.0e3}
#: default start resolution (capped further by memory: four levels must fit) and refinement factor
START_RESOLUTION = {2: 4.0 / 3.0, 3: 1.4}
#: levels the default start leaves room for: the error estimate must hold on two successive levels,
#: and the first two-level estimate is the whole Richardson correction (5 % on a 100-sphere pack),
#: so a converged 3-D k needs four
DEFAULT_LEVELS = {2: 3, 3: 4}
#: order of the extrapolation: P2 on piecewise-flat walls has an O(h^2) geometric error.
#: The order observed on three levels is noisy on unstructured meshes (0.9-4 on the simple
#: cubic array, where p = 2 extrapolated all five cases to within 0.15 % of the table); it
#: is reported and enters the error estimate, not the value
ORDER = 2.0
#: safety factor on the order sensitivity (Roache's GCI factor for three or more levels)
SAFETY = 1.25
#: a first level predicted at this many unknowns or more meshes in a helper process, one level
#: ahead of the solve (converged_permeability's ``overlap``; the helper costs ~3 s CPU to start).
#: 2-D 1,000 disks (first level 0.11 M unknowns) 36.6 -> 27.6 s, 500 disks (0.05 M) 15.3 -> 11.2 s
OVERLAP_MIN_UNKNOWNS = {2: 20_000, 3: 300_000}
#: 3-D: start each level's GMRES from the previous level's field interpolated onto its mesh
#: (porescale.transfer; 100 spheres, 0.95 M unknowns: 55 -> 31 iterations)
GUESS_FROM_PREVIOUS = True
#: peak memory of the mesh helper per unknown of the mesh it builds [bytes] (measured: 1,000
#: spheres, 4.45 M unknowns, 2.67 GB = 0.60 kB; a third of margin)
MESH_BYTES_PER_UNKNOWN = 0.8e3
#: stokes_permeability keywords of the mesh, and of the solve
_MESH_KEYS = ("side_bc", "window", "g_min")
_SOLVE_KEYS = ("mu", "dp", "side_bc", "io_bc", "solver")


def _predicted_unknowns(nv: int, nt: int, dim: int = 3) -> float:
    """Unknowns of the P2-P1 solve on a mesh of ``nv`` vertices and ``nt`` cells before its
    edges are built: P2 nodes = vertices + edges, and edges ~ vertices + cells (Euler's
    relation; in 3-D with ~2 faces per tet). An upper value: the fixed wall DOFs are not
    subtracted (3-D 1.64-1.70 x the solve's count, 12 to 1,000 spheres; 2-D 1.13 x, 1,000 disks)."""
    return float(dim * (2 * nv + nt) + nv)


def _observed_order(h, ratio):
    """Order p with ``(h1^p - h0^p) / (h2^p - h1^p) = ratio`` for sizes h0 > h1 > h2
    (bisection on [1, 4]; the ends where the ratio is out of that range; the caller caps it)."""
    def f(p):
        return (h[1] ** p - h[0] ** p) / (h[2] ** p - h[1] ** p) - ratio
    lo_, hi_ = 1.0, 4.0
    if f(lo_) * f(hi_) > 0:
        return lo_ if abs(f(lo_)) < abs(f(hi_)) else hi_
    for _ in range(60):
        mid = 0.5 * (lo_ + hi_)
        if f(lo_) * f(mid) <= 0:
            hi_ = mid
        else:
            lo_ = mid
    return 0.5 * (lo_ + hi_)


def converged_permeability(snap: Snapshot, axis: int, start_resolution: float | None = None, rtol: float = 0.005,
                           max_levels: int = 5, factor: float | None = None, memory_gb: float = 8.0,
                           overlap: bool | None = None, **kw) -> dict:
    """Refine the mesh (``resolution *= factor``) until the error estimate of k is < ``rtol``.

    After each level ``l >= 1`` k is Richardson-extrapolated with the order ``ORDER = 2``,
    ``k_R = k_l + (k_l - k_{l-1}) / (factor^2 - 1)``. Error estimate (relative): with two
    levels ``SAFETY`` x the correction ``|k_R - k_l|``; from three levels the larger of the
    change of ``k_R`` since the previous level and ``SAFETY`` x its change when the order
    observed on the last three levels (``order``; one unit lower if they are not monotone)
    is used instead. In 2-D (curved walls, not monotone at coarse levels) k is extrapolated
    only once three levels are monotone; before that ``k`` is the finest level and the error
    its last change. The reported estimate is the larger of the last two levels' (it must
    hold on two successive levels: on a simple cubic array at c = 0.45 three levels looked
    converged to 0.05 % at +0.8 %); it stops when that is below ``rtol``.

    Memory: a level whose predicted size (``UNKNOWNS_PER_GRAIN`` x grains x resolution^dim,
    later scaled from the last level) would need more than ``memory_gb``
    (``BYTES_PER_UNKNOWN``) is not started; the default start (``start_resolution=None``)
    is ``START_RESOLUTION`` (3-D 1.4, factor 1.25; 2-D 4/3, factor 1.5), lowered where
    ``DEFAULT_LEVELS`` levels (3-D four, 2-D three) would not fit: a 100-sphere pack runs at
    1.4 / 1.75 / 2.19 / 2.73 (predicted 0.19 / 0.38 / 0.73 / 1.43 M unknowns, 4.3 GB at most).

    Overlap: with ``overlap=True``, or by default where the first level is predicted at
    ``OVERLAP_MIN_UNKNOWNS`` or more, the meshes are built by a helper process
    (:class:`porescale.meshworker.MeshWorker`), level ``l + 1``'s while level ``l`` solves, if the
    solve and that mesh fit in ``memory_gb`` together (``BYTES_PER_UNKNOWN``,
    ``MESH_BYTES_PER_UNKNOWN``); the first level is meshed here while the helper meshes the
    second. A mesh started for a level that is not needed is discarded.
    The meshes and k are those of the sequential run. ``wall_levels`` are each level's mesh
    plus solve time; ``wall`` is the study's elapsed time; ``overlap`` whether any level was
    meshed by the helper.

    Returns ``dict(k, k_error, k_finest, order, extrapolated, converged, resolutions,
    n_unknowns, k_levels, wall_levels, wall, overlap, stats_levels, result, percolates, message)``
    (``stats_levels``: each level's ``mesh_stats`` with its phase times, solver and flux mismatch;
    with the helper also ``t_mesh_helper`` and ``mesh_helper_peak_bytes``).
    Non-percolating packs return k = 0 at once.
    """
    t_start = time.perf_counter()
    dim = snap.dim
    if factor is None:
        factor = 1.25 if dim == 3 else 1.5
    require(rtol > 0 and max_levels >= 2 and factor > 1 and memory_gb > 0,
            "converged_permeability needs rtol > 0, max_levels >= 2, factor > 1 and memory_gb > 0")
    bad = sorted(set(kw) - set(_MESH_KEYS) - set(_SOLVE_KEYS))
    require(not bad, f"converged_permeability got unknown keyword(s) {bad}: use {sorted({*_MESH_KEYS, *_SOLVE_KEYS})}")
    mesh_kw = {k: kw[k] for k in _MESH_KEYS if k in kw}
    solve_kw = {k: kw[k] for k in _SOLVE_KEYS if k in kw}
    check_solver(solve_kw.get("solver", "builtin"))
    wlo, whi = _window(snap, kw.get("window"), axis, kw.get("side_bc", "free-slip"))
    n_grains = max(int(np.count_nonzero(np.all((snap.centers >= wlo) & (snap.centers <= whi), axis=1))), 1)
    n_budget = memory_gb * 1e9 / BYTES_PER_UNKNOWN[dim]

    def fits(res):
        return UNKNOWNS_PER_GRAIN[dim] * n_grains * res ** dim <= n_budget

    if start_resolution is None:
        r_fit = (n_budget / (UNKNOWNS_PER_GRAIN[dim] * n_grains)) ** (1 / dim) / factor ** (DEFAULT_LEVELS[dim] - 1)
        start_resolution = min(START_RESOLUTION[dim], r_fit)
    res_l, nu_l, k_l, t_l, kr_l, err_l, st_l = [], [], [], [], [], [], []
    r = float(start_resolution)
    converged = False
    last = None
    k_best, err, p_used, extrap = None, np.inf, float("nan"), False
    note = ""
    if overlap is None:
        overlap = UNKNOWNS_PER_GRAIN[dim] * n_grains * r ** dim >= OVERLAP_MIN_UNKNOWNS[dim]
    worker, pred_l, helped = None, [], []
    if overlap:
        from .meshworker import MeshWorker
        from .poremesh import mesh_threads
        try:
            worker = MeshWorker(mesh_threads(dim))
        except (OSError, ValueError) as exc:        # no helper process on this platform
            note += f"; no mesh helper process ({exc}): levels meshed in-process"

    def submit_next(lev, r, n_here):
        """Start the next level's mesh in the helper if there is a next level and it fits in
        memory beside this level's solve (``n_here`` this level's predicted unknowns)."""
        n_next = n_here * factor ** dim
        if (lev + 1 < max_levels and n_next <= n_budget
                and BYTES_PER_UNKNOWN[dim] * n_here + MESH_BYTES_PER_UNKNOWN * n_next <= memory_gb * 1e9):
            submit(r * factor)

    def submit(res):
        args, kwargs = _mesh_job(snap, axis, res, **mesh_kw)
        worker.submit(res, *args, **kwargs)

    def level_solve_kw():
        """This level's solve keywords: it starts from the last level's field (3-D), which is
        then dropped from that level's result, and keeps its own for the next."""
        guess = last.solution if (last is not None and GUESS_FROM_PREVIOUS) else None
        if last is not None:
            last.solution = None
        return dict(solve_kw, keep_fields=False, guess=guess, keep_solution=dim == 3 and GUESS_FROM_PREVIOUS)

    def level(lev, r):
        """One level's StokesResult; with the helper, the next level's mesh is started first
        (at the first level the helper takes the second level's mesh and this process meshes
        the first itself, so that the helper starts one level ahead)."""
        nonlocal worker, note
        if worker is not None and lev == 0:
            submit_next(lev, r, UNKNOWNS_PER_GRAIN[dim] * n_grains * r ** dim)
            out = _mesh_and_solve(snap, axis, r, mesh_kw, level_solve_kw())
            if "n_nodes" in out.mesh_stats:
                pred_l.append(_predicted_unknowns(out.mesh_stats["n_nodes"], out.mesh_stats["n_cells"], dim))
            return out
        if worker is not None:
            from .meshworker import MeshWorkerError
            t_wait = time.perf_counter()
            try:
                if worker.pending is not None and worker.pending != r:
                    worker.result()                  # another level's mesh: not this one
                if worker.pending is None:
                    submit(r)
                pm, t_mesh, peak = worker.result()
                helped.append(r)
            except MeshWorkerError as exc:
                worker.close()
                worker = None
                note += f"; {exc}: meshed in-process from resolution {r:.3g} on"
                return level(lev, r)
            t_wait = time.perf_counter() - t_wait
            # the count before the solve, scaled by the last level's measured / predicted
            scale = nu_l[-1] / pred_l[-1] if pred_l else 1.0
            pred_l.append(_predicted_unknowns(pm.points.shape[1], pm.cells.shape[1], dim))
            if pm.percolates:
                submit_next(lev, r, scale * pred_l[-1])
            out = _solve_job(snap, pm, axis, time.perf_counter() - t_mesh, **level_solve_kw())
            out.mesh_stats.update(t_mesh_helper=t_mesh, t_mesh_wait=t_wait, mesh_helper_peak_bytes=int(peak))
            return out
        return _mesh_and_solve(snap, axis, r, mesh_kw, level_solve_kw())

    try:
        for lev in range(max_levels):
            if lev == 0 and not fits(r):
                note = (f"; the start resolution {r:.3g} is predicted to need "
                        f"~{UNKNOWNS_PER_GRAIN[dim] * n_grains * r ** dim * BYTES_PER_UNKNOWN[dim] / 1e9:.1f} GB "
                        f"> memory_gb {memory_gb:g}: lower start_resolution")
            if lev > 0:
                n_next = nu_l[-1] * factor ** dim
                if n_next > n_budget:
                    note = (f"; stopped before resolution {r:.3g} (~{n_next / 1e6:.2f} M unknowns, "
                            f"~{n_next * BYTES_PER_UNKNOWN[dim] / 1e9:.1f} GB > memory_gb {memory_gb:g})")
                    break
            last = level(lev, r)
            res_l.append(r)
            nu_l.append(last.n_unknowns)
            k_l.append(last.k)
            t_l.append(last.wall_time)
            st_l.append(dict(last.mesh_stats, solver=last.solver, flux_mismatch=last.flux_mismatch))
            if not last.percolates:
                converged, k_best, err = True, 0.0, 0.0
                break
            if len(k_l) >= 2:
                # every mesh size is proportional to 1 / resolution (necks included)
                q = res_l[-1] / res_l[-2]
                d1 = k_l[-1] - k_l[-2]
                kr = k_l[-1] + d1 / (q ** ORDER - 1)
                kr_l.append(kr)
                p_obs, monotone = float("nan"), False
                if len(k_l) >= 3:
                    d0 = k_l[-2] - k_l[-3]
                    monotone = d0 * d1 > 0 and abs(d1) < abs(d0)
                    if monotone:
                        p_obs = _observed_order(1.0 / np.asarray(res_l[-3:]), d0 / d1)
                if dim == 3 or monotone:
                    k_best, extrap = kr, True
                    if len(kr_l) >= 2:
                        # consistency of the extrapolation between levels, and its sensitivity
                        # to the order (observed on three monotone levels, else one unit)
                        p_alt = p_obs if np.isfinite(p_obs) else ORDER - 1.0
                        kr_alt = k_l[-1] + d1 / (q ** p_alt - 1)
                        err = max(abs(kr - kr_l[-2]), SAFETY * abs(kr - kr_alt)) / abs(kr)
                    else:
                        err = SAFETY * abs(kr - k_l[-1]) / abs(kr)    # two levels: the whole correction
                else:
                    # 2-D, not (yet) monotone: no extrapolation trusted
                    k_best, extrap = k_l[-1], False
                    err = abs(d1) / abs(k_l[-1])
                p_used = p_obs
                # the estimate must hold on two successive levels: a pre-asymptotic plateau
                # (3-D necks at coarse levels) can look converged on one
                err_l.append(err)
                if len(err_l) >= 2:
                    err = max(err_l[-2:])
                if err <= rtol:
                    converged = True
                    break
            r *= factor
    finally:
        if worker is not None:
            worker.close()
    if last is not None:
        last.solution = None                 # the finest field: not kept past the study
    if k_best is None:                       # one level only (memory): no error estimate
        k_best = k_l[-1] if k_l else 0.0
    msg = (last.message if last is not None else "no level run") + note
    return dict(k=float(k_best), k_error=float(err), k_finest=float(k_l[-1]) if k_l else 0.0, order=float(p_used),
                extrapolated=bool(extrap), converged=converged, resolutions=res_l, n_unknowns=nu_l, k_levels=k_l,
                wall_levels=t_l, wall=time.perf_counter() - t_start, overlap=bool(helped),
                stats_levels=st_l, result=last, percolates=bool(last.percolates) if last is not None else False,
                message=msg, hydraulic_factor=float(snap.hydraulic_factor))


# ----------------------------------------------------------------------------- periodic 2-D
def _periodic_map(X, lo, hi, axes, tol):
    """Map each DOF location (dim, n) on face hi[a] to its partner on lo[a]."""
    from scipy.spatial import cKDTree
    n = X.shape[1]
    m = np.arange(n)
    for a in axes:
        hi_side = np.flatnonzero(np.abs(X[a] - hi[a]) < tol)
        lo_side = np.flatnonzero(np.abs(X[a] - lo[a]) < tol)
        if len(hi_side) == 0:
            continue
        Y = X[:, hi_side].copy()
        Y[a] -= hi[a] - lo[a]
        d, j = cKDTree(X[:, lo_side].T).query(Y.T)
        require(bool(np.all(d < 10 * tol)), "periodic mesh faces do not match: report this geometry as a bug")
        m[hi_side] = lo_side[j]
    for _ in range(3):
        m = m[m]
    return m


def stokes_tensor_periodic_2d(snap_or_cell, resolution: float = 6.0, mu: float = 1e-3,
                              return_info: bool = False, curved: bool = True):
    """Full 2-D permeability tensor [m^2] of a periodic cell driven by a body force.

    ``snap_or_cell``: a :class:`Snapshot` (its box is the cell) or a tuple
    ``(centers, radii, lo, hi)`` (radii used as given). Grains crossing a face are imaged
    on the opposite side (:func:`porescale.poremesh.periodic_images`), the mesh is made
    periodic with gmsh ``setPeriodic`` and DOFs on opposite faces are identified. For a
    DEM snapshot (not periodic) this imposes periodicity by wrapping the pack.
    ``k_ij = mu <u_i> / f_j`` with ``<u>`` the superficial (cell-averaged) velocity for a
    unit body force ``f = e_j``; both loads share one factorisation (:func:`direct_solve`,
    PARDISO where installed). Grains are snapped once through their periodic images
    (:func:`porescale.poremesh.prepare_grains`), so every image changes with its grain;
    the mesh size sees all images. Walls are curved (``curved``, as in the flow-through
    solve); pore regions that do not wrap around the cell (closed pockets) are removed
    from the system (``u = 0``), one pressure DOF is pinned per open region.
    ``k`` does not depend on ``mu`` (kept for a uniform signature). A cell with no pore
    space, or only closed pockets, gives a zero tensor.
    """
    from skfem import LinearForm, asm

    t0 = time.perf_counter()
    if isinstance(snap_or_cell, Snapshot):
        require(snap_or_cell.dim == 2, "stokes_tensor_periodic_2d needs a 2-D snapshot: use stokes_permeability in 3-D")
        c, r, lo, hi = snap_or_cell.centers, snap_or_cell.hydraulic_radii, snap_or_cell.lo, snap_or_cell.hi
        hf = float(snap_or_cell.hydraulic_factor)
    else:
        c, r, lo, hi = snap_or_cell
        hf = 1.0                                  # radii used as given
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    pm = build_pore_mesh(c, r, lo, hi, axis=0, resolution=resolution, periodic=True)
    if not pm.percolates:                       # no pore space at all
        kt = np.zeros((2, 2))
        info = dict(n_unknowns=0, n_elements=0, n_regions=0, wall_time=time.perf_counter() - t0,
                    n_regions_open=0, solver="none", mesh_stats=pm.stats, message=pm.message, hydraulic_factor=hf)
        return (kt, info) if return_info else kt
    s = float((hi - lo).max())
    L_hat = (hi - lo) / s
    mesh = pm.scaled(lo, s).to_skfem(curved=curved)
    bu, bp, A, B, _ = _assemble(mesh, 2)
    tol = 1e-9
    # DOF identification, per velocity component via the scalar P2 layout
    X = bu.doflocs
    comp = np.empty(bu.N, dtype=int)
    for k_, ix in enumerate(bu.split_indices()):
        comp[ix] = k_
    mu_ = np.arange(bu.N)
    for k_ in range(2):
        ix = np.flatnonzero(comp == k_)
        mloc = _periodic_map(X[:, ix], np.zeros(2), L_hat, (0, 1), tol)
        mu_[ix] = ix[mloc]
    mp_ = _periodic_map(bp.doflocs, np.zeros(2), L_hat, (0, 1), tol)
    uu, u_red = np.unique(mu_, return_inverse=True)
    pu, p_red = np.unique(mp_, return_inverse=True)
    Pu = sp.csr_matrix((np.ones(bu.N), (np.arange(bu.N), u_red)), shape=(bu.N, len(uu)))
    Pp = sp.csr_matrix((np.ones(bp.N), (np.arange(bp.N), p_red)), shape=(bp.N, len(pu)))
    Ar = (Pu.T @ A @ Pu).tocsr()
    Br = (Pp.T @ B @ Pu).tocsr()
    nb = mesh.boundaries
    D = [u_red[_velocity_dofs(bu, nb["grains"], (0, 1))]] if "grains" in nb else []
    # pore regions after identification; those that do not wrap around the cell (closed
    # pockets) carry no flow: u = 0 and no pressure unknowns there, one pin per open region
    lab, open_ = _periodic_regions(mesh, p_red, L_hat, tol)
    ncomp = len(open_)
    closed_p = np.flatnonzero(~open_[lab])
    if len(closed_p):
        cells_closed = np.flatnonzero(~open_[lab[p_red[mesh.t[0]]]])
        D.append(u_red[np.unique(bu.element_dofs[:, cells_closed])])
    D = np.unique(np.concatenate(D)) if D else np.zeros(0, int)
    _, pins = np.unique(lab, return_index=True)
    keep_p = np.setdiff1d(np.arange(len(pu)), np.concatenate([pins, closed_p]))
    Brk = Br[keep_p]
    free = np.setdiff1d(np.arange(len(uu)), D)
    area = float(np.prod(L_hat))
    kt = np.zeros((2, 2))
    solver = "none"
    n_unknowns = 0
    if len(free):
        K = sp.bmat([[Ar[free][:, free], -Brk[:, free].T], [-Brk[:, free], None]], format="csr")
        n_unknowns = K.shape[0]
        F = np.zeros((K.shape[0], 2))
        for j in range(2):
            @LinearForm
            def body(v, w, j=j):
                return v[j]
            F[: len(free), j] = (Pu.T @ asm(body, bu))[free]
        node_u, node_p = _dof_nodes(bu, bp)
        node_of, late = _saddle_nodes(node_u[uu][free], node_p[pu][keep_p])
        with blas_threads(1):
            x, solver = direct_solve(K, F, node_of=node_of, late=late)
        for j in range(2):
            ur = np.zeros(len(uu))
            ur[free] = x[: len(free), j]
            u = Pu @ ur
            for i in range(2):
                @LinearForm
                def ones_i(v, w, i=i):
                    return v[i]
                kt[i, j] = float(asm(ones_i, bu) @ u) / area
    kt *= s * s                                       # k_hat (mu = f = 1) -> m^2
    if return_info:
        return kt, dict(n_unknowns=int(n_unknowns), n_elements=int(mesh.t.shape[1]), n_regions=int(ncomp),
                        n_regions_open=int(np.count_nonzero(open_)), solver=solver, hydraulic_factor=hf,
                        wall_time=time.perf_counter() - t0, mesh_stats=pm.stats,
                        message=pm.message + _factor_note(hf))
    return kt


def _periodic_regions(mesh, p_red, L_hat, tol):
    """Pore regions of a periodic mesh and whether each one is open (wraps around the cell).

    ``lab``: region of every identified vertex (``p_red`` numbering). A region is open when
    following its pieces across the identified faces returns to a piece at another lattice
    offset (a path of non-zero winding: fluid can cross the cell); a closed pocket cannot
    carry a mean flow. Returns ``(lab (n_identified,), open (n_regions,) bool)``.
    """
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree
    nv = len(p_red)                  # P1 DOFs = the mesh vertices
    t = mesh.t
    rows = np.concatenate([t[0], t[1], t[2]])
    cols = np.concatenate([t[1], t[2], t[0]])
    G = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(nv, nv))
    npiece, piece = connected_components(G, directed=False)
    # links piece(hi vertex) -> piece(its lo partner), partner one cell over along +a
    links = []
    x = mesh.doflocs[:, :nv]
    for a in range(2):
        # the partner across this face only (mp_ maps a corner to (0, 0) in one go)
        hi_v = np.flatnonzero(np.abs(x[a] - L_hat[a]) < tol)
        lo_all = np.flatnonzero(np.abs(x[a]) < tol)
        if len(hi_v) == 0 or len(lo_all) == 0:
            continue
        y = x[:, hi_v].copy()
        y[a] -= L_hat[a]
        _, jj = cKDTree(x[:, lo_all].T).query(y.T)
        lo_v = lo_all[jj]
        e = np.zeros((len(hi_v), 2), int)
        e[:, a] = 1
        links.append(np.column_stack([piece[hi_v], piece[lo_v], e]))
    links = np.unique(np.vstack(links), axis=0) if links else np.zeros((0, 4), int)
    off = np.full((npiece, 2), np.iinfo(np.int64).min)
    region = np.full(npiece, -1)
    open_r = []
    adj = [[] for _ in range(npiece)]
    for pa, pb, ex, ey in links:
        adj[pa].append((pb, ex, ey))
        adj[pb].append((pa, -ex, -ey))
    for s0 in range(npiece):
        if region[s0] >= 0:
            continue
        rid = len(open_r)
        open_r.append(False)
        region[s0] = rid
        off[s0] = 0
        stack = [s0]
        while stack:
            pa = stack.pop()
            for pb, ex, ey in adj[pa]:
                o = off[pa] + (ex, ey)
                if region[pb] < 0:
                    region[pb] = rid
                    off[pb] = o
                    stack.append(pb)
                elif np.any(off[pb] != o):
                    open_r[rid] = True
    lab = np.zeros(int(p_red.max()) + 1, int)
    lab[p_red[:nv]] = region[piece]
    return lab, np.array(open_r, bool)
