"""Stokes permeability benchmarks (porescale.stokes).

(a) robustness: many random polydisperse 2-D packs (overlaps up to 10 % of a radius,
    30 % of the grains resized to within +-1 % of touching) meshed and solved; prints
    the failure count (target 0);
(b) a 2-D 1,000-disk pack, mesh-converged k (rtol 1 %), target < 30 s;
(c) a 3-D 100-sphere pack, target < 3 min;
(r) not in the default parts: a much finer single solve of (b)'s pack, to check that
    the converged k is honest (~0.6 M unknowns, ~3 GB, a few minutes).

Each part runs in its own subprocess so its peak memory (max RSS) is its own.
Usage: ``python benchmarks/stokes.py [--parts abc|b|br] [--n-packs 100] [--quick]``.
The last line printed is one JSON object.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")      # see porescale.stokes.blas_threads
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402

import numpy as np  # noqa: E402


def peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def part_a(n_packs, n_grains=40, resolution=2.5):
    from porescale.poremesh import random_pack
    from porescale.stokes import stokes_permeability
    t0 = time.perf_counter()
    fails, nonperc, ks, mism, nu = [], 0, [], [], []
    for seed in range(n_packs):
        rng = np.random.default_rng(1000 + seed)
        hf = 0.9 if seed % 2 == 0 else 1.0
        snap = random_pack(n_grains, phi=float(rng.uniform(0.45, 0.6)), seed=seed, polydispersity=0.4,
                           max_overlap=0.1, near_tangent=0.3, hydraulic_factor=hf)
        axis = seed % 2
        try:
            r = stokes_permeability(snap, axis, resolution=resolution, keep_fields=False)
        except Exception as exc:            # counted, reported, not hidden
            fails.append(f"seed {seed}: {exc.__class__.__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
            traceback.print_exc()
            continue
        if not r.percolates:
            nonperc += 1
            continue
        ks.append(r.k)
        mism.append(r.flux_mismatch)
        nu.append(r.n_unknowns)
    wall = time.perf_counter() - t0
    print(f"(a) {n_packs} random 2-D packs of {n_grains} grains: {len(fails)} failures, "
          f"{nonperc} non-percolating (k = 0), {len(ks)} solved; max |Qin-Qout|/Q = {max(mism, default=0):.1e}; "
          f"unknowns {min(nu, default=0)}-{max(nu, default=0)}; {wall:.1f} s, peak {peak_mb():.0f} MB")
    for f in fails:
        print("   FAIL", f)
    return dict(n_packs=n_packs, failures=len(fails), non_percolating=nonperc, wall_s=round(wall, 2),
                max_flux_mismatch=float(max(mism, default=0)), peak_mb=round(peak_mb()))


def _pack_b(n_grains):
    from porescale.poremesh import random_pack
    return random_pack(n_grains, phi=0.55, seed=7, polydispersity=0.3, max_overlap=0.1,
                       near_tangent=0.2, hydraulic_factor=0.9)


def part_b(n_grains=1000, start=4.0 / 3.0, factor=1.5):
    from porescale.stokes import converged_permeability
    snap = _pack_b(n_grains)
    load0 = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    out = converged_permeability(snap, 0, start_resolution=start, rtol=0.01, max_levels=4, factor=factor)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    r = out["result"]
    print(f"(b) 2-D {n_grains}-disk pack, mesh convergence (rtol 1 %, start {start:.3g}, x{factor}): "
          f"converged={out['converged']} in {len(out['k_levels'])} levels")
    for res, n, k, tl in zip(out["resolutions"], out["n_unknowns"], out["k_levels"], out["wall_levels"]):
        print(f"    resolution {res:5.2f}  unknowns {n:9d}  k = {k:.5e} m^2  ({tl:.1f} s)")
    st = r.mesh_stats
    print(f"    k = {out['k']:.5e} m^2, total wall {wall:.1f} s, CPU {cpu:.1f} s (target < 30 s), load "
          f"{load0:.1f} -> {os.getloadavg()[0]:.1f}; last level: geometry {st.get('t_geometry', 0):.1f} s, size "
          f"{st.get('t_size', 0):.1f} s, gmsh {st.get('t_mesh', 0):.1f} s, assembly+solve {st.get('t_solve', 0):.1f} s "
          f"[{r.solver}], peak {peak_mb():.0f} MB")
    return dict(n_grains=n_grains, k=out["k"], converged=out["converged"], resolutions=out["resolutions"],
                n_unknowns=out["n_unknowns"], k_levels=out["k_levels"], wall_levels=out["wall_levels"],
                wall_s=round(wall, 2), cpu_s=round(cpu, 2), load=round(load0, 2), solver=r.solver,
                peak_mb=round(peak_mb()))


def part_r(n_grains=1000, resolution=3.5):
    """Reference for (b): one solve ~2.6x finer than (b)'s last level (~0.6 M unknowns)."""
    from porescale.stokes import stokes_permeability
    snap = _pack_b(n_grains)
    t0, c0 = time.perf_counter(), time.process_time()
    r = stokes_permeability(snap, 0, resolution=resolution, keep_fields=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"(r) reference for (b), resolution {resolution}: unknowns {r.n_unknowns}, k = {r.k:.5e} m^2, "
          f"|Qin-Qout|/Q = {r.flux_mismatch:.1e}, wall {wall:.1f} s, CPU {cpu:.1f} s [{r.solver}], peak {peak_mb():.0f} MB")
    return dict(n_grains=n_grains, resolution=resolution, k=r.k, n_unknowns=r.n_unknowns, wall_s=round(wall, 2),
                cpu_s=round(cpu, 2), peak_mb=round(peak_mb()))


