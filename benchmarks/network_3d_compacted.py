"""3-D calibrated network against Stokes on compacted stages (porosity ~0.30 down to ~0.12).

The packs are made by the project's own pipeline: ``chemcompact compact CONFIG`` (default
``workflows/configs/network_3d_compacted.toml``: a 300-sphere box, Gaussian 160-320 µm diameters,
oedometric 40 MPa, 300 °C, open system, log-spaced stages to arrest). Of its stage snapshots the
script takes stage 0 (the loaded pack, the reference at the porosity the network was checked at) and,
for each target in ``--phi``, the stage nearest that porosity. On each it runs the pipeline's stage
permeability (:func:`porescale.stage.stage_permeability`, ``stokes_window_box``): Stokes on the
``box_window`` of ``--window`` grain centres at its centre, free-slip faces, along x, y, z, at
``--resolution`` with ``--levels`` levels (the row's ``k_stokes_err_<axis>``, Richardson with a safety
factor), and the calibrated network of the same window (``k_cal_window_<axis>_m2``). Printed per stage
and axis: the whole pack's and the window's own porosity, k_Stokes, its error, k_network, the ratio
network / Stokes, and the ratio against the Richardson-extrapolated Stokes k (order 2 from the two
finest levels), and ``outside``: the share of the window network's three-grain throat conductance whose
size-factor lookups fall outside the ``isosceles_3d`` table (:func:`porescale.throats.isosceles_outside`;
held at its edge). The ratio's drift with porosity is fitted as log(ratio) = a + b log(phi_window).

    .venv/bin/python benchmarks/network_3d_compacted.py --out /tmp/cmp_s1             # compaction + Stokes
    .venv/bin/python benchmarks/network_3d_compacted.py --out /tmp/cmp_s1 --stages 0,7,8,9,11,13 \
        --refine 0:x,7:y,11:y,11:z
                                                   # the stored run (docs/results/network_3d_compacted.txt)
    .venv/bin/python benchmarks/network_3d_compacted.py --out /tmp/cmp_s2 --seed 2    # another pack seed
    .venv/bin/python benchmarks/network_3d_compacted.py --out /tmp/cmp_s1 --stokes FILE   # reuse the Stokes
                                                   # k of an earlier run's JSON line (networks only)

``--seed`` writes the config with ``[pack] seed`` replaced into the study folder's parent (the pipeline
refuses a folder made by another config, so each seed needs its own ``--out``). ``--refine STAGE:AXIS`` adds one finer
Stokes level (``--refine-res``) on that window: three levels, their observed order, and the ratio at the
finer level. A stage whose mesher fails is a row of NaN with the error. A rerun of the same
command resumes the compaction (the pipeline's checkpoints). Each stage prints its rows as a JSON line
when it is done (``--stokes`` reads every JSON line of a file); the last line printed is one JSON object
with every row.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_CONFIG = os.path.join(HERE, "workflows", "configs", "network_3d_compacted.toml")
AXES = "xyz"


def study_config(config, seed, out):
    """The config to run: ``config`` itself, or a copy with ``[pack] seed = seed`` beside ``out``."""
    if seed is None:
        return config
    with open(config) as fh:
        text = fh.read()
    text, n = re.subn(r"(?m)^seed\s*=\s*\d+", f"seed = {int(seed)}", text, count=1)
    if n == 0:
        text = text.replace("[pack]\n", f"[pack]\nseed = {int(seed)}\n", 1)
    path = os.path.join(os.path.dirname(os.path.abspath(out)),
                        f"{os.path.splitext(os.path.basename(config))[0]}_seed{int(seed)}.toml")
    with open(path, "w") as fh:
        fh.write(text)
    return path


def compacted_stages(config, out):
    """Run (or resume) the pipeline's compaction of ``config`` into ``out``; the stage snapshots."""
    from chemcompact.cli import main as cli
    from chemcompact.folder import Paths
    from porescale.snapshot import read_snapshot

    rc = cli(["compact", config, "--out", out, "--quiet"])
    if rc != 0:
        raise SystemExit(f"chemcompact compact {config} --out {out} ended with status {rc}")
    paths = Paths(out)
    stages = sorted(int(p.stem.split("_")[1]) for p in paths.snapshots.glob("stage_*.npz"))
    return {s: read_snapshot(paths.snapshot(s)) for s in stages}


def pick_stages(snaps, targets):
    """Stage 0 and, for each target porosity, the stage nearest it (each stage once)."""
    chosen = [min(snaps)]
    for t in targets:
        s = min(snaps, key=lambda k: abs(snaps[k].porosity - t))
        if s not in chosen:
            chosen.append(s)
    return sorted(chosen)


