"""The MPI entry of the PETSc back end: ``mpiexec -n N python -m porescale.stokes.petsc_main SNAPSHOT.npz``.

Rank 0 reads the snapshot, meshes, assembles and calls the solve driver with ``solver="petsc"``;
the other ranks wait in :func:`porescale.stokes.petsc.serve` and take part in each solve
(:mod:`porescale.stokes.petsc`). With ``--distributed`` rank 0 meshes (or ``--mesh`` names a
pore mesh written by ``--save-mesh``), every rank reads the mesh and assembles and holds only
its own elements and rows (:func:`porescale.stokes.petsc_dist.solve_distributed`); with
``--parts PREFIX`` each rank reads only its own share (no snapshot needed), which is how
:func:`porescale.stokes.petsc_dist.solve_on_ranks` starts it. ``--converge --ranks R`` (one
process, not under mpiexec) runs the refinement study with every level on R ranks.
``python -m porescale.petsc_stokes`` runs this module too.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import resource
import sys
import tempfile
import time

from chemcompact_core.atomic import write_text
from chemcompact_core.errors import ChemcompactError, InputError

from ..poremesh import build_pore_mesh
from ..snapshot import read_snapshot
from .converge import converged_permeability
from .permeability import mesh_job, stokes_permeability
from .petsc import finalize, load_petsc, serve, stop_workers
from .petsc_dist import (
    prepare_parts,
    read_part,
    solve_distributed,
    solve_part,
    write_parts,
)

__all__ = ["AXES", "main"]

AXES = {"x": 0, "y": 1, "z": 2}


def main(argv: list[str] | None = None) -> int:
    """``mpiexec -n N python -m porescale.stokes.petsc_main SNAPSHOT.npz [--axis x,y,z] ...``:
    the Stokes permeability of a stage snapshot with the PETSc back end on N ranks; rank 0
    prints one JSON line per axis (and writes them to ``--out``)."""
    ap = argparse.ArgumentParser(prog="python -m porescale.stokes.petsc_main", description=main.__doc__)
    ap.add_argument("snapshot", nargs="?", default=None,
                    help="a stage snapshot, e.g. STUDY/snapshots/stage_0004.npz (not with --parts)")
    ap.add_argument("--axis", default="x", help="flow axes, e.g. x or x,y,z")
    ap.add_argument("--resolution", type=float, default=1.4, help="elements per median grain radius")
    ap.add_argument("--converge", action="store_true", help="refine until the error estimate is < 0.5 %%")
    ap.add_argument("--ranks", type=int, default=None, metavar="R",
                    help="--converge in one process (no mpiexec): each level by the distributed solve on R ranks")
    ap.add_argument("--side-bc", default="free-slip", choices=("free-slip", "no-slip"))
    ap.add_argument("--out", default=None, help="write the JSON lines here too")
    ap.add_argument("--distributed", action="store_true",
                    help="every rank assembles and holds only its own elements and rows (one resolution)")
    ap.add_argument("--mesh", default=None, help="--distributed: solve this pore mesh (from --save-mesh), no meshing")
    ap.add_argument("--save-mesh", default=None, help="--distributed: write rank 0's pore mesh here")
    ap.add_argument("--window", default=None, help="--distributed: x0,y0,z0,x1,y1,z1 [m] (default: the whole sample)")
    ap.add_argument("--partition", type=int, default=None, metavar="R",
                    help="one process, no solve: write the serial part for R ranks to --parts PREFIX")
    ap.add_argument("--parts", default=None, metavar="PREFIX",
                    help="--distributed: each rank reads only its own share PREFIX.rank{r}.npz (from --partition)")
    args = ap.parse_args(argv)
    if args.snapshot is None and not args.parts and not (args.mesh and (args.distributed or args.partition)):
        print("error: give a stage snapshot (or --distributed with --mesh or --parts)", file=sys.stderr)
        return 2
    if args.partition is not None:
        return main_partition(args)
    if args.ranks is not None:
        return main_ranks(args)
    PETSc = load_petsc()
    if args.distributed:
        return main_distributed(args, PETSc)
    if PETSc.COMM_WORLD.getRank() != 0:
        serve()
        finalize()
        return 0
    try:
        snap = read_snapshot(args.snapshot)
        if snap.dim != 3:
            raise InputError(f"{args.snapshot} is a {snap.dim}-D snapshot: the PETSc back end solves 3-D packs")
        axes = [a.strip() for a in args.axis.split(",")]
        bad = [a for a in axes if a not in AXES]
        if bad:
            raise InputError(f"--axis {bad[0]!r} is not an axis: give x, y or z, e.g. --axis x,z")
        rows = []
        for a in axes:
            t0 = time.perf_counter()
            if args.converge:
                c = converged_permeability(snap, AXES[a], start_resolution=args.resolution, side_bc=args.side_bc,
                                           solver="petsc", overlap=False)
                row = dict(axis=a, k_m2=c["k"], k_error=c["k_error"], converged=c["converged"],
                           n_unknowns=c["n_unknowns"][-1], solver=c["result"].solver)
            else:
                r = stokes_permeability(snap, AXES[a], resolution=args.resolution, side_bc=args.side_bc,
                                        keep_fields=False, solver="petsc")
                row = dict(axis=a, k_m2=r.k, n_unknowns=r.n_unknowns, mass_balance=abs(r.Q_in - r.Q_out) / r.Q_in,
                           t_mesh_s=round(r.mesh_stats.get("t_mesh", 0.0), 2),
                           t_assemble_s=round(r.mesh_stats.get("t_assemble", 0.0), 2),
                           t_linear_s=round(r.mesh_stats.get("t_linear", 0.0), 2), solver=r.solver)
            row.update(ranks=PETSc.COMM_WORLD.getSize(), wall_s=round(time.perf_counter() - t0, 2),
                       peak_mb_rank0=round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024))
            rows.append(row)
            print(json.dumps(row), flush=True)
        if args.out:
            write_text(args.out, "".join(json.dumps(r) + "\n" for r in rows))
        return 0
    except ChemcompactError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    finally:
        stop_workers()
        finalize()


def main_ranks(args) -> int:
    """``--converge --ranks R`` (one process, not under mpiexec): the refinement study with every
    level solved by the distributed path on R ranks (:func:`porescale.stokes.converge.converged_permeability`
    with ``ranks``); one JSON line per axis."""
    try:
        if not args.converge or args.distributed or args.ranks < 1:
            raise InputError("--ranks R (R >= 1) goes with --converge, without --distributed and without mpiexec")
        snap = read_snapshot(args.snapshot)
        rows = []
        for a in _axes(args.axis):
            t0 = time.perf_counter()
            c = converged_permeability(snap, AXES[a], start_resolution=args.resolution, side_bc=args.side_bc,
                                       solver="petsc", ranks=args.ranks)
            rows.append(dict(axis=a, k_m2=c["k"], k_error=c["k_error"], converged=c["converged"],
                             resolutions=c["resolutions"], k_levels=c["k_levels"], n_unknowns=c["n_unknowns"],
                             ranks=args.ranks, wall_s=round(time.perf_counter() - t0, 2),
                             peak_mb_per_rank=c["result"].mesh_stats.get("peak_mb_per_rank"),
                             solver=c["result"].solver, message=c["message"]))
            print(json.dumps(rows[-1]), flush=True)
    except ChemcompactError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.out:
        write_text(args.out, "".join(json.dumps(r) + "\n" for r in rows))
    return 0


def _axes(text):
    axes = [a.strip() for a in text.split(",")]
    bad = [a for a in axes if a not in AXES]
    if bad:
        raise InputError(f"--axis {bad[0]!r} is not an axis: give x, y or z, e.g. --axis x,z")
    return axes


def _build_mesh(args, axis):
    """Mesh the snapshot's pore space for ``axis`` (``--resolution``, ``--side-bc``, ``--window``)."""
    snap = read_snapshot(args.snapshot)
    if snap.dim != 3:
        raise InputError(f"{args.snapshot} is a {snap.dim}-D snapshot: the PETSc back end solves 3-D packs")
    win = None
    if args.window:
        v = [float(x) for x in args.window.split(",")]
        if len(v) != 6:
            raise InputError(f"--window {args.window!r} needs 6 numbers: x0,y0,z0,x1,y1,z1")
        win = (v[:3], v[3:])
    a, kw = mesh_job(snap, AXES[axis], args.resolution, side_bc=args.side_bc, window=win)
    return build_pore_mesh(*a, **kw)


