"""Network vs. Stokes permeability on DEM compaction sequences: the data behind docs/crosscheck.md.

For every pack (PSD x generated porosity x seed) the DEM compacts it oedometrically
(top wall servoed to each stress, lateral walls fixed, ``chemcompact.crosscheck``);
every stage gets k_cal (Stokes-calibrated network, porescale.throats), k_eq28, k_hr
(network, Eq. 28 / hydraulic radius), k_avg (Eq. 31),
k_lub (network with lubrication throats, diagnostic) and k_Stokes along x and y.
Prints one row per stage and direction, then band statistics; the last line is one
JSON object.

    .venv/bin/python benchmarks/crosscheck.py                # 18 packs x 4 stages, ~15 min on 2 cores
    .venv/bin/python benchmarks/crosscheck.py --quick        # 3 packs
    .venv/bin/python benchmarks/crosscheck.py --converge 2   # + mesh convergence on the first 2 packs
    .venv/bin/python benchmarks/crosscheck.py --skip2d --dim3 1 --n3 100   # 3-D: 100 spheres, 2 stages x 3 axes
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from chemcompact_core.errors import ConvergenceError
from chemcompact.crosscheck import (
    AXES,
    chemical_sequence,
    compare,
    dem_pack,
    lubrication_permeability,
    oedometric_sequence,
)

PSDS = ("gaussian", "uniform", "bimodal")
POROSITIES = (0.15, 0.2, 0.25)
STRESSES = (2e7, 4e7, 6e7)


def _stats(x):
    x = np.asarray([v for v in x if np.isfinite(v)], float)
    if not x.size:
        return {"count": 0}
    return {"count": int(x.size), "min": float(x.min()), "p05": float(np.percentile(x, 5)),
            "median": float(np.median(x)), "p95": float(np.percentile(x, 95)), "max": float(x.max()),
            "log10_sd": float(np.std(np.log10(x)))}


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=60, help="grains per pack (default 60)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[101, 102], help="seeds per PSD x porosity")
    ap.add_argument("--resolution", type=float, default=1.5, help="Stokes elements per median radius")
    ap.add_argument("--converge", type=int, default=0, help="mesh-convergence check on the first N packs")
    ap.add_argument("--quick", action="store_true", help="3 packs (gaussian, seeds 101..103, porosity 0.2)")
    ap.add_argument("--out", type=str, default="", help="also write the rows as JSON lines here")
    ap.add_argument("--chemical", type=int, default=0,
                    help="also N pressure-solution sequences per PSD (20 MPa, 300 C, stages 0/1e7/1e8 s; not in the band)")
    ap.add_argument("--skip2d", action="store_true", help="no 2-D packs (with --dim3)")
    ap.add_argument("--dim3", type=int, default=0,
                    help="also N 3-D packs (--n3 spheres, porosity 0.40; stage 0 and oedometric --stress3; Stokes on "
                         "every axis at --resolution3)")
    ap.add_argument("--n3", type=int, default=100, help="spheres per 3-D pack")
    ap.add_argument("--stress3", type=float, default=6e7, help="oedometric stress of the 3-D stage 1 [Pa]")
    ap.add_argument("--resolution3", type=float, default=2.0, help="3-D Stokes elements per median radius")
    ap.add_argument("--save-snapshots", default="", help="write the 3-D stage snapshots (.npz) to this folder")
    ap.add_argument("--side-bc", default="free-slip", choices=("free-slip", "no-slip"),
                    help="side walls of Stokes and the calibrated network")
    return ap.parse_args(argv)


def run_2d(a):
    """The oedometric sequences of every 2-D pack: (rows, skipped, convergence checks, n_configs)."""
    configs = ([("gaussian", 0.2, s) for s in (101, 102, 103)] if a.quick else
               [(p, phi, s) for p in PSDS for phi in POROSITIES for s in a.seeds])
    if a.skip2d:
        configs = []
    rows, skipped, conv = [], [], []
    hdr = (f"{'psd':8s} {'phi0':>5s} {'seed':>4s} {'st':>2s} {'ax':>2s} {'phi':>6s} {'phi_h':>6s} "
           f"{'k_stokes':>9s} {'cal/S':>6s} {'eq28/S':>7s} {'hr/S':>6s} {'lub/S':>6s} {'avg31/S':>7s}")
    print(hdr)
    for ip, (psd, phi0, seed) in enumerate(configs):
        try:
            pack = dem_pack(a.n, phi0, seed=seed, psd=psd)
            snaps = oedometric_sequence(pack, STRESSES)
        except ConvergenceError as exc:
            skipped.append(f"{psd} {phi0} {seed}: {exc}")
            print(f"# skipped {psd} {phi0} {seed}: {exc}")
            continue
        for s in snaps:
            r = compare(s, resolution=a.resolution, side_bc=a.side_bc)
            r.update(psd=psd, phi0=phi0, seed=seed)
            for ax in range(s.dim):
                kl = lubrication_permeability(s, ax)
                r[f"k_lub_{AXES[ax]}"] = kl
                ks = r[f"k_stokes_{AXES[ax]}"]
                r[f"ratio_lub_{AXES[ax]}"] = kl / ks if ks > 0 else math.nan
                r[f"ratio_avg_{AXES[ax]}"] = r["k_avg_eq31"] / ks if ks > 0 else math.nan
                print(f"{psd:8s} {phi0:5.2f} {seed:4d} {s.stage:2d} {AXES[ax]:>2s} {r['porosity']:6.3f} "
                      f"{r['porosity_h']:6.3f} {ks:9.3e} {r[f'ratio_cal_{AXES[ax]}']:6.3f} "
                      f"{r[f'ratio_eq28_{AXES[ax]}']:7.3f} "
                      f"{r[f'ratio_hr_{AXES[ax]}']:6.3f} {r[f'ratio_lub_{AXES[ax]}']:6.3f} "
                      f"{r[f'ratio_avg_{AXES[ax]}']:7.3f}", flush=True)
            rows.append(r)
            if ip < a.converge:
                from porescale.stokes import converged_permeability
                for ax in range(s.dim):
                    c = converged_permeability(s, ax, start_resolution=a.resolution, rtol=0.005)
                    d = abs(r[f"k_stokes_{AXES[ax]}"] - c["k"]) / c["k"] if c["k"] > 0 else 0.0
                    conv.append({"psd": psd, "seed": seed, "stage": s.stage, "axis": AXES[ax], "rel_diff": d,
                                 "levels": c["resolutions"], "k_levels": c["k_levels"], "converged": c["converged"]})
                    print(f"#   convergence {AXES[ax]}: k(res {a.resolution}) vs converged "
                          f"(res {c['resolutions'][-1]:.2f}): {d:.2%}", flush=True)
    return rows, skipped, conv, len(configs)


def run_chemical(a):
    """``--chemical`` pressure-solution sequences per PSD: their rows."""
    rows_ch = []
    for psd in PSDS if a.chemical else ():
        for seed in range(201, 201 + a.chemical):
            snaps = chemical_sequence(dem_pack(a.n, 0.2, seed=seed, psd=psd))
            for s in snaps:
                r = compare(s, resolution=a.resolution, side_bc=a.side_bc)
                r.update(psd=psd, phi0=0.2, seed=seed, mechanism="chemical")
                for ax in range(s.dim):
                    kl = lubrication_permeability(s, ax)
                    r[f"k_lub_{AXES[ax]}"] = kl
                    r[f"ratio_lub_{AXES[ax]}"] = kl / r[f"k_stokes_{AXES[ax]}"]
                    print(f"chem {psd:8s} {seed:4d} {s.stage:2d} {AXES[ax]:>2s} {r['porosity']:6.3f} "
                          f"{r['porosity_h']:6.3f} {r[f'k_stokes_{AXES[ax]}']:9.3e} "
                          f"{r[f'ratio_cal_{AXES[ax]}']:6.3f} {r[f'ratio_eq28_{AXES[ax]}']:7.3f} {r[f'ratio_hr_{AXES[ax]}']:6.3f} "
                          f"{r[f'ratio_lub_{AXES[ax]}']:6.3f}", flush=True)
                rows_ch.append(r)
    return rows_ch


def run_3d(a):
    """``--dim3`` 3-D packs, stage 0 and one oedometric stage: their rows."""
    rows3 = []
    for seed in range(1, a.dim3 + 1):
        pack = dem_pack(a.n3, 0.40, seed=seed, dim=3)
        for s3 in oedometric_sequence(pack, (a.stress3,)):
            if a.save_snapshots:
                from porescale.snapshot import write_snapshot
                write_snapshot(Path(a.save_snapshots) / f"pack3d_{a.n3}_{seed}_{s3.stage}.npz", s3)
            r = compare(s3, resolution=a.resolution3, side_bc=a.side_bc)
            r.update(seed=seed)
            rows3.append(r)
            la = AXES[s3.loading_axis]
            perp = [x for x in AXES[:3] if x != la]
            for m in ("cal", "eq28", "hr", "stokes"):
                r[f"aniso_{m}"] = r[f"k_{m}_{la}"] / np.mean([r[f"k_{m}_{x}"] for x in perp])
            print(f"3-D seed {seed} stage {s3.stage}: phi {r['porosity']:.3f}, strain {r.get('strain_axial', 0):.3f}, "
                  + ", ".join(f"{x}: k_S {r[f'k_stokes_{x}']:.3e} ({r[f'stokes_unknowns_{x}']} unk) "
                              f"cal/S {r[f'ratio_cal_{x}']:.3f} eq28/S {r[f'ratio_eq28_{x}']:.3f} "
                              f"hr/S {r[f'ratio_hr_{x}']:.3f}" for x in AXES[:3])
                  + f"; k_par/k_perp: Stokes {r['aniso_stokes']:.3f} cal {r['aniso_cal']:.3f} "
                    f"eq28 {r['aniso_eq28']:.3f} hr {r['aniso_hr']:.3f} ({r['t_stokes_s']:.0f} s)", flush=True)
    return rows3


def summary(a, rows, skipped, conv, n_configs, rows_ch, rows3, wall_s):
    """Band statistics, monotonicity and direction ordering of all rows: the JSON object."""
    # ---- statistics
    def collect(tag, pick=lambda r, ax: True):
        return [r[f"ratio_{tag}_{AXES[ax]}"] for r in rows for ax in range(r["dim"]) if pick(r, ax)]

    out = {"benchmark": "crosscheck", "n_grains": a.n, "n_packs": n_configs - len(skipped),
           "n_stages": len(rows), "resolution": a.resolution, "wall_s": wall_s}
    for tag in ("cal", "eq28", "hr", "lub", "avg"):
        out[f"ratio_{tag}"] = _stats(collect(tag))
        out[f"ratio_{tag}_stage0"] = _stats(collect(tag, lambda r, ax: r["stage"] == 0))
    # monotonic decrease along each sequence and ordering of directions (parallel = y vs perpendicular = x)
    mono = {m: 0 for m in ("cal", "eq28", "hr", "lub", "stokes")}
    nseq = 0
    agree = {m: 0 for m in ("cal", "eq28", "hr", "lub")}
    nord = 0
    keyf = lambda r: (r["psd"], r["phi0"], r["seed"])
    seqs = {}
    for r in rows:
        seqs.setdefault(keyf(r), []).append(r)
    for seq in seqs.values():
        seq.sort(key=lambda r: r["stage"])
        comp = [r for r in seq if r["stage"] >= 1]   # stage 0 -> 1 can unload (pack relaxes against the walls)
        for ax in "xy":
            nseq += 1
            for m in mono:
                k = [r[f"k_{m}_{ax}"] for r in comp]
                mono[m] += int(all(k[i + 1] < k[i] for i in range(len(k) - 1)))
        for r in comp[1:]:
            ks = r["k_stokes_y"] / r["k_stokes_x"]
            if abs(math.log(ks)) < math.log(1.2):
                continue   # Stokes itself sees < 20 % anisotropy: no ordering to compare
            nord += 1
            for m in agree:
                agree[m] += int((r[f"k_{m}_y"] > r[f"k_{m}_x"]) == (ks > 1))
    out["monotonic"] = {m: f"{v}/{nseq}" for m, v in mono.items()}
    out["ordering_agrees"] = {m: f"{v}/{nord}" for m, v in agree.items()}
    # anisotropy k_y / k_x (parallel / perpendicular) network vs Stokes, on the stages where Stokes sees >= 20 %
    an = [(r["k_cal_y"] / r["k_cal_x"]) / (r["k_stokes_y"] / r["k_stokes_x"]) for r in rows
          if r["k_stokes_x"] > 0 and r["k_cal_x"] > 0]
    out["anisotropy_cal_over_stokes"] = _stats(an)
    out["stokes_convergence_max_rel_diff"] = max((c["rel_diff"] for c in conv), default=None)
    out["skipped"] = skipped
    if rows_ch:
        out["chemical"] = {f"ratio_{t}": _stats([r[f"ratio_{t}_{ax}"] for r in rows_ch for ax in "xy"])
                           for t in ("cal", "eq28", "hr", "lub")}
        last = [r for r in rows_ch if r["stage"] == 2]
        out["chemical"]["ordering_agrees_last_stage"] = {
            m: f"{sum((r[f'k_{m}_y'] > r[f'k_{m}_x']) == (r['k_stokes_y'] > r['k_stokes_x']) for r in last)}/{len(last)}"
            for m in ("cal", "eq28", "hr", "lub")}
        out["chemical"]["stokes_y_over_x_last_stage"] = _stats([r["k_stokes_y"] / r["k_stokes_x"] for r in last])
    if rows3:
        out["dim3"] = {"n_packs": a.dim3, "n_spheres": a.n3, "resolution": a.resolution3, "side_bc": a.side_bc,
                       **{f"ratio_{t}": _stats([r[f"ratio_{t}_{x}"] for r in rows3 for x in AXES[:3]])
                          for t in ("cal", "eq28", "hr")},
                       **{f"aniso_{m}_over_stokes": _stats([r[f"aniso_{m}"] / r["aniso_stokes"] for r in rows3])
                          for m in ("cal", "eq28", "hr")}}
    return out


def main(argv=None):
    a = parse_args(argv)
    t_all = time.perf_counter()
    rows, skipped, conv, n_configs = run_2d(a)
    rows_ch = run_chemical(a)
    rows3 = run_3d(a)
    if a.out:
        with open(a.out, "w") as fh:
            for r in rows + rows_ch + rows3:
                fh.write(json.dumps(r, default=float) + "\n")

    out = summary(a, rows, skipped, conv, n_configs, rows_ch, rows3, time.perf_counter() - t_all)
    print()
    for tag in ("cal", "eq28", "hr", "lub", "avg"):
        s = out[f"ratio_{tag}"]
        if s["count"]:
            print(f"k_{tag}/k_stokes: {s['count']} values, min {s['min']:.3f}  p05 {s['p05']:.3f}  median "
                  f"{s['median']:.3f}  p95 {s['p95']:.3f}  max {s['max']:.3f}")
    print(f"monotonic decrease over stages 1..: {out['monotonic']}; ordering agrees with Stokes: "
          f"{out['ordering_agrees']}")
    print(json.dumps(out, default=float))



if __name__ == "__main__":
    main()