def richardson2(res, ks):
    """Order-2 Richardson extrapolation from the two finest levels (NaN with one level)."""
    if len(ks) < 2 or not all(np.isfinite(ks[-2:])):
        return float("nan")
    q2 = (res[-1] / res[-2]) ** 2
    return float((q2 * ks[-1] - ks[-2]) / (q2 - 1.0))


def stage_rows(snap, a, old):
    """One row per axis of a stage: window porosity, Stokes k with error and levels, window network k."""
    from porescale.mirror import window_domains
    from porescale.network import network_permeability
    from porescale.stage import StageSettings, stage_permeability
    from porescale.stokes import box_window
    from porescale.throats import isosceles_outside

    reuse = all((snap.stage, ax) in old for ax in range(3))
    t0 = time.perf_counter()
    lo, hi = box_window(snap, a.window)
    wd = window_domains(snap, lo, hi)       # the window network: its throats' share outside the size-factor table
    outside = isosceles_outside(wd)
    if reuse:       # networks only: the window is the box_window of the same grain count
        kcal = {ax: network_permeability(axis=ax, domains=wd).k for ax in range(3)}
    else:
        st = StageSettings(network=True, stokes=True, stokes_resolution=a.resolution, stokes_levels=a.levels,
                           stokes_window_grains=a.window, stokes_window_box=True)
        def progress(axis, result, wall_s, levels):
            print(f"  stage {snap.stage} {AXES[axis]}: k {result.k:.4e}, unknowns {levels['n_unknowns']}, "
                  f"{wall_s:.0f} s", flush=True)

        try:
            res = stage_permeability(snap, st, after_stokes=progress)
        except Exception as exc:  # noqa: BLE001 -- a mesher failure on one window: reported as a row, the run goes on
            print(f"  stage {snap.stage}: Stokes failed ({type(exc).__name__}: {str(exc).strip()[:200]})", flush=True)
            return [{"stage": snap.stage, "time_s": snap.time, "porosity": snap.porosity, "axis": AXES[ax],
                     "porosity_window": float("nan"), "k_stokes": float("nan"), "k_stokes_err": float("nan"),
                     "k_network": float("nan"), "stokes_resolutions": [], "stokes_k_levels": [],
                     "k_stokes_extrapolated": float("nan"), "ratio": float("nan"), "ratio_extrapolated": float("nan"),
                     "table_outside": outside, "error": f"{type(exc).__name__}: {str(exc).strip()[:200]}"}
                    for ax in range(3)]
        r = res.row
    rows = []
    for ax in range(3):
        if reuse:
            o = old[(snap.stage, ax)]
            row = {k: o[k] for k in ("stage", "time_s", "porosity", "porosity_window", "window_grains",
                                     "window_edge_m", "strain_axial", "k_stokes", "k_stokes_err",
                                     "stokes_resolutions", "stokes_k_levels", "stokes_unknowns",
                                     "wall_s_stage")}
            row["k_network"] = kcal[ax]
        else:
            lev = res.stokes_levels[ax]
            row = {"stage": snap.stage, "time_s": snap.time, "porosity": snap.porosity,
                       "porosity_window": r["stokes_window_porosity"], "window_grains": r["stokes_window_grains"],
                       "window_edge_m": r["stokes_window_x_m"], "strain_axial": r["strain_axial"],
                       "k_stokes": r[f"k_stokes_{AXES[ax]}_m2"], "k_stokes_err": r[f"k_stokes_err_{AXES[ax]}"],
                       "stokes_resolutions": list(lev["resolutions"]), "stokes_k_levels": list(lev["k_levels"]),
                       "stokes_unknowns": list(lev["n_unknowns"]),
                       "k_network": r[f"k_cal_window_{AXES[ax]}_m2"]}
        row["axis"] = AXES[ax]
        row["table_outside"] = outside
        row["k_stokes_extrapolated"] = richardson2(row["stokes_resolutions"], row["stokes_k_levels"])
        row["ratio"] = row["k_network"] / row["k_stokes"] if row["k_stokes"] > 0 else float("nan")
        row["ratio_extrapolated"] = (row["k_network"] / row["k_stokes_extrapolated"]
                                     if row["k_stokes_extrapolated"] > 0 else float("nan"))
        rows.append(row)
    wall = time.perf_counter() - t0
    for row in rows:
        row.setdefault("wall_s_stage", wall)     # a reused row keeps the wall time of its Stokes run
    return rows


