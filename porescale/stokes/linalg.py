"""Linear algebra of the 3-D Stokes solve: the block operator, the pressure Laplacian, GMRES.

The 3-D system is assembled in velocity-component blocks (scalar P2 Laplacian ``A_c``, one
divergence block per component, :mod:`porescale.stokes.forms`) and never as one saddle
matrix. :func:`solve_gmres` is the built-in iterative back end: right-preconditioned
GMRES with a block-triangular preconditioner (SA-AMG per velocity component, cycled in
parallel by :mod:`porescale.stokes.multigrid`; on the Schur block the lumped pressure mass
plus a pressure Laplacian ``B W B^T`` that carries the Darcy behaviour across grains, ``W``
chosen by ``SCHUR``), stopped on mass balance (``FLUX_TOL``) and residual (``RES_TOL``).
"""

from __future__ import annotations

import contextlib
import ctypes

import numpy as np
import scipy.sparse as sp
from scipy.linalg import solve_triangular
from scipy.sparse.linalg import splu

from chemcompact_core.errors import ConvergenceError, require

from .multigrid import SETUP_SEED, STRENGTHS, ParallelCSR, smoothed_aggregation

__all__ = ["FLUX_TOL", "GMRES_RESTART", "POISEUILLE_RTOL", "RES_TOL", "SCHUR", "SCHURS", "SHARE_STRENGTH", "VELOCITY_AMG",
           "VELOCITY_AMGS", "blas_threads", "block_saddle", "gmres_flux", "pcg", "poiseuille_factors",
           "pressure_laplacian", "solve_gmres", "velocity_cycles"]

FLUX_TOL = 1e-5     # 3-D GMRES: relative mass-balance error |Q_in - Q_out| / Q it is driven below
RES_TOL = 1e-6      # 3-D GMRES: and relative residual |K x - b| / |b| below this
GMRES_RESTART = 30  # 3-D GMRES: basis vectors kept (31 x 8 bytes per unknown; 50: 1.5x the memory, same time)
SCHURS = ("poiseuille", "diagA")  # the Schur approximations of solve_gmres (see there)
SCHUR = "poiseuille"  # the default of the built-in back end
VELOCITY_AMGS = tuple(STRENGTHS)  # strength measures of the velocity blocks' AMG (multigrid.STRENGTHS)
VELOCITY_AMG = "evolution-finest"  # the default of the built-in back end (see solve_gmres)
SHARE_STRENGTH = True   # "evolution-finest": one finest-level strength for the three blocks (velocity_cycles)
POISEUILLE_RTOL = 0.1   # CG tolerance of the Poiseuille factors t_c = A_c^-1 diag(A_c) (a scaling:
                        # on 300 spheres 1e-2 and 0.1 both gave 77 GMRES iterations)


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


def pressure_laplacian(Ab, Bf, mp, shift=1e-6, factors=None):
    """``B W B^T`` with ``W = D^-1`` (``D = diag A``, the SIMPLE pressure Laplacian) or, with
    ``factors`` ``t`` (one array per velocity block), ``W = diag(t) D^-1``
    (:func:`poiseuille_factors`), plus ``shift`` x the median ``L_ii / m_ii`` times the lumped
    pressure mass ``mp``: a pressure node with a round-off B row (one on a 400-sphere pack:
    ``L_ii`` 1e-32 of the median) leaves L singular and the AMG smoother dividing by it."""
    w = 1.0 / np.concatenate([a.diagonal() for a in Ab])
    if factors is not None:
        w *= np.concatenate(factors)
    L = (Bf @ sp.diags(w) @ Bf.T).tocsr()
    return (L + sp.diags(shift * np.median(L.diagonal() / mp) * mp)).tocsr()


def pcg(a, b, prec, rtol, maxiter=200):
    """Preconditioned conjugate gradients on the SPD ``a`` (anything with ``@``) from zero,
    to ``|b - a x| <= rtol |b|``; returns ``x`` (the last iterate if ``maxiter`` is reached)."""
    x = np.zeros_like(b)
    r = b.copy()
    bn = np.linalg.norm(b)
    z = prec(r)
    d = z.copy()
    rz = r @ z
    for _ in range(maxiter):
        if np.linalg.norm(r) <= rtol * bn or rz <= 0:
            break
        q = a @ d
        alpha = rz / (d @ q)
        x += alpha * d
        r -= alpha * q
        z = prec(r)
        rz, rz_old = r @ z, rz
        d = z + (rz / rz_old) * d
    return x


