"""Network vs. Stokes permeability on one stage snapshot: the cross-check's measurements.

* :func:`box_snapshot` -- a :class:`~porescale.snapshot.Snapshot` of grains in a box, with the
  exact porosity of the box;
* :func:`compare` -- one table row per snapshot: porosity, k_network (Stokes-calibrated, Eq. 28
  and hydraulic radius), k_avg (Eq. 31), k_Stokes per axis and the ratios k_network / k_Stokes;
* :func:`ratios` -- the ratios of one network model over many rows;
* :func:`lubrication_domains`, :func:`lubrication_permeability` -- a diagnostic network with
  lubrication (Reynolds) throats.

The compaction sequences these run on are made by the DEM in the application
(:mod:`chemcompact.crosscheck`); this module sees only snapshots (docs/crosscheck.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from chemcompact_core.errors import require
from chemcompact_core.region import Region
from chemcompact_core.region import porosity as region_porosity
from porescale.domains import facet_sections_2d, build_domains
from porescale.network import network_permeabilities, network_permeability
from porescale.snapshot import Snapshot
from porescale.stokes import converged_permeability, stokes_permeability

__all__ = ["AXES", "NET_TAGS", "box_snapshot", "compare", "lubrication_domains", "lubrication_permeability",
           "ratios"]

AXES = "xyz"


def _box_porosity(centers, radii, lo, hi) -> float:
    """Exact porosity of the grains in the box ``[lo, hi]`` (3-D volumes to 1e-3)."""
    return float(region_porosity(centers, radii, Region.box(lo, hi), rel_tol=1e-3))


def box_snapshot(centers, radii, lo, hi, *, stage=0, porosity=None, initial_radii=None,
                 loading_axis=None, hydraulic_factor=None, metadata=None) -> Snapshot:
    """Snapshot of grains in the box ``[lo, hi]`` (2-D hydraulic factor 0.9, 3-D 1.0), with the exact
    porosity of the box unless ``porosity`` is given; the loading axis defaults to the last one."""
    centers = np.asarray(centers, float)
    dim = centers.shape[1]
    if porosity is None:
        porosity = _box_porosity(centers, radii, lo, hi)
    return Snapshot(centers=centers, radii=np.asarray(radii, float), lo=np.asarray(lo, float),
                    hi=np.asarray(hi, float), loading_axis=dim - 1 if loading_axis is None else loading_axis,
                    stage=stage, porosity=float(porosity), initial_radii=initial_radii,
                    hydraulic_factor=hydraulic_factor, metadata=dict(metadata or {}))


#: the name :func:`box_snapshot` is also known by, for callers written against it
snapshot_of = box_snapshot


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
    row = {"stage": snap.stage, "n": snap.n, "dim": snap.dim, "porosity": snap.porosity,
           "porosity_h": _box_porosity(snap.centers, snap.hydraulic_radii, snap.lo, snap.hi),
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
    w_open, w3 = facet_sections_2d(pts, ev, snap.centers, rh)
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
    d = lubrication_domains(snap, dom)
    return network_permeability(axis=axis, model="hydraulic_radius", mu=mu, domains=d).k
