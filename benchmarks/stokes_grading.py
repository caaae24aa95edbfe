"""Where the unknowns of a 3-D Stokes window go, and what a mesh graded to the pore throats buys.

A 3-D DEM pack (Gaussian 180-250 µm, porosity ``--phi``, ``--n`` spheres in a box, seed ``--seed``;
``--pack FILE.npz`` reuses one with ``centers``, ``radii``, ``lo``, ``hi``), a cube window at its
centre holding ``--window`` grain centres (``porescale.stokes.box_window``, free-slip faces), flow
along x. For each size rule in ``--gradings`` (``porescale.poremesh.sizing.GRADINGS``) and each
resolution in ``--res`` (ascending, the levels of one refinement study): the mesh, its tets split by
region (:func:`regions`: near contacts, inlet/outlet, side faces, throats, grain surfaces, pore bodies), one
solve (``porescale.stokes.solve_job``), k, unknowns per window grain; then per rule the error
estimate of the finest k (``porescale.stokes.level_error``) and the Richardson k of the two finest.
One solve at a time. The last line printed is one JSON object.

    nice -n 5 .venv/bin/python benchmarks/stokes_grading.py --n 400 --seed 1 --window 100 \
        --res 1.4 1.75 2.1875 --gradings uniform film --dissipation
    nice -n 5 .venv/bin/python benchmarks/stokes_grading.py --window 150 --res 1.4 1.75 2.1875 --mesh-only

(the first: docs/stokes.md, "Graded 3-D size rules", 21 min on the shared 2-core machine at load 8-16).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

#: region radii [x r_med] of :func:`regions`
CONTACT_REACH = 0.3      # tets within this of a contact point (a grain pair with gap < 0.1 m, or a filler)
FACE_REACH = 0.3         # ... of a window face
SURFACE_REACH = 0.2      # ... of a grain surface


def regions(pm, r_med, velocity=None):
    """Tets of the pore mesh ``pm`` by region of their centroid, first match in the order: near
    contacts (within ``CONTACT_REACH`` of a contact point: a grain pair of gap below a tenth of the
    smaller radius, overlaps included, or a filler grain), the inlet and outlet faces, the side faces
    (``FACE_REACH``), throats
    (within ``THROAT_REACH r_t`` of a throat of :func:`porescale.poremesh.sizing.find_throats`),
    grain surfaces (``SURFACE_REACH``), pore bodies (the rest). Returns name -> dict(tets, volume
    share, median edge [x r_med]; with the vertex ``velocity`` (n, 3) of a solve on ``pm`` also the
    region's share of the viscous dissipation of its piecewise-linear interpolant)."""
    from scipy.spatial import cKDTree

    from porescale.poremesh import sizing

    X = pm.points.T / r_med
    T = pm.cells.T
    P = X[T]
    cen = P.mean(axis=1)
    vol = np.abs(np.einsum("ij,ij->i", P[:, 1] - P[:, 0], np.cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 0]))) / 6
    lo, hi = pm.lo / r_med, pm.hi / r_med
    C, R = pm.grains[0] / r_med, pm.grains[1] / r_med
    n_fill = int(pm.stats.get("n_fillers", 0))
    tree = cKDTree(C)
    pairs = tree.query_pairs(2 * R.max() * 1.1, output_type="ndarray")
    ci, cj = C[pairs[:, 0]], C[pairs[:, 1]]
    d = np.linalg.norm(cj - ci, axis=1)
    gap = d - R[pairs[:, 0]] - R[pairs[:, 1]]
    near = gap < 0.1 * np.minimum(R[pairs[:, 0]], R[pairs[:, 1]])
    u = (cj - ci)[near] / d[near, None]
    cpts = ci[near] + u * (R[pairs[near, 0]] + 0.5 * gap[near])[:, None]
    if n_fill:
        cpts = np.vstack([cpts, C[len(C) - n_fill:]])
    d_contact = cKDTree(cpts).query(cen)[0] if len(cpts) else np.full(len(cen), np.inf)
    d_faces = np.minimum(cen - lo, hi - cen)
    ax = pm.axis if pm.axis is not None else 0
    d_io = d_faces[:, ax]
    d_side = np.min(np.delete(d_faces, ax, axis=1), axis=1)
    tp, rt = sizing.find_throats(C, R, lo, hi)
    if len(rt):
        dt, it = cKDTree(tp).query(cen, k=min(4, len(rt)))
        dt, it = dt.reshape(len(cen), -1), it.reshape(len(cen), -1)
        in_throat = np.any(dt < sizing.THROAT_REACH * rt[it], axis=1)
    else:
        in_throat = np.zeros(len(cen), bool)
    dg, ig = tree.query(cen)
    d_surf = dg - R[ig]
    name = np.full(len(cen), "pore bodies", dtype=object)
    name[d_surf < SURFACE_REACH] = "grain surfaces"
    name[in_throat] = "throats"
    name[d_side < FACE_REACH] = "side faces"
    name[d_io < FACE_REACH] = "inlet/outlet"
    name[d_contact < CONTACT_REACH] = "near contacts"
    edge = np.cbrt(6 * np.sqrt(2) * vol)
    diss = None
    if velocity is not None:
        M = np.transpose(P[:, 1:] - P[:, :1], (0, 2, 1))            # columns: edges from vertex 0
        V = np.asarray(velocity)[T]
        dU = V[:, 1:] - V[:, :1]                                   # (m, 3 edges, 3 components)
        G = np.linalg.solve(np.transpose(M, (0, 2, 1)), dU)         # grad: G[e, i, c] = d u_c / d x_i
        S = G + np.transpose(G, (0, 2, 1))
        diss = 0.5 * np.sum(S * S, axis=(1, 2)) * vol
    out = {}
    for n in ("near contacts", "inlet/outlet", "side faces", "throats", "grain surfaces", "pore bodies"):
        s = name == n
        out[n] = dict(tets=int(s.sum()), tet_share=float(s.mean()), volume_share=float(vol[s].sum() / vol.sum()),
                      median_edge=float(np.median(edge[s])) if s.any() else float("nan"))
        if diss is not None:
            out[n]["dissipation_share"] = float(diss[s].sum() / diss.sum())
    return out


