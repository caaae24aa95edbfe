"""Mesh the pore space of a box (or cylinder) of grains with gmsh, in-process.

:func:`build_pore_mesh` snaps the grains (:func:`porescale.poremesh.prepare_grains`), cuts them
out of the box with OCC, keeps the pore regions that carry flow, sets the size field
(:mod:`porescale.poremesh.sizing`), meshes, and returns a :class:`PoreMesh` in metres with the
nodes (3-D) in Z-order. The geometry is built in units of ``r_med`` with the box corner at the
origin (OCC's absolute tolerance 1e-7 would otherwise be 0.1 % of a 100 um grain).
"""

from __future__ import annotations

import pickle
import time

import numba
import numpy as np

from chemcompact_core.errors import MeshError, require
from porescale.snapshot import Cylinder

from . import parallel
from .grains import prepare_grains, snap_message
from .model import G_MIN, PoreMesh
from .ordering import spatial_order
from .parallel import (
    MergeError,
    deal_volumes,
    mesh_in_workers,
    start_workers,
    stop_workers,
)
from .periodic import periodic_images, periodic_shift, set_periodic_2d, tile_images
from .sizing import check_grading, size_fields_3d, size_view_2d
from .solid3d import pore_solid_3d

__all__ = ["ALGORITHM_2D", "ALGORITHM_3D", "LC_INTEGRATION_PRECISION", "MAX_MESH_THREADS", "MESH_THREADS",
           "SLIVER", "build_pore_mesh", "mesh_threads", "mesh_volumes"]

SLIVER = 0.05         # fragments smaller than (SLIVER * r_min)^dim are dropped
#: gmsh 3-D algorithm: 1 Delaunay. HXT (10) meshes a 100-sphere pack with ~25 % less CPU and
#: 13 % fewer tets, but its levels refine less regularly: on the simple cubic array
#: (c = 0.125) converged_permeability's error estimate stays at 0.63 % after 5 levels
#: (Delaunay: 0.32 % after 4), so Richardson needs more levels and the saving is lost
ALGORITHM_3D = 1
#: gmsh's precision of the size integral along each curve (Mesh.LcIntegrationPrecision): its
#: default 1e-9 makes 1-D meshing 15x slower than the whole 2-D meshing, and half of 3-D surface
#: meshing (300 spheres: 14.0 -> 7.5 s, the same mesh to 3 tets in 117,600). The meshes differ a
#: little from the default's (the 100-sphere convergence study, docs/stokes.md)
LC_INTEGRATION_PRECISION = 1e-3
ALGORITHM_2D = {2: 5, 3: 6}          # gmsh 2-D / surface algorithm per dimension

#: gmsh threads for 3-D meshes (0: numba's thread count, what a sweep worker was given; capped at 8).
#: The default 1 keeps every mesh bit-reproducible: with threads gmsh meshes surfaces in parallel
#: (300 spheres: surface meshing 7.5 -> 4.8 s wall on 2 threads), but the mesh then varies by a few
#: elements from run to run (60 spheres: 30,316 or 30,317 tets), so k varies at ~1e-5.
#: 2-D meshes one surface: always one thread.
MESH_THREADS = 1
MAX_MESH_THREADS = 8


def mesh_threads(dim: int) -> int:
    """gmsh threads for a ``dim``-D mesh (:data:`MESH_THREADS`)."""
    if dim != 3:
        return 1
    n = MESH_THREADS if MESH_THREADS > 0 else numba.get_num_threads()
    return int(max(1, min(MAX_MESH_THREADS, n)))


def _check_arguments(dim, resolution, axis, periodic, side_bc, cylinder):
    require(dim in (2, 3), f"dimension {dim} is not supported: give 2-D or 3-D geometry")
    require(resolution > 0, f"resolution {resolution} is not positive: give elements per median radius > 0")
    require(periodic or 0 <= axis < dim, f"flow axis {axis} is out of range: use 0..{dim - 1}")
    require(side_bc in ("free-slip", "no-slip"), f"side_bc {side_bc!r} is unknown: use 'free-slip' or 'no-slip'")
    require(not periodic or dim == 2, "periodic meshes are 2-D only: use a flow-through solve in 3-D")
    if cylinder is not None:
        require(dim == 3 and not periodic, "a cylinder sample is 3-D: give a 3-D box around it")
        require(cylinder.axis == axis == 2, f"Stokes on a whole cylinder flows along its axis (z): axis {axis} "
                                            "needs a window (porescale.stokes.cylinder_window)")
        require(side_bc == "no-slip", "the cylinder mantle is a no-slip wall: give side_bc='no-slip' "
                                      "(free-slip needs a window, porescale.stokes.cylinder_window)")


