"""Stokes permeability benchmarks (porescale.stokes).

(a) robustness: many random polydisperse 2-D packs (overlaps up to 10 % of a radius,
    30 % of the grains resized to within +-1 % of touching) meshed and solved; prints
    the failure count (target 0);
(b) a 2-D 1,000-disk pack, mesh-converged k (rtol 0.5 %, 4 levels at most; the mesh helper on), target < 30 s;
(c) a 3-D 100-sphere pack, target < 3 min;
(r) not in the default parts: a much finer single solve of (b)'s pack, to check that
    the converged k is honest (~0.6 M unknowns, ~3 GB, a few minutes);
(v) validation, 2-D: square arrays of cylinders c = 0.05 ... 0.75 against Sangani &
    Acrivos (1982) Table 1, through the flow-through solver and the periodic tensor with
    the grain centred and on the corner, at the default resolution;
(z) validation, 3-D: simple cubic arrays of spheres against Zick & Homsy (1982) Table 2,
    Richardson-extrapolated by converged_permeability (start 2, rtol 0.5 %);
(p) not in the default parts: the PETSc back end (``make petsc``) against the built-in solver on
    (c)'s pack (or ``--sizes`` spheres) at ``--start`` (default 1.2; 2 for (c)'s mesh): one solve each, built-in in this
    process, PETSc under ``mpiexec -n 1`` and ``-n --ranks`` (``python -m porescale.stokes.petsc_main``);
    k, linear-solve time, iterations and rank 0's peak RSS;
(m) not in the default parts: the 100-sphere pack of (c) through converged_permeability with
    its memory-aware default (3 levels within memory_gb = 8): needs up to ~8 GB.
(n) not in the default parts: 3-D scaling, random packs of ``--sizes`` spheres (default 100;
    the targets are 100, 1,000, 3,000) through converged_permeability (start ``--start``,
    ``--levels`` levels at most, rtol 1 %), each size in its own process: per level unknowns,
    wall and CPU time per phase (geometry = snapping + OCC boolean, gmsh, assembly, linear
    solve; with the mesh helper of converged_permeability, ``--overlap``, its mesh time and
    this process's wait for it), unknowns per second, and the peak RSS per unknown (this
    process plus the helper); converged k with its Richardson error, along ``--axis``. The target: 1,000 spheres converged to 1 % in <= 10 min
    and <= 12 GB on 2 cores. Check ``free -g`` first: 1,000 spheres needs several GB.
(i) not in the default parts: GMRES iterations per Schur approximation
    (``porescale.stokes.linalg.SCHURS``) and velocity AMG (``VELOCITY_AMGS``) on the packs of (n), ``--sizes`` spheres (default 100,1000;
    ``--full`` adds 3,000: check ``free -g`` for > 16 GB available first), one mesh per size at
    ``--start`` (resolution per grain, the same for every size), each size in its own process: the
    default solve through ``stokes_permeability`` (unknowns, k, mesh / assembly / linear-solve
    time, unknowns per second of the whole solve and of the warm linear solve, peak RSS per unknown:
    ``summary`` per size), then (``--compare all``; ``velocity``: the velocity AMGs only) each other
    Schur approximation and velocity AMG on the same blocks, the default's again last (iterations, linear-solve time with the Numba kernels
    loaded, k against the default's from its inlet flux). A pack within the direct solver's size
    says so (no iterations).

Each part runs in its own subprocess so its peak memory (max RSS) is its own.
Usage: ``python benchmarks/stokes.py [--parts abcvz|b|br|m|n|i] [--n-packs 100] [--quick] [--full]
[--sizes 100,1000] [--start 1.2] [--levels 3] [--memory-gb 12] [--mesh-threads 0] [--axis 0]
[--overlap auto|on|off] [--guess on|off] [--ranks 2] [--compare all|velocity|off]``.
The last line printed is one JSON object.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")      # see porescale.stokes.blas_threads
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import resource
import subprocess
import sys
import time
import traceback

import numpy as np

# measure the checkout this script lives in (the venv may hold another one)
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _children_cpu():
    """CPU seconds of this process's ended children (the mesh helper of converged_permeability)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def part_a(n_packs, n_grains=40, resolution=2.5):
    from porescale.stokes import stokes_permeability
    from porescale.synthetic import random_pack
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
    from porescale.synthetic import random_pack
    return random_pack(n_grains, phi=0.55, seed=7, polydispersity=0.3, max_overlap=0.1,
                       near_tangent=0.2, hydraulic_factor=0.9)