def load_pack(a):
    """The pack: ``--pack`` or generated (and cached there when ``--pack`` names a missing file)."""
    if a.pack and os.path.exists(a.pack):
        z = np.load(a.pack)
        return z["centers"], z["radii"], z["lo"], z["hi"]
    from dem.packing import generate_pack
    from dem.psd import Gaussian
    p = generate_pack(Gaussian.from_diameters(180e-6, 250e-6), a.phi, dim=3, n=a.n, seed=a.seed)
    if a.pack:
        np.savez(a.pack, centers=p.centers, radii=p.radii, lo=p.lo, hi=p.hi)
    return p.centers, p.radii, p.lo, p.hi


def level(snap, window, n_win, r_med, r, g, a) -> dict:
    """One level: the mesh at resolution ``r`` with size rule ``g``, its regions and (unless
    ``--mesh-only``) its solve."""
    from porescale.poremesh import build_pore_mesh
    from porescale.stokes.permeability import mesh_job, solve_job

    args, kw = mesh_job(snap, 0, r, side_bc="free-slip", window=window)
    t0 = time.perf_counter()
    pm = build_pore_mesh(*args, grading=g, **kw)
    t_mesh = time.perf_counter() - t0
    row = dict(resolution=r, n_cells=pm.stats["n_cells"], n_nodes=pm.stats["n_nodes"], t_mesh=t_mesh,
               n_fillers=pm.stats.get("n_fillers", 0), n_necks=pm.stats.get("n_necks", 0),
               n_throats=pm.stats.get("n_throats", 0), min_quality=pm.stats.get("min_quality"))
    res = None
    if not a.mesh_only:
        res = solve_job(snap, pm, 0, t0, keep_fields=a.dissipation)
        row.update(k=res.k, n_unknowns=res.n_unknowns, unknowns_per_grain=res.n_unknowns / n_win,
                   wall=res.wall_time, solver=res.solver,
                   peak_rss_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6)
    row["regions"] = reg = regions(pm, r_med, res.velocity if (res is not None and a.dissipation) else None)
    shares = ", ".join(f"{k} {100 * v['tet_share']:.0f} % of tets, {100 * v['volume_share']:.0f} % of volume"
                       + (f" (dissipation {100 * v['dissipation_share']:.1f} %)" if "dissipation_share" in v else "")
                       for k, v in reg.items())
    print(f"{g} {r:.4g}: {pm.stats['n_cells']} tets ({shares}), mesh {t_mesh:.1f} s", flush=True)
    if res is not None:
        print(f"{g} {r:.4g}: k = {res.k:.5e} m², {res.n_unknowns} unknowns ({res.n_unknowns / n_win:.0f} per grain), "
              f"{res.wall_time:.1f} s", flush=True)
    return row


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=400, help="spheres of the DEM pack")
    ap.add_argument("--phi", type=float, default=0.36, help="porosity of the DEM pack")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--pack", default="", help="npz of the pack (read if it exists, else written)")
    ap.add_argument("--window", type=int, default=150, help="grain centres in the cube window")
    ap.add_argument("--res", type=float, nargs="+", default=[1.4, 1.75], help="resolutions, ascending")
    ap.add_argument("--gradings", nargs="+", default=["uniform", "film"])
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                    help="porescale.poremesh.sizing settings, e.g. THROAT_ELEMENTS=0.6 FILM_SIZE=0.25")
    ap.add_argument("--dissipation", action="store_true", help="each region's share of the dissipation")
    ap.add_argument("--mesh-only", action="store_true", help="regions and unknowns only, no solve")
    a = ap.parse_args(argv)

    from porescale.poremesh import sizing
    from porescale.snapshot import Snapshot
    from porescale.stokes import box_window, level_error

    for item in a.set:
        name, value = item.split("=")
        if not hasattr(sizing, name):
            raise SystemExit(f"porescale.poremesh.sizing has no setting {name}")
        setattr(sizing, name, float(value))
    centers, radii, lo, hi = load_pack(a)
    snap = Snapshot(centers, radii, lo, hi, loading_axis=2, shape="box")
    window = box_window(snap, a.window)
    n_win = int(np.count_nonzero(np.all((centers >= window[0]) & (centers <= window[1]), axis=1)))
    r_med = float(np.median(radii))
    print(f"pack: {len(radii)} spheres; window {n_win} grain centres, side "
          f"{(window[1] - window[0])[0] / r_med:.3g} r_med", flush=True)
    names = ("THROAT_ELEMENTS", "THROAT_REACH", "GRADE_DIST", "GRADED_SURFACE", "BODY_SIZE", "FILM_SIZE")
    out = {"n_pack": len(radii), "window_grains": n_win, "resolutions": a.res,
           "settings": {n: getattr(sizing, n) for n in names}, "gradings": {}}
    levels = {g: [] for g in a.gradings}
    for r in a.res:                      # levels outer: a run cut short still compares the rules
        for g in a.gradings:
            levels[g].append(level(snap, window, n_win, r_med, r, g, a))
    for g in a.gradings:
        rec = {"levels": levels[g]}
        if not a.mesh_only and len(a.res) >= 2:
            ks = [lv["k"] for lv in levels[g]]
            q = a.res[-1] / a.res[-2]
            rec.update(k_error=level_error(a.res, ks), k_richardson=ks[-1] + (ks[-1] - ks[-2]) / (q * q - 1),
                       changes=[ks[i + 1] / ks[i] - 1 for i in range(len(ks) - 1)])
            print(f"{g}: k = {ks[-1]:.5e} m² ± {100 * rec['k_error']:.2f} % (Richardson {rec['k_richardson']:.5e}); "
                  f"{rec['levels'][-1]['unknowns_per_grain']:.0f} unknowns per grain at the finest", flush=True)
        out["gradings"][g] = rec
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