def part_c(n_grains=100, resolution=2.0):
    from porescale.poremesh import random_pack
    from porescale.stokes import stokes_permeability
    snap = random_pack(n_grains, dim=3, phi=0.45, seed=0, polydispersity=0.3, max_overlap=0.1,
                       near_tangent=0.2, hydraulic_factor=1.0)
    t0 = time.perf_counter()
    r = stokes_permeability(snap, 0, resolution=resolution, keep_fields=False)
    wall = time.perf_counter() - t0
    st = r.mesh_stats
    print(f"(c) 3-D {n_grains}-sphere pack, resolution {resolution}: k = {r.k:.5e} m^2, "
          f"unknowns {r.n_unknowns}, tets {r.n_elements}, |Qin-Qout|/Q = {r.flux_mismatch:.1e}")
    print(f"    {wall:.1f} s (target < 180 s): mesh {st.get('t_mesh', 0):.1f} s, solve {st.get('t_solve', 0):.1f} s "
          f"[{r.solver}], peak {peak_mb():.0f} MB")
    return dict(n_grains=n_grains, resolution=resolution, k=r.k, n_unknowns=r.n_unknowns, n_elements=r.n_elements,
                wall_s=round(wall, 2), t_mesh=round(st.get("t_mesh", 0), 2), t_solve=round(st.get("t_solve", 0), 2),
                solver=r.solver, peak_mb=round(peak_mb()))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default="abc")
    ap.add_argument("--n-packs", type=int, default=100)
    ap.add_argument("--quick", action="store_true", help="smaller sizes (smoke run)")
    ap.add_argument("--part", help=argparse.SUPPRESS)            # internal: run one part in-process
    args = ap.parse_args(argv)
    if args.part:
        if args.part == "a":
            out = part_a(args.n_packs if not args.quick else 10)
        elif args.part == "b":
            out = part_b(200 if args.quick else 1000)
        elif args.part == "r":
            out = part_r(200 if args.quick else 1000)
        else:
            out = part_c(20 if args.quick else 100)
        print("RESULT " + json.dumps(out))
        return
    results = {}
    for p in args.parts:
        cmd = [sys.executable, __file__, "--part", p, "--n-packs", str(args.n_packs)] + (["--quick"] if args.quick else [])
        proc = subprocess.run(cmd, capture_output=True, text=True)
        for line in proc.stdout.splitlines():
            if line.startswith("RESULT "):
                results[p] = json.loads(line[7:])
            else:
                print(line, flush=True)
        if proc.returncode != 0:
            print(proc.stderr[-3000:], flush=True)
            results[p] = dict(error=f"part {p} exited with status {proc.returncode}")
    print(json.dumps(dict(benchmark="stokes", **results)))


if __name__ == "__main__":
    main()
