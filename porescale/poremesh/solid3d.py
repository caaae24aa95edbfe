"""The 3-D pore solid: the box (or a cylinder) minus the spheres, as an OCC boolean.

Large packs are cut as sub-boxes glued by an OCC fragment (:func:`subbox_counts`,
:func:`split_planes`); each cut is checked against a Monte-Carlo pore volume and retried by the
next of :data:`CUT_STRATEGIES` when it comes back broken. The solid of the last pack is kept as
a BREP file and read back at every mesh level (:func:`pore_solid_3d`).
"""

from __future__ import annotations

import atexit
import hashlib
import itertools
import os
import tempfile
import time

import numpy as np
from scipy.spatial import cKDTree

from chemcompact_core.errors import ChemcompactError
from porescale.snapshot import Cylinder

__all__ = ["CUT_STRATEGIES", "OCC_PARALLEL", "SUBBOX_GRAINS", "SUBBOX_MIN_GRAINS", "drop_solid_cache",
           "pore_solid_3d", "split_planes", "subbox_counts"]

_SOLID_CACHE: dict = {}     # key -> (BREP path, sub-box report) of the last 3-D pore solid (one entry)

#: 3-D packs of more than SUBBOX_MIN_GRAINS grains are cut as sub-boxes of about SUBBOX_GRAINS
#: grains each, glued by an OCC fragment: the cut time grows faster than the grain count (1,299
#: grains in one piece 10.9 s; 3,877 grains fused then cut 264 s, per 2x2x2 sub-box 3-10 s each)
#: (docs/stokes.md, "3,000 spheres").
SUBBOX_MIN_GRAINS = 1500
SUBBOX_GRAINS = 600

#: retries for an OCC cut that comes back broken (a box minus spheres with negative-volume pieces:
#: the sub-box of 619 grains of the 3,000-sphere pack in docs/stokes.md); each is tried in turn
CUT_STRATEGIES = ("one cut", "4 chunks", "fuse then cut", "fuzzy 1e-5")

#: OCC's multi-threaded boolean operators (gmsh ``Geometry.OCCParallel``) for the cut and the glue,
#: on as many threads as gmsh was given (``porescale.poremesh.build.MESH_THREADS``)
OCC_PARALLEL = False


def subbox_counts(n_grains: int, L, min_parts: int = 1) -> tuple[int, ...]:
    """Sub-boxes per axis for a pack of ``n_grains`` in a box of extent ``L``: one up to
    :data:`SUBBOX_MIN_GRAINS` grains; else the axis with the longest sub-box edge gets one more
    sub-box until each holds at most about :data:`SUBBOX_GRAINS` grains; and so on until there
    are at least ``min_parts`` sub-boxes (one per mesh worker, :mod:`porescale.poremesh.parallel`)."""
    m = np.ones(len(L), int)
    L = np.asarray(L, float)
    while (n_grains > SUBBOX_MIN_GRAINS and n_grains / np.prod(m) > SUBBOX_GRAINS) or np.prod(m) < min_parts:
        m[int(np.argmax(L / m))] += 1
    return tuple(int(v) for v in m)


def split_planes(C, R, L, counts, window=0.2, n_try=201):
    """Interior cut planes per axis for :func:`subbox_counts` sub-boxes (model units).

    Each plane sits within ``window`` of a sub-box edge from its uniform position, where it is
    farthest from every grain's tangent plane (``c_a +- r``: no tiny circle or cap) and from
    every narrow neck (centre gap below 0.25 r: no two nearly touching circles on the plane).
    The union of the sub-boxes is the box, so the pore space is exactly the same.
    """
    tree = cKDTree(C)
    pairs = tree.query_pairs(2.5 * float(R.max()), output_type="ndarray") if len(R) > 1 else np.zeros((0, 2), int)
    if len(pairs):
        gap = np.linalg.norm(C[pairs[:, 0]] - C[pairs[:, 1]], axis=1) - R[pairs[:, 0]] - R[pairs[:, 1]]
        pairs = pairs[gap < 0.25 * np.minimum(R[pairs[:, 0]], R[pairs[:, 1]])]
    out = []
    for a, m in enumerate(counts):
        step = L[a] / m
        avoid = np.concatenate([C[:, a] - R, C[:, a] + R]
                               + ([0.5 * (C[pairs[:, 0], a] + C[pairs[:, 1], a])] if len(pairs) else []))
        avoid = np.sort(avoid)
        planes = []
        for j in range(1, m):
            cand = j * step + np.linspace(-window, window, n_try) * step
            i = np.clip(np.searchsorted(avoid, cand), 1, len(avoid) - 1) if len(avoid) > 1 else None
            dist = (np.minimum(np.abs(cand - avoid[i - 1]), np.abs(cand - avoid[i])) if i is not None
                    else np.abs(cand - (avoid[0] if len(avoid) else -np.inf)))
            planes.append(float(cand[int(np.argmax(dist))]))
        out.append(np.array(planes))
    return out