def part_b(n_grains=1000, start=4.0 / 3.0, factor=1.5):
    from porescale.stokes import converged_permeability
    snap = _pack_b(n_grains)
    load0 = os.getloadavg()[0]
    t0, c0, h0 = time.perf_counter(), time.process_time(), _children_cpu()
    out = converged_permeability(snap, 0, start_resolution=start, rtol=0.005, max_levels=4, factor=factor)
    wall, cpu, cpu_helper = time.perf_counter() - t0, time.process_time() - c0, _children_cpu() - h0
    helper_mb = max((st.get("mesh_helper_peak_bytes", 0) for st in out["stats_levels"]), default=0) / 2 ** 20
    r = out["result"]
    print(f"(b) 2-D {n_grains}-disk pack, mesh convergence (rtol 0.5 %, start {start:.3g}, x{factor}): "
          f"converged={out['converged']} in {len(out['k_levels'])} levels, error estimate {out['k_error']:.2%}, "
          f"extrapolated={out['extrapolated']}, mesh helper {out['overlap']}")
    for res, n, k, tl in zip(out["resolutions"], out["n_unknowns"], out["k_levels"], out["wall_levels"]):
        print(f"    resolution {res:5.2f}  unknowns {n:9d}  k = {k:.5e} m^2  ({tl:.1f} s)")
    st = r.mesh_stats
    print(f"    k = {out['k']:.5e} m^2, total wall {wall:.1f} s, CPU {cpu:.1f} s + helper {cpu_helper:.1f} s "
          f"(target < 30 s), load {load0:.1f} -> {os.getloadavg()[0]:.1f}; last level: geometry "
          f"{st.get('t_geometry', 0):.1f} s, size {st.get('t_size', 0):.1f} s, gmsh {st.get('t_mesh', 0):.1f} s, "
          f"assembly {st.get('t_assemble', 0):.1f} s, linear {st.get('t_linear', 0):.1f} s [{r.solver}], "
          f"peak {peak_mb():.0f} MB + helper {helper_mb:.0f} MB")
    return dict(n_grains=n_grains, k=out["k"], k_error=out["k_error"], converged=out["converged"],
                resolutions=out["resolutions"],
                n_unknowns=out["n_unknowns"], k_levels=out["k_levels"], wall_levels=out["wall_levels"],
                wall_s=round(wall, 2), cpu_s=round(cpu, 2), cpu_helper_s=round(cpu_helper, 2), load=round(load0, 2),
                solver=r.solver, overlap=out["overlap"], peak_mb=round(peak_mb() + helper_mb),
                peak_main_mb=round(peak_mb()), peak_helper_mb=round(helper_mb))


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
    from porescale.stokes import stokes_permeability
    from porescale.synthetic import random_pack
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


