"""Permeability of one compaction stage: every method, every direction, one table row.

This is the cross-check the project exists for: the Stokes-calibrated network (default,
:mod:`porescale.throats`) and the paper's capillary network (Eq. 28 conductances and the
hydraulic-radius variant, Darcy experiment Eq. 30, average Eq. 31) beside a Stokes solve on
the real pore space, all on the SAME hydraulic geometry (``snap.hydraulic_radii``) and the
same side walls (``side_bc``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from chemcompact_core.errors import MeshError, require
from chemcompact_core.region import Region
from chemcompact_core.region import porosity as region_porosity
from porescale.domains import build_domains
from porescale.mirror import window_domains
from porescale.network import network_permeabilities, network_permeability
from porescale.network_vtk import write_network_vtk
from porescale.snapshot import Snapshot

__all__ = ["AXES", "FLAGS", "MIN_CYLINDER_RADII", "NETWORK_TAGS", "StagePermeability", "StageSettings",
           "stage_flags", "stage_permeability", "stokes_axes", "stokes_domain", "write_stage_networks",
           "write_stage_vtk"]

AXES = "xyz"
#: network models of every stage row and their column tags (k_<tag>_<axis>_m2), the default first
NETWORK_TAGS = (("calibrated", "cal"), ("eq28", "eq28"), ("hydraulic_radius", "hr"))
#: smallest validated cylinder radius, in median grain radii
MIN_CYLINDER_RADII = 5.0
#: the codes of a stage row's ``flags`` cell (:func:`stage_flags`): a configuration outside the
#: validated range, and why
FLAGS = {
    "free_slip_mantle": "a 3-D cylinder with a free-slip mantle ([permeability] side_bc = \"free-slip\"): "
                        "only the no-slip mantle is validated (calibrated network against Stokes of whole "
                        "DEM cylinders)",
    "thin_cylinder": f"a cylinder radius below {MIN_CYLINDER_RADII:g} median grain radii: the ordered grain "
                     "layer along the mantle is a large part of such a sample, outside the validated packs",
}


@dataclass
class StageSettings:
    """What to compute for a stage (SI units)."""

    network: bool = True
    stokes: bool = True
    stokes_resolution: float = 4.0
    converge: bool = False          # refine the Stokes mesh until k changes < 1 %
    mu: float = 1e-3
    triangulation: str = "regular"
    side_bc: str = "free-slip"      # side walls of network (calibrated) and Stokes: "free-slip" or "no-slip"
    #: grain centres of the Stokes window: a 3-D cylinder is always solved on a window
    #: (:func:`porescale.stokes.cylinder_window`); a box only when ``stokes_window_box``
    #: (:func:`porescale.stokes.box_window`), else whole
    #: (0: the whole sample -- a cylinder then only along its axis, with a no-slip mantle)
    stokes_window_grains: int = 500
    stokes_window_box: bool = False
    stokes_solver: str = "builtin"  # 3-D iterative solves: "builtin" or "petsc" (porescale.stokes.petsc)
    #: MPI ranks of a 3-D "petsc" solve: 1 in this process, >= 2 the distributed path on that many
    #: ranks (:func:`porescale.stokes.petsc_dist.solve_on_ranks`; no flow field)
    stokes_ranks: int = 1
    #: levels of each Stokes k: the solve at ``stokes_resolution`` and ``stokes_levels - 1`` coarser ones
    #: for its error estimate (:func:`porescale.stokes.level_permeability`; 1: no estimate)
    stokes_levels: int = 2
    #: 3-D size rule of every Stokes mesh, one of :data:`porescale.poremesh.sizing.GRADINGS`
    #: ("uniform": the default rule; "film": near-contact films not refined below ``FILM_SIZE h0``)
    stokes_grading: str = "uniform"


def stokes_domain(snap: Snapshot, settings: StageSettings) -> dict:
    """The box the stage's Stokes solves mesh: ``dict(window, lo, hi, n_grains)``; ``window`` is
    ``None`` for the whole sample (a box), else the ``(lo, hi)`` handed to the solver."""
    from porescale.stokes import box_window, cylinder_window

    window = None
    whole = settings.stokes_window_grains == 0
    if snap.shape == "cylinder" and whole:
        require(settings.side_bc == "no-slip", "the whole cylinder is solved with its mantle a wall: set "
                "[permeability] side_bc = \"no-slip\", or stokes_window_grains >= 1 for a window")
    elif snap.shape == "cylinder":
        window = cylinder_window(snap, n_grains=settings.stokes_window_grains)
    elif settings.stokes_window_box and not whole:
        window = box_window(snap, settings.stokes_window_grains)
    lo, hi = (snap.lo, snap.hi) if window is None else window
    n = int(np.count_nonzero(np.all((snap.centers >= lo) & (snap.centers <= hi), axis=1)))
    return dict(window=window, lo=np.asarray(lo, float), hi=np.asarray(hi, float), n_grains=n)


def stokes_axes(snap: Snapshot, domain: dict) -> list[int]:
    """The axes a stage's Stokes k is solved along: every axis, but a whole cylinder
    (``domain["window"] is None``) only along its axis (the flow across its curved mantle has no
    inlet or outlet face)."""
    if snap.shape == "cylinder" and domain["window"] is None:
        return [snap.loading_axis]
    return list(range(snap.dim))


def stage_flags(snap: Snapshot, settings: StageSettings) -> dict[str, str]:
    """Why a stage's configuration is outside the validated range: ``{code: reason in words}`` for
    each :data:`FLAGS` code that applies, in the order of :data:`FLAGS` (empty when inside): a
    free-slip cylinder mantle, a cylinder radius below :data:`MIN_CYLINDER_RADII` median grain radii.
    The row's ``flags`` cell holds the codes (";"-separated), the stage's messages the words."""
    flags = {}
    if snap.shape == "cylinder":
        if settings.side_bc == "free-slip":
            flags["free_slip_mantle"] = "free-slip cylinder mantle not validated"
        r_med = float(np.median(snap.radii))
        if snap.cylinder_radius < MIN_CYLINDER_RADII * r_med:
            flags["thin_cylinder"] = (f"cylinder radius {snap.cylinder_radius / r_med:.3g} median grain radii "
                                      f"< {MIN_CYLINDER_RADII:g} not validated")
    return flags


@dataclass
class StagePermeability:
    """Row values plus the full results (for VTK output)."""

    row: dict
    network: dict = field(default_factory=dict)   # {model: {axis: NetworkResult}}
    stokes: dict = field(default_factory=dict)    # {axis: StokesResult}
    stokes_domain: dict | None = None             # :func:`stokes_domain` of the Stokes solves
    #: {axis: the levels of its Stokes k} (resolutions, k_levels, n_unknowns, wall_levels, k_error)
    stokes_levels: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)


def stage_permeability(snap: Snapshot, settings: StageSettings | None = None, *, before_stokes=None,
                       after_stokes=None) -> StagePermeability:
    """Network (calibrated, Eq. 28, hydraulic radius) and Stokes permeability along every axis of ``snap``.

    Non-percolating directions give k = 0 and a message, never an exception; an axis whose pore
    space gmsh cannot mesh (:class:`MeshError`) gets k_stokes = NaN and the mesher's words as a message. ``before_stokes(axis)``
    and ``after_stokes(axis, result, wall_s, levels)`` (``levels``: that k's entry of
    ``StagePermeability.stokes_levels``) are called around each axis's Stokes solve (progress
    and cost estimates of the command line). Stokes meshes :func:`stokes_domain`: a 3-D cylinder
    a window of ``stokes_window_grains`` grain centres, reported in the row (``stokes_window``
    1/0, ``stokes_window_grains``, edges ``stokes_window_<axis>_m``, its own porosity
    ``stokes_window_porosity``) beside the side condition ``side_bc`` -- a window k is that of the
    sub-box with ``side_bc`` on its faces; ``stokes_window_grains = 0`` solves the whole sample (a
    cylinder only along its axis, :func:`stokes_axes`). Each Stokes k is the solve at
    ``stokes_resolution`` with ``k_stokes_err_<axis>``, the estimated relative discretisation error
    of that k from ``stokes_levels`` levels (:func:`porescale.stokes.level_error`; with ``converge``
    the refinement study's levels), and ``stokes_levels``. ``flags`` holds the codes of
    :func:`stage_flags` (";"-separated, "" when validated), and the first message says their reasons
    in words (``outside the validated range: ...``).
    """
    s = settings or StageSettings()
    row = {"stage": snap.stage, "time_s": snap.time, "porosity": snap.porosity,
           "hydraulic_factor": snap.hydraulic_factor,
           "strain_axial": snap.metadata.get("strain_axial", math.nan),
           "strain_vol": snap.metadata.get("strain_vol", math.nan), "side_bc": s.side_bc}
    out = StagePermeability(row)
    if s.network:
        dom = build_domains(snap, s.triangulation)
        out.network = network_permeabilities(domains=dom, models=tuple(m for m, _ in NETWORK_TAGS), mu=s.mu,
                                              side_bc=s.side_bc)
        for model, tag in NETWORK_TAGS:
            for axis, res in out.network[model].items():
                row[f"k_{tag}_{AXES[axis]}_m2"] = res.k
                if not res.percolates:
                    out.messages.append(f"network {tag} {AXES[axis]}: {res.message}")
        row["k_avg_eq31_m2"] = out.network["eq28"][0].k_avg_eq31
        # 1: the calibrated k is of the pack mirrored across the box faces (porescale.mirror), 0: wall points
        row["cal_mirror"] = int(out.network["calibrated"][0].mirror)
    if s.stokes:
        from porescale.stokes import (
            converged_permeability,
            level_error,
            level_permeability,
        )

        dom = out.stokes_domain = stokes_domain(snap, s)
        row["stokes_window"] = int(dom["window"] is not None)
        row["stokes_window_grains"] = dom["n_grains"]
        for a in range(snap.dim):
            row[f"stokes_window_{AXES[a]}_m"] = float(dom["hi"][a] - dom["lo"][a])
        row["stokes_window_porosity"] = (snap.porosity if dom["window"] is None else float(region_porosity(
            snap.centers, snap.radii, Region.box(dom["lo"], dom["hi"], thickness=snap.thickness), rel_tol=1e-4)))
        skipped = [AXES[a] for a in range(snap.dim) if a not in stokes_axes(snap, dom)]
        if skipped:
            out.messages.append(f"stokes {', '.join(skipped)}: not solved (the whole cylinder: flow along its "
                                f"axis {AXES[snap.loading_axis]} only)")
        for axis in stokes_axes(snap, dom):
            if before_stokes is not None:
                before_stokes(axis)
            t0 = time.perf_counter()
            kw = dict(mu=s.mu, side_bc=s.side_bc, window=dom["window"], solver=s.stokes_solver)
            if s.stokes_grading != "uniform":
                kw["grading"] = s.stokes_grading
            if s.stokes_solver == "petsc" and s.stokes_ranks > 1 and snap.dim == 3:
                kw["ranks"] = s.stokes_ranks
            try:
                if s.converge:
                    lev = converged_permeability(snap, axis, start_resolution=s.stokes_resolution, **kw)
                    lev["k_error"] = level_error(lev["resolutions"], lev["k_levels"])    # of the finest level's k
                else:
                    lev = level_permeability(snap, axis, s.stokes_resolution, s.stokes_levels, **kw)
            except MeshError as exc:     # this axis has no Stokes k; the stage's other results stand
                row[f"k_stokes_{AXES[axis]}_m2"] = row[f"k_stokes_err_{AXES[axis]}"] = math.nan
                out.messages.append(f"stokes {AXES[axis]}: not solved: {exc}")
                continue
            res = lev["result"]
            out.stokes_levels[axis] = {k: v for k, v in lev.items() if k != "result"}
            if after_stokes is not None:
                after_stokes(axis, res, time.perf_counter() - t0, out.stokes_levels[axis])
            out.stokes[axis] = res
            row[f"k_stokes_{AXES[axis]}_m2"] = res.k
            row[f"k_stokes_err_{AXES[axis]}"] = lev["k_error"]
            row["stokes_levels"] = len(lev["resolutions"])
            if not res.percolates or "near-contact snapping" in res.message:
                out.messages.append(f"stokes {AXES[axis]}: {res.message}")
        if s.network and dom["window"] is not None and snap.dim == 3:
            # the calibrated network of the window Stokes solved: the same sample, for the cross-check
            wd = window_domains(snap, dom["lo"], dom["hi"], s.triangulation)
            for axis in range(3):
                row[f"k_cal_window_{AXES[axis]}_m2"] = network_permeability(axis=axis, domains=wd, mu=s.mu,
                                                                            side_bc=s.side_bc).k
    flags = stage_flags(snap, s)
    row["flags"] = ";".join(flags)
    if flags:
        out.messages.insert(0, f"outside the validated range: {'; '.join(flags.values())}")
    return out


def write_stage_vtk(result: StagePermeability, out_dir: str | Path, stage: int) -> list[Path]:
    """Flow fields (Stokes) and networks (line cells) of a stage as VTK files."""
    from porescale.stokes import write_flow_vtk
    out_dir = Path(out_dir)
    paths = []
    for axis, res in result.stokes.items():
        if res.percolates and res.velocity is not None:
            paths.append(write_flow_vtk(out_dir / f"stokes_{AXES[axis]}_{stage:04d}.vtu", res,
                                        domain=result.stokes_domain))
    for axis, res in result.network.get(NETWORK_TAGS[0][0], {}).items():
        paths.append(write_network_vtk(out_dir / f"network_{AXES[axis]}_{stage:04d}.vtu", res))
    return paths


def write_stage_networks(result: StagePermeability, out_dir: str | Path, stage: int) -> list[Path]:
    """Each percolating network experiment of a stage in OpenPNM's array names (:mod:`porescale.openpnm_io`).

    One ``network_{model}_{axis}_{stage:04d}.npz`` per model and axis; load with
    :func:`porescale.openpnm_io.load_openpnm`, hand to OpenPNM with ``to_openpnm``.
    """
    from porescale.openpnm_io import save_openpnm, to_openpnm_dict

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for model, by_axis in result.network.items():
        for axis, res in by_axis.items():
            if res.percolates:
                paths.append(save_openpnm(out_dir / f"network_{model}_{AXES[axis]}_{stage:04d}.npz",
                                          to_openpnm_dict(res)))
    return paths
