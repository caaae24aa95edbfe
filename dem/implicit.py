"""Implicit quasi-static re-equilibration: a linear solve of the contact network, then FIRE.

Between two chemical steps the pack is a jammed frictional network slightly out of balance (the
chemical overlap u_ch grew, Eq. 19, and the radii changed). Instead of relaxing the residual by
pseudo-dynamics, :func:`implicit_relax` takes Newton-like steps on the tangent stiffness of the
current contact network and then settles what the linearisation misses with FIRE steps
(:mod:`dem.fire`) until the criterion of :meth:`dem.relax.Relaxation.relax` holds.

Tangent stiffness (assembled from per-contact triplets by :func:`contact_triplets`): each contact
relates the relative displacement of its contact points, Δ = (u_j − l_j θ_j × n) − (u_i + l_i θ_i × n)
(l = r − δ/2, the lever arms of :mod:`dem.contact.kernel`), to the change of the force on i,
ΔF_i = D Δ, with D = k_n n nᵀ + k_s (I − n nᵀ) (k_n of :mod:`dem.contact.stiffness`, section 3.2,
k_s = k_n/κ; the tangential term only while the contact sticks, times ``slide_factor`` when it
slides at the Coulomb limit), plus k̄_n A n nᵀ + k̄_s A (I − n nᵀ) and the bending/twist stiffness
k̄_n I, k̄_s J of an intact parallel bond (Eq. 18). With B the map from the dofs to Δ the
generalised forces change by −Bᵀ D B Δq, so K = Σ Bᵀ D B (symmetric, positive semi-definite).
Dofs: x, y, θ_z per disk (2-D), x, y, z, θ_x, θ_y, θ_z per sphere (3-D), and one dof per servoed
wall, its displacement along its axis, loaded by the target force σ_t A (the servo as a stress
boundary): its residual is side · (F_wall − σ_t A). Fixed walls are supports. The geometric
stiffness f_n/|x_j − x_i| of the rotating normal is left out (f_n/(k_n d) ≈ δ/d, ~1e-3 at
E_c = 1e10 Pa and 20 MPa).

A step solves (K + ε diag) Δq = R (R: net forces and moments, the wall residuals; ε regularises
floating particles, rattlers without contacts, and mechanisms) with SciPy's sparse LU (symmetric
mode), caps each particle's move at ``CAP`` of the mean elastic overlap and applies Δq through the
contact law, as the explicit step does (velocities Δq/h for one contact pass of step h,
:func:`apply_increment`), so tangential springs, Coulomb slip and bond breakage follow the contact
law; velocities are zero afterwards. Sliding contacts keep k_s by default (``SLIDE_FACTOR`` 1, the
elastic predictor): without it the grains held only by sliding contacts are mechanisms and the
solves diverge. K is assembled and factorised again for every solve (``REFACTOR``): the first
solve's factors reused for the later ones diverge when contacts open or close. Up to
``MAX_SOLVES`` steps are taken while each one cuts the unbalanced ratio below ``SOLVE_GAIN`` × the
last; FIRE then finishes (no step when the solves already meet the criterion). Nothing is kept
between relaxations, so a run continued from a saved state repeats the same solves.

With ``reuse=True`` (relax scheme ``"implicit-reuse"``) the LU factors are kept on the simulation
(``sim.implicit_factors``) from one relaxation to the next, as modified Newton steps
Δq = K_old⁻¹ R: a chemical step changes the network little, and a back substitution costs a few
per cent of an assembly and factorisation. A step with kept factors that does not cut the
unbalanced ratio below ``SOLVE_GAIN`` × the last hands the rest of the relaxation to the path
above (a new K assembled and factorised for every solve, from the current state), and the last
factors made are kept; a step with fresh factors that fails hands over to FIRE. The factors are not saved with a checkpoint: the
caller asks for fresh ones (``fresh=True``) at the relaxations a resumed run starts from (the
compaction driver: after every chemical step whose index is a multiple of its checkpoint
interval), so a resumed run factorises where the uninterrupted one did and repeats it bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .contact.kernel import contact_rows, wall_sums
from .contact.layout import (
    P_BOND_KN,
    P_BOND_KS,
    P_BOND_RADIUS_FACTOR,
    P_E_C,
    P_FRICTION,
    P_KAPPA,
    P_KN,
    P_THICKNESS,
    P_VISCOUS_DAMPING,
    P_WALL_FRICTION,
)
from .contact.stiffness import bond_area, kn_pair, kn_wall
from .integrate import update_particles

__all__ = [
    "CAP", "EPS", "MAX_SOLVES", "REFACTOR", "SLIDE_FACTOR", "SOLVE_GAIN", "apply_increment",
    "contact_triplets", "dof_layout", "factorize", "implicit_relax", "residual", "solve_increment",
    "tangent_stiffness"
]

MAX_SOLVES = 10       # linear solves per relaxation at most
SOLVE_GAIN = 0.8      # a further solve only while each one cuts the unbalanced ratio below this x the last
SLIDE_FACTOR = 1.0    # tangential stiffness of a sliding contact / k_s (1: elastic predictor, 0: no tangential stiffness)
EPS = 1e-8            # regularisation: ε diag(K) + ε k_ref on every dof
CAP = 0.5             # largest move of a particle per solve / mean elastic overlap of the contacts
REFACTOR = True       # True: a new K at every solve (Newton); False: the first solve's factors for all (modified Newton)


@njit(cache=True, inline="always")
def _cross_cols(n0, n1, n2, c):
    """c[:, a] = e_a × n (the contact-point displacement of a unit rotation θ_a, lever 1)."""
    c[0, 0] = 0.0
    c[1, 0] = -n2
    c[2, 0] = n1
    c[0, 1] = n2
    c[1, 1] = 0.0
    c[2, 1] = -n0
    c[0, 2] = -n1
    c[1, 2] = n0
    c[2, 2] = 0.0


@njit(cache=True, inline="always")
def _fill_d(d, n0, n1, n2, kn, kt):
    """D = kn n nᵀ + kt (I − n nᵀ)."""
    nv = (n0, n1, n2)
    for a in range(3):
        for b in range(3):
            nn = nv[a] * nv[b]
            d[a, b] = (kn - kt) * nn + (kt if a == b else 0.0)


@njit(cache=True, inline="always")
def _particle_block(bm, col, sign, lev, c, dim, nrot):
    """Columns of particle dofs in B: sign · [I, lev (e_a × n)] (3 rows)."""
    for a in range(dim):
        for q in range(3):
            bm[q, col + a] = sign * (1.0 if q == a else 0.0)
    for a in range(nrot):
        ax = 2 if nrot == 1 else a
        for q in range(3):
            bm[q, col + dim + a] = sign * lev * c[q, ax]


@njit(cache=True, inline="always")
def _emit(bm, d, dofs, nloc, rows, cols, vals, cnt):
    """Triplets of Bᵀ D B (nloc local dofs) for the global ``dofs`` (−1: a support, skipped)."""
    db = np.empty((3, nloc))
    for q in range(3):
        for b in range(nloc):
            s = 0.0
            for e in range(3):
                s += d[q, e] * bm[e, b]
            db[q, b] = s
    for a in range(nloc):
        if dofs[a] < 0:
            continue
        for b in range(nloc):
            if dofs[b] < 0:
                continue
            s = 0.0
            for q in range(3):
                s += bm[q, a] * db[q, b]
            if s != 0.0:
                rows[cnt] = dofs[a]
                cols[cnt] = dofs[b]
                vals[cnt] = s
                cnt += 1
    return cnt


@njit(cache=True)
def contact_triplets(x, r, pi, pj, delta, u_ch, us, bond, barea, wp, ww, wdelta, wuch, wus,
                     wkind, waxis, wside, wcen, wdof, params, slide_factor, rows, cols, vals):
    """Triplets (rows, cols, vals) of the tangent stiffness of the current contact rows (module
    docstring); ``wdof[w]`` is the dof of wall w (−1: fixed). Returns the triplet count."""
    dim = x.shape[1]
    nrot = 1 if dim == 2 else 3
    ndp = dim + nrot
    E_c = params[P_E_C]
    thick = params[P_THICKNESS]
    kappa = params[P_KAPPA]
    mu = params[P_FRICTION]
    muw = params[P_WALL_FRICTION]
    kl = params[P_KN]
    with_bonds = barea.size > 0
    c = np.empty((3, 3))
    d = np.empty((3, 3))
    bm = np.zeros((3, 2 * ndp))
    dofs = np.empty(2 * ndp, np.int64)
    cnt = 0
    for k in range(pi.size):
        i = pi[k]
        j = pj[k]
        bonded = with_bonds and bond[k] == 1
        mech = delta[k] - u_ch[k]
        if not ((delta[k] > 0.0 and mech > 0.0) or bonded):
            continue
        e0 = x[j, 0] - x[i, 0]
        e1 = x[j, 1] - x[i, 1]
        e2 = x[j, 2] - x[i, 2] if dim == 3 else 0.0
        dist = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        n0 = e0 / dist
        n1 = e1 / dist
        n2 = e2 / dist
        li = r[i] - 0.5 * delta[k]
        lj = r[j] - 0.5 * delta[k]
        kn = 0.0
        kt = 0.0
        if delta[k] > 0.0 and mech > 0.0:
            kn = kn_pair(r[i], r[j], dim, E_c, thick, kl)
            ks = kn / kappa
            fs = kn * mech
            u2 = 0.0
            for a in range(dim):
                u2 += us[k, a] * us[k, a]
            kt = ks if ks * math.sqrt(u2) < mu * fs * (1.0 - 1e-9) else ks * slide_factor
        kr = 0.0
        kw = 0.0
        if bonded:
            area = barea[k] if barea[k] > 0.0 else bond_area(params[P_BOND_RADIUS_FACTOR] * min(r[i], r[j]), dim, thick)
            kn += params[P_BOND_KN] * area
            kt += params[P_BOND_KS] * area
            if dim == 2:
                rb = area / (2.0 * thick)
                kr = params[P_BOND_KN] * 2.0 / 3.0 * thick * rb * rb * rb
            else:
                rb = math.sqrt(area / math.pi)
                kr = params[P_BOND_KN] * 0.25 * math.pi * rb ** 4
                kw = params[P_BOND_KS] * 0.5 * math.pi * rb ** 4
        _cross_cols(n0, n1, n2, c)
        _fill_d(d, n0, n1, n2, kn, kt)
        _particle_block(bm, 0, -1.0, li, c, dim, nrot)
        _particle_block(bm, ndp, 1.0, -lj, c, dim, nrot)
        for a in range(ndp):
            dofs[a] = i * ndp + a
            dofs[ndp + a] = j * ndp + a
        cnt = _emit(bm, d, dofs, 2 * ndp, rows, cols, vals, cnt)
        if kr > 0.0:        # bond moment: M_i = Kr (θ_j − θ_i), −M_i on j
            for a in range(nrot):
                for b in range(nrot):
                    if nrot == 1:
                        s = kr
                    else:
                        nv = (n0, n1, n2)
                        s = (kw - kr) * nv[a] * nv[b] + (kr if a == b else 0.0)
                    for h in range(4):
                        p = i if h < 2 else j
                        q = i if h % 2 == 0 else j
                        rows[cnt] = p * ndp + dim + a
                        cols[cnt] = q * ndp + dim + b
                        vals[cnt] = s if p == q else -s
                        cnt += 1
    bw = np.zeros((3, ndp + 1))
    wd = np.empty(ndp + 1, np.int64)
    for k in range(wp.size):
        mech = wdelta[k] - wuch[k]
        if not (wdelta[k] > 0.0 and mech > 0.0):
            continue
        p = wp[k]
        wi = ww[k]
        n0 = 0.0
        n1 = 0.0
        n2 = 0.0
        ax = waxis[wi]
        if wkind[wi] == 0:
            s = -1.0 if wside[wi] < 0 else 1.0
            if ax == 0:
                n0 = s
            elif ax == 1:
                n1 = s
            else:
                n2 = s
        else:
            e0 = x[p, 0] - wcen[wi, 0]
            e1 = x[p, 1] - wcen[wi, 1]
            rho = math.sqrt(e0 * e0 + e1 * e1)
            if rho > 0.0:
                n0 = e0 / rho
                n1 = e1 / rho
            else:
                n0 = 1.0
        kn = kn_wall(r[p], dim, E_c, thick, kl)
        kt = 0.0
        if muw > 0.0:
            ks = kn / kappa
            u2 = 0.0
            for a in range(dim):
                u2 += wus[k, a] * wus[k, a]
            kt = ks if ks * math.sqrt(u2) < muw * kn * mech * (1.0 - 1e-9) else ks * slide_factor
        _cross_cols(n0, n1, n2, c)
        _fill_d(d, n0, n1, n2, kn, kt)
        _particle_block(bw, 0, -1.0, r[p] - 0.5 * wdelta[k], c, dim, nrot)
        for q in range(3):
            bw[q, ndp] = 1.0 if (wkind[wi] == 0 and q == ax) else 0.0
        for a in range(ndp):
            wd[a] = p * ndp + a
        wd[ndp] = wdof[wi]
        cnt = _emit(bw, d, wd, ndp + 1, rows, cols, vals, cnt)
    return cnt


def dof_layout(sim):
    """Dof index of each wall (servoed planes only; −1: fixed) and the number of dofs."""
    wl = sim.walls
    ndp = sim.dim + (1 if sim.dim == 2 else 3)
    wdof = np.full(wl.n, -1, np.int64)
    nd = sim.n * ndp
    for k in range(wl.n):
        if wl.target[k] > 0 and wl.kind[k] == 0:
            wdof[k] = nd
            nd += 1
    return wdof, nd, ndp


def residual(sim, wdof, nd, ndp):
    """R: net force and moment of every particle, then side · (F_wall − σ_t A) of the servoed walls."""
    R = np.empty(nd)
    Rp = R[: sim.n * ndp].reshape(sim.n, ndp)
    Rp[:, : sim.dim] = sim.p.f
    Rp[:, sim.dim:] = sim.p.t
    wl = sim.walls
    for k in range(wl.n):
        if wdof[k] >= 0:
            R[wdof[k]] = wl.side[k] * (sim.wforce[k] - wl.target[k] * _wall_area(sim, k))
    return R


def _wall_area(sim, k):
    from .walls import area_tables, wall_area

    wl = sim.walls
    lo_idx, hi_idx, cyl = area_tables(wl)
    return float(wall_area(k, wl.kind, wl.axis, wl.pos, lo_idx, hi_idx, cyl, sim.dim, sim.mat.thickness))


def tangent_stiffness(sim, wdof, nd, slide_factor):
    """The tangent stiffness K (scipy.sparse CSC, nd × nd) of the current contact rows."""
    import scipy.sparse as sp

    P, W, wl = sim.pairs, sim.wc, sim.walls
    ndp = sim.dim + (1 if sim.dim == 2 else 3)
    cap = P.i.size * (2 * ndp) ** 2 + (P.i.size * 4 * (ndp - sim.dim) ** 2 if sim.with_bonds else 0) \
        + W.p.size * (ndp + 1) ** 2
    rows = np.empty(cap, np.int64)
    cols = np.empty(cap, np.int64)
    vals = np.empty(cap)
    barea = P.barea if sim.with_bonds else np.zeros(0)
    bond = P.bond
    x3 = sim.p.x
    cnt = contact_triplets(x3, sim.p.r, P.i, P.j, P.delta, P.u_ch, P.us, bond, barea, W.p, W.w, W.delta, W.u_ch,
                           W.us, wl.kind, wl.axis, wl.side, wl.center, wdof, sim.params, float(slide_factor),
                           rows, cols, vals)
    return sp.csc_matrix((vals[:cnt], (rows[:cnt], cols[:cnt])), shape=(nd, nd))


def factorize(sim, slide_factor):
    """LU factors of K + ε (diag K + k_ref s) (s = 1 on translations and wall dofs, r² on
    rotations) for the current contact rows, and the dof layout: (lu, wall dofs, nd, ndp)."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    wdof, nd, ndp = dof_layout(sim)
    K = tangent_stiffness(sim, wdof, nd, slide_factor)
    scale = np.ones(nd)
    rp = scale[: sim.n * ndp].reshape(sim.n, ndp)
    rp[:, sim.dim:] = (sim.p.r ** 2)[:, None]         # rotational dofs: k r² is the stiffness scale
    K = K + sp.diags(EPS * (K.diagonal() + sim.kref * scale), format="csc")
    # symmetric positive definite after regularisation: symmetric ordering, diagonal pivots
    lu = splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return lu, wdof, nd, ndp


