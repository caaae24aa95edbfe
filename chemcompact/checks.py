"""Checks of a study's keys against each other and against the machine, done before any work.

:func:`chemcompact.config.validate` checks every key on its own (type, finite, range) and the
pairs it can judge from the text (``d_lo_um <= d_hi_um``, ``stokes_stages`` within the stage
count). What needs the expected pack -- the Stokes window against the sample, the Stokes memory
against the machine -- is judged here from the config alone (grain sizes drawn as the pack draws
them, no packing): :func:`check_up_front` runs before the pack is built. A default Stokes window
larger than a small sample can hold shrinks to fit (said in the log); an explicit one is refused
with the key to change.
"""

from __future__ import annotations

import math
import os

import numpy as np

from chemcompact.config import Config
from chemcompact_core.errors import InputError
from dem.psd import distribution_from_config, grain_measure, make_rng, sample_radii

__all__ = ["WINDOW_SHARE", "check_up_front", "expected_sample", "fit_text", "machine_memory", "petsc_machine_memory",
           "petsc_ranks", "ranks_needed", "stokes_memory_estimate", "stokes_unknowns"]

#: the share of what a small sample can hold that a default Stokes window too large for it takes (the
#: expected grain count is an estimate, and the exact check on the built pack must still pass)
WINDOW_SHARE = 0.5


def ranks_needed(n_unknowns: float, memory: float) -> int | None:
    """The fewest MPI ranks, each on a machine of ``memory`` bytes, of the distributed PETSc path
    for a solve of ``n_unknowns``, by its memory model (one home:
    :func:`porescale.stokes.petsc_dist.ranks_needed`, per rank ``241 MB + 2.0 kB N / R``); None
    when its serial part (the meshing, one process) alone exceeds ``memory``."""
    from porescale.stokes import petsc_dist
    return petsc_dist.ranks_needed(n_unknowns, memory)


def petsc_machine_memory(n_unknowns: float, ranks: int) -> float:
    """Memory [bytes] on this machine of a distributed PETSc solve of ``n_unknowns`` on ``ranks``
    ranks started here: every rank (:func:`porescale.stokes.petsc_dist.rank_memory`) and the
    serial part held by the process that meshed (:func:`porescale.stokes.petsc_dist.serial_memory`)."""
    from porescale.stokes import petsc_dist
    return ranks * petsc_dist.rank_memory(n_unknowns, ranks) + petsc_dist.serial_memory(n_unknowns)


def fit_text(n_unknowns: float, need: float, have: float | None = None) -> str:
    """Whether a Stokes solve of ``n_unknowns`` needing ``need`` bytes fits this machine's memory
    (``have``, default :func:`machine_memory`), and if not how many MPI ranks of this machine's
    memory the distributed PETSc path's model (:func:`ranks_needed`) asks for."""
    from porescale.stokes import petsc_dist
    have = machine_memory() if have is None else have
    if need <= have:
        return f"fits this machine ({need / 1e9:.3g} of {have / 1e9:.3g} GB)"
    text = f"does not fit this machine ({need / 1e9:.3g} > {have / 1e9:.3g} GB)"
    ranks = ranks_needed(n_unknowns, have)
    model = (f"distributed PETSc model: {petsc_dist.RANK_CONSTANT_BYTES / 2 ** 20:.0f} MB + "
             f"{petsc_dist.RANK_BYTES_PER_UNKNOWN / 1e3:.2f} kB/unknown / ranks per rank, serial meshing "
             f"{petsc_dist.SERIAL_BYTES_PER_UNKNOWN / 1e3:.2f} kB/unknown")
    if ranks is None:
        solve = petsc_dist.ranks_needed(n_unknowns, have, serial=0.0)
        return (text + f"; no MPI rank count fits: the solve would need {solve} MPI ranks of this machine's "
                f"memory, but its serial meshing alone needs {petsc_dist.serial_memory(n_unknowns) / 1e9:.3g} GB "
                f"({model})")
    return (text + f"; it needs {ranks} MPI ranks of this machine's memory ({model}: "
            f"{petsc_dist.rank_memory(n_unknowns, ranks) / 1e9:.3g} GB per rank)")


