"""Benchmark of the chemical compaction driver (dem.compaction).

2-D (default): a pack of 2,000 grains, Gaussian 160-320 µm diameters (dem.psd convention:
sizes are diameters), porosity 0.20, 20 MPa, 300 °C, open system, run to chemical arrest.
Target < 2 min wall on 2 cores.
--3d: the Fig. 17 cylinder (radius 2 mm, height 4 mm, 180-250 µm diameters, ~5,700 spheres at pack
porosity 0.40; Fig. 17a shows 39.7 %) under the Fig. 17-18 loading, σ_eff = 39 MPa, oedometric (top platen
servoed), 300 °C, open system, to chemical arrest. Target < 30 min. The step settings default to a
study's [numerics] defaults (chemcompact.config): in 2-D frac_overlap 0.3, frac_stress 0.05, relax_tol
1e-3, dt_resolve_fraction 0.9; in 3-D the validated ones of docs/compaction.md (NUMERICS_3D:
frac_overlap 1.0, relax_tol 3e-3, dt_resolve_fraction 0.3, transient_fraction 1e-4).
--quick: small sizes (300 disks / ~370 spheres in R 0.8 mm x H 1.6 mm); --radius R (m): a 3-D cylinder of
radius R and height 2R (scaling runs).

Prints wall time, chemical steps, mechanical iterations per chemical step, the split of the wall
time between mechanics (relaxation), chemistry (contact law, concentrations, creep), geometry
(porosity, growth) and I/O (CompactionResult.wall_split_s), porosity; the last line is one JSON
object. --pore-fluid per-domain runs the per-pore-domain model (dem.porefluid).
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
from dem.compaction.settings import predictor_mode
from dem.packing import generate_pack
from dem.psd import distribution_from_diameters
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls


def build(dim3: bool, quick: bool, seed: int, cache: str | None = None, n: int | None = None,
          radius: float | None = None, serial: bool | None = None):
    from dem.packing import Pack

    t0 = time.perf_counter()
    if cache and Path(cache).exists():
        pk = Pack.load(cache)
        walls = Walls.box(pk.lo, pk.hi) if pk.shape == "box" else Walls.cylinder(
            pk.cylinder_radius, pk.lo[2], pk.hi[2], center=tuple(pk.center_xy))
    elif not dim3:
        dist = distribution_from_diameters("gaussian", d_lo=160e-6, d_hi=320e-6)
        pk = generate_pack(dist, 0.20, dim=2, n=n or (300 if quick else 2000), seed=seed)
        walls = Walls.box(pk.lo, pk.hi)
    else:
        dist = distribution_from_diameters("gaussian", d_lo=180e-6, d_hi=250e-6)
        R = radius or (0.8e-3 if quick else 2e-3)
        H = 2.0 * R
        pk = generate_pack(dist, 0.40, dim=3, shape="cylinder", cylinder_radius=R, cylinder_height=H, seed=seed)
        walls = Walls.cylinder(R, pk.lo[2], pk.hi[2], center=tuple(pk.center_xy))
    if cache and not Path(cache).exists():
        pk.save(cache)
    pk.info["benchmark_generate_s"] = time.perf_counter() - t0      # 0-ish when read from the cache
    sim = Simulation((pk.centers, pk.radii), walls, Material(friction=0.5), contact_state=("chemistry",), serial=serial)
    return sim, pk, time.perf_counter() - t0


def bench_settings(dim3: bool, **over) -> CompactionSettings:
    """The benchmark's compaction settings (20 MPa in 2-D, 39 MPa in 3-D, 300 °C, open, to arrest,
    the step controls of a study's [numerics] defaults, chemcompact.config) with ``over`` on top."""
    nm = validate({"pack": {"dim": 3 if dim3 else 2}})["numerics"]
    kw = {"temperature": 573.15, "stress": 39e6 if dim3 else 20e6, "system": "open", "t_end": 3.15e10,
          "frac_overlap": nm["chem_frac_overlap"], "frac_stress": nm["chem_frac_stress"],
          "relax_tol": nm["chem_relax_tol"], "stress_tol": 5e-3, "dt_resolve_fraction": nm["chem_resolve_fraction"],
          "transient_fraction": nm["chem_transient_fraction"], "porosity_refresh": 5e-3, "relax_check_every": 25}
    kw.update(over)
    return CompactionSettings(**kw)


def _rounded(split: dict) -> dict:
    return {k: round(v, 3) for k, v in split.items()}


