"""Timing of the exact pack-geometry kernels (chemcompact_core.geometry).

Cases: the 2-D union-area measure of the compaction (the porosity and growth measure, at fixed
centres inside the walls) on 500 / 2,000 / 8,000-disk packs of benchmarks/compaction.py's size
distribution, per call with the sweep in x, the cell grid and the prepared search (same bits, checked);
2-D union area in 1e5 Delaunay triangles, 2-D 1e4-disk rectangle porosity, 3-D 1e3-sphere box
porosity (rel_tol 1e-3), cylinder, and Delaunay tetrahedra. ``--union-only``: the first case only.
First calls (Numba compilation / cache load) are done before timing. Times are the best of repeated
calls, wall and CPU (the CPU time of the calling thread: on a shared machine the wall time of a call
longer than a scheduler slice includes other processes' turns).
Last line: one JSON object.
"""

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import Delaunay

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from chemcompact_core import geometry as G
from chemcompact_core.geometry.prepared2d import PreparedRectUnion, prepare_pairs
from chemcompact_core.geometry.union2d import SEARCH_GRID, SEARCH_SWEEP, union_area_search


def _pack2d(n, rng):
    L = math.sqrt(n) * 2.0e-4  # spacing ~ 2e-4 m, radii ~1.1e-4 m: overlapping sand-like pack
    g = int(math.ceil(math.sqrt(n)))
    ij = np.array([(i, j) for i in range(g) for j in range(g)][:n], float)
    c = (ij + 0.2 * rng.standard_normal(ij.shape)) * (L / g)
    r = 1.1e-4 * (1 + 0.1 * rng.standard_normal(n)).clip(0.5)
    return c, r, L


def _pack3d(n, rng):
    g = int(round(n ** (1 / 3)))
    ijk = np.array([(i, j, k) for i in range(g) for j in range(g) for k in range(g)], float)
    c = (ijk + 0.15 * rng.standard_normal(ijk.shape)) * 2.0e-4
    r = 1.15e-4 * (1 + 0.1 * rng.standard_normal(len(c))).clip(0.5)
    return c, r, g * 2.0e-4


def timed(f, *a, **k):
    t = time.perf_counter()
    out = f(*a, **k)
    return out, time.perf_counter() - t


def best_of(f, reps):
    """(value, best wall s, best thread-CPU s) of ``reps`` calls of f()."""
    wall, cpu = math.inf, math.inf
    for _ in range(reps):
        t, c = time.perf_counter(), time.thread_time()
        out = f()
        cpu = min(cpu, time.thread_time() - c)
        wall = min(wall, time.perf_counter() - t)
    return out, wall, cpu


def _compaction_pack(n):
    """A pack of benchmarks/compaction.py's 2-D case: Gaussian 160-320 µm diameters, porosity 0.20."""
    from dem.packing import generate_pack
    from dem.psd import distribution_from_diameters

    pk = generate_pack(distribution_from_diameters("gaussian", d_lo=160e-6, d_hi=320e-6), 0.20, dim=2, n=n, seed=1)
    return pk.centers, pk.radii, pk.lo, pk.hi