def poiseuille_factors(Ab, vel, rtol=None):
    """Per velocity block ``t_c = A_c^-1 diag(A_c)`` (CG preconditioned by the block's V-cycle
    ``vel[c]``, to ``rtol``, default ``POISEUILLE_RTOL``), clipped below at 1.

    Why: ``D^-1`` (``D = diag A``) stands for ``A^-1`` in ``B D^-1 B^T`` as if every velocity
    unknown were held by its own row only; a pore that is ``n`` elements wide lets a pressure
    gradient drive ``~n^2`` times more flow (the Poiseuille profile), and ``n`` varies from
    throat to pore body. ``t = (D^-1 A)^-1 1`` is that factor, unknown by unknown (1 where a
    row is isolated by the walls, ``n^2`` in the middle of a wide pore): ``diag(t) D^-1`` is
    exact on the load ``diag(A)`` (``diag(t) D^-1 D 1 = A^-1 D 1``), so ``B diag(t) D^-1 B^T`` carries the
    local conductance of each pore and throat, the Darcy operator ``-div(k grad p)`` of the
    sample, which ``B D^-1 B^T`` has only up to a factor that varies from place to place
    (measured on a 100-sphere pack at resolution 1: ``t`` from 1 to 52, median 7.3, 5-95 %
    1.75-21).
    """
    rtol = POISEUILLE_RTOL if rtol is None else rtol
    out = []
    for a, M_ in zip(Ab, vel):
        d = a.diagonal()
        out.append(np.maximum(pcg(ParallelCSR(a), d, M_, rtol), 1.0))
    return out


def velocity_cycles(Ab, velocity, free=None, share=None):
    """One parallel SA V-cycle per velocity block (:func:`porescale.stokes.multigrid.smoothed_aggregation`
    with the strength ``velocity``, a key of ``VELOCITY_AMGS``).

    ``free`` (the free scalar-P2 DOFs of each block, as the back ends get them) and ``share``
    (default ``SHARE_STRENGTH``): for ``"evolution-finest"`` the evolution strength of the finest
    level, most of that hierarchy's set-up, is computed once, on the block whose free DOFs hold
    the others' (the three blocks are principal submatrices of one scalar P2 Laplacian and differ
    only in the Dirichlet rows of the faces), and each other block takes its principal submatrix;
    a block outside it gets its own. Why: the measure is a property of the scalar operator near a
    DOF, which the three components share away from the faces."""
    if velocity != "evolution-finest" or free is None or not (SHARE_STRENGTH if share is None else share):
        return [smoothed_aggregation(a, strength=velocity) for a in Ab]
    from pyamg.strength import evolution_strength_of_connection
    big = int(np.argmax([len(fr) for fr in free]))
    fine = STRENGTHS[velocity][0]
    state = np.random.get_state()
    try:
        np.random.seed(SETUP_SEED)
        C = evolution_strength_of_connection(sp.csr_matrix(Ab[big]), np.ones((Ab[big].shape[0], 1)),
                                             **fine[1]).tocsr()
    finally:
        np.random.set_state(state)
    out = []
    for a, fr in zip(Ab, free):
        loc = np.searchsorted(free[big], fr)
        inside = len(fr) == 0 or (loc[-1] < len(free[big]) and np.array_equal(free[big][loc], fr))
        out.append(smoothed_aggregation(a, strength=velocity, finest=C[loc][:, loc] if inside else None))
    return out