def solve_increment(sim, factors):
    """Δq = K⁻¹ R for the current residual with the ``factors`` of :func:`factorize`, each
    particle's move (translation, rotation × radius) and each wall's capped at ``CAP`` of the mean
    elastic overlap (a grain without stiffness in K that touches after the first move would
    otherwise jump by R/ε);
    returns (particle part (N, ndp), wall part, wall dofs)."""
    lu, wdof, nd, ndp = factors
    dq = lu.solve(residual(sim, wdof, nd, ndp))
    dp = dq[: sim.n * ndp].reshape(sim.n, ndp)
    cap = CAP * _mean_overlap(sim)
    move = np.sqrt(np.sum(dp[:, : sim.dim] ** 2, axis=1) + np.sum(dp[:, sim.dim:] ** 2, axis=1) * sim.p.r ** 2)
    big = move > cap
    if big.any():
        dp[big] *= (cap / move[big])[:, None]
    dw = dq[sim.n * ndp:]
    np.clip(dw, -cap, cap, out=dw)
    return dp, dw, wdof


def _mean_overlap(sim) -> float:
    """Mean elastic overlap δ − u_ch of the loaded pair contacts (r_min / 100 without any)."""
    P = sim.pairs
    mech = P.delta - P.u_ch
    on = (P.delta > 0) & (mech > 0)
    return float(np.mean(mech[on])) if on.any() else 0.01 * float(np.min(sim.p.r))


