"""The MPI entry of the PETSc back end: ``mpiexec -n N python -m porescale.stokes.petsc_main SNAPSHOT.npz``.

Rank 0 reads the snapshot, meshes, assembles and calls the solve driver with ``solver="petsc"``;
the other ranks wait in :func:`porescale.stokes.petsc.serve` and take part in each solve
(:mod:`porescale.stokes.petsc`). ``python -m porescale.petsc_stokes`` runs this module too.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time

from chemcompact_core.atomic import write_text
from chemcompact_core.errors import ChemcompactError, InputError

from ..snapshot import read_snapshot
from .converge import converged_permeability
from .permeability import stokes_permeability
from .petsc import finalize, load_petsc, serve, stop_workers

__all__ = ["AXES", "main"]

AXES = {"x": 0, "y": 1, "z": 2}


def main(argv: list[str] | None = None) -> int:
    """``mpiexec -n N python -m porescale.stokes.petsc_main SNAPSHOT.npz [--axis x,y,z] ...``:
    the Stokes permeability of a stage snapshot with the PETSc back end on N ranks; rank 0
    prints one JSON line per axis (and writes them to ``--out``)."""
    ap = argparse.ArgumentParser(prog="python -m porescale.stokes.petsc_main", description=main.__doc__)
    ap.add_argument("snapshot", help="a stage snapshot, e.g. STUDY/snapshots/stage_0004.npz")
    ap.add_argument("--axis", default="x", help="flow axes, e.g. x or x,y,z")
    ap.add_argument("--resolution", type=float, default=1.4, help="elements per median grain radius")
    ap.add_argument("--converge", action="store_true", help="refine until the error estimate is < 0.5 %%")
    ap.add_argument("--side-bc", default="free-slip", choices=("free-slip", "no-slip"))
    ap.add_argument("--out", default=None, help="write the JSON lines here too")
    args = ap.parse_args(argv)
    PETSc = load_petsc()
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


if __name__ == "__main__":
    sys.exit(main())