def main_partition(args) -> int:
    """``--partition R --parts PREFIX`` (one process): the serial part, written as one file
    per rank (``PREFIX.rank{r}.npz``) for ``mpiexec -n R ... --distributed --parts PREFIX``;
    prints one JSON line (unknowns, files, this process's peak RSS)."""
    try:
        axes = _axes(args.axis)
        if len(axes) != 1 or not args.parts or args.partition < 1:
            raise InputError("--partition R needs R >= 1, one --axis and --parts PREFIX")
        t0 = time.perf_counter()
        if args.mesh:
            with open(args.mesh, "rb") as fh:
                pm = pickle.load(fh)
        else:
            pm = _build_mesh(args, axes[0])
        if not pm.percolates:
            raise InputError(f"the pore space does not percolate along {axes[0]}: {pm.message}")
        parts = prepare_parts(pm, AXES[axes[0]], args.partition, side_bc=args.side_bc)
        del pm
        paths = write_parts(parts, args.parts)
    except ChemcompactError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(dict(axis=axes[0], parts=paths, n_unknowns=int(parts[0]["starts"][-1]),
                          t_partition_s=round(time.perf_counter() - t0, 2),
                          peak_mb=round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024))), flush=True)
    return 0


def _mesh_for(args, axis, mpi):
    """The pore mesh for ``axis``: read from ``--mesh``, or built on rank 0 and read by every
    rank from a temporary file (the serial part); ``None`` and an error line where it fails."""
    path, err = args.mesh, None
    if path is None and mpi.Get_rank() == 0:
        try:
            pm = _build_mesh(args, axis)
            where = os.path.dirname(os.path.abspath(args.save_mesh)) if args.save_mesh else None
            fd, path = tempfile.mkstemp(suffix=".pkl", dir=where)
            with os.fdopen(fd, "wb") as fh:
                pickle.dump(pm, fh, protocol=pickle.HIGHEST_PROTOCOL)
            del pm
            if args.save_mesh:
                os.replace(path, args.save_mesh)
                path = args.save_mesh
        except ChemcompactError as e:
            err = str(e)
    path, err = mpi.bcast((path, err), root=0)
    if err:
        return None, err
    with open(path, "rb") as fh:
        pm = pickle.load(fh)
    mpi.Barrier()
    if mpi.Get_rank() == 0 and args.mesh is None and not args.save_mesh:
        os.remove(path)
    return pm, None


