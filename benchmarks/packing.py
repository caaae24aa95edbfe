"""Benchmark of pack generation (dem.packing.generate_pack, FIRE radius expansion).

Cases (docs/packing.md conventions: sizes are diameters):

* ``box2d``: the 2-D pack of benchmarks/compaction.py, 2,000 disks, Gaussian 160-320 µm,
  porosity 0.20, seed 1 (target < 10 s);
* ``cyl3d``: the Fig. 17 cylinder of workflows/fig18_3d_vs_2d.py, R 2 mm x H 4 mm, Gaussian
  180-250 µm, porosity 0.38, seed 0 (~5,860 spheres; target < 60 s).

First a warm-up packs 20 disks and 20 spheres: its time is the Numba compilation on a fresh
clone (tens of seconds, once per machine: the kernels are cached) or the cache load after that;
the case timings exclude it. Per case: wall and CPU time (on a shared machine the CPU time is the
figure to compare; the load average is reported), its split (placement, radius expansion,
porosity tuning with the exact measure), FIRE iterations, whether the last relaxation converged,
porosity, mean and largest grain overlap, largest wall overlap, and the wall stiffening the
packing guarantee needed. ``--cases box2d`` runs one; ``--seed`` overrides both seeds.
The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dem.packing import WALL_STIFFNESS, generate_pack
from dem.psd import distribution_from_diameters

CASES = {
    "box2d": dict(dist=("gaussian", dict(d_lo=160e-6, d_hi=320e-6)), porosity=0.20, seed=1,
                  kw=dict(dim=2, n=2000), target_s=10.0),
    "cyl3d": dict(dist=("gaussian", dict(d_lo=180e-6, d_hi=250e-6)), porosity=0.38, seed=0,
                  kw=dict(dim=3, shape="cylinder", cylinder_radius=2e-3, cylinder_height=4e-3), target_s=60.0),
}


def warm_up() -> tuple[float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    g = distribution_from_diameters("gaussian", d_lo=160e-6, d_hi=320e-6)
    generate_pack(g, 0.25, dim=2, n=20, seed=0)
    generate_pack(g, 0.45, dim=3, n=20, seed=0)
    return time.perf_counter() - t0, time.process_time() - c0


def run_case(name: str, seed: int | None) -> dict:
    c = CASES[name]
    kind, params = c["dist"]
    dist = distribution_from_diameters(kind, **params)
    seed = c["seed"] if seed is None else seed
    t0, c0 = time.perf_counter(), time.process_time()
    p = generate_pack(dist, c["porosity"], seed=seed, **c["kw"])
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    i = p.info
    return {"case": name, "grains": p.n, "seed": seed, "wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
            "place_s": round(i["time_place_s"], 2), "grow_s": round(i["time_grow_s"], 2),
            "tune_s": round(i["time_total_s"] - i["time_place_s"] - i["time_grow_s"], 2),
            "relax_iterations": i["relax_iterations"], "relax_converged": i["relax_converged"],
            "tuning_steps": len(i["tuning"]) - 1, "porosity": round(p.porosity, 5),
            "target_porosity": c["porosity"], "mean_overlap": round(p.mean_overlap, 5),
            "max_overlap": round(p.max_overlap, 4), "max_wall_overlap": round(i["max_wall_overlap"], 4),
            "wall_stiffening": i["wall_stiffness"] / WALL_STIFFNESS, "target_s": c["target_s"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="box2d,cyl3d", help="comma-separated: " + ", ".join(CASES))
    ap.add_argument("--seed", type=int, default=None)
    a = ap.parse_args(argv)
    names = [s for s in a.cases.split(",") if s]
    for s in names:
        if s not in CASES:
            ap.error(f"unknown case {s!r}: use {', '.join(CASES)}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    t_warm, c_warm = warm_up()
    print(f"warm-up (Numba compile on a fresh clone, else cache load): {t_warm:.1f} s wall, {c_warm:.1f} s CPU",
          flush=True)
    out = []
    for s in names:
        r = run_case(s, a.seed)
        out.append(r)
        print(f"{s}: {r['grains']} grains, {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s CPU (place {r['place_s']:.1f}, grow {r['grow_s']:.1f}, "
              f"tune {r['tune_s']:.1f}), {r['relax_iterations']} FIRE iterations "
              f"(last relax converged: {r['relax_converged']}), porosity {r['porosity']:.4f} "
              f"(target {r['target_porosity']}), mean/max overlap {r['mean_overlap']:.4f}/{r['max_overlap']:.3f}, "
              f"max wall overlap {r['max_wall_overlap']:.3f} (walls x{r['wall_stiffening']:g}); "
              f"target < {r['target_s']:g} s", flush=True)
    print(json.dumps({"benchmark": "packing", "warmup_s": round(t_warm, 2), "warmup_cpu_s": round(c_warm, 2), "cases": out,
                      "load_average_1min": round(load, 2), "cpus": os.cpu_count(),
                      "machine": platform.processor() or platform.machine(),
                      "numba_threads": os.environ.get("NUMBA_NUM_THREADS")}))


if __name__ == "__main__":
    main()
