"""Timing of the exact pack-geometry kernels (chemcompact_core.geometry).

Cases: 2-D union area in 1e5 Delaunay triangles, 2-D 1e4-disk rectangle porosity,
3-D 1e3-sphere box porosity (rel_tol 1e-3), cylinder, and Delaunay tetrahedra.
First calls (Numba compilation / cache load) are done before timing.
Last line: one JSON object.
"""

import json
import math
import os
import time

import numpy as np
from scipy.spatial import Delaunay

from chemcompact_core import geometry as G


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


def main():
    rng = np.random.default_rng(0)
    res = {"threads": int(os.environ.get("NUMBA_NUM_THREADS", os.cpu_count() or 1))}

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
    print(json.dumps(res))


if __name__ == "__main__":
    main()