def part_p(n_grains=100, resolution=2.0, ranks=2):
    import shutil
    import tempfile

    from porescale.snapshot import write_snapshot
    from porescale.stokes import petsc as petsc_stokes
    from porescale.stokes import stokes_permeability
    if not petsc_stokes.available() or shutil.which("mpiexec") is None:
        print("(p) skipped: the PETSc extra or mpiexec is missing (make petsc)")
        return dict(skipped="no petsc4py / mpi4py / mpiexec")
    snap = sphere_pack_of(n_grains)                      # (c)'s pack at 100 spheres
    t0 = time.perf_counter()
    r = stokes_permeability(snap, 0, resolution=resolution, keep_fields=False)
    rows = [dict(solver="builtin", ranks=1, k_m2=r.k, n_unknowns=r.n_unknowns, wall_s=round(time.perf_counter() - t0, 2),
                 t_linear_s=round(r.mesh_stats["t_linear"], 2), mass_balance=r.flux_mismatch, peak_mb_rank0=round(peak_mb()),
                 detail=r.solver)]
    with tempfile.TemporaryDirectory() as tmp:
        path = write_snapshot(os.path.join(tmp, "stage_0000.npz"), snap)
        for n in sorted({1, ranks}):
            out = os.path.join(tmp, f"k{n}.json")
            cmd = ["mpiexec", "--allow-run-as-root", "--oversubscribe", "-n", str(n), sys.executable, "-m",
                   "porescale.stokes.petsc_main", path, "--axis", "x", "--resolution", str(resolution), "--out", out]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                print(proc.stderr[-3000:], flush=True)
                rows.append(dict(solver="petsc", ranks=n, error=f"exit status {proc.returncode}"))
                continue
            row = json.loads(open(out).read().splitlines()[0])
            rows.append(dict(solver="petsc", ranks=n, k_m2=row["k_m2"], n_unknowns=row["n_unknowns"],
                             wall_s=row["wall_s"], t_linear_s=row["t_linear_s"], mass_balance=row["mass_balance"],
                             peak_mb_rank0=row["peak_mb_rank0"], detail=row["solver"]))
    for row in rows:
        if "error" in row:
            print(f"(p) {row['solver']} on {row['ranks']} rank(s): {row['error']}")
            continue
        print(f"(p) {n_grains} spheres, resolution {resolution}, {row['solver']} on {row['ranks']} rank(s): "
              f"k = {row['k_m2']:.6e} m^2 ({row['k_m2'] / rows[0]['k_m2'] - 1:+.1e} vs built-in), {row['n_unknowns']} "
              f"unknowns, linear solve {row['t_linear_s']} s, mesh + solve {row['wall_s']} s, "
              f"|Qin-Qout|/Q {row['mass_balance']:.1e}, rank-0 peak {row['peak_mb_rank0']} MB [{row['detail']}]", flush=True)
    return dict(n_grains=n_grains, resolution=resolution, rows=rows)


def part_v(resolution=6.0, cs=None):
    from porescale.snapshot import Snapshot
    from porescale.stokes import stokes_permeability, stokes_tensor_periodic_2d
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
    from test_stokes import SANGANI_ACRIVOS_SQUARE, k_square_array
    a = 1e-4            # reference: the table; at c = 0.75 the fundamental-solution value (tests/test_stokes.py)
    rows = []
    t_all = time.perf_counter()
    for c in (cs or SANGANI_ACRIVOS_SQUARE):
        kref = k_square_array(a, c)
        L = np.sqrt(np.pi * a * a / c)
        t0 = time.perf_counter()
        r = stokes_permeability(Snapshot(np.array([[L / 2, L / 2]]), np.array([a]), [0, 0], [L, L],
                                         hydraulic_factor=1.0), 0, resolution=resolution, keep_fields=False)
        t1 = time.perf_counter()
        kc, ic = stokes_tensor_periodic_2d((np.array([[L / 2, L / 2]]), np.array([a]), [0, 0], [L, L]),
                                           resolution=resolution, return_info=True)
        t2 = time.perf_counter()
        kk, ik = stokes_tensor_periodic_2d((np.array([[0.0, 0.0]]), np.array([a]), [0, 0], [L, L]),
                                           resolution=resolution, return_info=True)
        t3 = time.perf_counter()
        row = dict(c=c, flow=r.k / kref - 1, centre_xx=kc[0, 0] / kref - 1, centre_yy=kc[1, 1] / kref - 1,
                   corner_xx=kk[0, 0] / kref - 1, corner_yy=kk[1, 1] / kref - 1,
                   n_flow=r.n_unknowns, n_centre=ic["n_unknowns"], n_corner=ik["n_unknowns"],
                   t_flow=round(t1 - t0, 2), t_centre=round(t2 - t1, 2), t_corner=round(t3 - t2, 2),
                   flow_vs_table=r.k / (a * a * (np.pi / c) / SANGANI_ACRIVOS_SQUARE[c]) - 1)
        rows.append(row)
        print(f"(v) c = {c:5.3f}: flow-through {row['flow']:+.3%} ({r.n_unknowns}, {t1 - t0:.1f} s), periodic "
              f"centre {row['centre_xx']:+.3%} / {row['centre_yy']:+.3%} ({ic['n_unknowns']}, {t2 - t1:.1f} s), "
              f"corner {row['corner_xx']:+.3%} / {row['corner_yy']:+.3%} ({ik['n_unknowns']}, {t3 - t2:.1f} s)"
              + (f"; flow-through against the table {row['flow_vs_table']:+.3%}"
                 if abs(row['flow_vs_table'] - row['flow']) > 1e-4 else ""), flush=True)
    worst = max(max(abs(r_[k]) for k in ("flow", "centre_xx", "centre_yy", "corner_xx", "corner_yy")) for r_ in rows)
    return dict(resolution=resolution, rows=rows, max_abs_rel_err=worst, wall_s=round(time.perf_counter() - t_all, 2),
                peak_mb=round(peak_mb()))


