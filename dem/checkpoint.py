"""Checkpoints: the full Simulation state in one ``.npz`` (atomic write).

Saved: particles (x, v, ω, last forces/torques, radii, masses, inertia, material
ids, ``ids`` = input index of each particle), material, options, the neighbour list with all contact history (pairs,
overlaps, tangential springs, u_ch, bond state and forces, per-contact state,
last pair forces), the CSR order, wall contacts with history, walls with servo
state, the neighbour-build references (positions and wall positions at the last
build — this fixes the rebuild schedule), time bookkeeping and step counter.
Loading restores every array exactly, so ``run(2n)`` and
``run(n); save; load; run(n)`` give identical arrays (``np.array_equal``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from chemcompact_core.atomic import atomic_path
from chemcompact_core.errors import InputError, require

from .state import Material, PairStore, Particles, WallStore
from .walls import Walls

FORMAT = "chemcompact-dem-checkpoint"
VERSION = 1


def save(sim, path) -> Path:
    """Write ``sim`` to ``path`` atomically and return the path."""
    path = Path(path)
    d = {"format": np.array(FORMAT), "version": np.array(VERSION)}
    for k, a in sim.p.arrays().items():
        d["p_" + k] = a
    for k, a in sim.pairs.arrays().items():
        d["c_" + k] = a
    for k, a in sim.wc.arrays().items():
        d["wc_" + k] = a
    d.update(sim.walls.arrays())
    d.update(material=sim.mat.as_array(), params=sim.params, gravity=sim.gravity, fext=sim.fext, top_loaded=sim.top_loaded,
             top_weight=sim.top_weight,
             ids=sim.ids, csr_offs=sim.csr_offs, csr_entries=sim.csr_entries, woffs=sim.woffs, xref=sim.xref, wref=sim.wref,
             wforce=sim.wforce, wstiff=sim.wstiff, wcount=sim.wcount, ref_lo=sim._ref_lo, ref_hi=sim._ref_hi,
             scalars=np.array([sim._dt, sim.skin, sim.dt_safety, sim._time_base, sim.kref]),
             grown=np.array(sim._grown),
             counters=np.array([sim.nsteps, sim._steps_base, sim.n_rebuilds, sim.n_state,
                                int(sim.with_bonds), int(sim.mass_scaling), int(sim.serial)], dtype=np.int64),
             servo_vmax=np.array(np.nan if sim._servo_vmax is None else float(sim._servo_vmax)),
             vmax_user=np.full(sim.walls.n, np.nan) if getattr(sim, "_vmax_user", None) is None else sim._vmax_user)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, **d)
    return path


def load(path):
    """Rebuild a :class:`~dem.simulation.Simulation` from a checkpoint."""
    from .simulation import Simulation

    path = Path(path)
    require(path.exists(), f"checkpoint {path} does not exist: give the path of a file written by Simulation.save")
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is bad input
        raise InputError(f"{path} is not a DEM checkpoint ({exc.__class__.__name__}): give a file written by Simulation.save") from None
    with data:
        require("format" in data and str(data["format"]) == FORMAT,
                f"{path} is not a DEM checkpoint: give a file written by Simulation.save")
        v = int(data["version"])
        require(v == VERSION, f"{path} has checkpoint version {v}, this code reads {VERSION}: re-save it with this version")
        d = {k: data[k] for k in data.files}
    sim = Simulation.__new__(Simulation)
    sim.p = Particles(**{k[2:]: d[k].copy() for k in d if k.startswith("p_")})
    sim.pairs = PairStore(**{k[2:]: d[k].copy() for k in d if k.startswith("c_")})
    sim.wc = WallStore(**{k[3:]: d[k].copy() for k in d if k.startswith("wc_")})
    sim.walls = Walls.from_arrays(d)
    sim.mat = Material.from_array(d["material"])
    from .contact.kernel import pack_params

    sim.params = pack_params(sim.mat)  # derived from the material; older files lack the linear k_n slot
    require(np.array_equal(sim.params[:d["params"].size], d["params"]),
            f"{path} holds kernel parameters that differ from its material: re-save it with this code")
    sim.gravity = d["gravity"].copy()
    sim.fext = d["fext"].copy() if "fext" in d else np.zeros((sim.p.n, 3))   # older files: no applied force
    sim.top_loaded = d["top_loaded"].astype(np.int64) if "top_loaded" in d else np.zeros(0, np.int64)
    sim.top_weight = d["top_weight"].copy() if "top_weight" in d else np.zeros(0)
    sim.ids = d["ids"].copy() if "ids" in d else np.arange(sim.p.n, dtype=np.int64)
    sim.csr_offs = d["csr_offs"].copy()
    sim.csr_entries = d["csr_entries"].copy()
    sim.woffs = d["woffs"].copy()
    sim.xref = d["xref"].copy()
    sim.wref = d["wref"].copy()
    sim.wforce = d["wforce"].copy()
    sim.wstiff = d["wstiff"].copy()
    sim.wcount = d["wcount"].copy()
    sim._ref_lo = d["ref_lo"].copy()
    sim._ref_hi = d["ref_hi"].copy()
    sim._dt, sim.skin, sim.dt_safety, sim._time_base, sim.kref = (float(a) for a in d["scalars"])
    sim._grown = float(d["grown"]) if "grown" in d else 0.0     # radius growth since the last rebuild
    c = [int(a) for a in d["counters"]]
    sim.nsteps, sim._steps_base, sim.n_rebuilds, sim.n_state = c[:4]
    sim.with_bonds, sim.mass_scaling, sim.serial = bool(c[4]), bool(c[5]), bool(c[6])
    vm = float(d["servo_vmax"])
    sim._servo_vmax = None if np.isnan(vm) else vm
    sim._vmax_user = None if np.all(np.isnan(d["vmax_user"])) else d["vmax_user"].copy()
    from . import integrate as _int

    sim._chunk = np.zeros(min(_int.NCHUNK, sim.n))
    return sim
