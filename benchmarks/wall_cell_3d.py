"""The 3-D network's wall throats against FEM on a canonical wall cell.

Four equal spheres (r = 1) on a square lattice of spacing ``d`` in the x-z plane, centred between
two free-slip walls ``y = 0`` and ``y = 2 (1 + w)``: every facet of the cell's network has a wall
point, and the x and z faces are mirror planes (free-slip sides, normal-flow inlet/outlet), so the
cell is a periodic layer of spheres in a slit. Flow along z. The FEM k (``stokes_permeability``,
``g_min = 0``: the gaps are meshed as they are) is Richardson-extrapolated from two resolutions;
the calibrated, hydraulic-radius and Eq. 28 networks are solved on the same cell.

Usage: ``python benchmarks/wall_cell_3d.py [--d 2.05] [--w 0.02,0.1,0.3] [--res 3,4.5] [--side-bc no-slip]``
(``--side-bc no-slip``: every side face a no-slip wall, the cell a duct of four spheres)
(2-6 minutes per point on a 2-core machine; the gap w = 0.02 needs the finest level).
The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def point(d, w, res, side_bc="free-slip"):
    from benchmarks.throat_factors import richardson
    from porescale.network import network_permeability
    from porescale.stokes import stokes_permeability
    from porescale.throats import canonical_wall_3d
    snap = canonical_wall_3d(d, w)
    t0 = time.perf_counter()
    ks = [stokes_permeability(snap, 2, resolution=r, mu=1.0, g_min=0.0, keep_fields=False, side_bc=side_bc).k
          for r in res]
    k_fem = richardson(ks[0], ks[1], *res)
    row = dict(d=d, w=w, side_bc=side_bc, k_fem_levels=ks, k_fem=k_fem, fem_s=round(time.perf_counter() - t0, 1))
    for model in ("calibrated", "hydraulic_radius", "eq28"):
        row[f"{model}_over_fem"] = network_permeability(snap, 2, model=model, mu=1.0, side_bc=side_bc).k / k_fem
    print(f"d {d} w {w}: k_FEM {ks} -> {k_fem:.4e} ({row['fem_s']} s); calibrated / FEM "
          f"{row['calibrated_over_fem']:.3f}, hydraulic radius / FEM {row['hydraulic_radius_over_fem']:.3f}, "
          f"Eq. 28 / FEM {row['eq28_over_fem']:.3f}", flush=True)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--d", default="2.05", help="sphere spacings (units of r), comma-separated")
    ap.add_argument("--w", default="0.02,0.1,0.3", help="gaps to each wall (units of r), comma-separated")
    ap.add_argument("--res", default="3,4.5", help="the two FEM resolutions")
    ap.add_argument("--side-bc", default="free-slip", choices=("free-slip", "no-slip"),
                    help="every side face of the cell (no-slip: a duct of spheres), FEM and networks")
    args = ap.parse_args(argv)
    res = [float(x) for x in args.res.split(",")]
    rows = [point(float(d), float(w), res, args.side_bc) for d in args.d.split(",") for w in args.w.split(",")]
    cal = [r["calibrated_over_fem"] for r in rows]
    print(json.dumps({"benchmark": "wall_cell_3d", "rows": rows, "calibrated_over_fem_min": min(cal),
                      "calibrated_over_fem_max": max(cal)}))


if __name__ == "__main__":
    main()