def part_z(cs=(0.027, 0.125, 0.216, 0.343, 0.45)):
    from porescale.stokes import converged_permeability
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
    from test_stokes_3d import k_simple_cubic, sc_cell
    a = 1e-4
    rows = []
    for c in cs:
        t0 = time.perf_counter()
        out = converged_permeability(sc_cell(a, c), 0, start_resolution=2.0, rtol=0.005)
        kref = k_simple_cubic(a, c)
        row = dict(c=c, k_rel_err=out["k"] / kref - 1, k_error_est=out["k_error"], order=out["order"],
                   converged=out["converged"], levels=[k / kref - 1 for k in out["k_levels"]],
                   resolutions=out["resolutions"], n_unknowns=out["n_unknowns"],
                   flux_mismatch=out["result"].flux_mismatch, wall_s=round(time.perf_counter() - t0, 2))
        rows.append(row)
        print(f"(z) c = {c:5.3f}: extrapolated {row['k_rel_err']:+.3%} (estimate {row['k_error_est']:.3%}, "
              f"order {row['order']:.2f}, converged {row['converged']}); levels "
              + ", ".join(f"{x:+.2%}" for x in row["levels"])
              + f" at {out['n_unknowns']} unknowns; {row['wall_s']:.0f} s, peak {peak_mb():.0f} MB", flush=True)
    return dict(rows=rows, max_abs_rel_err=max(abs(r_["k_rel_err"]) for r_ in rows), peak_mb=round(peak_mb()))


def part_m(n_grains=100):
    from porescale.stokes import converged_permeability
    from porescale.synthetic import random_pack
    snap = random_pack(n_grains, dim=3, phi=0.45, seed=0, polydispersity=0.3, max_overlap=0.1,
                       near_tangent=0.2, hydraulic_factor=1.0)
    t0 = time.perf_counter()
    out = converged_permeability(snap, 0)
    wall = time.perf_counter() - t0
    print(f"(m) 3-D {n_grains}-sphere pack, converged_permeability defaults: k = {out['k']:.5e} m^2 "
          f"(error estimate {out['k_error']:.2%}, converged {out['converged']}), levels "
          f"{[round(r_, 3) for r_ in out['resolutions']]} {out['n_unknowns']} unknowns, k {out['k_levels']}; "
          f"{wall:.0f} s, peak {peak_mb():.0f} MB; {out['message']}")
    return dict(n_grains=n_grains, k=out["k"], k_error=out["k_error"], converged=out["converged"],
                resolutions=out["resolutions"], n_unknowns=out["n_unknowns"], k_levels=out["k_levels"],
                wall_s=round(wall, 2), peak_mb=round(peak_mb()))