def drift(rows, key="ratio", max_err=0.25):
    """Least-squares slope b of log(ratio) = a + b log(phi_window) over the rows whose Stokes error
    estimate is at most ``max_err`` (the others are not resolved), with the ratio predicted at
    phi_window 0.35 and 0.12 (the fit's range of interest)."""
    ok = [r for r in rows if np.isfinite(r[key]) and r[key] > 0 and r["k_stokes_err"] <= max_err]
    if len({r["stage"] for r in ok}) < 2:
        return None
    x = np.log([r["porosity_window"] for r in ok])
    y = np.log([r[key] for r in ok])
    b, a = np.polyfit(x, y, 1)
    resid = y - (a + b * x)
    return {"slope": float(b), "at_phi_0_35": float(np.exp(a + b * np.log(0.35))),
                "at_phi_0_12": float(np.exp(a + b * np.log(0.12))), "resid_sd": float(np.std(resid))}


def order3(res, ks):
    """Order p of three levels (resolutions ascending): (k2 - k1) / (k1 - k0) = (h1^p - h2^p) / (h0^p - h1^p),
    h = 1 / resolution, by bisection on [0.05, 4]; NaN where the changes are not monotone or p is outside."""
    h = [1.0 / x for x in res]
    ratio = (ks[2] - ks[1]) / (ks[1] - ks[0])

    def f(p):
        return (h[1] ** p - h[2] ** p) / (h[0] ** p - h[1] ** p) - ratio

    lo, hi = 0.05, 4.0
    if not ratio > 0 or f(lo) * f(hi) > 0:
        return float("nan")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(lo) * f(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def refine_rows(snaps, rows, specs, res, old):
    """A finer Stokes level on the window of each ``STAGE:AXIS`` of ``specs``: with the stage row's two
    levels three resolutions, their successive changes and the order they show (2: the order the error
    estimate assumes), and network / Stokes at the finer level."""
    from porescale.stokes import box_window, stokes_permeability

    out = []
    for spec in specs:
        st, ax = int(spec.split(":")[0]), AXES.index(spec.split(":")[1])
        row = next(r for r in rows if r["stage"] == st and r["axis"] == AXES[ax])
        key = (st, AXES[ax], float(res))
        if key in old:
            k, n_u, wall = old[key]["k"], old[key]["unknowns"], old[key]["wall_s"]
        else:
            t0 = time.perf_counter()
            sol = stokes_permeability(snaps[st], ax, resolution=res, window=box_window(snaps[st], row["window_grains"]),
                                      keep_fields=False)
            k, n_u, wall = sol.k, sol.n_unknowns, time.perf_counter() - t0
        r3, k3 = [*row["stokes_resolutions"], float(res)], [*row["stokes_k_levels"], k]
        d1, d2 = k3[1] - k3[0], k3[2] - k3[1]
        p_obs = order3(r3, k3)
        out.append({"stage": st, "axis": AXES[ax], "res": float(res), "k": k, "unknowns": n_u, "wall_s": wall, "resolutions": r3,
                        "k_levels": k3, "change_last": d2 / k3[1], "change_first": d1 / k3[0], "order_observed": p_obs,
                        "ratio": row["k_network"] / k, "ratio_extrapolated_finest": row["k_network"] / richardson2(r3, k3)})
        print(f"refine stage {st} {AXES[ax]}: k(res {res:g}) {k:.4e} ({n_u} unknowns, {wall:.0f} s); levels "
              + ", ".join(f"{x:g}:{y:.4e}" for x, y in zip(r3, k3))
              + f"; observed order {p_obs:.2f}; network / S {out[-1]['ratio']:.3f}, / extrapolated from the two "
              f"finest {out[-1]['ratio_extrapolated_finest']:.3f}", flush=True)
    return out


def nanext(f, values):
    """``f`` (np.nanmin / np.nanmax) of ``values``, NaN when none is finite."""
    v = np.asarray(values, float)
    return float(f(v)) if np.isfinite(v).any() else float("nan")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=DEFAULT_CONFIG, help="study TOML (3-D box)")
    ap.add_argument("--out", required=True, help="study folder of the compaction (resumed when it exists)")
    ap.add_argument("--seed", type=int, default=None, help="replace the config's [pack] seed")
    ap.add_argument("--phi", default="0.30,0.22,0.15,0.12", help="target porosities of the stages")
    ap.add_argument("--window", type=int, default=60, help="grain centres in the Stokes window")
    ap.add_argument("--resolution", type=float, default=1.25, help="Stokes elements per median grain radius")
    ap.add_argument("--levels", type=int, default=2, help="Stokes levels (error estimate)")
    ap.add_argument("--stages", default=None, help="these stages (comma-separated) instead of stage 0 and --phi")
    ap.add_argument("--max-err", type=float, default=0.25,
                    help="rows whose Stokes error estimate exceeds this are left out of the drift fit")
    ap.add_argument("--refine", default="", help="STAGE:AXIS[,...]: one finer Stokes level on those windows")
    ap.add_argument("--refine-res", type=float, default=1.6, help="resolution of the --refine level")
    ap.add_argument("--stokes", default=None,
                    help="FILE[,FILE...]: the last JSON line of each, earlier runs: reuse their Stokes k")
    a = ap.parse_args(argv)

    old, old_refine = {}, {}
    if a.stokes:
        for name in a.stokes.split(","):
            with open(name) as fh:       # every JSON line: each stage's own and the final one
                for prev in (json.loads(ln) for ln in fh if ln.startswith("{")):
                    old.update({(r["stage"], AXES.index(r["axis"])): r for r in prev["rows"]
                                if np.isfinite(r["k_stokes"])})
                    old_refine.update({(r["stage"], r["axis"], r["res"]): r for r in prev.get("refine", [])})
    t0 = time.perf_counter()
    config = study_config(a.config, a.seed, a.out)
    snaps = compacted_stages(config, a.out)
    t_compact = time.perf_counter() - t0
    print(f"compaction: {len(snaps)} stages, porosity "
          + ", ".join(f"{s}:{snaps[s].porosity:.3f}" for s in sorted(snaps)) + f" ({t_compact:.0f} s)", flush=True)
    chosen = (sorted(int(x) for x in a.stages.split(",") if x) if a.stages
              else pick_stages(snaps, [float(x) for x in a.phi.split(",") if x]))
    rows = []
    print("stage  phi    phi_win  axis  k_Stokes [m2]  err     k_network [m2]  net/S   net/S_extrap  outside",
          flush=True)
    for s in chosen:
        srows = stage_rows(snaps[s], a, old)
        for r in srows:
            rows.append(r)
            print(f"{r['stage']:5d}  {r['porosity']:.3f}  {r['porosity_window']:.3f}    {r['axis']}     "
                  f"{r['k_stokes']:.4e}     {r['k_stokes_err']:.3%}  {r['k_network']:.4e}      "
                  f"{r['ratio']:.3f}   {r['ratio_extrapolated']:.3f}         {r['table_outside']:.1%}"
                  + ("   (Stokes not resolved: left out of the fit)" if not r["k_stokes_err"] <= a.max_err else ""),
                  flush=True)
        print(json.dumps({"stage_rows": s, "rows": srows}), flush=True)    # kept should a later stage fail
    refine = refine_rows(snaps, rows, [x for x in a.refine.split(",") if x], a.refine_res, old_refine)
    ratios = np.array([r["ratio"] for r in rows])
    resolved = np.array([r["ratio"] for r in rows if r["k_stokes_err"] <= a.max_err])
    out = {"benchmark": "network_3d_compacted", "config": os.path.relpath(config, HERE) if config.startswith(HERE)
           else config, "seed": a.seed, "window": a.window, "resolution": a.resolution, "levels": a.levels,
           "stages": chosen, "stage_porosity": {int(s): snaps[s].porosity for s in sorted(snaps)},
           "rows": rows, "refine": refine, "ratio_min": nanext(np.nanmin, ratios), "ratio_max": nanext(np.nanmax, ratios),
           "ratio_resolved_min": nanext(np.nanmin, resolved), "ratio_resolved_max": nanext(np.nanmax, resolved),
           "max_err": a.max_err, "drift": drift(rows, max_err=a.max_err),
           "drift_extrapolated": drift(rows, "ratio_extrapolated", a.max_err),
           "drift_by_axis": {ax: drift([r for r in rows if r["axis"] == ax], max_err=a.max_err) for ax in AXES},
           "compaction_wall_s": t_compact, "wall_s": time.perf_counter() - t0}
    d = out["drift"]
    for ax, dd in out["drift_by_axis"].items():
        if dd:
            print(f"{ax}: log-log slope {dd['slope']:+.3f}, fit {dd['at_phi_0_35']:.3f} at phi 0.35, "
                  f"{dd['at_phi_0_12']:.3f} at 0.12 (residual sd {dd['resid_sd']:.3f})")
    print(f"network / Stokes {out['ratio_min']:.3f}-{out['ratio_max']:.3f} (all rows), "
          f"{out['ratio_resolved_min']:.3f}-{out['ratio_resolved_max']:.3f} where Stokes is resolved; drift fit over the rows "
          f"with Stokes error <= {a.max_err:.0%}"
          + (f"; log-log slope against the window porosity {d['slope']:+.3f} (fit {d['at_phi_0_35']:.3f} at "
             f"phi 0.35, {d['at_phi_0_12']:.3f} at 0.12, residual sd {d['resid_sd']:.3f})" if d else ""))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