def _snapped_grains(centers, radii, lo, hi, axis, g_min, periodic, side_bc, cylinder):
    """The grains to mesh (snapped, and in a periodic cell shifted and imaged), the grains the
    size function sees, and the snapping report: ``(c, r, snap, c_size, r_size)``."""
    dim = len(lo)
    if periodic:
        c, r, snap = prepare_grains(centers, radii, lo, hi, g_min, periodic=True)
        shift = periodic_shift(c, r, lo, hi, g_min)
        c = lo + np.mod(c - lo - shift, hi - lo)
        snap["periodic_shift"] = shift
        c_size, r_size = tile_images(c, r, lo, hi)      # what the size function sees
        c, r = periodic_images(c, r, lo, hi)             # what is meshed
    else:
        ff = np.full(dim, 2.0 if side_bc == "free-slip" else 1.0)
        if cylinder is not None:
            ff[:] = 0.0           # the box faces along the axis only touch the mantle
        ff[axis] = 2.0            # inlet/outlet: normal inflow is a mirror condition
        c, r, snap = prepare_grains(centers, radii, lo, hi, g_min, face_factor=ff, cylinder=cylinder)
        c_size, r_size = c, r
    return c, r, snap, c_size, r_size


def _on_face(bb, dim, a, value, eps):
    return abs(bb[a] - value) < eps and abs(bb[a + 3] - value) < eps


def _face_classifier(dim, L, axis, periodic, cyl, eps):
    """``classify(bdim, btag)``: the name of a boundary entity of the current gmsh model
    (``inlet``, ``outlet``, ``walls`` or ``grains``; in a periodic cell ``lo<a>``/``hi<a>``)."""
    import gmsh
    face_of = {}

    def classify(bdim, btag):
        if (bdim, btag) in face_of:
            return face_of[(bdim, btag)]
        bb = gmsh.model.getBoundingBox(bdim, btag)
        name = "grains"
        if cyl is not None and bdim == 2 and gmsh.model.getType(bdim, btag) == "Cylinder":
            name = "walls"
        for a in range(dim):
            if _on_face(bb, dim, a, 0.0, eps):
                name = ("inlet" if (not periodic and a == axis) else f"lo{a}")
            elif _on_face(bb, dim, a, L[a], eps):
                name = ("outlet" if (not periodic and a == axis) else f"hi{a}")
        if name.startswith(("lo", "hi")) and not periodic:
            name = "walls"
        face_of[(bdim, btag)] = name
        return name

    return classify


def _regions(ents, bnd_of):
    """Volumes joined through shared faces (the sub-box interfaces of a large 3-D pack; a
    one-piece cut gives one volume per region): root index -> list of entities."""
    parent = list(range(len(ents)))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    owner = {}
    for i, e in enumerate(ents):
        for b in bnd_of[e]:
            if b in owner:
                parent[root(i)] = root(owner[b])
            else:
                owner[b] = i
    regions: dict[int, list] = {}
    for i, e in enumerate(ents):
        regions.setdefault(root(i), []).append(e)
    return regions


def _sort_regions(occ, regions, bnd_of, classify, tiny, periodic):
    """Keep the regions that carry flow: ``(keep, drop, n_slivers, n_isolated)``. Dropped are
    slivers (volume below ``tiny``) and regions not touching both the inlet and the outlet (in a
    periodic cell: touching no face)."""
    keep, drop = [], []
    n_isolated = n_sliver = 0
    for vols in regions.values():
        mass = sum(occ.getMass(*e) for e in vols)
        names = {classify(*b) for e in vols for b in bnd_of[e]}
        # periodic: a small piece on a face is part of a pore wrapped across the cell (a grain
        # passing near a corner); dropping it would leave its face curves unmatched
        if mass < tiny and not (periodic and any(n != "grains" for n in names)):
            drop += vols
            n_sliver += 1
        elif periodic:
            if any(n != "grains" for n in names):
                keep += vols
            else:
                drop += vols
                n_isolated += 1
        elif "inlet" in names and "outlet" in names:
            keep += vols
        else:
            drop += vols
            n_isolated += 1
    return keep, drop, n_sliver, n_isolated