def sphere_pack_of(n_grains, seed=0):
    """The random sequential 3-D pack of the (n) sizes (solid fraction 0.45; also benchmarks/network_3d.py)."""
    from porescale.synthetic import random_pack
    return random_pack(n_grains, dim=3, phi=0.45, seed=seed, polydispersity=0.3, max_overlap=0.1,
                       near_tangent=0.2, hydraulic_factor=1.0)


def part_n1(n_grains, start, levels, memory_gb=12.0, mesh_threads=0, axis=0, overlap="auto", guess="on"):
    """One size of (n), in its own process (its peak RSS is its own; with the mesh helper
    process, the helper's peak is added: an upper value of the two together)."""
    from porescale.poremesh import build as mesh_build
    from porescale.stokes import converge, converged_permeability
    mesh_build.MESH_THREADS = mesh_threads    # opt-in parallel surface meshing (0: numba's count)
    converge.GUESS_FROM_PREVIOUS = guess == "on"  # GMRES from the previous level's field (the default)
    snap = sphere_pack_of(n_grains)
    load0 = os.getloadavg()[0]
    t0, c0, h0 = time.perf_counter(), time.process_time(), _children_cpu()
    out = converged_permeability(snap, axis, start_resolution=start, rtol=0.01, max_levels=levels,
                                 memory_gb=memory_gb, overlap={"auto": None, "on": True, "off": False}[overlap])
    wall, cpu, cpu_helper = time.perf_counter() - t0, time.process_time() - c0, _children_cpu() - h0
    helper_mb = max((st.get("mesh_helper_peak_bytes", 0) for st in out["stats_levels"]), default=0) / 2 ** 20
    peak_main = peak_mb()
    peak = peak_main + helper_mb
    rows = []
    for res, n, k, tl, st in zip(out["resolutions"], out["n_unknowns"], out["k_levels"], out["wall_levels"],
                                 out["stats_levels"]):
        row = dict(resolution=round(res, 3), n_unknowns=n, k=k, wall_s=round(tl, 1),
                   geometry_s=round(st.get("t_geometry", 0), 1), gmsh_s=round(st.get("t_mesh", 0), 1),
                   gmsh_cpu_s=round(st.get("cpu_mesh", 0), 1), assemble_s=round(st.get("t_assemble", 0), 1),
                   linear_s=round(st.get("t_linear", 0), 1), n_cells=st.get("n_cells", 0),
                   subboxes=st.get("subboxes"), boolean_s=round(st.get("t_boolean", 0), 1),
                   n_volumes=st.get("n_volumes"),
                   unknowns_per_s=round(n / max(tl, 1e-9)), flux_mismatch=st.get("flux_mismatch", 0),
                   mesh_helper_s=round(st.get("t_mesh_helper", 0), 1), mesh_wait_s=round(st.get("t_mesh_wait", 0), 1),
                   solver=st.get("solver", ""))
        rows.append(row)
        print(f"(n) {n_grains} spheres, resolution {res:.3g}: {n} unknowns, {row['n_cells']} tets, k = {k:.5e} m^2, "
              f"wall {tl:.0f} s (geometry {row['geometry_s']} s [boolean {row['boolean_s']} s, sub-boxes {row['subboxes']}, "
              f"{row['n_volumes']} volumes], gmsh {row['gmsh_s']} s [{row['gmsh_cpu_s']} s CPU], "
              f"assembly {row['assemble_s']} s, linear {row['linear_s']} s [{row['solver']}]; mesh helper "
              f"{row['mesh_helper_s']} s, waited {row['mesh_wait_s']} s), "
              f"{row['unknowns_per_s']} unknowns/s, |Qin-Qout|/Q {row['flux_mismatch']:.1e}", flush=True)
    nmax = max(out["n_unknowns"], default=0)
    bpu = peak * 2 ** 20 / max(nmax, 1)
    print(f"(n) {n_grains} spheres: k = {out['k']:.5e} m^2, Richardson error {out['k_error']:.2%}, converged (1 %) "
          f"{out['converged']}; axis {axis}, mesh helper {out['overlap']}; total wall {wall:.0f} s, CPU {cpu:.0f} s "
          f"(+ mesh helper {cpu_helper:.0f} s), peak RSS {peak:.0f} MB (this process {peak_main:.0f} + mesh helper {helper_mb:.0f}) = "
          f"{bpu:.0f} bytes per unknown at the finest level; load {load0:.1f} -> {os.getloadavg()[0]:.1f}",
          flush=True)
    return dict(n_grains=n_grains, axis=axis, overlap=out["overlap"], guess=guess, k=out["k"], k_error=out["k_error"],
                converged=out["converged"], levels=rows, peak_main_mb=round(peak_main), peak_helper_mb=round(helper_mb),
                wall_s=round(wall, 1), cpu_s=round(cpu, 1), cpu_helper_s=round(cpu_helper, 1), peak_mb=round(peak),
                bytes_per_unknown=round(bpu),
                load=round(load0, 1), memory_gb=memory_gb,
                mesh_threads=mesh_build.mesh_threads(3), message=out["message"])