def stokes_unknowns(dim: int, volume: float, r_med: float, n_grains: float, resolution: float, cost: dict) -> float:
    """Expected unknowns of one Stokes solve of a box of ``volume`` (area in 2-D) holding ``n_grains``
    grain centres, with the cost model ``cost[dim]`` (:data:`chemcompact.pipeline.STOKES_COST`: the box
    model ``C (volume / r_med^dim) resolution^p``; in 3-D at least the grain model ``grain n_grains
    resolution^3``, which holds at the resolutions of large windows)."""
    c = cost[dim]
    n = c["C"] * volume / r_med ** dim * resolution ** c["p"]
    if c.get("grain"):
        n = max(n, c["grain"] * n_grains * resolution ** dim)
    return float(n)


def machine_memory() -> float:
    """Physical memory of this machine [bytes]."""
    return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def expected_sample(cfg: Config) -> dict:
    """The pack the config makes, without packing: radii drawn as the pack draws them, the sample
    volume (area in 2-D), and the grain centres a Stokes window may hold (``capacity``: the
    inscribed square prism of a cylinder, every grain of a box)."""
    p = cfg["pack"]
    dim = p["dim"]
    dist = distribution_from_config(p)
    if p["shape"] == "cylinder":
        vol = math.pi * p["cylinder_radius"] ** 2 * p["cylinder_height"]
        radii = sample_radii(dist, target_solid=(1.0 - p["porosity"]) * vol, dim=dim, rng=make_rng(p["seed"]))
        capacity = int(len(radii) * 2.0 / math.pi)        # prism (R sqrt 2)^2 H of the cylinder pi R^2 H
    else:
        radii = sample_radii(dist, p["n_grains"], dim=dim, rng=make_rng(p["seed"]))
        vol = float(grain_measure(radii, dim).sum()) / (1.0 - p["porosity"])
        capacity = len(radii)
    return dict(dim=dim, radii=radii, n=len(radii), volume=vol, capacity=capacity)


def _windowed(cfg: Config) -> bool:
    pc = cfg["permeability"]
    return (pc["stokes"] and pc["stokes_window_grains"] > 0
            and (cfg["pack"]["shape"] == "cylinder" or pc["stokes_window_box"]))


def petsc_ranks(cfg: Config) -> int:
    """MPI ranks of the study's 3-D Stokes solves: ``[permeability] stokes_ranks`` with
    ``stokes_solver = "petsc"`` in 3-D, else 1 (in the study's process)."""
    pc = cfg["permeability"]
    if cfg["pack"]["dim"] != 3 or pc.get("stokes_solver", "builtin") != "petsc":
        return 1
    return int(pc.get("stokes_ranks", 1))


def _solve_size(cfg: Config, cost: dict, sample: dict) -> tuple[float, float]:
    """(unknowns, bytes on this machine) of one Stokes solve of the study at ``stokes_resolution``
    (on ``stokes_ranks`` >= 2: the distributed path's ranks and serial part together,
    :func:`petsc_machine_memory`)."""
    pc = cfg["permeability"]
    dim = sample["dim"]
    factor = pc["hydraulic_factor"] if dim == 2 else 1.0
    r_med = float(np.median(sample["radii"])) * factor
    vol, n_grains = sample["volume"], sample["n"]
    if _windowed(cfg):
        share = min(1.0, pc["stokes_window_grains"] / max(sample["n"], 1))
        vol, n_grains = vol * share, n_grains * share
    n = stokes_unknowns(dim, vol, r_med, n_grains, pc["stokes_resolution"], cost)
    ranks = petsc_ranks(cfg)
    return n, (petsc_machine_memory(n, ranks) if ranks > 1 else n * cost[dim]["bytes"])