@njit(cache=True)
def _contact_pass(x, v, w, f, t, r, m, inertia, xref, chunk,
                  pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec, offs, entries,
                  wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, woffs,
                  wkind, waxis, wside, wpos, wvel, wcen, params, gravity, fext, wforce, wstiff, wcount, h, serial):
    """One contact pass of step h at the current velocities (history advances by v h), then the
    forces gathered per particle and summed per wall (as :func:`dem.stepping.forces_now` with h)."""
    contact_rows(x, v, w, r, m, pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec,
                 wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, wkind, waxis, wside, wpos, wvel, wcen,
                 params, h, serial)
    update_particles(x, v, w, f, t, r, m, inertia, xref, chunk, delta, fvec, cvec, offs, entries,
                     wdelta, wfvec, wcvec, woffs, gravity, fext, 0.0, 0.0, True, False, False, serial)
    wall_sums(r, wp, ww, wdelta, wfn, params, x.shape[1], wforce, wstiff, wcount)


def apply_increment(sim, dp, dw, wdof) -> None:
    """Move particles and servoed walls by (dp, dw) through the contact law: positions and wall
    positions advance, then one contact pass of step h = sim.dt with velocities Δq/h (tangential
    springs and bonds advance by the relative displacement, slip is capped by the contact law,
    dashpots are off), a neighbour rebuild first when a move uses up the Verlet skin; velocities
    are zero afterwards."""
    p, wl = sim.p, sim.walls
    h = sim.dt
    dim = sim.dim
    p.x += dp[:, :dim]
    p.v[:] = dp[:, :dim] / h
    p.w[:] = dp[:, dim:] / h
    wl.vel[:] = 0.0
    for k in range(wl.n):
        if wdof[k] >= 0:
            d = dw[wdof[k] - sim.n * dp.shape[1]]
            wl.pos[k] += d
            wl.vel[k] = d / h
    left = 0.5 * (sim.skin - 2.0 * sim._grown)
    moved = float(np.sqrt(np.max(np.sum((p.x - sim.xref) ** 2, axis=1)))) if sim.n else 0.0
    drift = float(np.max(np.abs(wl.pos - sim.wref))) if wl.n else 0.0
    if moved > left or drift > left:
        sim._rebuild()
    params = sim.params.copy()
    params[P_VISCOUS_DAMPING] = 0.0
    _contact_pass(*sim._kernel_args(), params, sim.gravity, sim.fext, sim.wforce, sim.wstiff, sim.wcount, h,
                  sim.serial)
    p.v[:] = 0.0
    p.w[:] = 0.0
    wl.vel[:] = 0.0


