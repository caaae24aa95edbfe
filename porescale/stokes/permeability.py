"""Stokes permeability of a snapshot along one axis: the sample box or a window of it.

``stokes_permeability`` meshes the pore space (:func:`porescale.poremesh.build_pore_mesh`)
and solves Stokes flow on it (:func:`porescale.stokes.solve.solve_on_mesh`); the mesh and
the solve are two jobs (:func:`mesh_job`, :func:`solve_job`) so that the refinement study
(:mod:`porescale.stokes.converge`) can mesh in a helper process.
"""

from __future__ import annotations

import time

import numpy as np

from chemcompact_core.errors import InputError, require

from ..poremesh import G_MIN, build_pore_mesh
from ..poremesh.sizing import check_grading
from ..snapshot import Cylinder, Snapshot
from .result import StokesResult, factor_note
from .solve import solve_on_mesh
from .solvers import check_solver

__all__ = ["box_window", "check_window", "cylinder_window", "mesh_and_solve", "mesh_job", "solve_job",
           "stokes_permeability"]


def check_window(snap: Snapshot, window, axis: int, side_bc: str = "free-slip"):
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
                        keep_fields: bool = True, solver: str = "builtin",
                        grading: str | None = None) -> StokesResult:
    """Stokes permeability ``k`` [m^2] of ``snap`` along ``axis`` (Eq. 32 on the pore space).

    ``resolution``: elements per median hydraulic grain radius (mesh size ``r_med /
    resolution``, refined on grain surfaces and in narrow necks). If the pore space
    does not connect inlet and outlet, ``k = 0`` and ``percolates = False``. ``grading``: the 3-D
    size rule of the mesh (None: :data:`porescale.poremesh.sizing.GRADING`, see :func:`mesh_job`).
    """
    check_solver(solver)
    return mesh_and_solve(snap, axis, resolution, dict(side_bc=side_bc, window=window, g_min=g_min, grading=grading),
                           dict(mu=mu, dp=dp, side_bc=side_bc, io_bc=io_bc, keep_fields=keep_fields, solver=solver))


def mesh_and_solve(snap: Snapshot, axis: int, resolution: float, mesh_kw: dict, solve_kw: dict) -> StokesResult:
    """Mesh (:func:`mesh_job` keywords ``mesh_kw``) and solve (:func:`solve_job` keywords
    ``solve_kw``) in this process; ``wall_time`` counts both."""
    t0 = time.perf_counter()
    args, kwargs = mesh_job(snap, axis, resolution, **mesh_kw)
    return solve_job(snap, build_pore_mesh(*args, **kwargs), axis, t0, **solve_kw)


def mesh_job(snap: Snapshot, axis: int, resolution: float, side_bc: str = "free-slip", window=None,
              g_min: float | None = None, grading: str | None = None):
    """``(args, kwargs)`` of the :func:`build_pore_mesh` call of :func:`stokes_permeability`
    (checked here, so that a helper process gets only valid input). ``grading`` (None: the mesher's
    default :data:`porescale.poremesh.sizing.GRADING`, not passed on): the 3-D size rule, one of
    :data:`porescale.poremesh.sizing.GRADINGS`."""
    if not isinstance(snap, Snapshot):
        raise InputError(f"snap is a {type(snap).__name__}: give a porescale.snapshot.Snapshot")
    require(0 <= axis < snap.dim, f"flow axis {axis} is out of range: use 0..{snap.dim - 1}")
    lo, hi = check_window(snap, window, axis, side_bc)
    cyl = Cylinder.of(snap) if (window is None and snap.shape == "cylinder") else None
    kwargs = dict(axis=axis, resolution=resolution, g_min=G_MIN if g_min is None else g_min, side_bc=side_bc,
                  cylinder=cyl)
    if grading is not None:
        kwargs["grading"] = check_grading(grading)
    return (snap.centers, snap.hydraulic_radii, lo, hi), kwargs


def solve_job(snap: Snapshot, pm, axis: int, t0: float, mu=1e-3, dp=1.0, side_bc="free-slip",
               io_bc="normal-flow", keep_fields=True, guess=None, keep_solution=False,
               solver="builtin") -> StokesResult:
    """The solve of :func:`stokes_permeability` on its mesh ``pm`` (``t0``: when it started;
    ``guess``, ``keep_solution``: :func:`solve_on_mesh`)."""
    if not pm.percolates:
        return StokesResult(0.0, 0.0, 0.0, 0, 0, False, pm.message + factor_note(snap.hydraulic_factor),
                            axis, dict(pm.stats),
                            time.perf_counter() - t0, "none", float(snap.hydraulic_factor))
    res = solve_on_mesh(pm, axis, mu=mu, dp=dp, side_bc=side_bc, io_bc=io_bc,
                        thickness=snap.thickness, keep_fields=keep_fields, guess=guess, keep_solution=keep_solution,
                        solver=solver)
    res.wall_time = time.perf_counter() - t0
    res.hydraulic_factor = float(snap.hydraulic_factor)
    res.message += factor_note(snap.hydraulic_factor)
    return res
