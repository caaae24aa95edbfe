"""Distributed PETSc Stokes solve: peak memory per MPI rank against the rank count, and a memory model.

Needs the PETSc extra (``make petsc``) and ``mpiexec``. On a random 3-D pack of ``--grains``
spheres at ``--resolution`` (or, with ``--cylinder``, a whole cylinder of about that many
spheres: axial flow, no-slip mantle):

1. the pore mesh is built once in its own process (``--mesh-only``; its peak RSS is the
   meshing's, gmsh's serial part) and written to a file;
2. for each ``R`` in ``--ranks``: the serial part (DOFs, partition, numbering) in one process,
   ``python -m porescale.stokes.petsc_main --mesh FILE --partition R --parts PREFIX`` (its peak
   RSS), then ``mpiexec -n R python -m porescale.stokes.petsc_main --distributed --parts PREFIX``,
   each rank reading only its own share: k, iterations, times and every rank's peak RSS;
3. ``--builtin``: the built-in solver on the same mesh in its own process (k, peak RSS);
4. a tiny pack (8 spheres) on 1 rank gives the constant part (interpreter, numpy, PETSc).

Memory model per rank: ``RSS = c0 + b n_rows`` with ``c0`` the tiny run's peak (interpreter,
numpy, Numba, PETSc) and ``b`` the bytes per owned row of the largest rank, measured for each
rank count; the model takes ``b`` of the largest rank count above 1 (PETSc's parallel matrices
and GAMG cost more per row than its sequential ones), so ``RSS = c0 + b N / R``. The serial
steps (meshing, partition) run in one process each, their bytes per unknown above ``c0``. From
it: the unknowns of the Fig. 17 cylinder (5,858 spheres) at ``--fig17-resolution`` (unknowns
per grain measured here, scaled by resolution^3), the memory of its serial steps and the
ranks it needs for per-rank budgets of 4, 8 and 16 GB.

Usage: ``python benchmarks/petsc_ranks.py [--grains 300] [--resolution 1.4] [--ranks 1,2]
[--axis x] [--cylinder] [--builtin] [--fig17-resolution 2.0]``. The last line printed is one JSON object.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import math
import pickle
import resource
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

FIG17_GRAINS = 5858
AXES = {"x": 0, "y": 1, "z": 2}


def _peak_mb():
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


def make_snapshot(n, cylinder, path):
    """A random pack of ``n`` spheres (phi 0.45, the packs of benchmarks/stokes.py part n), or
    the spheres of a larger box pack whose centres lie in the inscribed cylinder (axis z)."""
    from porescale.snapshot import Snapshot, write_snapshot
    from porescale.synthetic import random_pack
    if not cylinder:
        snap = random_pack(n, dim=3, phi=0.45, seed=0, polydispersity=0.3, max_overlap=0.1, hydraulic_factor=1.0)
        return write_snapshot(path, snap)
    box = random_pack(int(n * 4 / math.pi), dim=3, phi=0.45, seed=0, polydispersity=0.3, max_overlap=0.1,
                      hydraulic_factor=1.0)
    mid = 0.5 * (box.lo + box.hi)
    R = 0.5 * float(box.hi[0] - box.lo[0])
    keep = np.linalg.norm(box.centers[:, :2] - mid[:2], axis=1) <= R - box.radii
    snap = Snapshot(box.centers[keep], box.radii[keep], box.lo, box.hi, loading_axis=2, shape="cylinder",
                    cylinder_radius=R, hydraulic_factor=1.0)
    return write_snapshot(path, snap)


def mesh_only(snap_path, axis, resolution, side_bc, out):
    """Child: mesh the snapshot, pickle the pore mesh to ``out``, print its stats and peak RSS."""
    from porescale.poremesh import build_pore_mesh
    from porescale.snapshot import read_snapshot
    from porescale.stokes.permeability import mesh_job
    snap = read_snapshot(snap_path)
    t0 = time.perf_counter()
    a, kw = mesh_job(snap, axis, resolution, side_bc=side_bc)
    pm = build_pore_mesh(*a, **kw)
    with open(out, "wb") as fh:
        pickle.dump(pm, fh, protocol=pickle.HIGHEST_PROTOCOL)
    print(json.dumps(dict(grains=len(snap.centers), n_nodes=int(pm.points.shape[1]), n_tets=int(pm.cells.shape[1]),
                          percolates=bool(pm.percolates), t_mesh_s=round(time.perf_counter() - t0, 1),
                          peak_mb=_peak_mb())))


def builtin_on(mesh_path, axis, side_bc):
    """Child: the built-in solver on the pickled mesh; prints k, unknowns, times and peak RSS."""
    from porescale.stokes.solve import solve_on_mesh
    with open(mesh_path, "rb") as fh:
        pm = pickle.load(fh)
    t0 = time.perf_counter()
    r = solve_on_mesh(pm, axis, side_bc=side_bc, keep_fields=False)
    print(json.dumps(dict(k_m2=r.k, n_unknowns=r.n_unknowns, mass_balance=abs(r.Q_in - r.Q_out) / r.Q_in,
                          t_assemble_s=round(r.mesh_stats["t_assemble"], 1),
                          t_linear_s=round(r.mesh_stats["t_linear"], 1), wall_s=round(time.perf_counter() - t0, 1),
                          solver=r.solver, peak_mb=_peak_mb())))


def _child(args, timeout=3600):
    run = subprocess.run(args, capture_output=True, text=True, timeout=timeout,
                         env={**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
    if run.returncode != 0:
        raise RuntimeError(f"{' '.join(args[:6])} ... failed: {run.stderr[-1500:]}")
    return json.loads(run.stdout.strip().splitlines()[-1])


def _mpi(n, snap, mesh, axis, side_bc, resolution, parts=None):
    where = ["--parts", parts] if parts else (["--mesh", mesh] if mesh else [])
    return _child(["mpiexec", "--allow-run-as-root", "--oversubscribe", "-n", str(n), sys.executable, "-m",
                   "porescale.stokes.petsc_main", snap, "--axis", axis, "--resolution", str(resolution),
                   "--side-bc", side_bc, "--distributed"] + where)


def _partition(n, snap, mesh, axis, side_bc, prefix):
    """The serial part for ``n`` ranks in one process (``petsc_main --partition``): its JSON line."""
    return _child([sys.executable, "-m", "porescale.stokes.petsc_main", snap, "--axis", axis, "--side-bc", side_bc,
                   "--mesh", mesh, "--partition", str(n), "--parts", prefix])


def bytes_per_row(c0_mb, run):
    """Bytes per owned row of the largest rank of ``run`` above the constant ``c0_mb``."""
    i = int(np.argmax(run["peak_mb_per_rank"]))
    return (run["peak_mb_per_rank"][i] - c0_mb) * 2 ** 20 / run["n_rows_per_rank"][i]


def ranks_needed(n, c0_mb, b, budget_gb):
    """Fewest ranks whose per-rank peak ``c0 + b N / R`` fits ``budget_gb`` (the library's model,
    :func:`porescale.stokes.petsc_dist.ranks_needed`, with the measured ``c0`` and ``b``; the serial
    steps are reported on their own)."""
    from porescale.stokes.petsc_dist import ranks_needed as model
    if budget_gb * 2 ** 30 <= c0_mb * 2 ** 20:
        return None
    return model(n, budget_gb * 2 ** 30, constant=c0_mb * 2 ** 20, per_unknown=b, serial=0.0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grains", type=int, default=300)
    ap.add_argument("--resolution", type=float, default=1.4)
    ap.add_argument("--ranks", default="1,2")
    ap.add_argument("--axis", default="x")
    ap.add_argument("--cylinder", action="store_true", help="a whole cylinder (axis z, no-slip mantle)")
    ap.add_argument("--builtin", action="store_true", help="also the built-in solver on the same mesh")
    ap.add_argument("--fig17-resolution", type=float, default=2.0, help="the 3-D study default stokes_resolution")
    ap.add_argument("--mesh-only", nargs=2, metavar=("SNAPSHOT", "OUT"), help=argparse.SUPPRESS)
    ap.add_argument("--builtin-on", metavar="MESH", help=argparse.SUPPRESS)
    ap.add_argument("--side-bc", default="free-slip", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    axis = "z" if args.cylinder else args.axis
    side_bc = "no-slip" if args.cylinder else args.side_bc
    if args.mesh_only:
        return mesh_only(args.mesh_only[0], AXES[axis], args.resolution, side_bc, args.mesh_only[1])
    if args.builtin_on:
        return builtin_on(args.builtin_on, AXES[axis], side_bc)
    if shutil.which("mpiexec") is None:
        raise SystemExit("benchmarks/petsc_ranks.py needs mpiexec and the PETSc extra: make petsc")
    ranks = [int(r) for r in args.ranks.split(",")]
    tmp = tempfile.mkdtemp(prefix="petsc-ranks-")
    me = [sys.executable, os.path.abspath(__file__), "--resolution", str(args.resolution), "--axis", axis,
          "--side-bc", side_bc] + (["--cylinder"] if args.cylinder else [])
    try:
        tiny, tiny_mesh = str(make_snapshot(8, False, os.path.join(tmp, "tiny.npz"))), os.path.join(tmp, "tiny.pkl")
        _child([sys.executable, os.path.abspath(__file__), "--resolution", str(args.resolution), "--axis", "x",
                "--mesh-only", tiny, tiny_mesh])
        base = _mpi(1, tiny, tiny_mesh, "x", "free-slip", args.resolution)
        print(json.dumps(dict(part="constant", **base)), flush=True)
        snap = str(make_snapshot(args.grains, args.cylinder, os.path.join(tmp, "pack.npz")))
        mesh = os.path.join(tmp, "mesh.pkl")
        m = _child(me + ["--mesh-only", snap, mesh])
        print(json.dumps(dict(part="mesh", **m)), flush=True)
        runs, preps = {}, {}
        for r in ranks:
            prefix = os.path.join(tmp, f"parts{r}")
            preps[r] = _partition(r, snap, mesh, axis, side_bc, prefix)
            print(json.dumps(dict(part=f"partition {r}", **preps[r])), flush=True)
            runs[r] = _mpi(r, snap, mesh, axis, side_bc, args.resolution, parts=prefix)
            print(json.dumps(dict(part=f"{r} ranks", **runs[r])), flush=True)
        ref = None
        if args.builtin:
            ref = _child(me + ["--builtin-on", mesh])
            print(json.dumps(dict(part="builtin", **ref)), flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    n = runs[ranks[0]]["n_unknowns"]
    out = dict(grains=m["grains"], cylinder=args.cylinder, resolution=args.resolution, n_unknowns=n,
               unknowns_per_grain=round(n / m["grains"]), mesh_peak_mb=m["peak_mb"], t_mesh_s=m["t_mesh_s"],
               constant_mb=max(base["peak_mb_per_rank"]),
               runs={r: dict(k_m2=v["k_m2"], iterations=v["iterations"], peak_mb_per_rank=v["peak_mb_per_rank"],
                             peak_mb_setup_per_rank=v["peak_mb_setup_per_rank"],
                             peak_mb_assembly_per_rank=v["peak_mb_assembly_per_rank"],
                             t_setup_s=v["t_setup_s"], t_assemble_s=v["t_assemble_s"], t_linear_s=v["t_linear_s"])
                     for r, v in runs.items()})
    if ref is not None:
        out["builtin"] = dict(k_m2=ref["k_m2"], peak_mb=ref["peak_mb"], t_linear_s=ref["t_linear_s"],
                              solver=ref["solver"])
        out["k_rel_diff_vs_builtin"] = {r: abs(v["k_m2"] / ref["k_m2"] - 1) for r, v in runs.items()}
    out["partition_peak_mb"] = {r: v["peak_mb"] for r, v in preps.items()}
    c0 = out["constant_mb"]
    per_row = {r: round(bytes_per_row(c0, v)) for r, v in runs.items()}
    par = [r for r in runs if r > 1]
    b = per_row[max(par)] if par else per_row[max(runs)]
    n17 = n / m["grains"] * FIG17_GRAINS * (args.fig17_resolution / args.resolution) ** 3
    per_unknown = lambda mb: round((mb - c0) * 2 ** 20 / n)   # noqa: E731
    out["memory_model"] = dict(rank_constant_mb=c0, rank_bytes_per_row=per_row, model_bytes_per_row=b,
                               mesh_bytes_per_unknown=per_unknown(m["peak_mb"]),
                               partition_bytes_per_unknown=per_unknown(max(out["partition_peak_mb"].values())))
    from porescale.stokes import petsc_dist
    mm = out["memory_model"]
    mm["library_model"] = dict(rank_constant_mb=petsc_dist.RANK_CONSTANT_BYTES / 2 ** 20,
                               rank_bytes_per_unknown=petsc_dist.RANK_BYTES_PER_UNKNOWN,
                               serial_bytes_per_unknown=petsc_dist.SERIAL_BYTES_PER_UNKNOWN)
    out["fig17"] = dict(grains=FIG17_GRAINS, resolution=args.fig17_resolution, n_unknowns=round(n17),
                        distributed_gb=round(b * n17 / 2 ** 30, 1),
                        serial_mesh_gb=round((c0 * 2 ** 20 + mm["mesh_bytes_per_unknown"] * n17) / 2 ** 30, 1),
                        serial_partition_gb=round((c0 * 2 ** 20 + mm["partition_bytes_per_unknown"] * n17) / 2 ** 30, 1),
                        ranks_needed={f"{g} GB per rank": ranks_needed(n17, c0, b, g) for g in (4, 8, 16)})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
