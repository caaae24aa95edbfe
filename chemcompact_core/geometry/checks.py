"""Validation of geometry inputs: disks/spheres, boxes and polygons (one-line InputError messages)."""

from __future__ import annotations

import numpy as np

from chemcompact_core.errors import require

__all__ = ["as_disks", "bbox_mask", "check_box", "check_polygon", "checked_radii", "prefilter_bbox", "rect_frame"]


def as_disks(centers, radii, dim=2):
    c = np.ascontiguousarray(np.asarray(centers, dtype=np.float64))
    r = np.ascontiguousarray(np.asarray(radii, dtype=np.float64).reshape(-1))
    require(c.ndim == 2 and c.shape[1] == dim, f"centers has shape {c.shape}: give an (N, {dim}) array")
    require(r.shape[0] == c.shape[0], f"radii has {r.shape[0]} entries but centers has {c.shape[0]} rows: give one radius per centre")
    require(bool(np.all(np.isfinite(c))), "centers contain NaN or inf: give finite coordinates in m")
    if r.size:
        bad = ~(r > 0) | ~np.isfinite(r)
        if bad.any():
            require(False, f"radius {r[bad][0]:.3e} m is not positive: give radii > 0")
    return c, r


def check_box(lo, hi, dim):
    lo = np.asarray(lo, dtype=np.float64).reshape(-1)
    hi = np.asarray(hi, dtype=np.float64).reshape(-1)
    require(lo.shape == (dim,) and hi.shape == (dim,), f"lo/hi have shapes {lo.shape}/{hi.shape}: give {dim} coordinates each")
    require(bool(np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))), "lo/hi contain NaN or inf: give finite box corners")
    require(bool(np.all(hi > lo)), f"box lo={lo.tolist()} hi={hi.tolist()} is empty: give hi > lo in every axis")
    return lo, hi


def check_polygon(polygon):
    P = np.ascontiguousarray(np.asarray(polygon, dtype=np.float64))
    require(P.ndim == 2 and P.shape[1] == 2 and P.shape[0] >= 3, f"polygon has shape {P.shape}: give a (K, 2) array with K >= 3")
    require(bool(np.all(np.isfinite(P))), "polygon contains NaN or inf: give finite vertices")
    e = np.roll(P, -1, axis=0) - P
    cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    area2 = float(np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1]))
    scale = float(np.max(np.abs(e))) ** 2 if P.size else 1.0
    require(area2 > 0, f"polygon signed area {0.5 * area2:.3e} m² is not positive: give the vertices counter-clockwise")
    require(bool(np.all(cross >= -1e-12 * scale)), "polygon is not convex: give a convex polygon (split it into triangles otherwise)")
    return P


def bbox_mask(c, r, lo, hi):
    """Mask of the disks (or spheres) whose bounding box meets the box [lo, hi]."""
    return np.all((c + r[:, None] > lo) & (c - r[:, None] < hi), axis=1)


def prefilter_bbox(c, r, lo, hi):
    """Indices of disks (or spheres) whose bounding box meets the box [lo, hi]."""
    return np.nonzero(bbox_mask(c, r, lo, hi))[0]


def rect_frame(centers, lo, hi):
    """Checked 2-D centres and box [lo, hi] in the frame centred on the box (local coordinates keep
    the union integrals accurate): ``(local centres, local lo, local hi, polygon x, polygon y)``, the
    polygon being the box counter-clockwise."""
    c, _ = as_disks(centers, np.ones(len(centers)), 2)
    lo, hi = check_box(lo, hi, 2)
    o = 0.5 * (lo + hi)
    qx = np.array([lo[0], hi[0], hi[0], lo[0]]) - o[0]
    qy = np.array([lo[1], lo[1], hi[1], hi[1]]) - o[1]
    return c - o, lo - o, hi - o, qx, qy


def checked_radii(radii, n):
    """``radii`` as a contiguous float64 vector of ``n`` positive finite entries (one per centre)."""
    r = np.ascontiguousarray(np.asarray(radii, dtype=np.float64).reshape(-1))
    require(r.shape[0] == n, f"radii has {r.shape[0]} entries for {n} centres: give one radius per centre")
    require(bool(np.all(r > 0)) and bool(np.all(np.isfinite(r))), "a radius is not positive: give radii > 0")
    return r

