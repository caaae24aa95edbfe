"""Same physics, fewer iterations: the re-equilibration schemes of the compaction driver compared.

Runs the compaction benchmark's sample (benchmarks/compaction.py: 2-D Gaussian 160-320 µm disks at
porosity 0.20, 20 MPa, or with --3d the Fig. 17 cylinder at 39 MPa; 300 °C, open system, to chemical
arrest, a study's [numerics] step settings) for several seeds with each ``relax_scheme``
("damped": local damping α = 0.7, checks every 25 steps; "fire": dem.fire) and prints, per run,
"implicit": dem.implicit, sparse solves of the contact stiffness finished by FIRE;
"implicit-reuse": the same with the LU factors kept between relaxations) and prints, per
run, the final porosity, the arrest time, the volumetric and axial strain, the mass budget error,
the chemical steps, the mechanical iterations per chemical step (for "implicit" solves + FIRE
steps, the solves and the LU factorisations apart), the wall time and the CPU time
(time.process_time) of the mechanics (the sim.relax calls) and of the whole run.

The same-physics check: for each of porosity, arrest time and strains, the largest per-seed
difference |scheme − reference| against the seed-to-seed spread (max − min over seeds) of the
reference scheme (``--reference``, default "damped");
``same_physics`` is true when every difference is within the spread and every mass budget error
is <= 1e-12. Iterations per chemical step are the machine-independent cost; wall times depend on
the load of the machine. The last line is one JSON object.

    .venv/bin/python benchmarks/relax_schemes.py --quick --seeds 1 2 3
    .venv/bin/python benchmarks/relax_schemes.py --quick --3d --seeds 1 2 3
    .venv/bin/python benchmarks/relax_schemes.py --quick --schemes fire implicit --reference fire
    .venv/bin/python benchmarks/relax_schemes.py --quick --seeds 1 --schemes fire implicit implicit-reuse
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from chemcompact.config import validate
from dem.compaction import CompactionSettings, compact
from dem.packing import generate_pack
from dem.psd import distribution_from_diameters
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls

YEAR = 3.15576e7
SCHEMES = ("damped", "fire", "implicit", "implicit-reuse")
QUANTITIES = ("porosity_final", "arrest_time_years", "strain_vol", "strain_axial")


def build(dim3: bool, quick: bool, seed: int, n: int | None):
    """The sample of benchmarks/compaction.py."""
    if not dim3:
        dist = distribution_from_diameters("gaussian", d_lo=160e-6, d_hi=320e-6)
        pk = generate_pack(dist, 0.20, dim=2, n=n or (300 if quick else 2000), seed=seed)
        walls = Walls.box(pk.lo, pk.hi)
    else:
        dist = distribution_from_diameters("gaussian", d_lo=180e-6, d_hi=250e-6)
        R = 0.8e-3 if quick else 2e-3
        pk = generate_pack(dist, 0.40, dim=3, shape="cylinder", cylinder_radius=R, cylinder_height=2 * R, seed=seed)
        walls = Walls.cylinder(R, pk.lo[2], pk.hi[2], center=tuple(pk.center_xy))
    return Simulation((pk.centers, pk.radii), walls, Material(friction=0.5), contact_state=("chemistry",))


def run(dim3: bool, quick: bool, seed: int, n: int | None, scheme: str, fire_check: int,
        predictor: str = "affine") -> dict:
    """One compaction run to arrest; its figures."""
    numerics = validate({"pack": {"dim": 3 if dim3 else 2}})["numerics"]
    sim = build(dim3, quick, seed, n)
    s = CompactionSettings(temperature=573.15, stress=39e6 if dim3 else 20e6, system="open", t_end=3.15e10,
                           frac_overlap=numerics["chem_frac_overlap"], frac_stress=numerics["chem_frac_stress"],
                           relax_tol=numerics["chem_relax_tol"], dt_resolve_fraction=numerics["chem_resolve_fraction"],
                           transient_fraction=numerics["chem_transient_fraction"], relax_scheme=scheme,
                           fire_check_every=fire_check, predictor=predictor)
    relax, cpu = sim.relax, [0.0]

    def timed_relax(*args, **kw):       # CPU seconds of the mechanics (robust to a loaded machine)
        c0 = time.process_time()
        try:
            return relax(*args, **kw)
        finally:
            cpu[0] += time.process_time() - c0

    sim.relax = timed_relax
    t0, c0 = time.perf_counter(), time.process_time()
    res = compact(sim, s)
    wall, cpu_all = time.perf_counter() - t0, time.process_time() - c0
    return {"scheme": scheme, "predictor": predictor, "seed": seed, "n_grains": sim.n, "stop_reason": res.stop_reason,
            "porosity_initial": res.porosity_initial, "porosity_final": res.porosity_final,
            "arrest_time_years": res.time / YEAR, "strain_vol": res.strain_vol, "strain_axial": res.strain_axial,
            "budget_rel_error": res.budget_rel_error, "chem_steps": res.n_chem_steps,
            "mech_per_chem_step": round(res.mech_steps_per_chem_step, 1), "relax_failures": res.n_relax_failures,
            "solves_per_chem_step": round(getattr(sim, "implicit_solves", 0) / max(res.n_chem_steps, 1), 2),
            "factorizations_per_chem_step": round(getattr(sim, "implicit_factorizations", 0) / max(res.n_chem_steps, 1),
                                                  2),
            "mech_wall_s": round(res.wall_split_s.get("mechanics", float("nan")), 2), "wall_s": round(wall, 2),
            "mech_cpu_s": round(cpu[0], 2), "cpu_s": round(cpu_all, 2)}


def compare(rows: list, schemes: list, seeds: list, reference: str = "damped") -> dict:
    """Per-seed differences of each scheme against ``reference`` and the seed spread of ``reference``."""
    by = {(r["scheme"], r["seed"]): r for r in rows}
    ref = [by[reference, k] for k in seeds]
    spread = {q: max(r[q] for r in ref) - min(r[q] for r in ref) for q in QUANTITIES}
    out = {"reference": reference, "spread_reference": spread}
    ok = all(r["budget_rel_error"] <= 1e-12 for r in rows)
    for sc in schemes:
        if sc == reference:
            continue
        diff = {q: max(abs(by[sc, k][q] - by[reference, k][q]) for k in seeds) for q in QUANTITIES}
        within = {q: diff[q] <= spread[q] for q in QUANTITIES}
        mech = [by[sc, k]["mech_per_chem_step"] for k in seeds]
        mref = [by[reference, k]["mech_per_chem_step"] for k in seeds]
        wall = sum(by[sc, k]["wall_s"] for k in seeds)
        wref = sum(by[reference, k]["wall_s"] for k in seeds)
        cpu = sum(by[sc, k]["mech_cpu_s"] for k in seeds)
        cref = sum(by[reference, k]["mech_cpu_s"] for k in seeds)
        out[sc] = {"max_diff": diff, "within_spread": within, "mech_per_chem_step_ratio": sum(mref) / sum(mech),
                   "wall_ratio": wref / wall, "mech_cpu_ratio": cref / cpu if cpu else float("nan")}
        ok = ok and all(within.values())
    out["same_physics"] = ok
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--3d", dest="dim3", action="store_true", help="Fig. 17 cylinder of spheres")
    ap.add_argument("--quick", action="store_true", help="small sizes (300 disks / ~370 spheres)")
    ap.add_argument("--n", type=int, default=None, help="2-D grain count (default 2000, --quick 300)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--schemes", nargs="+", default=["damped", "fire"], choices=SCHEMES)
    ap.add_argument("--reference", default=None, choices=SCHEMES,
                    help="the scheme whose seed spread judges the others (default: damped, else the first)")
    ap.add_argument("--fire-check-every", type=int, default=1, help="fire: steps between convergence checks")
    ap.add_argument("--predictor", choices=("affine", "field", "none"), default="affine",
                    help="predictor before every re-equilibration, all schemes (CompactionSettings.predictor)")
    a = ap.parse_args(argv)
    reference = a.reference or ("damped" if "damped" in a.schemes else a.schemes[0])
    schemes = [reference] + [s for s in dict.fromkeys(a.schemes) if s != reference]
    rows = []
    hdr = (f"{'scheme':>14} {'seed':>4} {'porosity':>9} {'arrest_yr':>9} {'e_vol':>8} {'e_ax':>8} {'budget':>8} "
           f"{'chem':>5} {'mech/chem':>9} {'solve/chem':>10} {'lu/chem':>7} {'mech_s':>7} {'mech_cpu':>8} {'wall_s':>7}")
    print(hdr, flush=True)
    for seed in a.seeds:
        for sc in schemes:
            r = run(a.dim3, a.quick, seed, a.n, sc, a.fire_check_every, a.predictor)
            rows.append(r)
            print(f"{sc:>14} {seed:>4} {r['porosity_final']:9.5f} {r['arrest_time_years']:9.3f} {r['strain_vol']:8.5f} "
                  f"{r['strain_axial']:8.5f} {r['budget_rel_error']:8.1e} {r['chem_steps']:5d} "
                  f"{r['mech_per_chem_step']:9.1f} {r['solves_per_chem_step']:10.2f} {r['factorizations_per_chem_step']:7.2f} "
                  f"{r['mech_wall_s']:7.1f} {r['mech_cpu_s']:8.1f} {r['wall_s']:7.1f}", flush=True)
    cmp = compare(rows, schemes, a.seeds, reference)
    for sc in schemes[1:]:
        c = cmp[sc]
        for q in QUANTITIES:
            print(f"{sc} vs {reference}, {q}: max per-seed difference {c['max_diff'][q]:.4g}, {reference} seed spread "
                  f"{cmp['spread_reference'][q]:.4g} ({'within' if c['within_spread'][q] else 'OUTSIDE'})")
        print(f"{sc}: {c['mech_per_chem_step_ratio']:.2f}x fewer mechanical iterations per chemical step, "
              f"{c['wall_ratio']:.2f}x less wall time, {c['mech_cpu_ratio']:.2f}x less mechanics CPU time (load average {os.getloadavg()[0]:.2f}, shared machine)")
    print(json.dumps({"benchmark": "relax_schemes", "dim": 3 if a.dim3 else 2, "quick": a.quick, "seeds": a.seeds,
                      "cores": len(os.sched_getaffinity(0)), "load_avg_1min": round(os.getloadavg()[0], 2),
                      "runs": rows, **cmp}))


if __name__ == "__main__":
    main()
