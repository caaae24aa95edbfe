"""Network vs. Stokes permeability cross-check on packs made by the DEM (GitHub issue 4).

Helpers shared by ``tests/test_crosscheck.py`` and ``benchmarks/crosscheck.py``
(docs/crosscheck.md):

* :func:`dem_pack` -- a 2-D/3-D pack from :func:`dem.packing.generate_pack`;
* :func:`oedometric_sequence` -- compaction stages made by the DEM engine
  (:class:`dem.simulation.Simulation`): lateral walls and the bottom fixed, the top
  wall servoed to increasing effective stress, relaxed to equilibrium at each step
  (uniaxial strain: the pore geometry becomes anisotropic, contacts along the
  loading axis overlap most, Zheng & Elsworth 2012 sec. 4.4, Fig. 16);
* :func:`chemical_sequence` -- stages of pressure-solution compaction
  (:func:`dem.compaction.compact`, Eq. 3-25) at a held stress;
* :func:`compare` -- one table row per snapshot: porosity, k_network (Eq. 28 and
  hydraulic radius), k_avg (Eq. 31), k_Stokes per axis and the ratios
  k_network / k_Stokes.

Only this module imports both :mod:`dem` and :mod:`porescale`; it passes
:class:`porescale.snapshot.Snapshot` objects between them, as the pipeline does.
"""

from __future__ import annotations

import math
import time

import numpy as np

from chemcompact_core.errors import require
from porescale.snapshot import Snapshot

AXES = "xyz"
#: Soft contact modulus so that a few tens of MPa give percent-level strains in a
#: test-sized pack (the DEM's quartz value 1e10 Pa needs ~10x the stress for the same
#: overlaps; the pore geometry only depends on the overlaps, not on E_c).
SOFT_MATERIAL = {"E_c": 1.0e9, "friction": 0.3, "local_damping": 0.7}


def dem_pack(n: int = 60, porosity: float = 0.2, seed: int = 0, psd: str = "gaussian",
             r_lo: float = 80e-6, r_hi: float = 160e-6, dim: int = 2, aspect: float = 1.0):
    """Pack of ``n`` grains at ``porosity`` by :func:`dem.packing.generate_pack` (radius expansion)."""
    from dem.packing import generate_pack
    from dem.psd import make_distribution

    if psd == "uniform":
        dist = make_distribution("uniform", r=0.5 * (r_lo + r_hi))
    elif psd == "bimodal":
        dist = make_distribution("bimodal", r_small=r_lo, r_large=r_hi, small_fraction=0.3)
    else:
        dist = make_distribution(psd, r_lo=r_lo, r_hi=r_hi)
    return generate_pack(dist, porosity, dim=dim, n=n, seed=seed, aspect=aspect)


def snapshot_of(centers, radii, lo, hi, *, stage=0, porosity=None, initial_radii=None,
                loading_axis=None, hydraulic_factor=None, metadata=None) -> Snapshot:
    """Snapshot (2-D hydraulic factor 0.9, 3-D 1.0) with the exact porosity of the box."""
    from dem.measure import porosity as measure

    centers = np.asarray(centers, float)
    dim = centers.shape[1]
    if porosity is None:
        porosity = float(measure(centers, radii, lo, hi, rel_tol=1e-3))
    return Snapshot(centers=centers, radii=np.asarray(radii, float), lo=np.asarray(lo, float),
                    hi=np.asarray(hi, float), loading_axis=dim - 1 if loading_axis is None else loading_axis,
                    stage=stage, porosity=float(porosity), initial_radii=initial_radii,
                    hydraulic_factor=hydraulic_factor, metadata=dict(metadata or {}))


