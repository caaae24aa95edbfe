"""Where the 3-D pore meshing time goes (porescale.poremesh.build_pore_mesh), per pack size and
per meshing option, and what fraction of a Stokes level it is.

The packs are those of ``benchmarks/stokes.py`` part n (random sequential packs, solid fraction
0.45), meshed at ``--resolution`` elements per median radius along x with free-slip sides. Each
(size, variant) runs in a fresh process (its own gmsh, no cached solid, its own peak RSS; CPU
seconds include the mesh workers'). The
split, wall seconds (CPU seconds beside the gmsh phases):

* ``snap``: near-contact snapping (``prepare_grains``);
* ``boolean``: the OCC cut of box minus spheres (sub-box cuts and their glue above
  ``SUBBOX_MIN_GRAINS``), written as BREP; ``import``: the BREP read back;
* ``classify``: the pore regions, their boundary groups and the dropped pieces;
* ``size``: the 3-D size fields (surface samples, necks);
* ``surface`` / ``volume``: gmsh's 2-D and 3-D meshing (``Mesh.Optimize`` included; with workers,
  ``volume`` is their wall time from the job sent to the merged mesh);
* ``extract``: nodes, tets, facets and element qualities from the gmsh API;
* ``renumber``: the Z-order numbering (``porescale.poremesh.ordering``).

Variants (``--variants``, comma-separated, each ``name`` or ``name:value``): ``base`` (the
defaults: one gmsh thread, Delaunay), ``threads:N`` (``build.MESH_THREADS = N``: surface meshing in
parallel), ``hxt`` (``build.ALGORITHM_3D = 10``, HXT, parallel on the gmsh threads), ``occpar``
(``solid3d.OCC_PARALLEL``: OCC's parallel booleans), ``subbox:N`` (sub-box booleans from ``N``
grains: ``solid3d.SUBBOX_MIN_GRAINS = N``), ``workers:N`` (``parallel.MESH_WORKERS = N``: the solid cut
as at least N sub-boxes, the volumes meshed by N worker processes and merged); combined with ``+``, e.g. ``threads:2+hxt``.
``--solve`` also solves each mesh (``porescale.stokes.permeability.solve_job``, the built-in solver) and
prints meshing / (meshing + solve), the fraction of a level that is meshing.

Usage: ``python benchmarks/meshing.py [--sizes 100,300,1000] [--resolution 1.0]
[--variants base,threads:2] [--solve]``. The last line printed is one JSON object.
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

PHASES = ("snap", "boolean", "import", "classify", "size", "surface", "volume", "extract", "renumber")


def sphere_pack_of(n_grains, seed=0):
    """The random sequential 3-D pack of benchmarks/stokes.py part n."""
    from porescale.synthetic import random_pack
    return random_pack(n_grains, dim=3, phi=0.45, seed=seed, polydispersity=0.3, max_overlap=0.1,
                       near_tangent=0.2, hydraulic_factor=1.0)


def apply_variant(variant: str) -> None:
    """Set the module options that ``variant`` names (module docstring)."""
    from porescale.poremesh import build, parallel, solid3d
    for part in filter(None, variant.split("+")):
        name, _, value = part.partition(":")
        if name == "base":
            continue
        if name == "threads":
            build.MESH_THREADS = int(value or 2)
        elif name == "hxt":
            build.ALGORITHM_3D = 10
        elif name == "occpar":
            solid3d.OCC_PARALLEL = True
        elif name == "subbox":
            solid3d.SUBBOX_MIN_GRAINS = int(value)
        elif name == "workers":
            parallel.MESH_WORKERS = int(value or 2)
        else:
            raise SystemExit(f"variant {part!r} is unknown: use base, threads:N, hxt, occpar, subbox:N, workers:N")


def children_cpu() -> float:
    """CPU seconds of this process's ended children (the mesh workers)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def tet_volume(points, cells) -> float:
    """Total volume [m^3] of the tets ``cells`` (4, m) on ``points`` (3, n)."""
    import numpy as np
    p = points[:, cells]                                  # (3, 4, m)
    d = p[:, 1:, :] - p[:, :1, :]
    return float(np.abs(np.einsum("im,im->m", d[:, 0], np.cross(d[:, 1], d[:, 2], axis=0))).sum() / 6)


def split_of(st: dict) -> dict:
    """The phase split (wall seconds) of one mesh's ``stats``."""
    t_geo = st.get("t_geometry", 0.0)
    boolean = st.get("t_boolean", 0.0)
    imp = st.get("t_import", 0.0)
    snap = st.get("t_snap", 0.0)
    return dict(snap=snap, boolean=boolean, import_=imp, classify=max(t_geo - snap - boolean - imp, 0.0),
                size=st.get("t_size", 0.0), surface=st.get("t_mesh_surface", 0.0),
                volume=st.get("t_mesh_volume", 0.0), extract=st.get("t_extract", 0.0),
                renumber=st.get("t_renumber", 0.0))


