"""Exact 2-D solid areas: the disk union inside a convex polygon, a rectangle, a disk (a cylinder's
cross-section) or each triangle of a triangulation; the common intersection of disks (the circular
triangle of Appendix A); the two-disk lens; the porosity of a rectangle.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from chemcompact_core.cells import bin_points
from chemcompact_core.errors import require

from .checks import (
    as_disks,
    check_box,
    check_polygon,
    checked_radii,
    prefilter_bbox,
    rect_frame,
)
from .lens import lens_area  # noqa: F401  (re-exported: the 2-D lens lives in .lens)
from .union2d import intersection_area, union_area

__all__ = ["disk_union_area_in_polygon", "disk_union_area_in_rect", "union_area_in_rect_at",
           "disk_union_area_in_disk", "disk_union_area_in_triangles", "disk_intersection_area",
           "three_circle_overlap_area", "porosity_2d"]


@njit(cache=True, parallel=True)
def _triangles_kernel(x, y, r, V, x0, y0, h, gx, gy, start, items, rmax):
    P = V.shape[0]
    out = np.zeros(P)
    for p in prange(P):
        ax, ay = V[p, 0, 0], V[p, 0, 1]
        bx, by = V[p, 1, 0], V[p, 1, 1]
        cx, cy = V[p, 2, 0], V[p, 2, 1]
        cr = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        if cr == 0.0:
            continue
        ox = (ax + bx + cx) / 3.0
        oy = (ay + by + cy) / 3.0
        px = np.empty(3)
        py = np.empty(3)
        px[0] = ax - ox
        py[0] = ay - oy
        if cr > 0.0:
            px[1] = bx - ox
            py[1] = by - oy
            px[2] = cx - ox
            py[2] = cy - oy
        else:
            px[1] = cx - ox
            py[1] = cy - oy
            px[2] = bx - ox
            py[2] = by - oy
        bx0 = min(ax, min(bx, cx))
        bx1 = max(ax, max(bx, cx))
        by0 = min(ay, min(by, cy))
        by1 = max(ay, max(by, cy))
        ix0 = max(int((bx0 - rmax - x0) / h), 0)
        ix1 = min(int((bx1 + rmax - x0) / h), gx - 1)
        iy0 = max(int((by0 - rmax - y0) / h), 0)
        iy1 = min(int((by1 + rmax - y0) / h), gy - 1)
        cnt = 0
        for ix in range(ix0, ix1 + 1):
            for iy in range(iy0, iy1 + 1):
                c = ix * gy + iy
                for q in range(start[c], start[c + 1]):
                    i = items[q]
                    if x[i] + r[i] > bx0 and x[i] - r[i] < bx1 and y[i] + r[i] > by0 and y[i] - r[i] < by1:
                        cnt += 1
        if cnt == 0:
            continue
        sel = np.empty(cnt, np.int64)
        cnt = 0
        for ix in range(ix0, ix1 + 1):
            for iy in range(iy0, iy1 + 1):
                c = ix * gy + iy
                for q in range(start[c], start[c + 1]):
                    i = items[q]
                    if x[i] + r[i] > bx0 and x[i] - r[i] < bx1 and y[i] + r[i] > by0 and y[i] - r[i] < by1:
                        sel[cnt] = i
                        cnt += 1
        sel.sort()  # deterministic order (identical-circle tie-break by index)
        lx = x[sel] - ox
        ly = y[sel] - oy
        lr = r[sel]
        out[p] = union_area(lx, ly, lr, px, py, bool(False), 0.0, 0.0, 0.0)
    return out

# --------------------------------------------------------------------------------------
# Public 2-D API
# --------------------------------------------------------------------------------------
def disk_union_area_in_polygon(centers, radii, polygon) -> float:
    """Exact area (m²) of (union of disks) ∩ convex CCW polygon, overlaps counted once.

    Green's theorem on the boundary of the clipped union (arcs + polygon edge pieces);
    the pairwise and triple overlaps of Appendix A (Eq. A1–A9) are implied exactly.
    """
    c, r = as_disks(centers, radii, 2)
    P = check_polygon(polygon)
    sel = prefilter_bbox(c, r, P.min(axis=0), P.max(axis=0))
    if sel.size == 0:
        return 0.0
    o = P.mean(axis=0)
    loc = c[sel] - o
    Q = P - o
    return float(union_area(np.ascontiguousarray(loc[:, 0]), np.ascontiguousarray(loc[:, 1]),
                                  np.ascontiguousarray(r[sel]), np.ascontiguousarray(Q[:, 0]),
                                  np.ascontiguousarray(Q[:, 1]), False, 0.0, 0.0, 0.0))


def disk_union_area_in_rect(centers, radii, lo, hi) -> float:
    """Exact area (m²) of (union of disks) ∩ axis-aligned rectangle [lo, hi]."""
    lo, hi = check_box(lo, hi, 2)
    poly = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    return disk_union_area_in_polygon(centers, radii, poly)


def union_area_in_rect_at(centers, lo, hi):
    """``r -> disk_union_area_in_rect(centers, r, lo, hi)`` at fixed centres, checked once: the
    measure the growth step evaluates a dozen times per chemical step (dem.compaction), without
    re-validating the centres and the box on every call. Radii are still checked positive."""
    loc, llo, lhi, qx, qy = rect_frame(centers, lo, hi)

    def area(radii) -> float:
        r = checked_radii(radii, loc.shape[0])
        sel = prefilter_bbox(loc, r, llo, lhi)
        if sel.size == 0:
            return 0.0
        return float(union_area(np.ascontiguousarray(loc[sel, 0]), np.ascontiguousarray(loc[sel, 1]),
                                      np.ascontiguousarray(r[sel]), qx, qy, False, 0.0, 0.0, 0.0))

    return area


def disk_union_area_in_disk(centers, radii, center, radius) -> float:
    """Exact area (m²) of (union of disks) ∩ the disk (center, radius) — a cylinder's cross-section."""
    c, r = as_disks(centers, radii, 2)
    C = np.asarray(center, dtype=np.float64).reshape(-1)
    require(C.shape == (2,) and bool(np.all(np.isfinite(C))), f"center has shape {C.shape}: give 2 finite coordinates")
    require(float(radius) > 0 and math.isfinite(float(radius)), f"clip radius {radius} m is not positive: give radius > 0")
    R = float(radius)
    sel = prefilter_bbox(c, r, C - R, C + R)
    if sel.size == 0:
        return 0.0
    loc = c[sel] - C
    e = np.empty(0)
    return float(union_area(np.ascontiguousarray(loc[:, 0]), np.ascontiguousarray(loc[:, 1]),
                                  np.ascontiguousarray(r[sel]), e, e, True, 0.0, 0.0, R))


