"""The refinement study: Stokes permeability refined until its Richardson error estimate is small.

Each level is one :func:`porescale.stokes.permeability.stokes_permeability` solve at a finer
resolution; k is extrapolated with the order ``ORDER`` and the error estimate follows
Roache's grid convergence index (safety factor ``SAFETY``). The memory model
(``UNKNOWNS_PER_GRAIN``, ``BYTES_PER_UNKNOWN``) decides which levels are started, and a helper
process (:mod:`porescale.stokes.meshworker`) may mesh the next level while this one solves.
With ``ranks`` (``solver="petsc"``) each level is solved by the distributed PETSc path on that many
MPI ranks (:func:`porescale.stokes.petsc_dist.solve_on_ranks`): this process meshes and runs the
serial part, every rank assembles and holds only its own elements and rows.
"""

from __future__ import annotations

import time

import numpy as np

from chemcompact_core.errors import require

from ..poremesh import build_pore_mesh, mesh_threads
from ..snapshot import Snapshot
from .meshworker import MeshWorker, MeshWorkerError
from .permeability import (
    check_window,
    mesh_and_solve,
    mesh_job,
    solve_job,
    stokes_permeability,
)
from .result import StokesResult, factor_note
from .solvers import check_solver

__all__ = ["BYTES_PER_UNKNOWN", "DEFAULT_LEVELS", "GUESS_FROM_PREVIOUS", "LEVEL_COST_EXPONENT", "LEVEL_FACTOR",
           "MESH_BYTES_PER_UNKNOWN", "MESH_KEYS", "ORDER", "OVERLAP_MIN_UNKNOWNS", "SAFETY", "SOLVE_KEYS", "START_RESOLUTION",
           "UNKNOWNS_PER_GRAIN", "check_ranks", "converged_permeability", "level_error", "level_permeability",
           "level_time_factor", "observed_order", "predicted_unknowns", "richardson_update", "solve_on_ranks_job"]

#: unknowns per grain per resolution^dim (measured: 2-D 1,000-disk pack at resolution 2,
#: 0.206 M unknowns; 3-D 100-sphere pack, 627-729 at resolution 2.18-1.40 (0.65-0.20 M
#: unknowns) and 646 at 1.875: the upper value of the resolutions a default run uses)
UNKNOWNS_PER_GRAIN = {2: 51.0, 3: 700.0}
#: peak memory of the process per unknown [bytes] (measured: 2-D PARDISO 0.21 M unknowns 0.75 GB,
#: SuperLU 0.5 M 2.2 GB; 3-D block-triangular GMRES + AMG, meshing included: 100 spheres
#: 2.1-2.6 kB, 1,000 spheres 1.9 kB) -- upper values, with a margin of 15 % in 3-D
BYTES_PER_UNKNOWN = {2: 4.5e3, 3: 3.0e3}
#: default start resolution (capped further by memory: four levels must fit) and refinement factor
START_RESOLUTION = {2: 4.0 / 3.0, 3: 1.4}
#: refinement factor between successive levels (resolution ratio), of the refinement study and of
#: the coarser levels of :func:`level_permeability`
LEVEL_FACTOR = {2: 1.5, 3: 1.25}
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
#: ahead of the solve (converged_permeability's ``overlap``; the helper costs ~3 s CPU to start;
#: 2-D 1,000 disks, first level 0.11 M unknowns: 36.6 -> 27.6 s)
OVERLAP_MIN_UNKNOWNS = {2: 20_000, 3: 300_000}
#: 3-D: start each level's GMRES from the previous level's field interpolated onto its mesh
#: (porescale.stokes.transfer; 100 spheres, 0.95 M unknowns: 55 -> 31 iterations)
GUESS_FROM_PREVIOUS = True
#: peak memory of the mesh helper per unknown of the mesh it builds [bytes] (measured: 1,000
#: spheres, 4.45 M unknowns, 2.67 GB = 0.60 kB; a third of margin)
MESH_BYTES_PER_UNKNOWN = 0.8e3
#: stokes_permeability keywords of the mesh (``grading``: the 3-D size rule, sent to the mesh
#: helper too), and of the solve
MESH_KEYS = ("side_bc", "window", "g_min", "grading")
#: (``ranks``: the distributed PETSc path on that many MPI ranks, :func:`solve_on_ranks_job`)
SOLVE_KEYS = ("mu", "dp", "side_bc", "io_bc", "solver", "ranks")