def solve_gmres(Ab, Bf, Mp, f, flux_tol=None, maxiter=3000, verbose=False, x0=None, schur=None, velocity=None,
                free=None):
    """GMRES on ``[[diag(A_c), -B^T], [-B, 0]] [u; p] = [f; 0]``, right-preconditioned by
    the block upper-triangular ``[[A, -B^T], [0, -S~]]`` with ``S~^-1 = diag(Mp)^-1 +
    (B W B^T)^-1``; ``schur`` (default ``SCHUR``) picks ``W``: ``"poiseuille"``
    ``W = diag(t) D^-1`` with the Poiseuille factors ``t`` of :func:`poiseuille_factors`,
    ``"diagA"`` ``W = D^-1`` (``D = diag(A)``); ``velocity`` (default ``VELOCITY_AMG``) the
    strength-of-connection measure of the velocity blocks' AMG (``VELOCITY_AMGS``,
    :func:`velocity_cycles`); ``free`` the free scalar-P2 DOFs of each velocity block (the back
    ends' argument), which lets the blocks share the AMG set-up.

    Why: in a porous medium the Schur complement ``S = B A^-1 B^T`` (mu = 1 in scaled
    units) is like the pressure mass matrix only at the pore scale; across grains it is a
    Darcy Laplacian ``-div(k grad p)``, which the mass matrix misses (Lanczos on 100 spheres:
    eig(Mp^-1 S) down to 1.2e-3, condition 713), so MINRES with ``diag(AMG, Mp)`` needed
    many iterations on the larger packs (224 on 100 spheres, 661 on 400, 535 on 1,000).
    ``B W B^T`` (P1 pressures, zero flux through the grains) carries that large-scale part;
    the sum of inverses is Cahouet & Chabard's (1988, Int. J. Numer. Methods Fluids 8, 869)
    form for a mass plus a Laplacian. The triangular form (Elman, Silvester & Wathen 2014,
    Finite Elements and Fast Iterative Solvers, sec. 9.2) clusters the velocity part at 1.
    ``B D^-1 B^T`` (the SIMPLE pressure Laplacian) has the conductance of each pore only up
    to a local factor (the number of elements across it, squared), which spreads the Darcy
    part of the spectrum. ``diag(t) D^-1`` puts the factor back (:func:`poiseuille_factors`;
    its set-up is one CG solve per velocity block to 10 %). GMRES iterations at resolution 1
    (docs/benchmarks.md, part i), ``"diagA"`` / ``"poiseuille"``: 100 spheres 43 / 35, 300
    spheres 88 / 77, 1,000 spheres 58 / 40; with exact velocity solves the 100-sphere count
    is 24, so part of what is left lies in the velocity V-cycle: with the evolution strength on
    the finest velocity level (``velocity="evolution-finest"``, the default; its measure shared by
    the three blocks when ``free`` is given, :func:`velocity_cycles`) the Poiseuille counts are
    24 / 36 / 34 (``"symmetric"``: 35 / 77 / 40) at about the same cost per solve at 1,000 spheres
    and 30 % less at 100 (docs/stokes.md, Solvers).

    The operator is applied block by block (the saddle matrix is never assembled). Each
    velocity component block and ``B W B^T`` get a scalar smoothed-aggregation hierarchy
    (pyamg's set-up; one V-cycle each, run in parallel by :mod:`porescale.stokes.multigrid`); without
    pyamg, exact LUs (SuperLU, symmetric minimum-degree ordering). The preconditioner is a fixed linear map, so plain right-preconditioned GMRES
    (restart ``GMRES_RESTART``: only the Arnoldi basis is stored) is enough.

    Stopping: what the user sees is mass balance, ``Q_in - Q_out = -1^T B u`` (P1 holds
    the constants) against ``Q_in = f^T u``. GMRES runs until the mismatch is below
    ``flux_tol`` and ``Q_in`` changed by less than ``flux_tol`` over the last 10
    iterations and the relative residual is below ``RES_TOL`` (the Arnoldi residual, then
    the true one). Both functionals are followed every iteration from their values on the
    preconditioned basis vectors, without forming the iterate.
    """
    schur = SCHUR if schur is None else schur
    velocity = VELOCITY_AMG if velocity is None else velocity
    require(schur in SCHURS, f"Schur approximation {schur!r} is unknown: use one of {', '.join(SCHURS)}")
    require(velocity in VELOCITY_AMGS,
            f"velocity AMG {velocity!r} is unknown: use one of {', '.join(VELOCITY_AMGS)}")
    kmv, _, BT, off = block_saddle(Ab, Bf)
    nuf, npp = int(off[-1]), Bf.shape[0]
    n = nuf + npp
    mp = np.asarray(Mp.sum(axis=1)).ravel()
    what = "B diag(t) D^-1 B^T, Poiseuille factors t" if schur == "poiseuille" else "B D^-1 B^T"
    try:
        import pyamg  # noqa: F401  (the hierarchies are pyamg's, cycled by porescale.stokes.multigrid)
        setup = smoothed_aggregation
        vsetup = None
        name = (f"GMRES + block-triangular SA-AMG (pyamg set-up, {velocity} strength, parallel V-cycles) per "
                f"velocity component / Schur lumped Mp + AMG({what})")
    except ImportError:
        setup = vsetup = lambda a: splu(a.tocsc(), permc_spec="MMD_AT_PLUS_A").solve
        name = (f"GMRES + block-triangular LU per velocity component / Schur lumped Mp + LU({what}) "
                "(install pyamg for speed)")
    vel = velocity_cycles(Ab, velocity, free) if vsetup is None else [vsetup(a) for a in Ab]
    factors = poiseuille_factors(Ab, vel) if schur == "poiseuille" else None
    L = pressure_laplacian(Ab, Bf, mp, factors=factors)
    del factors
    lap = setup(L)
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
    out = gmres_flux(kmv, prec, rhs, G, flux_tol, maxiter, x0=x0)
    if out is None:
        raise ConvergenceError(f"GMRES did not reach |Q_in - Q_out|/Q < {flux_tol:g} in {maxiter} "
                               "iterations: lower the resolution or report the pack")
    x, it = out
    res = np.linalg.norm(kmv(x) - rhs) / bn
    if verbose:
        print(f"GMRES: {it} iterations, relative residual {res:.1e}")
    return x, f"{name} ({it} it, residual {res:.0e})"


def gmres_flux(kmv, prec, b, G, flux_tol, maxiter, m=None, flexible=False, x0=None):
    """Right-preconditioned GMRES(m) (Saad & Schultz 1986; Givens rotations, classical
    Gram-Schmidt applied twice) stopped by the flux rule of :func:`solve_gmres` on the
    functionals ``G x``: ``(Q_in, 1^T B u)``. Returns ``(x, iterations)`` or None.
    ``flexible``: keep the preconditioned vectors (FGMRES, Saad 1993; twice the memory), for a
    preconditioner that changes between iterations (benchmarks/precond_experiment.py)."""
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
