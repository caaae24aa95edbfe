"""Compaction sequences made by the DEM for the network vs. Stokes cross-check (docs/crosscheck.md).

Used by ``tests/test_crosscheck.py`` and ``benchmarks/crosscheck.py``:

* :func:`dem_pack` -- a 2-D/3-D pack from :func:`dem.packing.generate_pack`;
* :func:`oedometric_sequence` -- compaction stages made by the DEM engine
  (:class:`dem.simulation.Simulation`): lateral walls and the bottom fixed, the top
  wall servoed to increasing effective stress, relaxed to equilibrium at each step
  (uniaxial strain: the pore geometry becomes anisotropic, contacts along the
  loading axis overlap most, Zheng & Elsworth 2012 sec. 4.4, Fig. 16);
* :func:`chemical_sequence` -- stages of pressure-solution compaction
  (:func:`dem.compaction.compact`, Eq. 3-25) at a held stress.

Each stage is a :class:`porescale.snapshot.Snapshot` (:func:`porescale.crosscheck.box_snapshot`),
the only thing the measurements of :mod:`porescale.crosscheck` (:func:`compare`, :func:`ratios`,
the lubrication diagnostic) see; they are re-exported here, so one import serves a cross-check.
"""

from __future__ import annotations

import time

import numpy as np

from chemcompact_core.errors import require
from dem.compaction import CompactionSettings, compact
from dem.packing import generate_pack
from dem.psd import make_distribution
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls
from porescale.crosscheck import (
    AXES,
    NET_TAGS,
    box_snapshot,
    compare,
    lubrication_domains,
    lubrication_permeability,
    ratios,
)
from porescale.snapshot import Snapshot

__all__ = ["SOFT_MATERIAL", "chemical_sequence", "dem_pack", "oedometric_sequence",
           # the measurements of porescale.crosscheck
           "AXES", "NET_TAGS", "box_snapshot", "compare", "lubrication_domains", "lubrication_permeability",
           "ratios"]


#: Soft contact modulus so that a few tens of MPa give percent-level strains in a
#: test-sized pack (the DEM's quartz value 1e10 Pa needs ~10x the stress for the same
#: overlaps; the pore geometry only depends on the overlaps, not on E_c).
SOFT_MATERIAL = {"E_c": 1.0e9, "friction": 0.3, "local_damping": 0.7}


def dem_pack(n: int = 60, porosity: float = 0.2, seed: int = 0, psd: str = "gaussian",
             r_lo: float = 80e-6, r_hi: float = 160e-6, dim: int = 2, aspect: float = 1.0):
    """Pack of ``n`` grains at ``porosity`` by :func:`dem.packing.generate_pack` (radius expansion)."""
    if psd == "uniform":
        dist = make_distribution("uniform", r=0.5 * (r_lo + r_hi))
    elif psd == "bimodal":
        dist = make_distribution("bimodal", r_small=r_lo, r_large=r_hi, small_fraction=0.3)
    else:
        dist = make_distribution(psd, r_lo=r_lo, r_hi=r_hi)
    return generate_pack(dist, porosity, dim=dim, n=n, seed=seed, aspect=aspect)


def oedometric_sequence(pack, stresses=(1e6, 2e7, 5e7, 1e8), material=None, tol: float = 1e-3,
                        max_steps: int = 400_000) -> list[Snapshot]:
    """Compaction stages of ``pack`` by the DEM: uniaxial-strain loading at each stress [Pa].

    The top wall of the last axis is servoed (``Simulation.set_loading("oedometric")``),
    the other walls are held; each stage is relaxed to equilibrium (unbalanced ratio
    < ``tol``, stress within 0.5 %) and exported with the walls' box as sample bounds.
    Stage 0 is the generated pack as it is.
    """
    require(len(stresses) >= 1 and all(s > 0 for s in stresses),
            f"stresses {list(stresses)} must be positive: give increasing effective stresses in Pa")
    mat = Material(**(material or SOFT_MATERIAL))
    r0 = pack.radii.copy()
    sim = Simulation((pack.centers.copy(), pack.radii.copy()), Walls.box(pack.lo, pack.hi), mat)
    sim.set_strain_reference()
    snaps = [box_snapshot(pack.centers, pack.radii, pack.lo, pack.hi, stage=0, initial_radii=r0,
                          metadata={"stress_Pa": 0.0, "strain_axial": 0.0, "strain_vol": 0.0})]
    for k, s in enumerate(stresses, start=1):
        sim.set_loading("oedometric", float(s))
        t0 = time.perf_counter()
        res = sim.relax(tol=tol, stress_tol=5e-3, max_steps=max_steps)
        lo, hi = sim.box()
        eps = sim.strain()
        snaps.append(box_snapshot(sim.positions.copy(), sim.radii.copy(), lo.copy(), hi.copy(), stage=k,
                                  initial_radii=r0,
                                  metadata={"stress_Pa": float(s), "strain_axial": float(eps[-1]),
                                            "strain_vol": float(1 - np.prod(1 - eps)), "relax_steps": res.steps,
                                            "relax_s": time.perf_counter() - t0}))
    return snaps


def chemical_sequence(pack, stress: float = 20e6, temperature: float = 573.15, stage_times=(1e7,),
                      t_end: float = 1e8, loading: str = "oedometric", material=None, **settings) -> list[Snapshot]:
    """Compaction stages of ``pack`` by pressure solution (:func:`dem.compaction.compact`).

    The driver loads the pack mechanically (``loading``, default uniaxial strain at
    ``stress``), then dissolves contacts and reprecipitates on the grains (Eq. 3-25) at
    ``temperature`` in an open system; a Snapshot is taken at t = 0 (after loading), at each
    of ``stage_times`` and at the end (``t_end`` or arrest). ``settings`` go to
    :class:`dem.compaction.CompactionSettings` (default ``frac_overlap=0.1, frac_stress=0.05``,
    the step fractions of tests/test_compaction.py).
    """
    mat = Material(**(material or {"friction": 0.5}))
    sim = Simulation((pack.centers.copy(), pack.radii.copy()), Walls.box(pack.lo, pack.hi), mat, contact_state=("chemistry",))
    r0 = pack.radii.copy()
    snaps = []

    def on_stage(k, t, sm, chem):
        lo, hi = sm.box()
        eps = sm.strain()
        snaps.append(box_snapshot(sm.positions.copy(), sm.radii.copy(), lo.copy(), hi.copy(), stage=len(snaps),
                                  initial_radii=r0,
                                  metadata={"time_s": float(t), "stress_Pa": float(stress),
                                            "strain_axial": float(eps[-1]), "strain_vol": float(1 - np.prod(1 - eps))}))

    kw = {"frac_overlap": 0.1, "frac_stress": 0.05}
    kw.update(settings)
    s = CompactionSettings(temperature=temperature, stress=stress, stage_times=tuple(stage_times), t_end=t_end,
                           loading=loading, **kw)
    compact(sim, s, on_stage=on_stage)
    return snaps