def _boundary_groups(keep, bnd_of, classify):
    """Name -> boundary entity tags of the kept volumes; a face shared by two of them is an
    interface, not a boundary."""
    seen: dict = {}
    for e in keep:
        for b in bnd_of[e]:
            seen[b] = seen.get(b, 0) + 1
    groups: dict[str, list[int]] = {}
    for b, count in seen.items():
        if count == 1:
            groups.setdefault(classify(*b), []).append(b[1])
    return groups


def _mesh_options(dim):
    """The module's meshing options in the current gmsh session."""
    import gmsh
    gmsh.option.setNumber("Mesh.LcIntegrationPrecision", LC_INTEGRATION_PRECISION)
    gmsh.option.setNumber("Mesh.Algorithm", ALGORITHM_2D[dim])
    gmsh.option.setNumber("Mesh.Algorithm3D", ALGORITHM_3D)
    gmsh.option.setNumber("Mesh.Optimize", 1)
    gmsh.option.setNumber("Mesh.SaveAll", 0)


def _mesh_generate(dim: int) -> None:
    """``gmsh.model.mesh.generate(dim)``, its failure (gmsh raises a bare ``Exception``: "PLC Error:
    A segment and a facet intersect", "Invalid boundary mesh (overlapping facets)") as one
    :class:`MeshError` line."""
    import gmsh
    try:
        gmsh.model.mesh.generate(dim)
    except Exception as exc:  # noqa: BLE001 - gmsh's only exception type
        words = (str(exc).strip().splitlines() or [exc.__class__.__name__])[0]
        raise MeshError(f"gmsh could not mesh the {dim}-D pore space ({words}): grain surfaces this close can "
                        f"defeat the mesher; try another [permeability] stokes_resolution, or leave this stage "
                        f"out of [permeability] stokes_stages") from None


def _generate(dim, nt, stats, volume=True):
    """Mesh the current gmsh model (surfaces, then with ``volume`` the volume) with the module's
    algorithm options; records the thread count and the wall and CPU times."""
    import gmsh
    _mesh_options(dim)
    stats["mesh_threads"] = nt
    t1, c1 = time.perf_counter(), time.process_time()
    _mesh_generate(dim - 1)
    t2, c2 = time.perf_counter(), time.process_time()
    stats.update(t_mesh_surface=t2 - t1, cpu_mesh_surface=c2 - c1)
    if volume:
        _generate_volume(dim, stats)


def _generate_volume(dim, stats):
    """The volume mesh of the current gmsh model, after :func:`_generate` meshed its surfaces."""
    import gmsh
    t2, c2 = time.perf_counter(), time.process_time()
    _mesh_generate(dim)
    t3, c3 = time.perf_counter(), time.process_time()
    stats.update(t_mesh_volume=t3 - t2, cpu_mesh_volume=c3 - c2, t_mesh=stats["t_mesh_surface"] + t3 - t2,
                 cpu_mesh=stats["cpu_mesh_surface"] + c3 - c2)


def _extract(dim, keep, groups, order_check):
    """The mesh of the kept pore entities: ``(node tags, coordinates (n, dim), cells (m, dim+1) by
    node tag, boundary facets by name, element qualities or None)``."""
    import gmsh
    ntags, coords, _ = gmsh.model.mesh.getNodes()
    coords = coords.reshape(-1, 3)[:, :dim]
    etype = 2 if dim == 2 else 4
    cells = []
    for e in keep:
        types, _, enodes = gmsh.model.mesh.getElements(dim, e[1])
        for ty, en in zip(types, enodes):
            if ty == etype:
                cells.append(en.reshape(-1, dim + 1))
    cells = np.vstack(cells).astype(np.int64)
    ftype = 1 if dim == 2 else 2
    bfac = {}
    for name, tags in groups.items():
        lst = []
        for tg in sorted(set(tags)):
            types, _, enodes = gmsh.model.mesh.getElements(dim - 1, tg)
            for ty, en in zip(types, enodes):
                if ty == ftype:
                    lst.append(en.reshape(-1, dim))
        bfac[name] = np.vstack(lst).astype(np.int64) if lst else np.zeros((0, dim), np.int64)
    quality = None
    if order_check:
        q = []
        for e in keep:
            types, etags, _ = gmsh.model.mesh.getElements(dim, e[1])
            for ty, et in zip(types, etags):
                if ty == etype and len(et):
                    q.append(gmsh.model.mesh.getElementQualities(et, "minSICN"))
        quality = np.concatenate(q)
    return ntags, coords, cells, bfac, quality


