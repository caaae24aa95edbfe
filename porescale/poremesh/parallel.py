"""3-D pore meshes whose volumes are meshed by several worker processes and merged into one
conforming mesh.

Why: gmsh's 3-D Delaunay mesher is serial, and the volumes of one pore solid that share faces
are one Delaunay problem (gmsh meshes each connected group of volumes in one piece). With
:data:`MESH_WORKERS` ``= W > 1``, :func:`porescale.poremesh.build_pore_mesh` cuts the pore solid
as at least ``W`` sub-boxes glued by one OCC fragment (:func:`porescale.poremesh.solid3d.pore_solid_3d`:
the interfaces are faces shared by two volumes), meshes every surface in its own gmsh session as
before (one surface mesh: each interface face has one triangulation), deals the volumes to ``W``
groups by sub-box (:func:`deal_volumes`) and sends each group's boundary triangles to a worker
(a ``python -m porescale.poremesh.volume_worker`` child, started before the cut so that its imports
overlap it). The worker puts the triangles on discrete surfaces, fills them with tetrahedra
(:func:`porescale.poremesh.build.mesh_volumes`: the same size fields, 3-D algorithm and
optimiser, one gmsh thread) and sends the tets back.

Why it is exact: the surface nodes keep their numbers in every worker, so the parts share the
interface triangles node for node and are merged by number, not by coordinates. The merge is
checked (:func:`merge_parts`): no triangle belongs to more than two tets, and the triangles that
belong to one only are exactly the named boundary facets (no interface face left open, no hanging
node). The mesh differs from the in-process one only inside the volumes (each sub-box is its own
Delaunay problem); with one gmsh thread it is reproducible bit for bit.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import time

import numpy as np

__all__ = ["MESH_WORKERS", "MergeError", "deal_volumes", "merge_parts", "mesh_in_workers", "one_sided_faces",
           "start_workers", "stop_workers"]

#: worker processes that volume-mesh a 3-D pore mesh (1: meshed in-process). Each worker holds the
#: surface nodes and its part of the tets; the merged mesh is checked conforming (module docstring).
MESH_WORKERS = 1


class MergeError(RuntimeError):
    """The parts' interface meshes do not match (the merged mesh would not be conforming)."""


def deal_volumes(vols, centres, planes, n_workers):
    """Volume tags per worker: each volume belongs to the sub-box of its centre (``planes``: the
    interior split planes per axis, model units), and whole sub-boxes are dealt in turn to
    ``n_workers`` groups by their pore volume (largest first, to the lightest group)."""
    box_of = {}
    for v, c in zip(vols, centres):
        key = tuple(int(np.searchsorted(p, c[a])) for a, p in enumerate(planes))
        box_of.setdefault(key, []).append(v)
    boxes = sorted(box_of.values(), key=lambda vs: -sum(m for _, m in vs))
    groups = [[] for _ in range(n_workers)]
    load = np.zeros(n_workers)
    for vs in boxes:
        j = int(np.argmin(load))
        groups[j] += [t for t, _ in vs]
        load[j] += sum(m for _, m in vs)
    return [sorted(g) for g in groups if g]


def one_sided_faces(cells):
    """Triangles (sorted node triples) that belong to exactly one tetrahedron of ``cells`` (m, 4)."""
    f = np.sort(np.concatenate([cells[:, [1, 2, 3]], cells[:, [0, 2, 3]], cells[:, [0, 1, 3]],
                                cells[:, [0, 1, 2]]]), axis=1)
    u, c = np.unique(f, axis=0, return_counts=True)
    return u[c == 1], int(np.max(c)) if len(c) else 0


def merge_parts(node_xyz, outs, named):
    """One mesh from the surface nodes ``node_xyz`` (n, 3) and the workers' volume meshes ``outs``
    (:func:`porescale.poremesh.build.mesh_volumes`: tets by node tag, the tags and coordinates of
    its new nodes); ``named``: the boundary facets by name (by surface node). Returns ``(coords,
    cells (m, 4), named)``. Raises :class:`MergeError` unless the one-sided faces of the merged
    tets are exactly the named facets and no triangle belongs to more than two tets."""
    n0 = len(node_xyz)
    coords, cells, start = [node_xyz], [], n0
    for tets, new_tags, new_xyz, *_ in outs:
        row = np.full(int(max(tets.max(), n0 - 1)) + 1, -1, dtype=np.int64)
        row[:n0] = np.arange(n0)
        row[new_tags] = start + np.arange(len(new_tags))
        cells.append(row[tets])
        coords.append(new_xyz)
        start += len(new_tags)
    cells = np.vstack(cells)
    once, most = one_sided_faces(cells)
    facets = np.sort(np.vstack(list(named.values()) or [np.zeros((0, 3), np.int64)]), axis=1)
    facets_u = np.unique(facets, axis=0)
    if (cells.min() < 0 or most > 2 or len(facets_u) != len(facets) or len(once) != len(facets_u)
            or not np.array_equal(once, facets_u)):
        raise MergeError(f"the parts' volume meshes do not match on their interfaces ({len(once)} one-sided "
                         f"faces against {len(facets_u)} named boundary facets, up to {most} tets per face)")
    return np.vstack(coords), cells, named


def start_workers(n: int) -> list:
    """Start ``n`` worker processes (``python -m porescale.poremesh.volume_worker``): they import while the
    caller cuts and surface-meshes, and wait for their job on stdin."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    return [subprocess.Popen([sys.executable, "-m", "porescale.poremesh.volume_worker"], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env) for _ in range(n)]


def stop_workers(procs) -> None:
    """End the workers of :func:`start_workers` that are still running (killed) and reap them."""
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.wait()
        for f in (p.stdin, p.stdout, p.stderr):
            if f is not None and not f.closed:
                f.close()


def mesh_in_workers(procs, jobs, named, node_xyz):
    """Run the volume jobs (:func:`porescale.poremesh.build.mesh_volumes` keywords) in the workers
    ``procs`` (:func:`start_workers`, one job each; the spare ones are stopped) and merge
    (:func:`merge_parts`): ``(coords, cells, named facets, qualities or None, per-worker stats)``."""
    try:
        for p, job in zip(procs, jobs):
            p.stdin.write(pickle.dumps(job))
            p.stdin.close()
        outs, errors = [], []
        for p in procs[:len(jobs)]:
            data, err = p.stdout.read(), p.stderr.read()
            p.wait()
            if data:
                status, value = pickle.loads(data)
            else:
                status, value = "error", f"exit status {p.returncode}: {err.decode(errors='replace')[-300:]}"
            (outs if status == "ok" else errors).append(value)
    finally:
        stop_workers(procs)
    if errors:
        raise errors[0] if isinstance(errors[0], Exception) else MergeError(f"a mesh worker failed: {errors[0]}")
    t_m = time.perf_counter()
    coords, cells, facets = merge_parts(node_xyz, outs, named)
    q = [o[3] for o in outs if o[3] is not None]
    stats = [o[4] for o in outs]
    stats[0]["t_merge"] = time.perf_counter() - t_m
    return coords, cells, facets, (np.concatenate(q) if q else None), stats