def main_distributed(args, PETSc) -> int:
    """``--distributed``: every rank reads the mesh, assembles its elements, solves its rows;
    rank 0 prints one JSON line per axis with every rank's peak resident memory."""
    mpi = PETSc.COMM_WORLD.tompi4py()
    rank = mpi.Get_rank()
    rows, code = [], 0
    try:
        axes = _axes(args.axis)
        if args.parts and len(axes) != 1:
            raise InputError(f"--parts {args.parts} holds the shares of one axis: give one --axis")
        if args.converge:
            raise InputError("--converge --distributed under mpiexec: run the refinement study in one process "
                             "instead, `python -m porescale.stokes.petsc_main SNAPSHOT --converge --ranks N` "
                             "(each level on N ranks)")
    except InputError as e:
        axes, code = [], 2
        if rank == 0:
            print(f"error: {e}", file=sys.stderr)
    for a in axes:
        t0 = time.perf_counter()
        if args.parts:
            pm, err = None, None
            try:
                part = read_part(args.parts, rank, mpi.Get_size())
            except ChemcompactError as e:
                err = str(e)
            err = next((e for e in mpi.allgather(err) if e), None)
        else:
            pm, err = _mesh_for(args, a, mpi)
        if err is None and pm is not None and not pm.percolates:
            err = f"the pore space does not percolate along {a}: {pm.message}"
        if err is not None:
            if rank == 0:
                print(f"error: {err}", file=sys.stderr)
            code = 2
            break
        t_mesh = time.perf_counter() - t0
        try:
            r = (solve_part(part) if args.parts else solve_distributed(pm, AXES[a], side_bc=args.side_bc))
            err = None
        except ChemcompactError as e:
            r, err = None, str(e)
        del pm
        peaks = mpi.gather(round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024), root=0)
        elems = mpi.gather(None if r is None else r["n_elements_rank"], root=0)
        nrows = mpi.gather(None if r is None else r["n_rows_rank"], root=0)
        asm_peaks = mpi.gather(None if r is None else round(r["peak_mb_assembly"]), root=0)
        setup_peaks = mpi.gather(None if r is None else round(r["peak_mb_setup"]), root=0)
        if rank != 0:
            continue
        if err is not None:
            print(f"error: {err}", file=sys.stderr)
            code = 2
            break
        row = dict(axis=a, k_m2=r["k"], n_unknowns=r["n_unknowns"], mass_balance=r["mass_balance"],
                   Q_in_hat=r["Q_in"], Q_out_hat=r["Q_out"],
                   iterations=r["iterations"], ranks=r["ranks"], t_mesh_s=round(t_mesh, 2),
                   t_setup_s=round(r["t_setup"], 2), t_assemble_s=round(r["t_assemble"], 2),
                   t_linear_s=round(r["t_linear"], 2), wall_s=round(time.perf_counter() - t0, 2),
                   peak_mb_per_rank=peaks, peak_mb_setup_per_rank=setup_peaks,
                   peak_mb_assembly_per_rank=asm_peaks, n_elements_per_rank=elems, n_rows_per_rank=nrows,
                   solver=f"PETSc distributed GMRES + fieldsplit Schur-upper ({r['iterations']} it, "
                          f"{r['ranks']} MPI rank{'s' if r['ranks'] > 1 else ''})")
        rows.append(row)
        print(json.dumps(row), flush=True)
    if rank == 0 and args.out and rows:
        write_text(args.out, "".join(json.dumps(r) + "\n" for r in rows))
    finalize()
    return code


if __name__ == "__main__":
    sys.exit(main())