def _renumber(ntags, coords, cells, bfac, L, s, lo, hi):
    """Points (dim, n) [m], cells (dim+1, m) and boundary facets numbered over the used nodes;
    in 3-D nodes and cells in Z-order (:func:`spatial_order`)."""
    dim = coords.shape[1]
    tag_to_row = np.full(int(ntags.max()) + 1, -1, dtype=np.int64)
    tag_to_row[ntags] = np.arange(len(ntags))
    used = np.unique(cells)
    if dim == 3:
        used = used[spatial_order(coords[tag_to_row[used]], np.zeros(dim), L)]
    new = np.full(int(ntags.max()) + 1, -1, dtype=np.int64)
    new[used] = np.arange(len(used))
    pts = coords[tag_to_row[used]].T * s + lo[:, None]
    t_ = new[cells].T
    if dim == 3:
        t_ = np.ascontiguousarray(t_[:, spatial_order(pts[:, t_].mean(axis=1).T, lo, hi)])
    bfac = {k: new[v] for k, v in bfac.items()}
    for k, v in bfac.items():
        require(bool(np.all(v >= 0)), f"boundary '{k}' has nodes outside the pore mesh: report this geometry as a bug")
    return pts, t_, bfac


def mesh_volumes(part, faces, node_xyz, C, R, L, h0, n_gap, side_axes, resolution, surface_refine,
                 order_check, options, grading="uniform"):
    """Volume-mesh one group of pore volumes inside its given surface mesh, with the size fields of
    the whole pack and one gmsh thread: the worker side of :mod:`porescale.poremesh.parallel`.

    ``part``: the volume tags (one gmsh volume here, bounded by all the faces); ``faces``: boundary
    face tag -> triangles (k, 3) by global node index; ``node_xyz`` (n, 3): the surface nodes'
    coordinates by global index (model units). The faces are discrete surfaces carrying these
    triangles and nothing else (``Mesh.MeshOnlyEmpty``, ``Mesh.Renumber`` off), so every worker
    sees the same interface triangles. Returns ``(tets (m, 4) by node index, indices of the new
    nodes, their coordinates, qualities or None, stats)``; indices below ``len(node_xyz)`` are the
    given nodes."""
    import gmsh
    global LC_INTEGRATION_PRECISION, ALGORITHM_3D
    LC_INTEGRATION_PRECISION, ALGORITHM_3D = options["LC_INTEGRATION_PRECISION"], options["ALGORITHM_3D"]
    stats = {}
    gmsh.initialize(["", "-nt", "1"], readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.Verbosity", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.model.add("pore-part")
        t_i = time.perf_counter()
        added = np.zeros(len(node_xyz), bool)
        for f, tri in faces.items():
            gmsh.model.addDiscreteEntity(2, f)
            t = np.unique(tri)
            t = t[~added[t]]
            added[t] = True
            if len(t):
                gmsh.model.mesh.addNodes(2, f, (t + 1).tolist(), node_xyz[t].ravel().tolist())
        for f, tri in faces.items():
            gmsh.model.mesh.addElementsByType(f, 2, [], (tri + 1).ravel().tolist())
        vol = gmsh.model.geo.addVolume([gmsh.model.geo.addSurfaceLoop(sorted(faces))])
        gmsh.model.geo.synchronize()
        stats["t_import"] = time.perf_counter() - t_i
        t_s = time.perf_counter()
        size_fields_3d(gmsh.model.mesh.field, gmsh.model.occ, {"grains": [0]}, C, R, L, h0, n_gap, side_axes, 3,
                       resolution, surface_refine, stats, None, grading)
        stats["t_size"] = time.perf_counter() - t_s
        _mesh_options(3)
        gmsh.option.setNumber("Mesh.MeshOnlyEmpty", 1)      # the given faces keep their triangles
        gmsh.option.setNumber("Mesh.Renumber", 0)           # and their nodes their tags
        t1, c1 = time.perf_counter(), time.process_time()
        _mesh_generate(3)
        stats.update(t_mesh_volume=time.perf_counter() - t1, cpu_mesh_volume=time.process_time() - c1)
        t_x = time.perf_counter()
        types, etags, enodes = gmsh.model.mesh.getElements(3, vol)
        tets = np.vstack([en.reshape(-1, 4) for ty, en in zip(types, enodes) if ty == 4]).astype(np.int64) - 1
        quality = None
        if order_check:
            quality = np.concatenate([gmsh.model.mesh.getElementQualities(et, "minSICN")
                                      for ty, et in zip(types, etags) if ty == 4])
        ntags, coords, _ = gmsh.model.mesh.getNodes()
        ntags = ntags.astype(np.int64) - 1
        new = np.isin(ntags, tets[tets >= len(node_xyz)])    # the size-field points' nodes are not used
        stats["t_extract"] = time.perf_counter() - t_x
    finally:
        gmsh.finalize()
    return tets, ntags[new], coords.reshape(-1, 3)[new], quality, stats


def _surface_jobs(keep, groups, info, args):
    """After the surface mesh: one job per group of sub-box volumes
    (:func:`porescale.poremesh.parallel.deal_volumes`, :data:`porescale.poremesh.parallel.MESH_WORKERS`
    groups) for :func:`mesh_volumes`, and the named boundary facets by global node index
    (tag - 1); None when the volumes do not fill two groups. Runs in the caller's gmsh session."""
    import gmsh
    occ = gmsh.model.occ
    planes = [np.asarray(p, float) for p in info["split_planes"]]
    cm = [(occ.getCenterOfMass(*e), occ.getMass(*e)) for e in keep]
    deal = deal_volumes([(e[1], m) for e, (_, m) in zip(keep, cm)], [c for c, _ in cm], planes,
                        parallel.MESH_WORKERS)
    if len(deal) < 2:
        return None
    ntags, xyz, _ = gmsh.model.mesh.getNodes()
    node_xyz = np.zeros((int(ntags.max()), 3))
    node_xyz[ntags.astype(np.int64) - 1] = xyz.reshape(-1, 3)
    tri_of = {}

    def tris(f):
        if f not in tri_of:
            types, _, enodes = gmsh.model.mesh.getElements(2, f)
            tri_of[f] = np.vstack([en.reshape(-1, 3) for ty, en in zip(types, enodes) if ty == 2]
                                  or [np.zeros((0, 3))]).astype(np.int64) - 1
        return tri_of[f]

    options = {"LC_INTEGRATION_PRECISION": LC_INTEGRATION_PRECISION, "ALGORITHM_3D": ALGORITHM_3D}
    jobs = []
    for vols in deal:
        fs = sorted({abs(b[1]) for b in gmsh.model.getBoundary([(3, v) for v in vols], combined=False,
                                                                oriented=False)})
        jobs.append(dict(part=vols, faces={f: tris(f) for f in fs}, node_xyz=node_xyz,
                         options=options, **args))
    named = {k: np.vstack([tris(f) for f in sorted(set(v))]) for k, v in groups.items()}
    return jobs, named, node_xyz


def _worker_stats(stats, per, wall):
    """The volume workers' timings into ``stats``: ``t_mesh_volume`` the workers' wall time (``wall``:
    job sent, meshed, merged), ``cpu_mesh_volume`` all of them together, ``t_mesh_volume_parts`` and
    ``cpu_mesh_volume_parts`` each one's gmsh volume meshing."""
    stats.update(mesh_workers=len(per), t_mesh_volume=wall, t_mesh_volume_parts=[p["t_mesh_volume"] for p in per],
                 cpu_mesh_volume_parts=[p["cpu_mesh_volume"] for p in per],
                 cpu_mesh_volume=sum(p["cpu_mesh_volume"] for p in per), t_merge=per[0].get("t_merge", 0.0))
    stats["t_mesh"] = stats["t_mesh_surface"] + wall
    stats["cpu_mesh"] = stats["cpu_mesh_surface"] + stats["cpu_mesh_volume"]


def build_pore_mesh(centers, radii, lo, hi, axis=0, resolution=6.0, g_min=G_MIN,
                    side_axes=None, periodic=False, order_check=True, verbose=False,
                    surface_refine: bool | None = None, side_bc: str = "free-slip",
                    cylinder: Cylinder | None = None, grading: str | None = None) -> PoreMesh:
    """Mesh box ``[lo, hi]`` minus the grains (already at hydraulic radii).

    ``axis``: flow axis (inlet at ``lo[axis]``, outlet at ``hi[axis]``); regions not
    touching both are dropped. ``side_bc`` only sets how near-contact snapping judges
    the gap at a side face (:func:`prepare_grains`: to the mirror image for
    ``"free-slip"``, to the wall for ``"no-slip"``). With ``periodic=True`` (2-D only)
    the grains are those of one cell: they are snapped through their periodic images,
    imaged across the faces (:func:`periodic_images`), the size function sees every
    image, and the opposite faces get matching meshes (gmsh ``setPeriodic``); only
    regions touching no face are dropped. ``stats`` holds the snapping report
    (:func:`prepare_grains`) and the message says when any grain was changed.
    ``cylinder`` (3-D, flow along its axis): the sample is that cylinder between the box faces
    normal to ``axis``; its mantle is the boundary ``"walls"``, a no-slip wall (``side_bc`` must be
    ``"no-slip"``); ``stats["cross_section"]`` is its area pi R^2 (the k of the flow-through experiment).
    With :data:`porescale.poremesh.parallel.MESH_WORKERS` ``> 1`` a 3-D box's volumes are meshed by
    worker processes inside this session's surface mesh and merged (that module; ``stats`` then has
    ``mesh_workers`` and the per-worker ``t_mesh_volume_parts`` / ``cpu_mesh_volume_parts``).
    ``grading`` (None: :data:`porescale.poremesh.sizing.GRADING`): the 3-D size rule, ``"uniform"``
    or ``"throat"`` (graded to the pore throats, :func:`porescale.poremesh.sizing.size_fields_3d`);
    a 2-D mesh is always graded by the channel width (:func:`porescale.poremesh.sizing.channel_size_2d`).
    """
    import gmsh

    t0 = time.perf_counter()
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    dim = len(lo)
    _check_arguments(dim, resolution, axis, periodic, side_bc, cylinder)
    grading = check_grading(grading)
    c, r, snap, c_size, r_size = _snapped_grains(centers, radii, lo, hi, axis, g_min, periodic, side_bc, cylinder)
    snap_msg = snap_message(snap)
    t_snap = time.perf_counter() - t0
    r_med = float(np.median(radii)) if len(radii) else float(np.min(hi - lo)) / 10
    s = r_med                      # length scale of the OCC model
    C = (c - lo) / s
    R = r / s
    L = (hi - lo) / s
    h0 = 1.0 / resolution
    n_gap = max(1.0, 0.75 * resolution)   # elements across a 3-D neck: in proportion, so levels refine alike
    if side_axes is None:
        side_axes = [] if (periodic or cylinder is not None) else [a for a in range(dim) if a != axis]
    cyl_m = None if cylinder is None else cylinder.scaled(lo, s)
    stats = dict(n_grains=int(len(r)), resolution=float(resolution), h0=h0 * s, t_snap=t_snap, **snap)
    if cylinder is not None:
        stats["cross_section"] = float(np.pi * cylinder.radius ** 2)

    # interruptible=False: gmsh would set SIGINT to SIG_DFL (kill without a word, never restored) and
    # fail outside the main thread (Dask workers); Python's handler stays, Ctrl-C raises on return.
    nt = mesh_threads(dim)
    workers = int(parallel.MESH_WORKERS) if (dim == 3 and cylinder is None) else 1
    par = None
    procs = start_workers(workers) if workers > 1 else []
    gmsh.initialize(["", "-nt", str(nt)], readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 1 if verbose else 0)
        gmsh.option.setNumber("General.Verbosity", 2 if verbose else 0)
        gmsh.option.setNumber("General.NumThreads", nt)
        gmsh.model.add("pore")
        occ = gmsh.model.occ
        if dim == 2:
            box = occ.addRectangle(0, 0, 0, L[0], L[1])
            tools = [(2, occ.addDisk(C[k, 0], C[k, 1], 0, R[k], R[k])) for k in range(len(R))]
            if tools:
                occ.cut([(dim, box)], tools, removeObject=True, removeTool=True)
        else:
            stats.update(pore_solid_3d(occ, C, R, L, cyl_m, min_parts=workers))
        occ.synchronize()
        ents = [e for e in gmsh.model.getEntities(dim)]
        eps = 1e-6 * max(1.0, float(L.max()))
        tiny = (SLIVER * (R.min() if len(R) else 1.0)) ** dim
        classify = _face_classifier(dim, L, axis, periodic, cyl_m, eps)
        bnd_of = {e: [(b[0], abs(b[1])) for b in gmsh.model.getBoundary([e], combined=False, oriented=False,
                                                                          recursive=False)] for e in ents}
        regions = _regions(ents, bnd_of)
        keep, drop, n_sliver, n_isolated = _sort_regions(occ, regions, bnd_of, classify, tiny, periodic)
        n_kept = len(regions) - n_sliver - n_isolated
        stats.update(n_regions=len(regions), n_regions_kept=n_kept, n_regions_isolated=n_isolated,
                     n_slivers=n_sliver, n_volumes=len(ents), t_geometry=time.perf_counter() - t0)
        if not keep:
            msg = ((f"no pore region of the periodic cell reaches a face ({len(regions)} closed regions)" if periodic
                    else f"pore space does not percolate along axis {axis}: no pore region touches both "
                         f"the inlet and the outlet face ({len(regions)} regions)")
                   + (f"; {snap_msg}" if snap_msg else ""))
            return PoreMesh(np.zeros((dim, 0)), np.zeros((dim + 1, 0), int), {}, lo, hi, axis,
                            False, msg, stats, cylinder=cylinder)
        if drop:
            occ.remove(drop, recursive=True)
            occ.synchronize()
        groups = _boundary_groups(keep, bnd_of, classify)
        for name, tags in groups.items():
            gmsh.model.addPhysicalGroup(dim - 1, sorted(set(tags)), name=name)
        gmsh.model.addPhysicalGroup(dim, [e[1] for e in keep], name="pore")
        if periodic:
            set_periodic_2d(groups, L, eps)

        fld = gmsh.model.mesh.field
        if dim == 2:
            size_view_2d(fld, C, R, L, side_axes, resolution, (c_size - lo) / s, r_size / s, stats)
        else:
            t_s = time.perf_counter()
            size_fields_3d(fld, occ, groups, C, R, L, h0, n_gap, side_axes, dim, resolution,
                           surface_refine, stats, cyl_m, grading)
            stats["t_size"] = time.perf_counter() - t_s
        _generate(dim, nt, stats, volume=workers == 1)
        if workers > 1:
            par = _surface_jobs(keep, groups, stats, {"C": C, "R": R, "L": L, "h0": h0, "n_gap": n_gap,
                                                      "side_axes": side_axes, "resolution": resolution,
                                                      "surface_refine": surface_refine, "order_check": order_check,
                                                      "grading": grading})
            if par is None:             # one volume group: this session meshes the volume
                _generate_volume(dim, stats)
        if par is None:
            t_x = time.perf_counter()
            ntags, coords, cells, bfac, quality = _extract(dim, keep, groups, order_check)
            stats["t_extract"] = time.perf_counter() - t_x
    finally:
        gmsh.finalize()
        if par is None:
            stop_workers(procs)
    if par is not None:
        t_w = time.perf_counter()
        try:
            coords, cells, bfac, quality, per = mesh_in_workers(procs, *par)
        except (MergeError, OSError, EOFError, pickle.UnpicklingError) as exc:   # a worker died or a gmsh fault
            parallel.MESH_WORKERS = 1
            try:
                pm = build_pore_mesh(centers, radii, lo, hi, axis, resolution, g_min, side_axes, periodic,
                                     order_check, verbose, surface_refine, side_bc, cylinder, grading)
            finally:
                parallel.MESH_WORKERS = workers
            pm.stats["mesh_workers_failed"] = f"{type(exc).__name__}: {exc}"
            return pm
        ntags = np.arange(len(coords))
        _worker_stats(stats, per, time.perf_counter() - t_w)

    t_r = time.perf_counter()
    pts, t_, bfac = _renumber(ntags, coords, cells, bfac, L, s, lo, hi)
    t_end = time.perf_counter()
    stats.update(n_nodes=int(pts.shape[1]), n_cells=int(t_.shape[1]), t_renumber=t_end - t_r, t_total=t_end - t0)
    if quality is not None:
        stats.update(min_quality=float(quality.min()), q01=float(np.quantile(quality, 0.01)))
    msg = ("periodic cell meshed" if periodic else
           f"pore space percolates along axis {axis} ({n_kept} of {len(regions)} regions kept)")
    if snap_msg:
        msg += f"; {snap_msg}"
    return PoreMesh(np.ascontiguousarray(pts), np.ascontiguousarray(t_), bfac, lo, hi,
                    None if periodic else axis, True, msg, stats, (c.copy(), r.copy()), cylinder)
