"""Mesh size from the pore geometry, one parameter ``resolution`` (elements per median radius).

2-D: ``resolution / 2`` elements across the local channel width (distance to the nearest plus
the second-nearest surface), capped at ``r / resolution`` along the grains and ``4 r_med /
resolution`` in pore bodies (:func:`channel_size_2d`), handed to gmsh as a background view
(:func:`size_view_2d`). 3-D: ``h0 = r_med / resolution`` in the bulk, ``h0 / 2`` on grain
surfaces (Distance + Threshold), and in each narrow neck of width ``w`` the size follows the
local gap ``(w + s^2 / (2 R_eff)) / n_gap`` with ``n_gap = max(1, 0.75 resolution)`` elements
across, one Threshold per width class (:func:`size_fields_3d`). All lengths in model units
(``r_med = 1``, box corner at the origin).

3-D options (``grading``, default :data:`GRADING` = ``"uniform"``, the rule above):

* ``"film"``: the uniform rule with no neck refined below ``FILM_SIZE h0``. The films of near
  contacts fill ~1.4 % of a DEM pack's pore space and carry ~0.1 % of its viscous dissipation,
  but take 30-44 % of the uniform rule's tets (benchmarks/stokes_grading.py, docs/stokes.md).
* ``"throat"``: graded to the pore throats and coarse in pore bodies. At each throat (the
  constriction of a Delaunay face of three grains, :func:`find_throats`, inscribed radius
  ``r_t``) ``2 r_t h0 / THROAT_ELEMENTS`` out to ``THROAT_REACH r_t``, growing linearly to
  ``BODY_SIZE h0`` over ``GRADE_DIST``; grain surfaces away from throats ``GRADED_SURFACE h0``,
  pore bodies ``BODY_SIZE h0``; necks as in ``"film"``. On DEM packs the dissipation is spread
  over the pore bodies and surfaces, so the coarse bodies cost more accuracy than they save.

The graded sizes are fixed functions of position divided by ``resolution`` (their distances are
geometric), so successive levels refine alike, as Richardson extrapolation needs.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from chemcompact_core.errors import require
from porescale.snapshot import Cylinder

__all__ = ["BODY_SIZE", "CIRC_ELEMENTS", "FILM_SIZE", "GAP_ELEMENTS", "GRADE_DIST", "GRADED_SURFACE", "GRADING", "GRADINGS",
           "SURFACE_REFINE", "THROAT_ELEMENTS", "THROAT_REACH", "WEDGE_WIDTH", "channel_size_2d", "check_grading",
           "find_necks", "find_throats", "size_background_2d", "size_fields_3d", "size_view_2d"]

GAP_ELEMENTS = 0.5    # 2-D: P2 elements across a local channel width, per unit resolution
CIRC_ELEMENTS = 1.0   # 2-D: elements per radian of a grain surface, per unit resolution
WEDGE_WIDTH = 0.5     # 2-D: channel width (x r_med) below which a wedge between overlapping grains stops refining
SURFACE_REFINE = {2: True, 3: True}    # h0/2 on grain surfaces (False: curvature rule, more nodes)

#: 3-D size rules: "uniform" (h0 in the bulk, h0/2 on grain surfaces, refined necks), "film" (the
#: same, near-contact films not refined below FILM_SIZE h0) or "throat" (graded to the pore throats,
#: coarse in pore bodies); the default of build_pore_mesh's ``grading``
GRADING = "uniform"
GRADINGS = ("uniform", "film", "throat")
THROAT_ELEMENTS = 1.0   # "throat": elements across a throat's diameter 2 r_t, per unit resolution
THROAT_REACH = 1.5      # "throat": the throat size holds out to this many r_t from the throat centre
GRADE_DIST = 1.0        # "throat": ... and grows linearly to the body size over this distance (x r_med)
GRADED_SURFACE = 1.0    # "throat": grain surfaces away from throats, x h0 (uniform: 0.5)
BODY_SIZE = 2.0         # "throat": pore bodies, x h0 (uniform: 1)
#: "film", "throat": necks are not refined below this, x h0 (the uniform rule: w / n_gap, down to
#: 0.02 r_med at the opened near contacts)
FILM_SIZE = 0.25


def find_necks(centers, radii, lo, hi, wmax, side_axes, cylinder: Cylinder | None = None):
    """Narrow gaps (width ``0 < w < wmax``) between grains and between grains and the
    faces normal to ``side_axes`` (and the mantle of ``cylinder``). Returns (points (m, dim),
    widths (m,), R_eff (m,))."""
    pts, ws, rs = [], [], []
    if len(radii) > 1:
        tree = cKDTree(centers)
        pairs = tree.query_pairs(2 * radii.max() + wmax, output_type="ndarray")
        if len(pairs):
            ci, cj = centers[pairs[:, 0]], centers[pairs[:, 1]]
            ri, rj = radii[pairs[:, 0]], radii[pairs[:, 1]]
            dv = cj - ci
            d = np.linalg.norm(dv, axis=1)
            w = d - ri - rj
            ok = (w > 0) & (w < wmax)
            u = dv[ok] / d[ok, None]
            pts.append(ci[ok] + u * (ri[ok] + 0.5 * w[ok])[:, None])
            ws.append(w[ok])
            rs.append(ri[ok] * rj[ok] / (ri[ok] + rj[ok]))
    for a in side_axes:
        for face, sign in ((lo[a], 1.0), (hi[a], -1.0)):
            w = sign * (centers[:, a] - face) - radii
            ok = (w > 0) & (w < wmax)
            p = centers[ok].copy()
            p[:, a] = face + sign * 0.5 * w[ok]
            pts.append(p)
            ws.append(w[ok])
            rs.append(radii[ok])
    if cylinder is not None and len(radii):
        rr, u = cylinder.radial(centers)
        w = cylinder.radius - rr - radii
        ok = (w > 0) & (w < wmax)
        p = centers[ok].copy()
        p[:, cylinder.perp] = np.asarray(cylinder.center) + (cylinder.radius - 0.5 * w[ok])[:, None] * u[ok]
        pts.append(p)
        ws.append(w[ok])
        rs.append(radii[ok])
    if not pts:
        return np.zeros((0, centers.shape[1])), np.zeros(0), np.zeros(0)
    return np.vstack(pts), np.concatenate(ws), np.concatenate(rs)


def check_grading(grading) -> str:
    """``grading`` checked against :data:`GRADINGS` (None: :data:`GRADING`)."""
    g = GRADING if grading is None else grading
    require(g in GRADINGS, f"mesh grading {g!r} is unknown: use one of {', '.join(map(repr, GRADINGS))}")
    return g


def _mirrored(C, R, lo, hi, reach):
    """The grains and their mirror images across the box faces they are within ``reach`` of
    (a symmetry face continues the pore space into the image: the throats across it)."""
    cs, rs = [C], [R]
    for a in range(C.shape[1]):
        for face in (lo[a], hi[a]):
            near = np.abs(C[:, a] - face) < reach
            m = C[near].copy()
            m[:, a] = 2 * face - m[:, a]
            cs.append(m)
            rs.append(R[near])
    return np.vstack(cs), np.concatenate(rs)


def find_throats(centers, radii, lo, hi):
    """The pore throats of a 3-D pack: one per face of the Delaunay tessellation of the grain
    centres (mirror images across the box faces included), at the point of the face's plane
    equidistant from the three grain surfaces (Apollonius' problem, a few Newton steps), with
    the inscribed radius ``r_t`` its distance to the nearest grain surface of the pack.
    Returns (points (m, 3), r_t (m,)) of the throats with ``r_t > 0`` inside the box."""
    C = np.asarray(centers, float)
    R = np.asarray(radii, float)
    if len(R) < 2:
        return np.zeros((0, 3)), np.zeros(0)
    Cm, Rm = _mirrored(C, R, lo, hi, 2.5 * R.max())
    if len(Rm) < 5:
        return np.zeros((0, 3)), np.zeros(0)
    simp = Delaunay(Cm).simplices
    tri = np.unique(np.sort(np.vstack([simp[:, [0, 1, 2]], simp[:, [0, 1, 3]], simp[:, [0, 2, 3]],
                                       simp[:, [1, 2, 3]]]), axis=1), axis=0)
    c = Cm[tri]                                                  # (m, 3 grains, 3)
    r = Rm[tri]
    e1 = c[:, 1] - c[:, 0]
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = c[:, 2] - c[:, 0]
    e2 -= np.sum(e2 * e1, axis=1)[:, None] * e1
    n2 = np.linalg.norm(e2, axis=1)
    ok = n2 > 1e-9 * R.max()
    c, r, e1, e2 = c[ok], r[ok], e1[ok], e2[ok] / n2[ok, None]
    # Newton on |p - c_i| - r_i - t = 0 (i = 1..3), p = centroid + u e1 + v e2
    p0 = c.mean(axis=1)
    x = np.zeros((len(c), 3))
    x[:, 2] = np.linalg.norm(p0[:, None] - c, axis=2).mean(axis=1) - r.mean(axis=1)
    for _ in range(12):
        p = p0 + x[:, :1] * e1 + x[:, 1:2] * e2
        dv = p[:, None] - c
        d = np.maximum(np.linalg.norm(dv, axis=2), 1e-300)
        f = d - r - x[:, 2:3]
        u = dv / d[:, :, None]
        J = np.stack([np.sum(u * e1[:, None], axis=2), np.sum(u * e2[:, None], axis=2), -np.ones_like(d)], axis=2)
        good = np.abs(np.linalg.det(J)) > 1e-12
        step = np.zeros_like(x)
        step[good] = np.linalg.solve(J[good], f[good][:, :, None])[:, :, 0]
        x -= np.clip(step, -R.max(), R.max())
    p = p0 + x[:, :1] * e1 + x[:, 1:2] * e2
    inside = np.all((p >= lo) & (p <= hi), axis=1) & np.all(np.isfinite(p), axis=1)
    p = p[inside]
    dist, idx = cKDTree(Cm).query(p, k=min(8, len(Rm)))
    rt = np.min(dist - Rm[idx], axis=1)
    keep = rt > 0
    return p[keep], rt[keep]


def _sphere_samples(C, R, spacing, lo, hi):
    """Points on the grain circles/spheres, about ``spacing`` apart, near the box."""
    dim = C.shape[1]
    out = []
    for c, r in zip(C, R):
        if dim == 2:
            m = max(8, int(np.ceil(2 * np.pi * r / spacing)))
            t = 2 * np.pi * np.arange(m) / m
            p = c + r * np.column_stack([np.cos(t), np.sin(t)])
        else:
            m = max(20, int(np.ceil(4 * np.pi * r * r / spacing ** 2)))
            k = np.arange(m) + 0.5                      # Fibonacci sphere
            z = 1 - 2 * k / m
            phi = np.pi * (1 + 5 ** 0.5) * k
            rho = np.sqrt(1 - z * z)
            p = c + r * np.column_stack([rho * np.cos(phi), rho * np.sin(phi), z])
        ok = np.all((p >= lo - spacing) & (p <= hi + spacing), axis=1)
        out.append(p[ok])
    return np.vstack(out) if out else np.zeros((0, dim))


# ----------------------------------------------------------------------------- 2-D size function
def channel_size_2d(X, C, R, L, side_axes, resolution, tree=None):
    """Mesh size [model units] at points ``X`` (m, 2) from the local channel width.

    ``W = d1 + d2``, the distances to the nearest and the second-nearest surface (grain
    or side wall), is the local width of the pore channel; the size is
    ``W / (GAP_ELEMENTS * resolution)`` -- a fixed number of P2 elements across every
    throat and pore, which is what controls the error of the throat conductances --
    capped by ``r / (CIRC_ELEMENTS * resolution)`` (surface curvature, r of the nearest
    grain) and ``4 / resolution`` in pore bodies (r_med = 1). In the wedge between two overlapping grains
    the width goes to zero but carries no flow, so there it stops refining at
    ``WEDGE_WIDTH``.
    """
    X = np.asarray(X, float)
    n = len(R)
    h_max = 4.0 / resolution
    if n == 0:
        return np.full(len(X), h_max)
    if tree is None:
        tree = cKDTree(C)
    k = min(8, n)
    dist, idx = tree.query(X, k=k)
    dist = dist.reshape(len(X), k)
    idx = idx.reshape(len(X), k)
    d = dist - R[idx]
    o = np.argsort(d, axis=1)
    d = np.take_along_axis(d, o, 1)
    idx = np.take_along_axis(idx, o, 1)
    d1 = np.maximum(d[:, 0], 0.0)
    i1 = idx[:, 0]
    if k > 1:
        d2 = np.maximum(d[:, 1], 0.0)
        wedge = np.linalg.norm(C[i1] - C[idx[:, 1]], axis=1) < R[i1] + R[idx[:, 1]]
    else:
        d2 = np.full(len(X), np.inf)
        wedge = np.zeros(len(X), bool)
    for a in side_axes:
        dw = np.maximum(np.minimum(X[:, a], L[a] - X[:, a]), 0.0)
        cw = np.minimum(C[i1, a], L[a] - C[i1, a]) < R[i1]       # nearest grain cuts this wall
        closer = dw < d2
        wedge = np.where(closer, cw, wedge)
        d2 = np.where(closer, dw, d2)
    W = d1 + d2
    W = np.where(wedge, np.maximum(W, WEDGE_WIDTH), W)
    h = W / (GAP_ELEMENTS * resolution)
    h = np.minimum(h, R[i1] / (CIRC_ELEMENTS * resolution))
    return np.minimum(h, h_max)


def _points_along(curve, hfun, n_probe):
    """Points along a parametrised closed/open curve spaced by the local size."""
    t = np.linspace(0.0, 1.0, n_probe)
    x = curve(t)
    h = hfun(x)
    ds = np.linalg.norm(np.diff(x, axis=0), axis=1)
    hm = 0.5 * (h[1:] + h[:-1])
    cum = np.concatenate([[0.0], np.cumsum(ds / hm)])
    m = max(int(np.ceil(cum[-1] * 1.5)), 4)
    tt = np.interp(np.linspace(0, cum[-1], m + 1), cum, t)
    return curve(tt)


def size_background_2d(C, R, L, side_axes, resolution, C_size=None, R_size=None):
    """Background triangulation (points (m, 2), triangles (nt, 3), sizes (m,)) of
    :func:`channel_size_2d`: points on every grain circle and box edge spaced by the
    local size, plus a coarse grid in the pore bodies; gmsh interpolates it linearly
    (a PostView field, one octree lookup per evaluation instead of many Distance fields).
    ``C_size, R_size`` (default ``C, R``): the grains the channel width is measured to --
    in a periodic cell every image around it, so that the gap between a grain and the
    neighbouring image across a face is refined even where that image is outside."""
    if C_size is None:
        C_size, R_size = C, R
    tree = cKDTree(C_size) if len(R_size) else None

    def hfun(x):
        return channel_size_2d(x, C_size, R_size, L, side_axes, resolution, tree)

    pts = []
    n_probe = 256
    if len(R):
        th = np.linspace(0, 2 * np.pi, n_probe)
        ring = np.column_stack([np.cos(th), np.sin(th)])
        # probe all circles at once, then place points per circle by the size integral
        Xp = (C[:, None, :] + R[:, None, None] * ring[None]).reshape(-1, 2)
        inside = np.all((Xp > -0.5) & (Xp < L + 0.5), axis=1)
        hp = np.full(len(Xp), np.inf)
        hp[inside] = hfun(Xp[inside])
        hp = hp.reshape(len(R), n_probe)
        hmin = np.minimum(hp[:, 1:], hp[:, :-1])
        cum = np.concatenate([np.zeros((len(R), 1)), np.cumsum((2 * np.pi / (n_probe - 1)) * R[:, None] / hmin, axis=1)], axis=1)
        for g in np.flatnonzero(np.isfinite(cum[:, -1])):
            m = max(int(np.ceil(cum[g, -1] * 1.5)), 8)
            tt = np.interp(np.linspace(0, cum[g, -1], m, endpoint=False), cum[g], th)
            pts.append(C[g] + R[g] * np.column_stack([np.cos(tt), np.sin(tt)]))
    corners = np.array([[0, 0], [L[0], 0], [L[0], L[1]], [0, L[1]], [0, 0]], float)
    for a, b in itertools.pairwise(corners):
        pts.append(_points_along(lambda t, a=a, b=b: a + t[:, None] * (b - a), hfun, 4 * int(np.ceil(np.linalg.norm(b - a) * resolution * 8)) + 2))
    hg = 2.0 / resolution
    gx = np.arange(-hg, L[0] + 2 * hg, hg)
    gy = np.arange(-hg, L[1] + 2 * hg, hg)
    G = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)
    if tree is not None:
        dd, ii = tree.query(G)
        G = G[dd - R_size[ii] > 0.25 * hg]
    pts.append(G)
    P = np.vstack(pts)
    P = np.unique(np.round(P, 9), axis=0)
    H = hfun(P)
    tri = Delaunay(P).simplices
    return P, tri, H


def size_view_2d(fld, C, R, L, side_axes, resolution, C_size, R_size, stats):
    """Set :func:`size_background_2d` as the background mesh of the current gmsh model (a
    PostView field ``fld``) with the 2-D size options; records ``n_background`` and ``t_size``."""
    import gmsh
    t_s = time.perf_counter()
    P, tri, H = size_background_2d(C, R, L, side_axes, resolution, C_size, R_size)
    vtag = gmsh.view.add("size")
    n_tri = len(tri)
    data = np.column_stack([P[tri, 0], P[tri, 1], np.zeros((n_tri, 3)), H[tri]]).ravel()
    gmsh.view.addListData(vtag, "ST", n_tri, data)
    fpv = fld.add("PostView")
    fld.setNumber(fpv, "ViewTag", vtag)
    fld.setAsBackgroundMesh(fpv)
    stats.update(n_background=int(len(P)), t_size=time.perf_counter() - t_s)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.MeshSizeMax", 4.0 / resolution)
    gmsh.option.setNumber("Mesh.MeshSizeMin", 1e-4 / resolution)


# ----------------------------------------------------------------------------- 3-D size fields
def _threshold(fld, dist_field, size_min, size_max, dist_min, dist_max):
    """A gmsh Threshold field: ``size_min`` up to ``dist_min``, linear to ``size_max`` at ``dist_max``."""
    ft = fld.add("Threshold")
    fld.setNumber(ft, "InField", dist_field)
    fld.setNumber(ft, "SizeMin", size_min)
    fld.setNumber(ft, "SizeMax", size_max)
    fld.setNumber(ft, "DistMin", dist_min)
    fld.setNumber(ft, "DistMax", dist_max)
    return ft


def _point_distance(fld, occ, pts, dim):
    """A gmsh Distance field to the points ``pts`` (added as OCC points)."""
    fd = fld.add("Distance")
    fld.setNumbers(fd, "PointsList", [occ.addPoint(*(list(p) + [0.0] * (3 - dim))) for p in pts])
    return fd


def _throat_fields(fld, occ, C, R, L, h0, stats):
    """``grading="throat"``: per class of throat radii (a factor sqrt 2 apart) a Threshold on the
    distance to the throat points, ``2 r_t h0 / THROAT_ELEMENTS`` (r_t the class's smallest) out
    to ``THROAT_REACH`` x its largest r_t, linear to ``BODY_SIZE h0`` over ``GRADE_DIST``."""
    tp, rt = find_throats(C, R, np.zeros(3), L)
    size = 2 * rt * h0 / THROAT_ELEMENTS
    sel = size < BODY_SIZE * h0
    tp, rt = tp[sel], rt[sel]
    stats.update(n_throats=int(len(rt)), throat_r_min=float(rt.min()) if len(rt) else float("nan"))
    out = []
    if not len(rt):
        return out
    cls = np.floor(2 * np.log2(rt / rt.min())).astype(int)
    for k in np.unique(cls):
        s = cls == k
        r_lo, r_hi = rt[s].min(), rt[s].max()
        fd = _point_distance(fld, occ, tp[s], 3)
        out.append(_threshold(fld, fd, 2 * r_lo * h0 / THROAT_ELEMENTS, BODY_SIZE * h0, THROAT_REACH * r_hi,
                              THROAT_REACH * r_hi + GRADE_DIST))
    return out


def size_fields_3d(fld, occ, groups, C, R, L, h0, n_gap, side_axes, dim, resolution, surface_refine, stats,
                   cyl=None, grading="uniform"):
    """3-D size fields: Threshold on the distance to grain surfaces (``h0/2 -> h0``) and,
    per width class of narrow necks, on the distance to the neck points. With
    ``grading="film"``: necks not below ``FILM_SIZE h0``; ``"throat"`` (boxes): also grain surfaces
    ``GRADED_SURFACE h0`` growing to ``BODY_SIZE h0`` over ``GRADE_DIST``, and the throat fields of
    :func:`find_throats` (module docstring)."""
    import gmsh
    grading = check_grading(grading)
    require(grading != "throat" or (dim == 3 and cyl is None),
            f"mesh grading {grading!r} is for 3-D boxes and windows: use grading='uniform' for a whole cylinder")
    graded = grading == "throat"
    films = grading in ("film", "throat")
    h_max = BODY_SIZE * h0 if graded else h0
    stats["grading"] = grading
    mins = []
    grain_b = sorted(set(groups.get("grains", [])))
    if surface_refine is None:
        surface_refine = SURFACE_REFINE[dim]
    if grain_b and (surface_refine or graded):
        # distance to points sampled on the spheres (spacing a third of the surface size): gmsh's
        # Distance to surfaces projects with OCC and makes 3-D meshing 5x slower
        h_s = GRADED_SURFACE * h0 if graded else h0 / 2
        fd = _point_distance(fld, occ, _sphere_samples(C, R, h_s * 2 / 3, np.zeros(dim), L), dim)
        mins.append(_threshold(fld, fd, h_s, h_max, 0.0, GRADE_DIST if graded else h0))
    if graded:
        mins += _throat_fields(fld, occ, C, R, L, h0, stats)
    npts, nw, nr = find_necks(C, R, np.zeros(dim), L, n_gap * h0, side_axes, cyl)
    stats["n_necks"] = int(len(nw))
    if len(nw):
        # width classes: factor 2 apart
        cls = np.floor(np.log2(nw / nw.min())).astype(int)
        for k in np.unique(cls):
            sel = cls == k
            w_k, r_k = nw[sel].min(), nr[sel].min()
            fd = _point_distance(fld, occ, npts[sel], dim)
            # size (w + s^2 / 2R) / n_gap as a Threshold: flat up to the lateral
            # distance where the gap has grown by half, then linear to h0 where the
            # gap reaches n_gap * h0 (a MathEval of the same is ~10x slower in gmsh)
            s_flat = np.sqrt(r_k * w_k)
            s_max = np.sqrt(max(2 * r_k * (n_gap * h0 - w_k), 0.0)) + s_flat
            h_k = max(w_k / n_gap, FILM_SIZE * h0) if films else w_k / n_gap
            mins.append(_threshold(fld, fd, h_k, h0, s_flat, s_max))
    occ.synchronize()        # once: each synchronize of a 1,000-sphere model costs ~0.4 s
    if mins:
        fmin = fld.add("Min")
        fld.setNumbers(fmin, "FieldsList", mins)
        fld.setAsBackgroundMesh(fmin)
    # without the surface Distance field (surface_refine=False), grain surfaces get h0/2 for a
    # median grain from the curvature rule (2 pi r / size elements per turn), extended
    # into the volume from the surface mesh (faster meshing, ~2x more nodes in packs)
    curv = not surface_refine and not graded and bool(grain_b)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 1 if curv else 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 4 * np.pi * resolution if curv else 0)
    gmsh.option.setNumber("Mesh.MeshSizeMax", h_max)
    gmsh.option.setNumber("Mesh.MeshSizeMin", 1e-4 * h0)