def union_measure(res, sizes=(500, 2000, 8000), grow=1.05):
    """Per-call time of the compaction's union-area measure: sweep, grid, prepared (reuse) and the
    preparation, on packs whose radii are scaled by ``grow`` (the generated packs barely touch;
    × 1.05 gives ~4 overlaps per disk, a compacted pack's)."""
    rows = []
    for n in sizes:
        c, r0, lo, hi = _compaction_pack(n)
        r = r0 * grow
        o = 0.5 * (lo + hi)
        x, y = np.ascontiguousarray(c[:, 0] - o[0]), np.ascontiguousarray(c[:, 1] - o[1])
        qx, qy = np.array([lo[0], hi[0], hi[0], lo[0]]) - o[0], np.array([lo[1], lo[1], hi[1], hi[1]]) - o[1]
        reps = max(5, 40000 // n)
        sweep = lambda: union_area_search(x, y, r, qx, qy, False, 0.0, 0.0, 0.0, SEARCH_SWEEP)
        grid = lambda: union_area_search(x, y, r, qx, qy, False, 0.0, 0.0, 0.0, SEARCH_GRID)
        fresh = G.union_area_in_rect_at(c, lo, hi)
        prep = PreparedRectUnion(c, lo, hi)
        r2 = r * (1 + 1e-5)   # a growth iteration's radii: the prepared search is reused
        same = sweep() == grid() == fresh(r) == prep(r) and prep(r2) == fresh(r2) and prep.builds == 1
        _, ws, cs = best_of(sweep, reps)
        _, wg, cg = best_of(grid, reps)
        _, wp, cp = best_of(lambda: prep(r), reps)
        _, wf, cf = best_of(lambda: fresh(r), reps)
        _, wb, cb = best_of(lambda: prepare_pairs(x, y, r, prep.margin * float(r.max())), reps)
        deg = prepare_pairs(x, y, r, 0.0)[0]
        row = {"n": n, "pairs_per_disk": round(float(deg[-1]) / n, 2), "same_bits": bool(same),
               "sweep_ms": round(1e3 * cs, 3), "grid_ms": round(1e3 * cg, 3), "prepared_ms": round(1e3 * cp, 3),
               "prepare_ms": round(1e3 * cb, 3), "rect_at_ms": round(1e3 * cf, 3), "sweep_wall_ms": round(1e3 * ws, 3),
               "grid_wall_ms": round(1e3 * wg, 3), "prepared_wall_ms": round(1e3 * wp, 3),
               "prepare_wall_ms": round(1e3 * wb, 3)}
        rows.append(row)
        print(f"2-D union measure, {n} disks ({row['pairs_per_disk']} overlaps per disk): sweep {1e3 * cs:.2f} ms, "
              f"grid {1e3 * cg:.2f} ms ({cs / cg:.1f}x), prepared {1e3 * cp:.2f} ms ({cs / cp:.1f}x) + "
              f"{1e3 * cb:.2f} ms to prepare; union_area_in_rect_at {1e3 * cf:.2f} ms; CPU per call (wall {1e3 * ws:.2f} / {1e3 * wg:.2f} / {1e3 * wp:.2f} ms); "
              f"same bits: {same}", flush=True)
    res["union2d"] = rows
    res["union2d_grow"] = grow


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--union-only", action="store_true", help="only the 2-D union-area measure")
    a = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    res = {"threads": int(os.environ.get("NUMBA_NUM_THREADS", os.cpu_count() or 1)),
           "load_avg_1min_start": round(os.getloadavg()[0], 2)}
    union_measure(res)
    if a.union_only:
        res["load_avg_1min_end"] = round(os.getloadavg()[0], 2)
        print(json.dumps(res))
        return

    # warm-up (compilation or cache load)
    c, r, L = _pack2d(400, rng)
    G.disk_union_area_in_triangles(c, r, Delaunay(c).simplices)
    G.disk_union_area_in_rect(c, r, [0, 0], [L, L])
    c3, r3, L3 = _pack3d(125, rng)
    G.sphere_union_volume_in_box(c3, r3, [0, 0, 0], [L3] * 3)
    G.sphere_union_volume_in_cylinder(c3, r3, [L3 / 2] * 2, L3 / 3, 0, L3)
    G.sphere_union_volume_in_tetrahedra(c3, r3, Delaunay(c3).simplices[:50])

    # 2-D: 1e5 triangles
    c, r, L = _pack2d(50_500, rng)
    tri = Delaunay(c).simplices
    _, t = timed(G.disk_union_area_in_triangles, c, r, tri)
    res["tri2d_n_triangles"] = len(tri)
    res["tri2d_s"] = round(t, 3)
    print(f"2-D union area in {len(tri)} Delaunay triangles ({len(c)} disks): {t:.3f} s")

    # 2-D: 1e4-disk rectangle
    c, r, L = _pack2d(10_000, rng)
    lo, hi = np.array([0.1, 0.1]) * L, np.array([0.9, 0.9]) * L
    phi, t = timed(G.porosity_2d, c, r, lo, hi)
    res["rect2d_n_disks"] = 10_000
    res["rect2d_s"] = round(t, 4)
    res["rect2d_porosity"] = round(phi, 6)
    print(f"2-D porosity of a 1e4-disk rectangle: {phi:.6f} in {t:.4f} s")

    # 3-D: 1e3-sphere box
    c3, r3, L3 = _pack3d(1000, rng)
    lo3, hi3 = np.full(3, 0.1 * L3), np.full(3, 0.9 * L3)
    box = float(np.prod(hi3 - lo3))
    (V, E), t = timed(G.sphere_union_volume_in_box, c3, r3, lo3, hi3, rel_tol=1e-3)
    (Vr, _), tr = timed(G.sphere_union_volume_in_box, c3, r3, lo3, hi3, rel_tol=1e-9, breakpoints="events")
    res["box3d_n_spheres"] = 1000
    res["box3d_s"] = round(t, 3)
    res["box3d_porosity"] = round(1 - V / box, 6)
    res["box3d_porosity_err_est"] = float(f"{E / box:.2e}")
    res["box3d_porosity_err_true"] = float(f"{abs(V - Vr) / box:.2e}")
    res["box3d_reference_s"] = round(tr, 3)
    print(f"3-D porosity of a 1e3-sphere box: {1 - V / box:.6f} (est. err {E / box:.1e}, "
          f"true err {abs(V - Vr) / box:.1e} vs events reference) in {t:.3f} s; reference {tr:.2f} s")

    (Vc, _), t = timed(G.sphere_union_volume_in_cylinder, c3, r3, [L3 / 2] * 2, 0.4 * L3, 0.1 * L3, 0.9 * L3)
    res["cyl3d_s"] = round(t, 3)
    print(f"3-D cylinder porosity: {1 - Vc / (math.pi * (0.4 * L3) ** 2 * 0.8 * L3):.6f} in {t:.3f} s")

    tets = Delaunay(c3).simplices
    _, t = timed(G.sphere_union_volume_in_tetrahedra, c3, r3, tets, rel_tol=1e-3)
    res["tet3d_n_tets"] = len(tets)
    res["tet3d_s"] = round(t, 3)
    res["tet3d_us_per_tet"] = round(1e6 * t / len(tets), 1)
    print(f"3-D union volume in {len(tets)} Delaunay tetrahedra: {t:.3f} s ({1e6 * t / len(tets):.0f} µs each)")
    res["load_avg_1min_end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(res))


if __name__ == "__main__":
    main()