def _each_size_apart(sizes, part, args) -> dict:
    """Run ``--part PART --sizes n ARGS`` in a fresh process per size (its own peak memory) and collect
    each one's RESULT line; a failed size gets an error entry."""
    res = {}
    for n in sizes:
        cmd = [sys.executable, __file__, "--part", part, "--sizes", str(n), *args]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        for line in proc.stdout.splitlines():
            if line.startswith("RESULT "):
                res[str(n)] = json.loads(line[7:])
            else:
                print(line, flush=True)
        if proc.returncode != 0:
            print(proc.stderr[-3000:], flush=True)
            res[str(n)] = dict(error=f"{n} spheres: exit status {proc.returncode}")
    return res


def part_n(sizes, start, levels, memory_gb=12.0, mesh_threads=0, axis=0, overlap="auto", guess="on"):
    return _each_size_apart(sizes, "n1", ["--start", str(start), "--levels", str(levels), "--memory-gb", str(memory_gb),
                                          "--mesh-threads", str(mesh_threads), "--axis", str(axis),
                                          "--overlap", overlap, "--guess", guess])


def part_i1(n_grains, resolution, axis=0, compare="all"):
    """One size of (i), in its own process (peak RSS after the default solve: its own). A pack
    small enough for the direct solver (``porescale.stokes.solvers.DIRECT_MAX_3D``) has no GMRES
    system: the row says which solver was used and has no iteration rows."""
    from porescale.stokes import linalg, solvers, stokes_permeability
    snap = sphere_pack_of(n_grains)
    grabbed = {}
    builtin = solvers.BACKENDS["builtin"]

    def grab(Ab, Bf, Mp, f, free, **kw):            # the blocks the built-in back end gets
        out = builtin(Ab, Bf, Mp, f, free, **kw)
        grabbed.update(Ab=Ab, Bf=Bf, Mp=Mp, f=f, free=free, x=out[0])
        return out

    solvers.BACKENDS["builtin"] = grab
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    r = stokes_permeability(snap, axis, resolution=resolution, keep_fields=False)
    wall = time.perf_counter() - t0
    solvers.BACKENDS["builtin"] = builtin
    peak = peak_mb()
    st = r.mesh_stats
    out = dict(n_grains=n_grains, resolution=resolution, axis=axis, n_unknowns=r.n_unknowns, k=r.k,
               flux_mismatch=r.flux_mismatch, wall_s=round(wall, 1), t_mesh_s=round(st.get("t_mesh", 0), 1),
               t_geometry_s=round(st.get("t_geometry", 0), 1), t_assemble_s=round(st.get("t_assemble", 0), 1),
               t_linear_s=round(st.get("t_linear", 0), 1), solver=r.solver, gmres="f" in grabbed,
               schur=linalg.SCHUR, velocity_amg=linalg.VELOCITY_AMG,
               unknowns_per_s=round(r.n_unknowns / wall), peak_mb=round(peak),
               bytes_per_unknown=round(peak * 2 ** 20 / r.n_unknowns), rows=[], load=round(load0, 1))
    if "f" not in grabbed:
        print(f"(i) {n_grains} spheres, resolution {resolution}, {r.n_unknowns} unknowns: no GMRES system, the "
              f"direct solver was used (up to DIRECT_MAX_3D = {solvers.DIRECT_MAX_3D} unknowns) [{r.solver}]", flush=True)
        return out
    out["iterations"] = _iterations(r.solver)
    f, nuf = grabbed["f"], len(grabbed["f"])
    q0 = float(f @ grabbed.pop("x")[:nuf])               # Q_in of the default (k is proportional to it)
    default = (linalg.SCHUR, linalg.VELOCITY_AMG)
    variants = ([(x, default[1]) for x in linalg.SCHURS if x != default[0] and compare == "all"]
                + [(default[0], v) for v in linalg.VELOCITY_AMGS if v != default[1] and compare != "off"])
    rows = []
    for schur, vel in (*variants, default):              # the default last: Numba kernels loaded
        t1 = time.perf_counter()
        with linalg.blas_threads(1):
            x, name = linalg.solve_gmres(grabbed["Ab"], grabbed["Bf"], grabbed["Mp"], f, schur=schur, velocity=vel,
                                         free=grabbed["free"])
        rows.append(dict(schur=schur, velocity_amg=vel, iterations=_iterations(name),
                         t_linear_s=round(time.perf_counter() - t1, 1), k_rel=float(f @ x[:nuf]) / q0 - 1, solver=name))
    rows.reverse()                                       # the default first
    out["rows"] = rows
    out["linear_unknowns_per_s"] = round(r.n_unknowns / max(rows[0]["t_linear_s"], 1e-9))
    for row in rows:
        print(f"(i) {n_grains} spheres, resolution {resolution}, {r.n_unknowns} unknowns: Schur {row['schur']!r}, "
              f"velocity AMG {row['velocity_amg']!r}: {row['iterations']} GMRES iterations, linear solve "
              f"{row['t_linear_s']} s, k {row['k_rel']:+.1e} against the default", flush=True)
    print(f"(i) {n_grains} spheres: default solve {wall:.0f} s (geometry {out['t_geometry_s']} s, gmsh {out['t_mesh_s']} s, "
          f"assembly {out['t_assemble_s']} s, linear {out['t_linear_s']} s, {out['iterations']} iterations), "
          f"{out['unknowns_per_s']} unknowns/s of the whole solve, {out['linear_unknowns_per_s']} of the warm linear "
          f"solve, peak {peak:.0f} MB = {out['bytes_per_unknown']} bytes per unknown; load {load0:.1f} -> "
          f"{os.getloadavg()[0]:.1f}", flush=True)
    return out