def stokes_memory_estimate(cfg: Config, cost: dict, sample: dict | None = None) -> float:
    """Expected memory [bytes] of one Stokes solve of the study, on the window or the whole sample, with
    the cost model ``cost`` (:data:`chemcompact.pipeline.STOKES_COST`: ``{dim: dict(C, p, bytes, grain)}``,
    :func:`stokes_unknowns`). The coarser levels of ``stokes_levels`` are smaller: the finest sets the peak."""
    return _solve_size(cfg, cost, sample or expected_sample(cfg))[1]


def _check_window(cfg: Config, sample: dict, log) -> None:
    pc = cfg["permeability"]
    want, cap = pc["stokes_window_grains"], sample["capacity"]
    if want <= cap:
        return
    where = ("the cylinder's inscribed square prism" if cfg["pack"]["shape"] == "cylinder" else "the box")
    fit = int(WINDOW_SHARE * cap)
    if cfg.was_given("permeability", "stokes_window_grains"):
        raise InputError(f"[permeability] stokes_window_grains = {want}: {where} holds only ~{cap} grain centres "
                         f"(expected from the [pack] keys): give [permeability] stokes_window_grains below {cap} "
                         f"(e.g. {max(fit, 1)}), or a larger sample")
    if fit < 2:
        raise InputError(f"{where} holds only ~{cap} grain centres: too few for a Stokes window; give a larger "
                         "sample ([pack] cylinder_radius_mm / cylinder_height_mm) or [permeability] stokes = false")
    pc["stokes_window_grains"] = fit
    cfg.resolved["permeability"]["stokes_window_grains"] = fit
    log(f"stokes window: {where} holds ~{cap} grain centres, fewer than the default window of {want}: the window "
        f"takes {fit} grains ([permeability] stokes_window_grains sets it)")


def _check_memory(cfg: Config, cost: dict, sample: dict, log) -> None:
    (n, need), have = _solve_size(cfg, cost, sample), machine_memory()
    if need <= 0.5 * have:
        return
    pc = cfg["permeability"]
    keys = "[permeability] stokes_resolution" + (" or stokes_window_grains (a smaller window)"
                                                  if _windowed(cfg) or cfg["pack"]["dim"] == 3 else "")
    text = (f"the Stokes solve needs ~{need / 1e9:.3g} GB, ~{n / 1e6:.3g} M unknowns (estimate at [permeability] "
            f"stokes_resolution = {pc['stokes_resolution']:g}), this machine has {have / 1e9:.3g} GB")
    if need > have:
        ranks = ranks_needed(n, have) if cfg["pack"]["dim"] == 3 else None
        more = (f", or run each stage's solve on {ranks} machines of this size (`mpiexec -n {ranks} python -m "
                f"porescale.stokes.petsc_main SNAPSHOT --distributed`, the distributed PETSc path)" if ranks else "")
        raise InputError(f"{text}: lower {keys}{more}, or set [permeability] stokes = false")
    log(f"warning: {text} (more than half): lower {keys} if the machine swaps")


def _check_whole_cylinder(cfg: Config) -> None:
    pc = cfg["permeability"]
    if cfg["pack"]["shape"] == "cylinder" and pc["stokes_window_grains"] == 0 and pc["side_bc"] != "no-slip":
        raise InputError("[permeability] stokes_window_grains = 0 solves the whole cylinder, whose mantle is a wall: "
                         "set [permeability] side_bc = \"no-slip\", or stokes_window_grains >= 1 for a window")


def check_up_front(cfg: Config, cost: dict, log=print) -> None:
    """The study's cross-key checks that need the expected pack (Stokes window, Stokes memory with the
    cost model ``cost``), before any work: refuses what cannot run, shrinks a default window a small
    sample cannot hold (and says so)."""
    if not cfg["permeability"]["stokes"]:
        return
    _check_whole_cylinder(cfg)
    if petsc_ranks(cfg) > 1:
        from porescale.stokes import petsc_dist
        try:
            petsc_dist.mpiexec_command(petsc_ranks(cfg))
        except InputError as exc:
            raise InputError(f"[permeability] stokes_ranks = {petsc_ranks(cfg)}: {exc}") from None
    sample = expected_sample(cfg)
    if _windowed(cfg):
        _check_window(cfg, sample, log)
    _check_memory(cfg, cost, sample, log)
