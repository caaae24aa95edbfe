"""DEM throughput on dense packs at mechanical equilibrium (2-D disks, 3-D spheres).

For each dimension and N (default 1e3, 1e4, 1e5; ``--quick``: 1e3, 3e3) a random
pack (radii uniform in r0·[0.8, 1.2]) is placed at low solid fraction in a box in
random order, its radii are expanded in stages to a dense, overlapping state (solid
fraction 0.84 in 2-D, 0.64 in 3-D) and relaxed between fixed walls to mechanical
equilibrium: unbalanced-force ratio below ``--tol`` (1e-4, the engine's default) or
``--relax-cap`` steps (reported). The engine holds the grains in cell order
(``Simulation(..., sort=True)``). Then ``--steps`` steps are timed with
``numba.set_num_threads(threads)`` (default 2) on the threaded kernels and again on the
serial kernels (the first timing uses the engine's default path: serial below
``dem.neighbors.SERIAL_BELOW`` = 1,000 grains, threads above). Every neighbour rebuild that falls in the timed window is counted in
the time. Wall and process CPU time are both reported (on a shared, loaded machine the
wall figure suffers; CPU-seconds per particle-step measure the kernels); the load
average is recorded. ``--cache DIR`` keeps the relaxed packs (checkpoints) for reruns.

Printed per case: particle-steps/s, contacts per particle, state memory per
particle (all arrays held by the Simulation), peak memory per particle during the timed window (state
arrays + the largest transient above the window start, from tracemalloc, which also
sees Numba-allocated arrays), ru_maxrss, wall time; per dimension the fitted exponent
of time/step vs N (threaded wall and CPU time). The last line is one JSON object with all figures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numba

from dem.neighbors import SERIAL_BELOW
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls

R0 = 1e-4
PHI = {2: 0.84, 3: 0.64}


def sim_bytes(sim) -> int:
    tot = 0
    for obj in (sim.p, sim.pairs, sim.wc):
        tot += sum(a.nbytes for a in obj.arrays().values())
    for a in (sim.csr_offs, sim.csr_entries, sim.xref, sim.wref, sim._chunk):
        tot += a.nbytes
    return tot


def dense_pack(dim: int, n: int, seed: int = 0, tol: float = 1e-4, relax_cap: int = 60000, log=print):
    """Random pack grown to solid fraction PHI[dim] between fixed walls, then relaxed to ratio < tol.

    Grains are placed in random order (no pre-sorting): the engine sorts them by cell
    (``sort=True``). After growth (8 stages of 150 steps) the grains are re-sorted in a
    fresh Simulation (they moved) and relaxed to mechanical equilibrium (unbalanced ratio < ``tol``, default 1e-4 as ``Simulation.relax``)
    or ``relax_cap`` steps, whichever comes first (reported).
    """
    rng = np.random.default_rng(seed)
    r = R0 * rng.uniform(0.8, 1.2, n)
    vol_p = (np.pi * r ** 2).sum() if dim == 2 else (4 / 3 * np.pi * r ** 3).sum()
    L = (vol_p / PHI[dim]) ** (1 / dim)
    phi0 = 0.45 if dim == 2 else 0.3
    shrink = (phi0 / PHI[dim]) ** (1 / dim)
    x = rng.uniform(0, L, (n, dim))
    x = np.clip(x, 0.3 * R0, L - 0.3 * R0)
    box = Walls.box(np.zeros(dim), np.full(dim, L))
    t0 = time.perf_counter()
    mat = Material(E_c=1e10, friction=0.3)
    sim = Simulation((x, r * shrink), box, mat, sort=True, dt=None)
    stages = 8
    f = (1 / shrink) ** (1 / stages)
    for _ in range(stages):
        sim.scale_radii(f)
        sim.dt = sim.critical_dt()
        sim.step(150)
    sim = Simulation((sim.positions.copy(), sim.radii.copy()), box, mat, sort=True, dt=None)
    res = sim.relax(tol=tol, max_steps=relax_cap, check_every=500, on_fail="return")
    log(f"  pack {dim}-D N={n}: relaxed in {time.perf_counter() - t0:.1f} s, ratio {res.ratio:.1e} after {res.steps} "
        f"steps ({'converged' if res.converged else 'cap reached'}), {len(sim.contacts) * 2 / n:.2f} contacts/particle")
    return sim, res


def cached_pack(dim: int, n: int, cache, tol: float, relax_cap: int, log=print):
    """:func:`dense_pack`, or the relaxed pack saved by an earlier run in ``cache`` (a checkpoint)."""
    path = Path(cache) / f"pack_{dim}d_{n}_tol{tol:g}_cap{relax_cap}.npz" if cache else None
    if path is not None and path.exists():
        sim = Simulation.load(path)
        log(f"  pack {dim}-D N={n}: loaded {path} (ratio {sim.unbalanced_ratio():.1e})")
        return sim, {"ratio": sim.unbalanced_ratio(), "steps": 0, "converged": sim.unbalanced_ratio() < tol}
    sim, res = dense_pack(dim, n, tol=tol, relax_cap=relax_cap, log=log)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        sim.save(path)
    return sim, {"ratio": res.ratio, "steps": res.steps, "converged": res.converged}


def measure(sim, steps: int, serial: bool | None):
    """Time ``steps`` steps (after steps/5 + 5 warm-up steps): wall, process CPU, peak engine memory, rebuilds.

    ``serial=None``: the engine's default path (threads from N = SERIAL_BELOW on).
    """
    sim.serial = sim.n < SERIAL_BELOW if serial is None else serial
    sim.step(steps // 5 + 5)                   # compile, warm caches and CPU clocks
    tracemalloc.reset_peak()
    start = tracemalloc.get_traced_memory()[0]
    rb = sim.n_rebuilds
    t = time.perf_counter()
    c = time.process_time()
    sim.step(steps)
    wall = time.perf_counter() - t
    cpu = time.process_time() - c
    # peak = state arrays + the largest transient (rebuilds) above the window start;
    # other traced memory (Numba typing caches, imports) is not the engine's
    peak = sim_bytes(sim) + tracemalloc.get_traced_memory()[1] - start
    return wall, cpu, peak, sim.n_rebuilds - rb


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small run (N = 1e3, 3e3)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=None, help="timed steps per case")
    ap.add_argument("--dims", default="2,3")
    ap.add_argument("--sizes", default=None, help="comma-separated N (default 1000,10000,100000)")
    ap.add_argument("--tol", type=float, default=1e-4, help="unbalanced-ratio tolerance of the relaxation")
    ap.add_argument("--relax-cap", type=int, default=40000, help="max relaxation steps per pack")
    ap.add_argument("--cache", default=None, help="folder to keep relaxed packs in (reused by later runs)")
    ap.add_argument("--no-serial", action="store_true", help="skip the serial-path timing")
    args = ap.parse_args(argv)
    numba.set_num_threads(args.threads)
    sizes = [1000, 3000] if args.quick else [1000, 10000, 100000]
    if args.sizes:
        sizes = [int(float(v)) for v in args.sizes.split(",")]
    dims = [int(d) for d in args.dims.split(",")]
    out = {"date": time.strftime("%Y-%m-%d %H:%M"), "machine": f"{platform.machine()} {os.cpu_count()} cores",
           "threads": args.threads, "threading_layer": os.environ.get("NUMBA_THREADING_LAYER", "default"),
           "loadavg_start": os.getloadavg()[0], "tol": args.tol, "cases": []}
    t_all = time.perf_counter()
    for dim in dims:
        times = []
        cpu_times = []
        for n in sizes:
            steps = args.steps or max(100, min(2000, int(3e7 // (n * 10))))
            tracemalloc.start()                        # before the pack: frees of its arrays are seen
            sim, res = cached_pack(dim, n, args.cache, args.tol, 400 if args.quick else args.relax_cap)
            tp = time.perf_counter()
            wall, cpu, peak, rebuilds = measure(sim, steps, serial=None)
            if args.no_serial:
                wall1 = cpu1 = math.nan
            else:
                wall1, cpu1, _, _ = measure(sim, steps, serial=True)
            tracemalloc.stop()
            ps = n * steps
            rate = ps / wall
            case = {"dim": dim, "n": n, "steps": steps, "path": "serial" if n < SERIAL_BELOW else f"{args.threads} threads", "wall_s": round(wall, 3), "particle_steps_per_s": round(rate),
                    "cpu_s": round(cpu, 3), "cpu_s_per_particle_step": float(f"{cpu / ps:.3e}"),
                    "particle_steps_per_cpu_s": round(ps / cpu),
                    "serial_wall_s": None if math.isnan(wall1) else round(wall1, 3), "serial_particle_steps_per_s": None if math.isnan(wall1) else round(ps / wall1),
                    "serial_particle_steps_per_cpu_s": None if math.isnan(cpu1) else round(ps / cpu1),
                    "loadavg": round(os.getloadavg()[0], 2),
                    "us_per_step": round(wall / steps * 1e6, 1), "contacts_per_particle": round(len(sim.contacts) * 2 / n, 2),
                    "pairs_per_particle": round(len(sim.pairs.i) / n, 2), "rebuilds": rebuilds,
                    "state_bytes_per_particle": round(sim_bytes(sim) / n), "tracemalloc_peak_per_particle": round(peak / n),
                    "unbalanced_ratio": float(f"{res['ratio']:.2e}"), "relax_steps": res["steps"],
                    "relax_converged": bool(res["converged"]), "timing_wall_s": round(time.perf_counter() - tp, 1)}
            out["cases"].append(case)
            times.append(wall / steps)
            cpu_times.append(cpu / steps)
            print(f"{dim}-D N={n:>6}: {rate / 1e6:7.2f} M particle-steps/s ({case['path']}, wall), "
                  f"{ps / cpu / 1e6:.2f} M per CPU-s ({cpu / ps * 1e9:.0f} ns CPU per particle-step); "
                  f"serial {ps / wall1 / 1e6:.2f} M/s wall, {ps / cpu1 / 1e6:.2f} M per CPU-s  "
                  f"{case['us_per_step']:9.1f} us/step  load {case['loadavg']}  "
                  f"{case['contacts_per_particle']} contacts/p  {case['state_bytes_per_particle']} B/p state  "
                  f"{case['tracemalloc_peak_per_particle']} B/p peak  {rebuilds} rebuilds in {steps} steps", flush=True)
        if len(sizes) > 1:
            slope = float(np.polyfit(np.log(sizes), np.log(times), 1)[0])
            cslope = float(np.polyfit(np.log(sizes), np.log(cpu_times), 1)[0])
        else:
            slope = cslope = math.nan
        out[f"exponent_{dim}d"] = None if math.isnan(slope) else round(slope, 3)
        out[f"exponent_cpu_{dim}d"] = None if math.isnan(cslope) else round(cslope, 3)
        print(f"{dim}-D scaling exponent of time/step vs N: {slope:.3f} (threaded wall), {cslope:.3f} (threaded CPU time)")
    out["ru_maxrss_MB"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    out["total_wall_s"] = round(time.perf_counter() - t_all, 1)
    out["loadavg_end"] = os.getloadavg()[0]
    print(f"ru_maxrss {out['ru_maxrss_MB']} MB (includes Numba/LLVM), total {out['total_wall_s']} s")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