def _iterations(solver):
    """The GMRES iteration count in a solver description ("... (42 it, residual ...)")."""
    return int(solver.rsplit("(", 1)[-1].split()[0])


def part_i(sizes, resolution, axis=0, compare="all"):
    res = _each_size_apart(sizes, "i1", ["--start", str(resolution), "--axis", str(axis), "--compare", compare])
    keys = ("n_unknowns", "iterations", "t_linear_s", "wall_s", "unknowns_per_s", "linear_unknowns_per_s",
            "bytes_per_unknown", "peak_mb", "solver")
    res["summary"] = {n: {k: r_.get(k) for k in keys} for n, r_ in res.items() if "error" not in r_}
    its = [r_["iterations"] for r_ in res.values() if "iterations" in r_]
    if its:
        print(f"(i) default preconditioner: GMRES iterations {its} over sizes "
              f"{[n for n, r_ in res.items() if 'iterations' in r_]}, max/min {max(its) / min(its):.2f} (target <= 1.5)",
              flush=True)
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default="abcvz")
    ap.add_argument("--n-packs", type=int, default=100)
    ap.add_argument("--quick", action="store_true", help="smaller sizes (smoke run)")
    ap.add_argument("--full", action="store_true", help="(i): add 3,000 spheres (needs > 16 GB free)")
    ap.add_argument("--sizes", default=None, help="(n), (i): sphere counts, comma-separated (default 100; (i): 100,1000)")
    ap.add_argument("--start", type=float, default=None, help="(n): start resolution (default 1.2); (i): the resolution (default 1.0)")
    ap.add_argument("--levels", type=int, default=3, help="(n): most levels")
    ap.add_argument("--memory-gb", type=float, default=12.0,
                    help="(n): converged_permeability's memory_gb (its model's budget; the peak RSS is measured)")
    ap.add_argument("--mesh-threads", type=int, default=0,
                    help="(n): gmsh threads (porescale.poremesh.build.MESH_THREADS; 0: numba's count; the library default is 1)")
    ap.add_argument("--axis", type=int, default=0, help="(n): flow axis (0, 1, 2)")
    ap.add_argument("--overlap", choices=("auto", "on", "off"), default="auto",
                    help="(n): mesh the next level in a helper process while this one solves (auto: from 0.3 M unknowns)")
    ap.add_argument("--guess", choices=("on", "off"), default="on",
                    help="(n): start each level's GMRES from the previous level's field (porescale.stokes.converge.GUESS_FROM_PREVIOUS)")
    ap.add_argument("--ranks", type=int, default=2, help="(p): MPI ranks of the second PETSc run")
    ap.add_argument("--compare", choices=("all", "velocity", "off"), default="all",
                    help="(i): also solve each other Schur approximation and velocity AMG (all), each other "
                         "velocity AMG only (velocity), or neither, on the same blocks")
    ap.add_argument("--part", help=argparse.SUPPRESS)            # internal: run one part in-process
    args = ap.parse_args(argv)
    if args.sizes is None:
        args.sizes = "100,1000" if args.parts == "i" or args.part == "i" else "100"
    if args.start is None:
        args.start = 1.0 if args.parts == "i" or args.part in ("i", "i1") else 1.2
    sizes = [int(x) for x in args.sizes.split(",")]
    if args.part:
        if args.part == "n1":
            out = part_n1(sizes[0], args.start, args.levels, args.memory_gb, args.mesh_threads, args.axis, args.overlap,
                          args.guess)
        elif args.part == "i1":
            out = part_i1(sizes[0], args.start, args.axis, args.compare)
        elif args.part == "i":
            out = part_i(sizes + ([3000] if args.full and 3000 not in sizes else []), args.start, args.axis,
                         args.compare)
        elif args.part == "n":
            out = part_n(sizes, args.start, args.levels, args.memory_gb, args.mesh_threads, args.axis, args.overlap,
                         args.guess)
        elif args.part == "a":
            out = part_a(args.n_packs if not args.quick else 10)
        elif args.part == "b":
            out = part_b(200 if args.quick else 1000)
        elif args.part == "r":
            out = part_r(200 if args.quick else 1000)
        elif args.part == "v":
            out = part_v(cs=(0.1, 0.5, 0.75) if args.quick else None)
        elif args.part == "z":
            out = part_z(cs=(0.125, 0.45) if args.quick else (0.027, 0.125, 0.216, 0.343, 0.45))
        elif args.part == "p":
            out = part_p(20 if args.quick else sizes[0], args.start, args.ranks)
        elif args.part == "m":
            out = part_m(20 if args.quick else 100)
        else:
            out = part_c(20 if args.quick else 100)
        print("RESULT " + json.dumps(out))
        return
    results = {}
    for p in args.parts:
        cmd = ([sys.executable, __file__, "--part", p, "--n-packs", str(args.n_packs), "--sizes", args.sizes,
                "--start", str(args.start), "--levels", str(args.levels), "--memory-gb", str(args.memory_gb),
                "--mesh-threads", str(args.mesh_threads), "--axis", str(args.axis), "--overlap", args.overlap,
                "--guess", args.guess, "--ranks", str(args.ranks), "--compare", args.compare]
               + (["--quick"] if args.quick else []) + (["--full"] if args.full else []))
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