def split_text(split: dict, wall: float) -> str:
    """'mechanics 41.2 s (82 %), chemistry ...' of a CompactionResult.wall_split_s."""
    return ", ".join(f"{k} {v:.1f} s ({100 * v / wall:.0f} %)" for k, v in split.items()) if wall > 0 else ""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--3d", dest="dim3", action="store_true", help="Fig. 17 cylinder of spheres")
    ap.add_argument("--quick", action="store_true", help="small sizes")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--stress", type=float, default=None, help="Pa (default 20 MPa in 2-D, 39 MPa in 3-D)")
    ap.add_argument("--temperature", type=float, default=573.15, help="K")
    ap.add_argument("--frac-overlap", type=float, default=None, help="default: [numerics] chem_frac_overlap (0.3, 3-D 1.0)")
    ap.add_argument("--frac-stress", type=float, default=None, help="default: [numerics] chem_frac_stress (0.05)")
    ap.add_argument("--relax-tol", type=float, default=None,
                    help="unbalanced-force ratio of sim.relax (default: [numerics] chem_relax_tol, 1e-3, 3-D 3e-3)")
    ap.add_argument("--radius", type=float, default=None, help="3-D cylinder radius (m), height 2 x radius")
    ap.add_argument("--porosity-refresh", type=float, default=5e-3,
                    help="3-D: exact porosity again after this change (0: every step)")
    ap.add_argument("--stress-tol", type=float, default=5e-3, help="servo stress tolerance of sim.relax")
    ap.add_argument("--t-end", type=float, default=3.15e10, help="s (arrest normally comes first)")
    ap.add_argument("--max-steps", type=int, default=1_000_000)
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--kernels", choices=("auto", "serial", "threads"), default="auto",
                    help="engine kernels: auto (serial below 20,000 grains), serial, or threaded")
    ap.add_argument("--wall-limit", type=float, default=None,
                    help="s: stop after this wall time and report the state reached (for projections)")
    ap.add_argument("--n", type=int, default=None, help="2-D grain count (default 2000, --quick 300)")
    ap.add_argument("--resolve", type=float, default=None,
                    help="dt_resolve_fraction (default: [numerics] chem_resolve_fraction, 0.9, 3-D 0.3)")
    ap.add_argument("--transient", type=float, default=None,
                    help="transient_fraction: contacts with creep time < this x t do not set the step "
                         "(default: [numerics] chem_transient_fraction, 0, 3-D 1e-4)")
    ap.add_argument("--check-every", type=int, default=25, help="mechanical steps between relax convergence checks")
    ap.add_argument("--relax-scheme", default=None,
                    help="re-equilibration scheme (CompactionSettings.relax_scheme; default: the settings' default)")
    ap.add_argument("--runlog", help="write the run log (CSV) here")
    ap.add_argument("--pack", help="cache the generated pack in this .npz (reused when it exists)")
    ap.add_argument("--no-predictor", action="store_true", help="no predictor before re-equilibration (--predictor none)")
    ap.add_argument("--predictor", choices=("affine", "field", "none"), default=None,
                    help="predictor before re-equilibration (CompactionSettings.predictor): affine pre-strain, or "
                         "the last step's displacement field scaled to this step (default: the settings' default)")
    ap.add_argument("--pore-fluid", choices=("well-mixed", "per-domain"), default="well-mixed",
                    help="one pore reservoir, or one per Delaunay pore domain (dem.porefluid)")
    ap.add_argument("--pore-diffusivity", type=float, default=1e-9, help="m2/s, per-domain exchange")
    a = ap.parse_args(argv)
    if a.stress is None:
        a.stress = 39e6 if a.dim3 else 20e6
    numerics = validate({"pack": {"dim": 3 if a.dim3 else 2}})["numerics"]   # a study's step defaults
    for name, key in (("frac_overlap", "chem_frac_overlap"), ("frac_stress", "chem_frac_stress"),
                      ("relax_tol", "chem_relax_tol"), ("resolve", "chem_resolve_fraction"),
                      ("transient", "chem_transient_fraction")):
        if getattr(a, name) is None:
            setattr(a, name, numerics[key])
    sim, pk, t_pack = build(a.dim3, a.quick, a.seed, a.pack, a.n, a.radius,
                           {"auto": None, "serial": True, "threads": False}[a.kernels])
    t_gen = pk.info["benchmark_generate_s"]
    # on a fresh clone both parts are mostly Numba compilation (cached afterwards): benchmarks/packing.py
    print(f"pack: {sim.n} grains, dim {sim.dim}, porosity {pk.porosity:.4f}, built in {t_pack:.1f} s "
          f"(generation {t_gen:.1f} s, engine set-up {t_pack - t_gen:.1f} s)", flush=True)
    predictor = "none" if a.no_predictor else (a.predictor or CompactionSettings.predictor)
    s = CompactionSettings(temperature=a.temperature, stress=a.stress, system="open", t_end=a.t_end,
                           frac_overlap=a.frac_overlap, frac_stress=a.frac_stress, max_chem_steps=a.max_steps,
                           relax_tol=a.relax_tol, stress_tol=a.stress_tol,
                           predictor=predictor, dt_resolve_fraction=a.resolve, pore_fluid=a.pore_fluid,
                           pore_diffusivity=a.pore_diffusivity, porosity_refresh=a.porosity_refresh,
                           relax_check_every=a.check_every, transient_fraction=a.transient,
                           **({} if a.relax_scheme is None else {"relax_scheme": a.relax_scheme}))
    t_last = [time.perf_counter()]
    last = {}
    mech_sum = [0]

    class _WallLimit(Exception):
        pass

    def prog(d):
        last.update(d)
        mech_sum[0] += d["mech_steps"]
        if a.wall_limit is not None and time.perf_counter() - t0 > a.wall_limit:
            raise _WallLimit
        if a.progress and time.perf_counter() - t_last[0] > 10:
            t_last[0] = time.perf_counter()
            print(f"  step {d['step']} t={d['time']:.3e} s dt={d['dt']:.2e} porosity {d['porosity']:.4f} "
                  f"mech {d['mech_steps']} over {d['n_over']} max sigma/sigma_c {d['sigma_ratio_max']:.3f}",
                  flush=True)

    runlog = None
    if a.runlog:
        from chemcompact.results import RUNLOG_COLUMNS, Table

        runlog = Table(a.runlog, RUNLOG_COLUMNS)
    c0 = time.process_time()
    t0 = time.perf_counter()
    try:
        res = compact(sim, s, runlog=runlog, progress=prog)
    except _WallLimit:
        res = None
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    run = {"benchmark": "compaction", "dim": sim.dim, "n_grains": sim.n, "quick": a.quick,
           "cores": len(os.sched_getaffinity(0)), "stress_Pa": a.stress, "temperature_K": a.temperature,
           "frac_overlap": a.frac_overlap, "frac_stress": a.frac_stress, "relax_tol": a.relax_tol,
           "stress_tol": a.stress_tol, "dt_resolve_fraction": a.resolve, "transient_fraction": a.transient,
           "predictor": predictor_mode(s), "pore_fluid": a.pore_fluid,
           "relax_scheme": getattr(s, "relax_scheme", "damped")}
    if res is None:
        st = last["step"]
        print(f"wall limit {a.wall_limit:.0f} s reached: {wall:.1f} s (CPU {cpu:.1f} s), {st} chemical steps, "
              f"{mech_sum[0] / st:.0f} mechanical iterations per chemical step, t = {last['time']:.3e} s "
              f"({last['time'] / 3.15576e7:.3f} years), porosity {last['porosity']:.4f}, dt {last['dt']:.3e} s; "
              f"load average {os.getloadavg()[0]:.2f}")
        print(json.dumps({**run, "stop_reason": "wall_limit", "wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
                          "pack_s": round(t_pack, 2), "chem_steps": st,
                          "mech_steps_per_chem_step": round(mech_sum[0] / st, 1), "time_s": last["time"],
                          "dt_s": last["dt"], "porosity": last["porosity"],
                          "wall_split_s": _rounded(last["wall_split_s"]),
                          "load_avg_1min": round(os.getloadavg()[0], 2)}))
        return
    why = {"arrested": "chemical arrest: every contact has sigma_a <= sigma_c (1 + arrest_tol)",
           "t_end": "reached t_end before arrest", "max_steps": "hit --max-steps before arrest"}[res.stop_reason]
    out = {**run, "wall_s": round(wall, 2), "cpu_s": round(cpu, 2), "pack_s": round(t_pack, 2),
           "pack_generate_s": round(pk.info["benchmark_generate_s"], 2), "stop_reason": res.stop_reason,
           "time_s": res.time, "time_years": res.time / 3.15576e7, "chem_steps": res.n_chem_steps,
           "mech_steps_per_chem_step": round(res.mech_steps_per_chem_step, 1),
           "porosity_initial": res.porosity_initial, "porosity_final": res.porosity_final,
           "strain_vol": res.strain_vol, "budget_rel_error": res.budget_rel_error,
           "relax_failures": res.n_relax_failures,
           "porosity_exact_measurements": res.n_porosity_exact,
           "porosity_track_error": res.porosity_track_error, "wall_split_s": _rounded(res.wall_split_s),
           "wall_split_fraction": {k: round(v / res.wall_time_s, 3) for k, v in res.wall_split_s.items()},
           "load_avg_1min": round(os.getloadavg()[0], 2)}
    print(f"wall time {wall:.1f} s (CPU {cpu:.1f} s), {res.n_chem_steps} chemical steps, {res.mech_steps_per_chem_step:.0f} "
          f"mechanical iterations per chemical step, stop: {res.stop_reason} at {res.time / 3.15576e7:.2f} years")
    print("wall split: " + split_text(res.wall_split_s, res.wall_time_s))
    print(f"porosity {res.porosity_initial:.4f} -> {res.porosity_final:.4f}, volumetric strain {res.strain_vol:.4f}, "
          f"mass budget error {res.budget_rel_error:.1e}")
    print(f"stopped: {why}; load average {os.getloadavg()[0]:.2f}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