def _reaching(C, R, blo, bhi):
    """Indices of the spheres whose bounding cubes reach into the box ``[blo, bhi]``."""
    return np.nonzero(np.all((C + R[:, None] > blo) & (C - R[:, None] < bhi), axis=1))[0]


def _cut_box(occ, blo, bhi, C, R, strategy, cyl: Cylinder | None = None):
    """Box ``[blo, bhi]`` (or the cylinder ``cyl`` between its faces normal to the axis) minus the
    spheres that reach into it, in the current OCC model, by one of :data:`CUT_STRATEGIES`;
    returns the result's volume tags."""
    import gmsh
    near = _reaching(C, R, blo, bhi)
    if cyl is None:
        obj = [(3, occ.addBox(*blo, *(bhi - blo)))]
    else:
        base = np.zeros(3)
        base[cyl.perp] = cyl.center
        base[cyl.axis] = blo[cyl.axis]
        along = np.zeros(3)
        along[cyl.axis] = bhi[cyl.axis] - blo[cyl.axis]
        obj = [(3, occ.addCylinder(*base, *along, cyl.radius))]
    if not len(near):
        return obj
    parts = np.array_split(near, 4) if strategy == "4 chunks" else [near]
    if strategy == "fuzzy 1e-5":
        gmsh.option.setNumber("Geometry.ToleranceBoolean", 1e-5)
    try:
        for part in parts:
            tools = [(3, occ.addSphere(C[k, 0], C[k, 1], C[k, 2], R[k])) for k in part]
            if strategy == "fuse then cut" and len(tools) > 1:
                tools, _ = occ.fuse(tools[:1], tools[1:])
            obj, _ = occ.cut(obj, tools, removeObject=True, removeTool=True)
    finally:
        gmsh.option.setNumber("Geometry.ToleranceBoolean", 0.0)
    return obj


def _pore_volume_mc(blo, bhi, C, R, n_points=40_000, cyl: Cylinder | None = None):
    """Pore volume of the box ``[blo, bhi]`` (or of the cylinder ``cyl`` in it) from ``n_points``
    fixed random points (standard error ~0.5 % for a pore fraction near 0.5): the reference of
    :func:`_valid_cut`."""
    box = float(np.prod(bhi - blo))
    X = blo + np.random.default_rng(0).random((n_points, len(blo))) * (bhi - blo)
    if cyl is not None:
        box = float(np.pi * cyl.radius ** 2 * (bhi[cyl.axis] - blo[cyl.axis]))
        X = X[cyl.radial(X)[0] <= cyl.radius]
    near = _reaching(C, R, blo, bhi)
    if not len(near) or not len(X):
        return box
    d, i = cKDTree(C[near]).query(X, k=min(16, len(near)))
    d, i = d.reshape(len(X), -1), i.reshape(len(X), -1)
    return box * (1.0 - np.any(d < R[near][i], axis=1).mean())


def _valid_cut(occ, vols, box, pore):
    """A cut of a box of volume ``box`` is sound when no piece has negative volume and the total
    is within 3 % of the estimated pore volume ``pore`` (:func:`_pore_volume_mc`; a broken cut is
    off by far more)."""
    m = np.array([occ.getMass(*v) for v in vols])
    return bool(len(m) and m.min() >= -1e-9 * box and abs(m.sum() - pore) <= 0.03 * pore)


