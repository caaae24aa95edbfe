"""Accuracy of the chemical step controls of the compaction driver against the seed spread.

The chemical time step (dem.compaction.timestep: frac_overlap of the elastic overlap, frac_stress
of σ_a − σ_c, over the contacts carrying dt_resolve_fraction of the creep work; step_control
"contact" at the worst of those contacts, "power" on their creep-power weighted mean) sets how
many chemical steps a run takes. This script runs the 2-D benchmark case (benchmarks/compaction.py:
Gaussian 160-320 µm, porosity 0.20, 20 MPa, 300 °C, open, to arrest; 300 grains, --n 2000 for
the benchmark size), or with --3d the 3-D benchmark case in a cylinder of radius --radius (180-250
µm spheres, height 2R, 39 MPa oedometric; 0.8 mm: ~360 spheres) over several seeds with

- ``half``: frac_overlap and frac_stress halved (the reference of each seed),
- ``default``: a study's [numerics] defaults (chemcompact.config),
- larger steps (``2x_overlap``, ``2x_stress``, ``2x_both``, ``resolve_0.6``, ...; --variants),
- ``power``, ``power_0.7``, ``power_0.5``: step_control "power" at 1, 0.7 and 0.5 × the default
  fractions, ``power_overlap``: step_control "power-overlap",
- ``transient_1e-3``, ``transient_1e-2``: transient_fraction 1e-3 or 1e-2 (3-D default 1e-4),
  ``power_transient_1e-3``: "power" with transient_fraction 1e-3,

and reports for each variant, per seed against that seed's ``half`` run: the porosity path
difference max |Δφ(t)| at matched times (both paths linear in t between steps, constant after
arrest, on a log-spaced time grid from the first step to the later arrest), |Δφ_final| and the
relative arrest-time difference; and the seed spread of the reference runs: the largest
difference between two seeds' paths at matched times, the range of φ_final and of the arrest
time (relative to their mean). A variant is within the seed spread when its worst error over the
seeds is at most the seed spread on all three measures.

--bounds also counts which limit set each step (the overlap or stress bound and at which kind of
contact, the growth cap, stage clipping). Prints a table; the last line is one JSON object. The machine load inflates the wall times:
the chemical steps and mechanical iterations are the load-free counts.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import pickle
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.compaction import bench_settings, build
from dem.compaction import compact
from dem.compaction.timestep import recording_bounds

# variant name -> (multiplier of frac_overlap, of frac_stress, dt_resolve_fraction or None, step_control,
# transient_fraction or None)
VARIANTS = {"half": (0.5, 0.5, None, "contact", None), "default": (1.0, 1.0, None, "contact", None),
            "2x_overlap": (2.0, 1.0, None, "contact", None), "2x_stress": (1.0, 2.0, None, "contact", None),
            "2x_both": (2.0, 2.0, None, "contact", None), "4x_overlap": (4.0, 1.0, None, "contact", None),
            "resolve_0.6": (1.0, 1.0, 0.6, "contact", None), "power": (1.0, 1.0, None, "power", None),
            "power_0.7": (0.7, 0.7, None, "power", None), "power_0.5": (0.5, 0.5, None, "power", None),
            "power_overlap": (1.0, 1.0, None, "power-overlap", None),
            "transient_1e-3": (1.0, 1.0, None, "contact", 1e-3), "transient_1e-2": (1.0, 1.0, None, "contact", 1e-2),
            "power_transient_1e-3": (1.0, 1.0, None, "power", 1e-3)}


def run_case(n: int, seed: int, variant: str, scheme: str | None = None, dim3: bool = False,
             radius: float | None = None, bounds: bool = False) -> dict:
    """One run to arrest: the porosity path (time, φ) with φ at t = 0, counts, wall time, split;
    with ``bounds`` the step bounds of every step (dem.compaction.timestep.step_bounds)."""
    fo, fs, resolve, control, transient = VARIANTS[variant]
    base = bench_settings(dim3)
    over = {"frac_overlap": base.frac_overlap * fo, "frac_stress": base.frac_stress * fs, "step_control": control}
    if resolve is not None:
        over["dt_resolve_fraction"] = resolve
    if transient is not None:
        over["transient_fraction"] = transient
    if scheme is not None:
        over["relax_scheme"] = scheme
    s = bench_settings(dim3, **over)
    sim, _pk, _ = build(dim3, False, seed, n=None if dim3 else n, radius=radius if dim3 else None)
    t, phi, dts, rec = [0.0], [np.nan], [], []

    def progress(d):
        t.append(d["time"])
        phi.append(d["porosity"])
        dts.append(d["dt"])

    with recording_bounds(rec.append) if bounds else _nothing():
        res = compact(sim, s, progress=progress)
    phi[0] = res.porosity_initial
    return {"variant": variant, "seed": seed, "n": sim.n, "frac_overlap": s.frac_overlap,
            "frac_stress": s.frac_stress, "dt_resolve_fraction": s.dt_resolve_fraction, "step_control": s.step_control,
            "transient_fraction": s.transient_fraction,
            "stop_reason": res.stop_reason, "t": np.array(t), "phi": np.array(phi),
            "porosity_final": res.porosity_final, "arrest_s": res.time, "chem_steps": res.n_chem_steps,
            "iters_per_step": res.mech_steps_per_chem_step, "wall_s": res.wall_time_s,
            "wall_split_s": res.wall_split_s, "budget_rel_error": res.budget_rel_error,
            "bounds": bound_census(rec, dts, s.arrest_tol) if bounds else None}


@contextlib.contextmanager
def _nothing():
    yield


def bound_census(rec: list, dts: list, arrest_tol: float) -> dict:
    """Share of the steps set by each limit: the overlap or stress bound of time_step (split by the
    binding contact: "marginal" within 10 × arrest_tol of σ_c, "fresh" with a creep time δ_e/U̇
    below 1e-3 t, else "mature"), the growth cap or the stage/t_end clipping (the step taken is
    shorter than time_step's); and the median σ_a/σ_c of the binding contacts."""
    n = min(len(rec), len(dts))
    out = {"steps": n}
    keys = []
    for r, dt in zip(rec[:n], dts[:n]):
        if dt < r["dt"] * (1.0 - 1e-9):
            keys.append("growth_cap_or_clip")
        elif r["bound"] == "none":
            keys.append("none")
        else:
            kind = ("marginal" if r["sigma_ratio"] <= 1.0 + 10.0 * arrest_tol else
                    "fresh" if r["creep_time_over_t"] < 1e-3 else "mature")
            keys.append(f"{r['bound']}_{kind}")
    for k in sorted(set(keys)):
        out[k] = round(keys.count(k) / max(n, 1), 4)
    for b in ("overlap", "stress"):
        sr = [r["sigma_ratio"] for r in rec[:n] if r["bound"] == b]
        out[f"{b}_sigma_ratio_median"] = float(np.median(sr)) if sr else None
    el = [r["elastic_over_dc"] for r in rec[:n] if "elastic_over_dc" in r]
    out["binding_elastic_over_dc_median"] = float(np.median(el)) if el else None
    out["ratio_stress_over_overlap_median"] = float(np.median([r["dt_stress"] / r["dt_overlap"] for r in rec[:n]
                                                               if np.isfinite(r["dt_overlap"])] or [np.nan]))
    return out


def cached_run(a, seed: int, variant: str) -> dict:
    """run_case for the arguments ``a``, read from / written to ``a.cache`` when given."""
    if not a.cache:
        return run_case(a.n, seed, variant, a.relax_scheme, a.dim3, a.radius, a.bounds)
    size = f"3d_R{a.radius:g}" if a.dim3 else f"2d_n{a.n}"
    f = Path(a.cache) / f"{size}_s{seed}_{variant}_{a.relax_scheme or 'default'}.pkl"
    if f.exists():
        with open(f, "rb") as fh:
            r = pickle.load(fh)
        if r["bounds"] is not None or not a.bounds:
            return r
    r = run_case(a.n, seed, variant, a.relax_scheme, a.dim3, a.radius, a.bounds)
    f.parent.mkdir(parents=True, exist_ok=True)
    with open(f, "wb") as fh:
        pickle.dump(r, fh)
    return r


def path_at(r: dict, grid: np.ndarray) -> np.ndarray:
    """φ of run ``r`` at the times ``grid``: linear in t between steps, constant after arrest."""
    return np.interp(grid, r["t"], r["phi"])


def time_grid(runs, n: int = 400) -> np.ndarray:
    """Log-spaced times from the earliest first step to the latest end of ``runs``, with t = 0."""
    t0 = min(float(r["t"][1]) for r in runs if r["t"].size > 1)
    t1 = max(float(r["t"][-1]) for r in runs)
    return np.concatenate([[0.0], np.geomspace(t0, t1, n)])


def compare(a: dict, b: dict) -> dict:
    """Path, final-porosity and arrest-time differences of run ``a`` against run ``b``."""
    g = time_grid([a, b])
    return {"max_dphi": float(np.max(np.abs(path_at(a, g) - path_at(b, g)))),
            "dphi_final": abs(a["porosity_final"] - b["porosity_final"]),
            "rel_darrest": abs(a["arrest_s"] - b["arrest_s"]) / b["arrest_s"]}


def seed_spread(runs) -> dict:
    """Spread of the seeds' runs: the largest path difference of two seeds at matched times, the
    range of φ_final and of the arrest time (relative to its mean)."""
    paths = max(compare(a, b)["max_dphi"] for a, b in itertools.combinations(runs, 2))
    pf = [r["porosity_final"] for r in runs]
    ta = [r["arrest_s"] for r in runs]
    return {"max_dphi": paths, "dphi_final": max(pf) - min(pf), "rel_darrest": (max(ta) - min(ta)) / np.mean(ta)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300, help="grains (300: the --quick case; 2000: the benchmark)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--variants", nargs="+", default=["default", "2x_overlap", "2x_stress", "2x_both"],
                    choices=[v for v in VARIANTS if v != "half"], help="step controls compared with 'half'")
    ap.add_argument("--relax-scheme", default=None, help="CompactionSettings.relax_scheme (default: its default)")
    ap.add_argument("--3d", dest="dim3", action="store_true",
                    help="a 3-D cylinder of spheres (benchmarks/compaction.py --3d) of radius --radius")
    ap.add_argument("--radius", type=float, default=0.8e-3, help="3-D cylinder radius (m), height 2 x radius "
                    "(0.8e-3: ~360 spheres, the --quick cylinder)")
    ap.add_argument("--cache", help="keep each run here (pickle per dimension, size, seed, variant, scheme) and "
                    "reuse it: a later call with more variants reruns only the new ones")
    ap.add_argument("--bounds", action="store_true",
                    help="also count which limit set each step (overlap/stress bound at which contacts, growth "
                         "cap or clipping; dem.compaction.timestep.step_bounds)")
    a = ap.parse_args(argv)
    if len(a.seeds) < 3:
        ap.error("give at least 3 seeds: the seed spread is the yardstick")
    t0 = time.perf_counter()
    runs = {}
    for v in ["half", *a.variants]:
        for seed in a.seeds:
            r = cached_run(a, seed, v)
            runs[v, seed] = r
            print(f"{v:>12} seed {seed}: {r['chem_steps']:5d} chem steps x {r['iters_per_step']:6.1f} it, "
                  f"phi {r['phi'][0]:.4f} -> {r['porosity_final']:.4f}, arrest {r['arrest_s']:.4e} s, "
                  f"{r['stop_reason']}, budget {r['budget_rel_error']:.1e}, wall {r['wall_s']:.1f} s", flush=True)
            if r["bounds"]:
                print(f"{'':>12} step set by: {json.dumps(r['bounds'])}", flush=True)
    spread = seed_spread([runs["half", s] for s in a.seeds])
    rows = []
    for v in ["half", *a.variants]:
        err = [compare(runs[v, s], runs["half", s]) for s in a.seeds]
        worst = {k: max(e[k] for e in err) for k in spread}
        ratio = {k: worst[k] / spread[k] if spread[k] > 0 else float("inf") for k in spread}
        steps = float(np.mean([runs[v, s]["chem_steps"] for s in a.seeds]))
        rows.append({"variant": v, "frac_overlap": runs[v, a.seeds[0]]["frac_overlap"],
                     "frac_stress": runs[v, a.seeds[0]]["frac_stress"],
                     "dt_resolve_fraction": runs[v, a.seeds[0]]["dt_resolve_fraction"],
                     "step_control": runs[v, a.seeds[0]]["step_control"],
                     "transient_fraction": runs[v, a.seeds[0]]["transient_fraction"],
                     "budget_rel_error_max": max(runs[v, s]["budget_rel_error"] for s in a.seeds),
                     "bounds": [runs[v, s]["bounds"] for s in a.seeds] if a.bounds else None,
                     "chem_steps_mean": steps,
                     "iters_per_step_mean": float(np.mean([runs[v, s]["iters_per_step"] for s in a.seeds])),
                     "wall_s_mean": float(np.mean([runs[v, s]["wall_s"] for s in a.seeds])),
                     "all_arrested": all(runs[v, s]["stop_reason"] == "arrested" for s in a.seeds),
                     "error_vs_half": worst, "error_over_spread": ratio,
                     "within_seed_spread": v == "half" or all(x <= 1.0 for x in ratio.values())})
    print(f"\nseed spread ({len(a.seeds)} seeds, 'half' runs): max |dphi(t)| {spread['max_dphi']:.2e}, "
          f"phi_final range {spread['dphi_final']:.2e}, arrest time range {100 * spread['rel_darrest']:.1f} %")
    print(f"{'variant':>12} {'ctl':>7} {'f_ov':>5} {'f_st':>5} {'steps':>7} {'it/st':>6} {'wall s':>7} "
          f"{'max|dphi|':>9} {'dphi_fin':>9} {'d_arrest':>8}  within")
    for r in rows:
        e, q = r["error_vs_half"], r["error_over_spread"]
        print(f"{r['variant']:>12} {r['step_control']:>7} {r['frac_overlap']:5.2f} {r['frac_stress']:5.3f} {r['chem_steps_mean']:7.0f} "
              f"{r['iters_per_step_mean']:6.1f} {r['wall_s_mean']:7.1f} {e['max_dphi']:9.2e} {e['dphi_final']:9.2e} "
              f"{100 * e['rel_darrest']:7.2f}%  {r['within_seed_spread']} (x{max(q.values()):.2f} of spread)")
    safe = [r["variant"] for r in rows if r["variant"] not in ("half", "default") and r["within_seed_spread"]
            and r["all_arrested"]]
    print(f"larger steps within the seed spread: {', '.join(safe) if safe else 'none'}; "
          f"total {time.perf_counter() - t0:.0f} s, load average {os.getloadavg()[0]:.2f}")
    print(json.dumps({"benchmark": "compaction_accuracy", "dim": 3 if a.dim3 else 2,
                      "n_grains": [runs["half", s]["n"] for s in a.seeds],
                      "radius_m": a.radius if a.dim3 else None, "seeds": a.seeds,
                      "relax_scheme": a.relax_scheme or bench_settings(False).relax_scheme, "seed_spread": spread,
                      "variants": rows,
                      "larger_steps_within_spread": safe, "cores": len(os.sched_getaffinity(0)),
                      "load_avg_1min": round(os.getloadavg()[0], 2)}))


if __name__ == "__main__":
    main()