def implicit_relax(sim, tol: float, stress_tol: float, max_steps: int, check: int,
                   max_solves: int | None = None, slide_factor: float | None = None, reuse: bool = False,
                   fresh: bool = False):
    """Up to ``max_solves`` implicit steps (module docstring), then FIRE until the criterion of
    :meth:`~dem.relax.Relaxation.relax` holds. Returns (iterations: solves + FIRE steps, converged,
    solves, factorisations). ``max_solves`` and ``slide_factor`` default to the module's
    ``MAX_SOLVES`` and ``SLIDE_FACTOR``, read at the call. ``reuse``: start from the factors kept
    on ``sim`` by the last relaxation and keep the last ones made (``fresh``: drop the kept ones
    first)."""
    max_solves = MAX_SOLVES if max_solves is None else int(max_solves)
    slide_factor = SLIDE_FACTOR if slide_factor is None else float(slide_factor)
    ratio = sim.unbalanced_ratio()
    err = sim.stress_error()
    solves = 0
    made = 0
    factors = None
    if reuse and not fresh:
        kept = getattr(sim, "implicit_factors", None)
        if kept is not None and kept[0] == slide_factor and kept[1][2] == dof_layout(sim)[1]:
            factors = kept[1]
    new_factors = False     # the factors in hand were made at the state the step starts from
    newton = REFACTOR and not reuse     # a new K at every solve
    while solves < max_solves and not (ratio < tol and err < stress_tol):
        if factors is None or newton:
            factors = factorize(sim, slide_factor)
            made += 1
            new_factors = True
        dp, dw, wdof = solve_increment(sim, factors)
        apply_increment(sim, dp, dw, wdof)
        solves += 1
        new = sim.unbalanced_ratio()
        err = sim.stress_error()
        failed = not math.isfinite(new) or new > SOLVE_GAIN * ratio
        ratio = new
        if failed:
            if reuse and not new_factors and math.isfinite(new):
                factors = None      # kept factors too old: Newton (a new K every solve) from this state
                newton = REFACTOR
                continue
            break
        new_factors = False
    if reuse:
        sim.implicit_factors = None if factors is None else (slide_factor, factors)
    if ratio < tol and err < stress_tol:
        return solves, True, solves, made
    done, conv, _, _ = sim.fire_relax(tol, stress_tol, max(max_steps - solves, 1), check)
    return solves + done, conv, solves, made