def _cut_pieces(occ, C, R, L, planes, cyl: Cylinder | None = None):
    """Box minus spheres as sub-box pieces glued by an OCC fragment (one piece: a plain cut).

    Each sub-box is cut in a model of its own (the OCC cut slows down with every shape already
    in the model: 3.3 -> 46 s per sub-box of the 3,000-sphere pack in one model, 3-10 s each
    alone), checked by :func:`_valid_cut` and retried by the next of :data:`CUT_STRATEGIES`
    when broken, then written as BREP and read into the caller's model. Returns the strategy
    used per sub-box."""
    import gmsh
    edges = [np.concatenate([[0.0], p, [L[a]]]) for a, p in enumerate(planes)]
    main = gmsh.model.getCurrent()
    pieces, used, paths = [], [], []
    try:
        for idx in itertools.product(*(range(len(e) - 1) for e in edges)):
            blo = np.array([edges[a][i] for a, i in enumerate(idx)])
            bhi = np.array([edges[a][i + 1] for a, i in enumerate(idx)])
            box = float(np.prod(bhi - blo)) if cyl is None else float(np.pi * cyl.radius ** 2 * L[cyl.axis])
            pore = _pore_volume_mc(blo, bhi, C, R, cyl=cyl)
            for strategy in CUT_STRATEGIES:
                gmsh.model.add(f"subbox-{len(paths)}")
                vols = _cut_box(occ, blo, bhi, C, R, strategy, cyl)
                occ.synchronize()
                ok = _valid_cut(occ, vols, box, pore)
                if ok:
                    fd, path = tempfile.mkstemp(prefix="chemcompact-subbox-", suffix=".brep")
                    os.close(fd)
                    paths.append(path)
                    gmsh.write(path)
                gmsh.model.remove()
                gmsh.model.setCurrent(main)
                if ok:
                    used.append(strategy)
                    break
            else:
                raise ChemcompactError(
                    f"the OCC boolean (box minus spheres) failed on sub-box {list(idx)} of "
                    f"{[len(e) - 1 for e in edges]} with every strategy {list(CUT_STRATEGIES)}: "
                    "perturb the pack slightly or report it")
        for path in paths:
            pieces += occ.importShapes(path)
    finally:
        for path in paths:
            if os.path.exists(path):
                os.remove(path)
    if len(pieces) > 1 and any(len(p) for p in planes):
        # conformal interfaces between the sub-boxes. The pieces only touch on the planes, so
        # OCC's full glue mode applies (faces coincide or are apart): 98 s against 280 s on the
        # 3,000-sphere pack, the same 10 volumes and 24 shared faces
        gmsh.option.setNumber("Geometry.OCCBooleanGlue", 2)
        try:
            occ.fragment(pieces[:1], pieces[1:])
        finally:
            gmsh.option.setNumber("Geometry.OCCBooleanGlue", 0)
    return used


def pore_solid_3d(occ, C, R, L, cyl: Cylinder | None = None, min_parts: int = 1):
    """Add the 3-D pore solid (box, or the cylinder ``cyl``, minus spheres, model units) to the OCC
    model; returns its sub-box report (``subboxes``, ``split_planes``, ``cut_retries``, ``t_boolean``, ``cpu_boolean``)
    and the time of reading the cached solid back (``t_import``).
    A cylinder is cut in one piece. ``min_parts``: at least this many sub-boxes (one per mesh
    worker, :mod:`porescale.poremesh.parallel`).

    The boolean is the same at every mesh level of a pack (snapping does not depend on the
    resolution) and costs ~11 s for 1,000 spheres; it is made once, written as BREP and read
    back (0.3 s). Every level, the first included, meshes the read-back shape, so all levels
    mesh the same entities. Packs above :data:`SUBBOX_MIN_GRAINS` grains are cut per sub-box
    (:func:`split_planes`) and glued by a fragment: the pore space is then several volumes
    with shared interface faces, which :func:`porescale.poremesh.build_pore_mesh` joins into
    regions.
    """
    import gmsh

    counts = subbox_counts(len(R), L, min_parts) if cyl is None else (1, 1, 1)
    ckey = [] if cyl is None else [cyl.axis, *cyl.center, cyl.radius]
    key = hashlib.sha1(np.ascontiguousarray(np.hstack([C.ravel(), R, L, counts, ckey])).tobytes()).hexdigest()
    path, info = _SOLID_CACHE.get(key, (None, None))
    if path is None or not os.path.exists(path):
        drop_solid_cache()
        t0, c0 = time.perf_counter(), time.process_time()
        planes = split_planes(C, R, L, counts) if max(counts) > 1 else [np.zeros(0)] * 3
        # built in a model of its own, dropped whole once written: removing the entities one by
        # one (occ.remove) takes 167 s on the 3,000-sphere solid, dropping the model 0.14 s
        main = gmsh.model.getCurrent()
        gmsh.model.add("pore-solid")
        gmsh.option.setNumber("Geometry.OCCParallel", 1 if OCC_PARALLEL else 0)
        try:
            strategies = _cut_pieces(occ, C, R, L, planes, cyl)
            fd, path = tempfile.mkstemp(prefix="chemcompact-pore-", suffix=".brep")
            os.close(fd)
            occ.synchronize()
            gmsh.write(path)
        finally:
            gmsh.model.remove()
            gmsh.model.setCurrent(main)
        info = dict(subboxes=list(counts), split_planes=[p.tolist() for p in planes],
                    cut_retries=sum(u != CUT_STRATEGIES[0] for u in strategies),
                    t_boolean=time.perf_counter() - t0, cpu_boolean=time.process_time() - c0)
        _SOLID_CACHE[key] = (path, info)
    t_i = time.perf_counter()
    occ.importShapes(path)
    return dict(info, t_import=time.perf_counter() - t_i)


@atexit.register
def drop_solid_cache():
    """Remove the cached BREP file(s) of the 3-D pore solid and forget them (at a new pack, and
    at exit)."""
    for path, _ in _SOLID_CACHE.values():
        if os.path.exists(path):
            os.remove(path)
    _SOLID_CACHE.clear()