def disk_union_area_in_triangles(centers, radii, triangles, vertices=None) -> np.ndarray:
    """Exact solid area (m²) of the disk union inside each triangle, shape (P,).

    ``triangles`` is either (P, 3) int indices into ``centers`` (Delaunay pore domains
    whose corners are grain centres) or (P, 3, 2) vertex coordinates. Orientation is
    free; degenerate triangles give 0. Areas are additive over a triangulation.
    ``vertices`` (optional (M, 2)) gives the coordinates the indices refer to when they
    are not the grain centres.
    """
    c, r = as_disks(centers, radii, 2)
    T = np.asarray(triangles)
    if T.ndim == 2:
        require(T.shape[1] == 3 and np.issubdtype(T.dtype, np.integer),
                f"triangles has shape {T.shape} dtype {T.dtype}: give (P, 3) int indices or (P, 3, 2) vertices")
        pts = c if vertices is None else np.asarray(vertices, dtype=np.float64)
        require(pts.ndim == 2 and pts.shape[1] == 2, f"vertices has shape {pts.shape}: give an (M, 2) array")
        if T.size:
            require(int(T.min()) >= 0 and int(T.max()) < pts.shape[0],
                    f"triangle index {int(T.max()) if T.max() >= pts.shape[0] else int(T.min())} out of range: give indices in [0, {pts.shape[0]})")
        V = pts[T]
    else:
        require(T.ndim == 3 and T.shape[1:] == (3, 2), f"triangles has shape {T.shape}: give (P, 3) int indices or (P, 3, 2) vertices")
        V = T.astype(np.float64)
    V = np.ascontiguousarray(V, dtype=np.float64)
    require(bool(np.all(np.isfinite(V))), "triangle vertices contain NaN or inf: give finite coordinates")
    P = V.shape[0]
    if P == 0 or c.shape[0] == 0:
        return np.zeros(P)
    lo = np.minimum(c.min(axis=0), V.reshape(-1, 2).min(axis=0))
    hi = np.maximum(c.max(axis=0), V.reshape(-1, 2).max(axis=0))
    h = max(2.0 * float(np.mean(r)), 1e-300)
    span = hi - lo
    # keep the number of cells below ~4N
    ncell = max(int(np.ceil(span[0] / h)), 1) * max(int(np.ceil(span[1] / h)), 1)
    if ncell > 4 * c.shape[0] + 16:
        h *= math.sqrt(ncell / (4 * c.shape[0] + 16))
    gx = max(int(span[0] / h) + 1, 1)
    gy = max(int(span[1] / h) + 1, 1)
    x = np.ascontiguousarray(c[:, 0])
    y = np.ascontiguousarray(c[:, 1])
    start, items, _ = bin_points(c, lo, h, np.array([gx, gy], np.int64))
    return _triangles_kernel(x, y, r, V, lo[0], lo[1], h, gx, gy, start, items, float(r.max()))


def disk_intersection_area(centers, radii) -> float:
    """Exact area (m²) of the common intersection of all given disks (Green's theorem)."""
    c, r = as_disks(centers, radii, 2)
    require(c.shape[0] >= 1, "no disks given: give at least one disk")
    o = c.mean(axis=0)
    loc = c - o
    return float(intersection_area(np.ascontiguousarray(loc[:, 0]), np.ascontiguousarray(loc[:, 1]), r))


def three_circle_overlap_area(c, r) -> float:
    """Area (m²) common to three disks — the circular triangle of Appendix A (Eq. A1–A9).

    Computed robustly by Green's theorem on the three bounding arcs instead of the
    printed Eq. A2–A9 (which carry typos, e.g. the d₁₂⁴ term outside the root in Eq. A2,
    1/(2d₁₂) for 1/(2d₁₃) in Eq. A5, x₁₃ − x₁₃ in Eq. A8); also covers the cases the
    printed algorithm rejects (one disk inside another, lens-shaped common part).
    """
    c = np.asarray(c, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64).reshape(-1)
    require(c.shape == (3, 2), f"c has shape {c.shape}: give three centres as a (3, 2) array")
    require(r.shape == (3,), f"r has shape {r.shape}: give three radii")
    return disk_intersection_area(c, r)


def porosity_2d(centers, radii, lo, hi) -> float:
    """Porosity of the rectangle [lo, hi]: 1 − (exact solid area)/(box area)."""
    lo_, hi_ = check_box(lo, hi, 2)
    return 1.0 - disk_union_area_in_rect(centers, radii, lo_, hi_) / float(np.prod(hi_ - lo_))