def predicted_unknowns(nv: int, nt: int, dim: int = 3) -> float:
    """Unknowns of the P2-P1 solve on a mesh of ``nv`` vertices and ``nt`` cells before its
    edges are built: P2 nodes = vertices + edges, and edges ~ vertices + cells (Euler's
    relation; in 3-D with ~2 faces per tet). An upper value: the fixed wall DOFs are not
    subtracted (3-D 1.64-1.70 x the solve's count, 12 to 1,000 spheres; 2-D 1.13 x, 1,000 disks)."""
    return float(dim * (2 * nv + nt) + nv)


def observed_order(h, ratio):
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
    (:class:`porescale.stokes.meshworker.MeshWorker`), level ``l + 1``'s while level ``l`` solves, if the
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

    ``ranks`` (with ``solver="petsc"``): each level solved by the distributed PETSc path on that many
    MPI ranks (:func:`solve_on_ranks_job`; no start field from the previous level: every level
    starts GMRES from zero); ``memory_gb`` then bounds the ranks' memory together.
    """
    t_start = time.perf_counter()
    dim = snap.dim
    if factor is None:
        factor = LEVEL_FACTOR[dim]
    require(rtol > 0 and max_levels >= 2 and factor > 1 and memory_gb > 0,
            "converged_permeability needs rtol > 0, max_levels >= 2, factor > 1 and memory_gb > 0")
    bad = sorted(set(kw) - set(MESH_KEYS) - set(SOLVE_KEYS))
    require(not bad, f"converged_permeability got unknown keyword(s) {bad}: use {sorted({*MESH_KEYS, *SOLVE_KEYS})}")
    mesh_kw = {k: kw[k] for k in MESH_KEYS if k in kw}
    solve_kw = {k: kw[k] for k in SOLVE_KEYS if k in kw}
    check_solver(solve_kw.get("solver", "builtin"))
    check_ranks(solve_kw.get("ranks"), solve_kw.get("solver", "builtin"), dim)
    wlo, whi = check_window(snap, kw.get("window"), axis, kw.get("side_bc", "free-slip"))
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
    k_best, err, p_used, extrap = None, np.inf, float("nan"), False
    if overlap is None:
        overlap = UNKNOWNS_PER_GRAIN[dim] * n_grains * r ** dim >= OVERLAP_MIN_UNKNOWNS[dim]
    run = _Levels(snap, axis, factor, max_levels, memory_gb, n_budget, n_grains, mesh_kw, solve_kw, nu_l, overlap)
    try:
        for lev in range(max_levels):
            if lev == 0 and not fits(r):
                run.note = (f"; the start resolution {r:.3g} is predicted to need "
                            f"~{UNKNOWNS_PER_GRAIN[dim] * n_grains * r ** dim * BYTES_PER_UNKNOWN[dim] / 1e9:.1f} GB "
                            f"> memory_gb {memory_gb:g}: lower start_resolution")
            if lev > 0:
                n_next = nu_l[-1] * factor ** dim
                if n_next > n_budget:
                    run.note = (f"; stopped before resolution {r:.3g} (~{n_next / 1e6:.2f} M unknowns, "
                                f"~{n_next * BYTES_PER_UNKNOWN[dim] / 1e9:.1f} GB > memory_gb {memory_gb:g})")
                    break
            last = run.level(lev, r)
            res_l.append(r)
            nu_l.append(last.n_unknowns)
            k_l.append(last.k)
            t_l.append(last.wall_time)
            st_l.append(dict(last.mesh_stats, solver=last.solver, flux_mismatch=last.flux_mismatch))
            if not last.percolates:
                converged, k_best, err = True, 0.0, 0.0
                break
            if len(k_l) >= 2:
                k_best, err, p_used, extrap = richardson_update(res_l, k_l, kr_l, err_l, dim)
                if err <= rtol:
                    converged = True
                    break
            r *= factor
    finally:
        run.close()
    last = run.last
    if last is not None:
        last.solution = None                 # the finest field: not kept past the study
    if k_best is None:                       # one level only (memory): no error estimate
        k_best = k_l[-1] if k_l else 0.0
    msg = (last.message if last is not None else "no level run") + run.note
    return dict(k=float(k_best), k_error=float(err), k_finest=float(k_l[-1]) if k_l else 0.0, order=float(p_used),
                extrapolated=bool(extrap), converged=converged, resolutions=res_l, n_unknowns=nu_l, k_levels=k_l,
                wall_levels=t_l, wall=time.perf_counter() - t_start, overlap=bool(run.helped),
                stats_levels=st_l, result=last, percolates=bool(last.percolates) if last is not None else False,
                message=msg, hydraulic_factor=float(snap.hydraulic_factor))


def richardson_update(res_l, k_l, kr_l, err_l, dim):
    """After a new level (``res_l``, ``k_l``: resolutions and k of the levels so far, at least
    two): append its extrapolated k to ``kr_l`` and its error estimate to ``err_l``; return
    ``(k_best, error estimate over the last two levels, observed order, extrapolated)``."""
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
            p_obs = observed_order(1.0 / np.asarray(res_l[-3:]), d0 / d1)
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
    # the estimate must hold on two successive levels: a pre-asymptotic plateau
    # (3-D necks at coarse levels) can look converged on one
    err_l.append(err)
    if len(err_l) >= 2:
        err = max(err_l[-2:])
    return k_best, err, p_obs, extrap


def level_error(resolutions, k_levels) -> float:
    """Estimated relative discretisation error of the finest level's k (the last of ``k_levels``,
    ``resolutions`` ascending, at least two levels; NaN with one level or k = 0).

    Richardson's estimate of the error of the finer of the two finest levels, with Roache's safety
    factor: ``SAFETY |k_f - k_c| / ((q^p - 1) |k_f|)``, ``q`` their resolution ratio. It is the
    distance of ``k_f`` from the extrapolated k, not the plain change ``|k_f - k_c|``: at the 3-D
    ratio 1.25 the change is 0.56 x the error an order-2 convergence leaves in ``k_f``. ``p`` is
    ``ORDER`` (P2 on piecewise-flat walls, Eq. 32's k is a flux); with three or more levels the
    order observed on the last three replaces it where lower (a lower order means a larger error),
    and ``ORDER - 1`` where they are not monotone."""
    r = [float(x) for x in resolutions]
    k = [float(x) for x in k_levels]
    if len(k) < 2 or k[-1] == 0.0 or not np.isfinite(k[-1]):
        return float("nan")
    q = r[-1] / r[-2]
    d1 = k[-1] - k[-2]
    p = ORDER
    if len(k) >= 3:
        d0 = k[-2] - k[-3]
        if d0 * d1 > 0 and abs(d1) < abs(d0):
            p = min(ORDER, observed_order(1.0 / np.asarray(r[-3:]), d0 / d1))
        elif d1 != 0.0:
            p = ORDER - 1.0
    return float(SAFETY * abs(d1) / ((q ** p - 1.0) * abs(k[-1])))


#: unknowns ~ resolution^this (3-D: ``UNKNOWNS_PER_GRAIN``; 2-D measured: 300 disks at resolution 2.5
#: and 2.5 / 1.5, 75.0 k and 40.5 k unknowns)
LEVEL_COST_EXPONENT = {2: 1.6, 3: 3.0}


def level_time_factor(levels: int, dim: int, factor: float | None = None) -> float:
    """Cost of :func:`level_permeability` in units of its finest level: each coarser level
    ``1 / factor^LEVEL_COST_EXPONENT`` of the next, by the unknowns (3-D x1.51, 2-D x1.52 at two levels)."""
    f = LEVEL_FACTOR[dim] if factor is None else factor
    return float(sum(f ** (-LEVEL_COST_EXPONENT[dim] * i) for i in range(max(int(levels), 1))))


def level_permeability(snap: Snapshot, axis: int, resolution: float, levels: int = 2, factor: float | None = None,
                       keep_fields: bool = True, **kw) -> dict:
    """Stokes k at ``resolution`` with its error estimate from ``levels - 1`` coarser levels.

    The finest level is the plain :func:`porescale.stokes.permeability.stokes_permeability` solve
    at ``resolution`` (no start field from another level, so its k is that solve's, bit for bit);
    the coarser levels are at ``resolution / factor^i`` (``LEVEL_FACTOR``: 3-D 1.25, 2-D 1.5),
    without fields. ``k_error`` is :func:`level_error` of the finest level's k (NaN with one
    level, or when the finest level does not percolate: then no coarser level runs).

    Returns ``dict(k, k_error, levels, resolutions, k_levels, n_unknowns, wall_levels, wall, result)``
    (lists ascending in resolution; ``result`` the finest level's StokesResult). ``ranks`` (with
    ``solver="petsc"``): every level by the distributed PETSc path on that many MPI ranks
    (:func:`solve_on_ranks_job`; no flow field is kept)."""

    require(int(levels) == levels and levels >= 1, f"levels = {levels}: give a whole number >= 1")
    f = LEVEL_FACTOR[snap.dim] if factor is None else float(factor)
    require(f > 1, f"factor {f} must be > 1")
    bad = sorted(set(kw) - set(MESH_KEYS) - set(SOLVE_KEYS))
    require(not bad, f"level_permeability got unknown keyword(s) {bad}: use {sorted({*MESH_KEYS, *SOLVE_KEYS})}")
    kw = dict(kw)
    ranks = kw.pop("ranks", None)
    check_ranks(ranks, kw.get("solver", "builtin"), snap.dim)
    t0 = time.perf_counter()

    def solve(res, fields):
        """One level: the plain solve, or the distributed one on ``ranks`` MPI ranks."""
        if ranks is None:
            return stokes_permeability(snap, axis, resolution=res, keep_fields=fields, **kw)
        return _mesh_and_solve(snap, axis, res, {k: kw[k] for k in MESH_KEYS if k in kw},
                               {k: kw[k] for k in SOLVE_KEYS if k in kw}, ranks)

    fine = solve(resolution, keep_fields)
    res_l, k_l, nu_l, t_l = [float(resolution)], [fine.k], [fine.n_unknowns], [fine.wall_time]
    for i in range(1, int(levels) if fine.percolates else 1):
        r = float(resolution) / f ** i
        c = solve(r, False)
        res_l.insert(0, r)
        k_l.insert(0, c.k)
        nu_l.insert(0, c.n_unknowns)
        t_l.insert(0, c.wall_time)
    return dict(k=float(fine.k), k_error=level_error(res_l, k_l), levels=len(res_l), resolutions=res_l,
                k_levels=k_l, n_unknowns=nu_l, wall_levels=t_l, wall=time.perf_counter() - t0, result=fine)


def check_ranks(ranks, solver: str, dim: int = 3) -> None:
    """A one-line error where ``ranks`` (MPI ranks of the distributed path; None: none) is not a
    whole number >= 1, is given with a solver other than ``"petsc"`` or a 2-D pack, or where the
    PETSc extra is missing."""
    if ranks is None:
        return
    require(isinstance(ranks, (int, np.integer)) and not isinstance(ranks, bool) and ranks >= 1,
            f"ranks = {ranks!r}: give a whole number of MPI ranks >= 1 (or None: no MPI)")
    require(solver == "petsc", f"ranks = {ranks} is the distributed PETSc path: give solver='petsc' (solver is "
                               f"{solver!r})")
    require(dim == 3, f"ranks = {ranks}: the distributed PETSc path solves 3-D packs (2-D is always the direct "
                      "solve): drop ranks")
    check_solver(solver)


def solve_on_ranks_job(snap: Snapshot, pm, axis: int, t0: float, ranks: int, mu=1e-3, dp=1.0,
                       side_bc="free-slip", io_bc="normal-flow", solver="petsc", keep_fields=False, guess=None,
                       keep_solution=False) -> StokesResult:
    """:func:`porescale.stokes.permeability.solve_job` by the distributed PETSc path on ``ranks``
    MPI ranks (:func:`porescale.stokes.petsc_dist.solve_on_ranks`): the same k to the solver
    tolerance, with Darcy's law on the outlet flux in the scaling of
    :func:`porescale.stokes.solve.solve_on_mesh`; no field (``keep_fields``, ``guess`` and
    ``keep_solution`` are ignored). ``mesh_stats`` gains ``ranks``, ``iterations``,
    ``peak_mb_per_rank``, ``t_partition``, ``t_assemble``, ``t_linear`` and ``t_solve`` [s]."""
    if not pm.percolates:
        return solve_job(snap, pm, axis, t0, mu=mu, dp=dp, side_bc=side_bc, io_bc=io_bc, keep_fields=False)
    from .petsc_dist import solve_on_ranks
    row = solve_on_ranks(pm, axis, int(ranks), side_bc=side_bc, io_bc=io_bc)
    s = float((pm.hi - pm.lo)[axis])
    qscale = dp * s / mu * s ** 2                 # velocity scale dP s / mu times the area scale s^2
    stats = dict(pm.stats, ranks=int(ranks), iterations=row["iterations"], peak_mb_per_rank=row["peak_mb_per_rank"],
                 t_partition=row["t_partition_s"], t_assemble=row["t_assemble_s"], t_linear=row["t_linear_s"],
                 t_solve=row["wall_s"])
    return StokesResult(k=float(row["k_m2"]), Q_in=float(row["Q_in_hat"] * qscale),
                        Q_out=float(row["Q_out_hat"] * qscale), n_unknowns=int(row["n_unknowns"]),
                        n_elements=int(pm.cells.shape[1]), percolates=True,
                        message=pm.message + factor_note(snap.hydraulic_factor), axis=axis, mesh_stats=stats,
                        wall_time=time.perf_counter() - t0, solver=row["solver"],
                        hydraulic_factor=float(snap.hydraulic_factor))


def _solve(snap, pm, axis, t0, solve_kw, ranks):
    """The solve of one level: :func:`solve_job`, or with ``ranks`` :func:`solve_on_ranks_job`."""
    if ranks is None:
        return solve_job(snap, pm, axis, t0, **solve_kw)
    return solve_on_ranks_job(snap, pm, axis, t0, ranks, **solve_kw)


def _mesh_and_solve(snap, axis, resolution, mesh_kw, solve_kw, ranks):
    """Mesh and solve one level in this process (:func:`mesh_and_solve` without ``ranks``)."""
    solve_kw = {k: v for k, v in solve_kw.items() if k != "ranks"}
    if ranks is None:
        return mesh_and_solve(snap, axis, resolution, mesh_kw, solve_kw)
    t0 = time.perf_counter()
    args, kwargs = mesh_job(snap, axis, resolution, **mesh_kw)
    return _solve(snap, build_pore_mesh(*args, **kwargs), axis, t0, solve_kw, ranks)


class _Levels:
    """The levels of one study: each level's StokesResult (``level``), meshed in this process
    or, with the helper process, one level ahead of the solve. ``last``: the last level's
    result; ``note``: what the study's message adds; ``helped``: resolutions the helper meshed;
    ``nu_l``: the study's list of each level's unknowns (read for the helper's predictions)."""

    def __init__(self, snap, axis, factor, max_levels, memory_gb, n_budget, n_grains, mesh_kw, solve_kw, nu_l,
                 overlap):
        self.snap, self.axis, self.dim = snap, axis, snap.dim
        self.factor, self.max_levels, self.memory_gb, self.n_budget = factor, max_levels, memory_gb, n_budget
        self.n_grains, self.mesh_kw, self.nu_l = n_grains, mesh_kw, nu_l
        self.solve_kw = {k: v for k, v in solve_kw.items() if k != "ranks"}
        self.ranks = solve_kw.get("ranks")
        self.last, self.note, self.worker, self.pred_l, self.helped = None, "", None, [], []
        if overlap:
            try:
                self.worker = MeshWorker(mesh_threads(self.dim))
            except (OSError, ValueError) as exc:        # no helper process on this platform
                self.note += f"; no mesh helper process ({exc}): levels meshed in-process"

    def close(self):
        if self.worker is not None:
            self.worker.close()

    def submit_next(self, lev, r, n_here):
        """Start the next level's mesh in the helper if there is a next level and it fits in
        memory beside this level's solve (``n_here`` this level's predicted unknowns)."""
        n_next = n_here * self.factor ** self.dim
        if (lev + 1 < self.max_levels and n_next <= self.n_budget
                and BYTES_PER_UNKNOWN[self.dim] * n_here + MESH_BYTES_PER_UNKNOWN * n_next <= self.memory_gb * 1e9):
            self.submit(r * self.factor)

    def submit(self, res):
        args, kwargs = mesh_job(self.snap, self.axis, res, **self.mesh_kw)
        self.worker.submit(res, *args, **kwargs)

    def solve_kw_of_level(self):
        """This level's solve keywords: it starts from the last level's field (3-D), which is
        then dropped from that level's result, and keeps its own for the next."""
        last = self.last
        keep = self.dim == 3 and GUESS_FROM_PREVIOUS and self.ranks is None
        guess = last.solution if (last is not None and keep) else None
        if last is not None:
            last.solution = None
        return dict(self.solve_kw, keep_fields=False, guess=guess, keep_solution=keep)

    def level(self, lev, r):
        """One level's StokesResult (kept as ``last``)."""
        self.last = self._level(lev, r)
        return self.last

    def _level(self, lev, r):
        """With the helper, the next level's mesh is started first (at the first level the
        helper takes the second level's mesh and this process meshes the first itself, so
        that the helper starts one level ahead)."""
        snap, axis, dim = self.snap, self.axis, self.dim
        if self.worker is not None and lev == 0:
            self.submit_next(lev, r, UNKNOWNS_PER_GRAIN[dim] * self.n_grains * r ** dim)
            out = _mesh_and_solve(snap, axis, r, self.mesh_kw, self.solve_kw_of_level(), self.ranks)
            if "n_nodes" in out.mesh_stats:
                self.pred_l.append(predicted_unknowns(out.mesh_stats["n_nodes"], out.mesh_stats["n_cells"], dim))
            return out
        if self.worker is None:
            return _mesh_and_solve(snap, axis, r, self.mesh_kw, self.solve_kw_of_level(), self.ranks)
        worker = self.worker
        t_wait = time.perf_counter()
        try:
            if worker.pending is not None and worker.pending != r:
                worker.result()                  # another level's mesh: not this one
            if worker.pending is None:
                self.submit(r)
            pm, t_mesh, peak = worker.result()
            self.helped.append(r)
        except MeshWorkerError as exc:
            worker.close()
            self.worker = None
            self.note += f"; {exc}: meshed in-process from resolution {r:.3g} on"
            return self._level(lev, r)
        t_wait = time.perf_counter() - t_wait
        # the count before the solve, scaled by the last level's measured / predicted
        scale = self.nu_l[-1] / self.pred_l[-1] if self.pred_l else 1.0
        self.pred_l.append(predicted_unknowns(pm.points.shape[1], pm.cells.shape[1], dim))
        if pm.percolates:
            self.submit_next(lev, r, scale * self.pred_l[-1])
        out = _solve(snap, pm, axis, time.perf_counter() - t_mesh, self.solve_kw_of_level(), self.ranks)
        out.mesh_stats.update(t_mesh_helper=t_mesh, t_mesh_wait=t_wait, mesh_helper_peak_bytes=int(peak))
        return out