def run_one(n: int, resolution: float, variant: str, solve: bool) -> dict:
    """Mesh (and with ``solve`` solve) the ``n``-sphere pack with ``variant``, in this process."""
    from porescale.poremesh import build, build_pore_mesh, prepare_grains
    from porescale.stokes.permeability import mesh_job, solve_job
    apply_variant(variant)
    warm = sphere_pack_of(20)                              # Numba kernels compiled / loaded before timing
    prepare_grains(warm.centers, warm.hydraulic_radii, warm.lo, warm.hi)
    snap = sphere_pack_of(n)
    load0 = os.getloadavg()[0]
    args, kwargs = mesh_job(snap, 0, resolution)
    t0, c0, h0 = time.perf_counter(), time.process_time(), children_cpu()
    pm = build_pore_mesh(*args, **kwargs)
    wall_mesh, cpu_mesh = time.perf_counter() - t0, time.process_time() - c0 + children_cpu() - h0
    st = pm.stats
    out = dict(n_grains=n, variant=variant, resolution=resolution, mesh_threads=build.mesh_threads(3),
               algorithm_3d=build.ALGORITHM_3D, mesh_workers=st.get("mesh_workers", 1), n_nodes=st["n_nodes"], n_cells=st["n_cells"],
               subboxes=st.get("subboxes"), n_volumes=st.get("n_volumes"),
               mesh_s=round(wall_mesh, 2), mesh_cpu_s=round(cpu_mesh, 2),
               cpu_boolean_s=round(st.get("cpu_boolean", 0.0), 2),
               cpu_surface_s=round(st.get("cpu_mesh_surface", 0.0), 2),
               cpu_volume_s=round(st.get("cpu_mesh_volume", 0.0), 2),
               split={k.rstrip("_"): round(v, 2) for k, v in split_of(st).items()},
               pore_volume=tet_volume(pm.points, pm.cells),
               min_quality=st.get("min_quality"), load=round(load0, 1))
    if solve:
        t1 = time.perf_counter()
        r = solve_job(snap, pm, 0, t1, keep_fields=False)
        wall_solve = time.perf_counter() - t1
        out.update(k=r.k, n_unknowns=r.n_unknowns, solve_s=round(wall_solve, 2), solver=r.solver,
                   mesh_fraction=round(wall_mesh / (wall_mesh + wall_solve), 3))
    out["peak_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    out["load_end"] = round(os.getloadavg()[0], 1)
    return out


def report(r: dict) -> str:
    sp = r["split"]
    parts = ", ".join(f"{k} {sp[k.rstrip('_')]:.1f}" for k in PHASES)
    line = (f"{r['n_grains']} spheres, {r['variant']} ({r['mesh_threads']} gmsh threads, {r['mesh_workers']} workers, 3-D algorithm "
            f"{r['algorithm_3d']}): {r['n_cells']} tets, {r['n_nodes']} nodes, {r['n_volumes']} volumes; mesh "
            f"{r['mesh_s']:.1f} s wall, {r['mesh_cpu_s']:.1f} s CPU [{parts}; CPU boolean {r['cpu_boolean_s']:.1f}, surface "
            f"{r['cpu_surface_s']:.1f}, volume {r['cpu_volume_s']:.1f}]")
    if "solve_s" in r:
        line += (f"; solve {r['solve_s']:.1f} s ({r['n_unknowns']} unknowns, {r['solver']}), k = {r['k']:.5e} m^2, "
                 f"meshing {r['mesh_fraction']:.0%} of the level")
    return line + f"; peak {r['peak_mb']} MB, load {r['load']} -> {r['load_end']}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100,300,1000")
    ap.add_argument("--resolution", type=float, default=1.0)
    ap.add_argument("--variants", default="base")
    ap.add_argument("--solve", action="store_true")
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)    # "n,variant": this process
    a = ap.parse_args(argv)
    if a.one is not None:
        n, variant = a.one.split(",", 1)
        print("RESULT " + json.dumps(run_one(int(n), a.resolution, variant, a.solve)), flush=True)
        return
    rows = []
    for n in (int(x) for x in a.sizes.split(",")):
        for variant in a.variants.split(","):
            cmd = [sys.executable, os.path.abspath(__file__), "--one", f"{n},{variant}",
                   "--resolution", str(a.resolution)] + (["--solve"] if a.solve else [])
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
            got = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
            if proc.returncode or not got:
                print(f"{n} spheres, {variant}: exit status {proc.returncode}\n{proc.stderr[-2000:]}", flush=True)
                rows.append(dict(n_grains=n, variant=variant, error=f"exit status {proc.returncode}"))
                continue
            r = json.loads(got[-1][7:])
            print(report(r), flush=True)
            rows.append(r)
    print(json.dumps(dict(resolution=a.resolution, rows=rows)))


if __name__ == "__main__":
    main()
