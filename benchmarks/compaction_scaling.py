"""Wall time to chemical arrest against grain count (the benchmark case of benchmarks/compaction.py).

2-D: 500, 1,000, 2,000, 4,000 grains (8,000 with --full), Gaussian 160-320 µm, porosity 0.20,
20 MPa, 300 °C, open system. 3-D: cylinders of radius 1 mm (2 and 3 mm with --full), height
twice the radius, 180-250 µm spheres at pack porosity 0.40, 39 MPa oedometric. Step controls: a
study's [numerics] defaults (chemcompact.config). Each run stops at arrest or after --max-wall
seconds (then its row is marked "limit": the chemical time reached and the step counts so far).

Prints a table (grains, chemical steps, mechanical iterations per chemical step, wall and CPU
time, the wall split between mechanics, chemistry, geometry and I/O, CompactionResult.wall_split_s); the last
line is one JSON object. Wall times on a loaded machine are inflated: the steps and iterations
are the load-free counts (a run's cost is about steps × iterations × the cost of one DEM step).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.compaction import bench_settings, build
from dem.compaction import compact

SIZES_2D, FULL_2D = (500, 1000, 2000, 4000), (8000,)
RADII_3D, FULL_3D = (1e-3,), (2e-3, 3e-3)


class _WallLimit(Exception):
    pass


def run_case(dim3: bool, size, seed: int, max_wall: float, scheme: str | None) -> dict:
    """One run to arrest (or to max_wall seconds): counts, wall time and its split."""
    t0 = time.perf_counter()
    sim, pk, t_pack = build(dim3, False, seed, n=None if dim3 else int(size), radius=size if dim3 else None)
    s = bench_settings(dim3, **({} if scheme is None else {"relax_scheme": scheme}))
    last = {}
    mech = [0]
    t_run = time.perf_counter()
    c_run = time.process_time()      # CPU seconds: less inflated than the wall time on a loaded machine

    def prog(d):
        last.update(d)
        mech[0] += d["mech_steps"]
        if time.perf_counter() - t_run > max_wall:
            raise _WallLimit

    row = {"dim": sim.dim, "n_grains": sim.n, "radius_m": size if dim3 else None, "seed": seed,
           "relax_scheme": s.relax_scheme, "pack_s": round(t_pack, 1)}
    try:
        res = compact(sim, s, progress=prog)
    except _WallLimit:
        st = max(last["step"], 1)
        wall = time.perf_counter() - t_run
        return {**row, "stop_reason": "limit", "time_s": last["time"], "chem_steps": last["step"],
                "iters_per_step": round(mech[0] / st, 1), "wall_s": round(wall, 1),
                "cpu_s": round(time.process_time() - c_run, 1), "porosity_final": last["porosity"],
                "wall_split_s": {k: round(v, 1) for k, v in last["wall_split_s"].items()},
                "total_s": round(time.perf_counter() - t0, 1)}
    return {**row, "stop_reason": res.stop_reason, "time_s": res.time, "chem_steps": res.n_chem_steps,
            "iters_per_step": round(res.mech_steps_per_chem_step, 1), "wall_s": round(res.wall_time_s, 1),
            "cpu_s": round(time.process_time() - c_run, 1), "porosity_initial": res.porosity_initial, "porosity_final": res.porosity_final,
            "wall_split_s": {k: round(v, 1) for k, v in res.wall_split_s.items()},
            "total_s": round(time.perf_counter() - t0, 1)}


def table_line(r: dict) -> str:
    sp = r["wall_split_s"]
    tot = max(r["wall_s"], 1e-9)
    parts = " ".join(f"{100 * sp[k] / tot:4.0f}" for k in ("mechanics", "chemistry", "geometry", "io"))
    size = f"R {1e3 * r['radius_m']:g} mm" if r["radius_m"] else "box"
    return (f"{r['dim']}-D {size:>7} {r['n_grains']:7d} {r['chem_steps']:7d} {r['iters_per_step']:7.1f} "
            f"{r['wall_s']:8.1f} {r['cpu_s']:7.1f} {parts}   {r['stop_reason']}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="also 8,000 disks and 3-D radii 2 and 3 mm")
    ap.add_argument("--sizes", type=int, nargs="+", default=None, help="2-D grain counts (default 500 1000 2000 4000)")
    ap.add_argument("--radii", type=float, nargs="*", default=None, help="3-D cylinder radii in m (default 1e-3)")
    ap.add_argument("--no-3d", action="store_true")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--max-wall", type=float, default=600.0, help="s per run; a run stopped here is marked 'limit'")
    ap.add_argument("--relax-scheme", default=None, help="CompactionSettings.relax_scheme (default: its default)")
    a = ap.parse_args(argv)
    sizes = a.sizes or list(SIZES_2D + (FULL_2D if a.full else ()))
    radii = [] if a.no_3d else (a.radii if a.radii is not None else list(RADII_3D + (FULL_3D if a.full else ())))
    cases = [(False, n) for n in sizes] + [(True, r) for r in radii]
    print(f"re-equilibration: {a.relax_scheme or bench_settings(False).relax_scheme}")
    print(f"{'case':>11} {'grains':>7} {'steps':>7} {'it/step':>7} {'wall s':>8} {'CPU s':>7}  mech chem geom io (% of wall)")
    rows = []
    for dim3, size in cases:
        r = run_case(dim3, size, a.seed, a.max_wall, a.relax_scheme)
        rows.append(r)
        print(table_line(r), flush=True)
    print(json.dumps({"benchmark": "compaction_scaling", "relax_scheme": bench_settings(False).relax_scheme
                      if a.relax_scheme is None else a.relax_scheme, "rows": rows,
                      "cores": len(os.sched_getaffinity(0)), "load_avg_1min": round(os.getloadavg()[0], 2)}))


if __name__ == "__main__":
    main()
