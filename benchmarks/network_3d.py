"""3-D network permeability against Stokes on an ensemble of random packs.

Packs: DEM radius-expansion packs (Gaussian sizes, porosity 0.40, ``--dem-seeds``) and random
sequential packs (``porescale.synthetic.random_pack``, solid fraction 0.45, ``--rsa-seeds``), ``--n``
spheres each, free-slip side walls. Stokes on every axis at resolutions ``--res`` (two levels,
Richardson-extrapolated, order 2); the calibrated network (mirror domains, the default), the same
network with wall points (``mirror=False``), Eq. 28 and the hydraulic-radius network on the same
pack. Prints one row per pack and axis, the ratio statistics, and k_par / k_perp (z = loading).
``--side-bc no-slip``: no-slip side walls (the networks close the box with wall points).
``--window N``: Stokes on the ``box_window`` of N grains and the calibrated network of that window
(``porescale.mirror.window_domains``; the other columns stay the whole pack's).
``--cylinder R_MM,H_MM``: DEM packs in a cylinder instead (``--dem-seeds``), flow along its axis only,
no-slip mantle (the one whole-cylinder Stokes solve); with ``--across``, flow along x, Stokes on the
inscribed square prism (free-slip faces), the region the networks use across a cylinder.

    .venv/bin/python benchmarks/network_3d.py                  # 5 packs x 3 axes, ~30 min on 2 cores
    .venv/bin/python benchmarks/network_3d.py --stokes FILE    # reuse the Stokes k of an earlier run's
                                                               # JSON line (networks only, seconds)
    .venv/bin/python benchmarks/network_3d.py --side-bc no-slip
    .venv/bin/python benchmarks/network_3d.py --cylinder 0.7,1.2 --side-bc no-slip --dem-seeds 1,2,3 \
        --res 1.5,2.25                                         # 135-sphere cylinders, ~4 min a pack
    .venv/bin/python benchmarks/network_3d.py --n 200 --dem-seeds 21,22 --rsa-seeds "" --window 60

The last line printed is one JSON object (rows with every k, and the ratio ranges).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def cylinder_packs(radius, height, dem_seeds):
    """DEM radius-expansion packs (Gaussian sizes 80-160 um radius, porosity 0.40) in a cylinder."""
    from dem.packing import generate_pack
    from dem.psd import make_distribution
    from porescale.snapshot import Snapshot

    dist = make_distribution("gaussian", r_lo=80e-6, r_hi=160e-6)
    for seed in dem_seeds:
        p = generate_pack(dist, 0.40, dim=3, shape="cylinder", cylinder_radius=radius, cylinder_height=height, seed=seed)
        yield f"dem_cyl_{len(p.radii)}_s{seed}", Snapshot(p.centers, p.radii, p.lo, p.hi, loading_axis=2,
                                                           shape="cylinder", cylinder_radius=p.cylinder_radius,
                                                           hydraulic_factor=1.0)


def packs(n, dem_seeds, rsa_seeds):
    from benchmarks.stokes import sphere_pack_of
    from chemcompact.crosscheck import box_snapshot, dem_pack

    for seed in dem_seeds:
        p = dem_pack(n, 0.40, seed=seed, dim=3)
        yield f"dem_{n}_s{seed}", box_snapshot(p.centers, p.radii, p.lo, p.hi)
    for seed in rsa_seeds:
        yield f"rsa_{n}_s{seed}", sphere_pack_of(n, seed)


def stokes_k(snap, axis, res, side_bc="free-slip", window=None):
    from benchmarks.throat_factors import richardson
    from porescale.stokes import stokes_permeability

    ks = [stokes_permeability(snap, axis, resolution=r, mu=1e-3, keep_fields=False, side_bc=side_bc,
                              window=window).k for r in res]
    return richardson(ks[0], ks[1], *res), ks


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=60, help="spheres per pack")
    ap.add_argument("--dem-seeds", default="11,12,13")
    ap.add_argument("--rsa-seeds", default="1,2")
    ap.add_argument("--res", default="2,3", help="the two Stokes resolutions")
    ap.add_argument("--stokes", default=None, help="JSON line of an earlier run: reuse its Stokes k")
    ap.add_argument("--side-bc", default="free-slip", choices=("free-slip", "no-slip"),
                    help="side walls of Stokes and networks")
    ap.add_argument("--cylinder", default=None, help="R_MM,H_MM: DEM packs in a cylinder, flow along its axis")
    ap.add_argument("--across", action="store_true",
                    help="with --cylinder: flow along x across it, Stokes on the inscribed square prism (a window, "
                         "free-slip faces) against the network's prism region")
    ap.add_argument("--window", type=int, default=0,
                    help="N: Stokes on the box_window of N grains; the calibrated k is that of window_domains")
    a = ap.parse_args(argv)
    from chemcompact_core.errors import require
    from porescale.domains import build_domains
    from porescale.network import network_permeability

    res = [float(x) for x in a.res.split(",")]
    old = {}
    if a.stokes:
        with open(a.stokes) as fh:
            line = [ln for ln in fh if ln.startswith("{")][-1]
        prev = json.loads(line)
        require(prev.get("side_bc", "free-slip") == a.side_bc,
                f"--stokes file has side_bc {prev.get('side_bc', 'free-slip')!r}: give --side-bc to match")
        old = {(r["pack"], r["axis"]): r for r in prev["rows"]}
    seeds = lambda s: [int(x) for x in s.split(",") if x]   # noqa: E731
    rows = []
    t0 = time.perf_counter()
    if a.cylinder:
        require(a.side_bc == "no-slip" or a.across,
                "--cylinder solves Stokes with a no-slip mantle: give --side-bc no-slip (or --across)")
        rad, height = (float(x) * 1e-3 for x in a.cylinder.split(","))
        samples, axes = cylinder_packs(rad, height, seeds(a.dem_seeds)), ([0] if a.across else [2])
    else:
        samples, axes = packs(a.n, seeds(a.dem_seeds), seeds(a.rsa_seeds)), range(3)
    for name, snap in samples:
        dom = build_domains(snap)
        window = None
        if a.across:          # the inscribed square prism, the network's sample across a cylinder
            c, half = 0.5 * (snap.lo + snap.hi), snap.cylinder_radius / np.sqrt(2.0) * (1 - 1e-9)
            window = (np.array([c[0] - half, c[1] - half, snap.lo[2]]), np.array([c[0] + half, c[1] + half, snap.hi[2]]))
        elif a.window:
            from porescale.mirror import window_domains
            from porescale.stokes import box_window
            window = box_window(snap, a.window)
            wdom = window_domains(snap, *window)
        for ax in axes:
            if (name, ax) in old:
                ks, levels = old[(name, ax)]["k_stokes"], old[(name, ax)]["k_stokes_levels"]
            else:
                ks, levels = stokes_k(snap, ax, res, a.side_bc, window)
            row = dict(pack=name, axis=ax, k_stokes=ks, k_stokes_levels=levels)
            for key, kw in (("cal", {}), ("cal_wall_points", {"mirror": False}), ("eq28", {"model": "eq28"}),
                            ("hr", {"model": "hydraulic_radius"})):
                d = wdom if (a.window and key == "cal") else dom
                row[f"k_{key}"] = network_permeability(axis=ax, domains=d, side_bc=a.side_bc, **kw).k
                row[f"ratio_{key}"] = row[f"k_{key}"] / ks
            rows.append(row)
            print(f"{name} {'xyz'[ax]}: k_Stokes {ks:.4e} (levels {levels[0]:.4e}, {levels[1]:.4e}); "
                  f"calibrated / S {row['ratio_cal']:.3f}, wall points {row['ratio_cal_wall_points']:.3f}, "
                  f"Eq. 28 {row['ratio_eq28']:.3f}, h. radius {row['ratio_hr']:.3f}", flush=True)
    out = {"benchmark": "network_3d", "n": a.n, "cylinder_mm": a.cylinder, "across": a.across, "window": a.window,
           "side_bc": a.side_bc, "resolutions": res, "rows": rows, "wall_s": time.perf_counter() - t0}
    for key in ("cal", "cal_wall_points", "eq28", "hr"):
        r = np.array([row[f"ratio_{key}"] for row in rows])
        out[f"ratio_{key}_min"], out[f"ratio_{key}_max"] = float(r.min()), float(r.max())
        out[f"ratio_{key}_mean"], out[f"ratio_{key}_sd"] = float(r.mean()), float(r.std())
    aniso = []
    for name in dict.fromkeys(r["pack"] for r in rows if not a.cylinder):
        k = {m: [r[f"k_{m}"] for r in rows if r["pack"] == name] for m in ("stokes", "cal")}
        a_s, a_c = (k[m][2] / np.mean(k[m][:2]) for m in ("stokes", "cal"))
        aniso.append(a_c / a_s - 1.0)
    out["aniso_rel_err_max"] = float(np.max(np.abs(aniso))) if aniso else None
    print(f"calibrated / Stokes {out['ratio_cal_min']:.3f}-{out['ratio_cal_max']:.3f} (mean {out['ratio_cal_mean']:.3f}, "
          f"sd {out['ratio_cal_sd']:.3f}); wall points {out['ratio_cal_wall_points_min']:.3f}-"
          f"{out['ratio_cal_wall_points_max']:.3f}"
          + (f"; k_z/k_xy error up to {out['aniso_rel_err_max']:.1%}" if aniso else ""))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