def oedometric_sequence(pack, stresses=(1e6, 2e7, 5e7, 1e8), material=None, tol: float = 1e-3,
                        max_steps: int = 400_000) -> list[Snapshot]:
    """Compaction stages of ``pack`` by the DEM: uniaxial-strain loading at each stress [Pa].

    The top wall of the last axis is servoed (``Simulation.set_loading("oedometric")``),
    the other walls are held; each stage is relaxed to equilibrium (unbalanced ratio
    < ``tol``, stress within 0.5 %) and exported with the walls' box as sample bounds.
    Stage 0 is the generated pack as it is.
    """
    from dem.simulation import Simulation
    from dem.state import Material
    from dem.walls import Walls

    require(len(stresses) >= 1 and all(s > 0 for s in stresses),
            f"stresses {list(stresses)} must be positive: give increasing effective stresses in Pa")
    mat = Material(**(material or SOFT_MATERIAL))
    r0 = pack.radii.copy()
    sim = Simulation((pack.centers.copy(), pack.radii.copy()), Walls.box(pack.lo, pack.hi), mat)
    sim.set_strain_reference()
    snaps = [snapshot_of(pack.centers, pack.radii, pack.lo, pack.hi, stage=0, initial_radii=r0,
                         metadata={"stress_Pa": 0.0, "strain_axial": 0.0, "strain_vol": 0.0})]
    for k, s in enumerate(stresses, start=1):
        sim.set_loading("oedometric", float(s))
        t0 = time.perf_counter()
        res = sim.relax(tol=tol, stress_tol=5e-3, max_steps=max_steps)
        lo, hi = sim.box()
        eps = sim.strain()
        snaps.append(snapshot_of(sim.positions.copy(), sim.radii.copy(), lo.copy(), hi.copy(), stage=k,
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
    from dem.compaction import CompactionSettings, compact
    from dem.simulation import Simulation
    from dem.state import Material
    from dem.walls import Walls

    mat = Material(**(material or {"friction": 0.5}))
    sim = Simulation((pack.centers.copy(), pack.radii.copy()), Walls.box(pack.lo, pack.hi), mat, n_contact_state=2)
    r0 = pack.radii.copy()
    snaps = []

    def on_stage(k, t, sm, chem):
        lo, hi = sm.box()
        eps = sm.strain()
        snaps.append(snapshot_of(sm.positions.copy(), sm.radii.copy(), lo.copy(), hi.copy(), stage=len(snaps),
                                 initial_radii=r0,
                                 metadata={"time_s": float(t), "stress_Pa": float(stress),
                                           "strain_axial": float(eps[-1]), "strain_vol": float(1 - np.prod(1 - eps))}))

    kw = {"frac_overlap": 0.1, "frac_stress": 0.05}
    kw.update(settings)
    s = CompactionSettings(temperature=temperature, stress=stress, stage_times=tuple(stage_times), t_end=t_end,
                           loading=loading, **kw)
    compact(sim, None, s, on_stage=on_stage)
    return snaps


NET_TAGS = (("calibrated", "cal"), ("eq28", "eq28"), ("hydraulic_radius", "hr"))


def compare(snap: Snapshot, resolution: float = 1.5, stokes: bool = True, mu: float = 1e-3,
            converge: bool = False, side_bc: str = "free-slip", axes=None) -> dict:
    """One cross-check row: porosity, network (calibrated, Eq. 28, hydraulic radius), Eq. 31, Stokes, ratios.

    Keys: ``k_cal_<ax>``, ``k_eq28_<ax>``, ``k_hr_<ax>``, ``k_stokes_<ax>`` [m^2], ``k_avg_eq31``,
    ``ratio_cal_<ax>`` / ``ratio_eq28_<ax>`` / ``ratio_hr_<ax>`` (network / Stokes, NaN when Stokes is 0),
    ``porosity`` (DEM radii), ``porosity_h`` (hydraulic radii, what the flow sees), and
    ``hydraulic_factor`` and wall times. ``converge=True`` uses
    :func:`porescale.stokes.converged_permeability` from ``resolution`` (Richardson-extrapolated
    k, its relative error estimate in ``stokes_k_error_<ax>``).
    """
    from dem.measure import porosity as measure
    from porescale.domains import build_domains
    from porescale.network import network_permeabilities

    row = {"stage": snap.stage, "n": snap.n, "dim": snap.dim, "porosity": snap.porosity,
           "porosity_h": float(measure(snap.centers, snap.hydraulic_radii, snap.lo, snap.hi, rel_tol=1e-3)),
           "loading_axis": snap.loading_axis, "hydraulic_factor": snap.hydraulic_factor, "side_bc": side_bc}
    row.update({k: v for k, v in snap.metadata.items() if isinstance(v, (int, float))})
    t0 = time.perf_counter()
    dom = build_domains(snap)
    net = network_permeabilities(domains=dom, models=tuple(m for m, _ in NET_TAGS), mu=mu, side_bc=side_bc)
    row["t_network_s"] = time.perf_counter() - t0
    row["k_avg_eq31"] = net["eq28"][0].k_avg_eq31
    for a in range(snap.dim):
        for m, tag in NET_TAGS:
            row[f"k_{tag}_{AXES[a]}"] = net[m][a].k
    if stokes:
        from porescale.stokes import converged_permeability, stokes_permeability

        t0 = time.perf_counter()
        for a in (range(snap.dim) if axes is None else axes):
            if converge:
                c = converged_permeability(snap, a, start_resolution=resolution, mu=mu, side_bc=side_bc)
                k, nu = c["k"], c["n_unknowns"][-1]
                row[f"stokes_levels_{AXES[a]}"] = len(c["k_levels"])
                row[f"stokes_conv_change_{AXES[a]}"] = (abs(c["k_levels"][-1] - c["k_levels"][-2]) / c["k"]
                                                       if len(c["k_levels"]) >= 2 and c["k"] > 0 else 0.0)
                row[f"stokes_k_error_{AXES[a]}"] = c["k_error"]
            else:
                r = stokes_permeability(snap, a, resolution=resolution, mu=mu, keep_fields=False, side_bc=side_bc)
                k, nu = r.k, r.n_unknowns
            row[f"k_stokes_{AXES[a]}"] = k
            row[f"stokes_unknowns_{AXES[a]}"] = nu
            for _, tag in NET_TAGS:
                row[f"ratio_{tag}_{AXES[a]}"] = row[f"k_{tag}_{AXES[a]}"] / k if k > 0 else math.nan
        row["t_stokes_s"] = time.perf_counter() - t0
    return row


def ratios(rows, tag: str) -> np.ndarray:
    """All finite k_network/k_Stokes ratios of model ``tag`` ("cal", "eq28" or "hr") in ``rows``."""
    out = [v for r in rows for k, v in r.items() if k.startswith(f"ratio_{tag}_") and np.isfinite(v)]
    return np.asarray(out, float)


# ----------------------------------------------------------------------------- diagnosis
def lubrication_domains(snap: Snapshot, dom=None):
    """2-D domains whose ``hyd_coeff`` gives lubrication (Reynolds) throat conductances.

    Diagnostic for docs/crosscheck.md, not a model of the paper. The
    ``hydraulic_radius`` model treats a throat of minimum aperture ``w`` as a slit
    of that aperture over the whole centroid distance ``L`` (``g = w^3 t / 12 mu L``).
    Between two disks the aperture opens as ``h(x) = w + x^2 / (2 R_eff)``
    (``R_eff = r_i r_j / (r_i + r_j)``, a disk and a wall: ``R_eff = r``), and
    lubrication theory integrates ``12 mu q / (t h^3)`` along the channel:
    ``dp = 12 mu q / t * (3 pi / 8) sqrt(2 R_eff) w^(-5/2)``, i.e.
    ``g = t w^(5/2) / (4.5 pi mu sqrt(2 R_eff))``. Facets between two wall points
    (no curvature) keep the slit value. The returned domains are a copy of ``dom``
    with ``hyd_coeff = g mu L`` so that ``network_permeability(model="hydraulic_radius")``
    solves the same network with lubrication throats (pore-body resistance still 0).
    """
    from dataclasses import replace

    from porescale.domains import _facet_sections_2d, build_domains

    require(snap.dim == 2, "lubrication_domains is 2-D only: give a 2-D snapshot")
    dom = dom if dom is not None else build_domains(snap)
    simp, sdom, pts, ng = dom.simplices, dom.simplex_domain, dom.points, dom.n_grains
    rh = snap.hydraulic_radii
    rv = np.concatenate([rh[dom.grain_index], np.zeros(len(pts) - ng)])
    edges = np.sort(np.concatenate([simp[:, [1, 2]], simp[:, [0, 2]], simp[:, [0, 1]]]), axis=1)
    owner = np.tile(np.arange(len(simp)), 3)
    uniq, inv, cnt = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    order = np.argsort(inv, kind="stable")
    inv_s, own_s = inv[order], owner[order]
    first = np.r_[True, inv_s[1:] != inv_s[:-1]]
    starts = np.flatnonzero(first)
    twice = cnt[inv_s[starts]] == 2
    e_id = inv_s[starts][twice]
    s_a = own_s[starts][twice]
    s_b = own_s[np.minimum(starts + 1, len(own_s) - 1)][twice]
    da, db = sdom[s_a], sdom[s_b]
    m = da != db
    e_id, da, db = e_id[m], da[m], db[m]
    ev = uniq[e_id]
    w_open, w3 = _facet_sections_2d(pts, ev, snap.centers, rh)
    w = np.cbrt(w3)  # one gap per facet (exact when only the two end grains cross it)
    ra, rb = rv[ev[:, 0]], rv[ev[:, 1]]
    reff = np.where((ra > 0) & (rb > 0), ra * rb / np.maximum(ra + rb, 1e-300), np.maximum(ra, rb))
    t = dom.thickness
    key = np.column_stack([np.minimum(da, db), np.maximum(da, db)])
    # map each facet to its path in dom.pair
    pid = {tuple(p): i for i, p in enumerate(dom.pair.tolist())}
    path = np.array([pid[(int(a), int(b))] for a, b in key], np.int64)
    L = dom.length[path]
    g_lub = np.where(reff > 0, t * w ** 2.5 / (4.5 * np.pi * np.sqrt(2.0 * np.maximum(reff, 1e-300))),
                     w3 * t / (12.0 * L))   # [m^3 / (s Pa)] * mu
    g_lub = np.where(w_open > 0, g_lub, 0.0)
    coeff = np.bincount(path, g_lub * L, dom.n_paths)
    return replace(dom, hyd_coeff=coeff, cache={})


def lubrication_permeability(snap: Snapshot, axis: int, mu: float = 1e-3, dom=None) -> float:
    """Network permeability with lubrication throats (see :func:`lubrication_domains`) [m^2]."""
    from porescale.network import network_permeability

    d = lubrication_domains(snap, dom)
    return network_permeability(axis=axis, model="hydraulic_radius", mu=mu, domains=d).k
