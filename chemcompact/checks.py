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

from chemcompact_core.errors import InputError
from chemcompact.config import Config
from dem.psd import distribution_from_config, grain_measure, make_rng, sample_radii

__all__ = ["WINDOW_SHARE", "check_up_front", "expected_sample", "machine_memory", "stokes_memory_estimate"]

#: the share of what a small sample can hold that a default Stokes window too large for it takes (the
#: expected grain count is an estimate, and the exact check on the built pack must still pass)
WINDOW_SHARE = 0.5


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
    return pc["stokes"] and (cfg["pack"]["shape"] == "cylinder" or pc["stokes_window_box"])


def stokes_memory_estimate(cfg: Config, cost: dict, sample: dict | None = None) -> float:
    """Expected memory [bytes] of one Stokes solve of the study, on the window or the whole box, with
    the cost model ``cost`` (:data:`chemcompact.pipeline.STOKES_COST`: ``{dim: dict(C, p, bytes)}``)."""
    s = sample or expected_sample(cfg)
    pc = cfg["permeability"]
    dim = s["dim"]
    factor = pc["hydraulic_factor"] if dim == 2 else 1.0
    r_med = float(np.median(s["radii"])) * factor
    vol = s["volume"]
    if _windowed(cfg):
        vol *= min(1.0, pc["stokes_window_grains"] / max(s["n"], 1))
    c = cost[dim]
    return c["C"] * vol / r_med ** dim * pc["stokes_resolution"] ** c["p"] * c["bytes"]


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
    need, have = stokes_memory_estimate(cfg, cost, sample), machine_memory()
    if need <= 0.5 * have:
        return
    keys = "[permeability] stokes_resolution" + (" or stokes_window_grains" if _windowed(cfg) else "")
    text = (f"the Stokes solve needs ~{need / 1e9:.3g} GB (estimate at [permeability] stokes_resolution = "
            f"{cfg['permeability']['stokes_resolution']:g}), this machine has {have / 1e9:.3g} GB")
    if need > have:
        raise InputError(f"{text}: lower {keys}, or set [permeability] stokes = false")
    log(f"warning: {text} (more than half): lower {keys} if the machine swaps")


def check_up_front(cfg: Config, cost: dict, log=print) -> None:
    """The study's cross-key checks that need the expected pack (Stokes window, Stokes memory with the
    cost model ``cost``), before any work: refuses what cannot run, shrinks a default window a small
    sample cannot hold (and says so)."""
    if not cfg["permeability"]["stokes"]:
        return
    sample = expected_sample(cfg)
    if _windowed(cfg):
        _check_window(cfg, sample, log)
    _check_memory(cfg, cost, sample, log)
