"""Triangulation of grain centres shared by the DEM chemistry (dem.porefluid) and the pore-scale
network (porescale.domains): wall points on the sample boundary, Delaunay / regular (power)
triangulation, orthogonal centres, simplex volumes, and merging of co-circular and flat simplices
into domains (Zheng & Elsworth 2012, Fig. 15a). Pure numpy/scipy; it imports nothing from dem or
porescale, so both can use it (data flows dem -> porescale only).
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, Delaunay, QhullError, cKDTree

from chemcompact_core.errors import InputError

__all__ = ["merge_simplices", "power_centres", "simplex_volumes", "thin", "triangulate", "wall_points"]

# ----------------------------------------------------------------------------- wall points

def thin(points: np.ndarray, dmin: float) -> np.ndarray:
    """Drop points closer than ``dmin`` to an earlier kept one (greedy, deterministic)."""
    if len(points) < 2:
        return points
    keep = np.ones(len(points), bool)
    for i, j in sorted(cKDTree(points).query_pairs(dmin)):
        if keep[i] and keep[j]:
            keep[j] = False
    return points[keep]


def wall_points(centers, lo, hi, h, shape, cyl_r, axis):
    """Points on the box walls (corners, edges, faces) and, for a cylinder, on its mantle."""
    dim = centers.shape[1]
    out = [np.array([np.where(np.array(c) == 1, hi, lo) for c in itertools.product((0, 1), repeat=dim)])]
    for nfix in range(1, dim):  # 2-D: walls; 3-D: edges then faces
        for fixed in itertools.combinations(range(dim), nfix):
            free = [a for a in range(dim) if a not in fixed]
            for sides in itertools.product((0, 1), repeat=nfix):
                wall = np.array([hi[a] if s else lo[a] for a, s in zip(fixed, sides)])
                near = np.all(np.abs(centers[:, fixed] - wall) < h, axis=1)
                p = centers[near].copy()
                p[:, fixed] = wall
                p[:, free] = np.clip(p[:, free], lo[free], hi[free])
                # coarse filler where no grain is near this wall
                grids = [np.linspace(lo[a], hi[a], max(int(np.ceil((hi[a] - lo[a]) / (2 * h))) + 1, 2))[1:-1]
                         for a in free]
                g = np.array(list(itertools.product(*grids))) if all(len(x) for x in grids) else np.zeros((0, len(free)))
                if len(g):
                    if len(p):
                        dist, _ = cKDTree(p[:, free]).query(g)
                        g = g[dist > h]
                    q = np.empty((len(g), dim))
                    q[:, fixed] = wall
                    q[:, free] = g
                    p = np.vstack([p, q])
                out.append(thin(p, 0.3 * h))
    if shape == "cylinder":
        t = [a for a in range(dim) if a != axis]
        c = 0.5 * (lo[t] + hi[t])
        rad = centers[:, t] - c
        rr = np.linalg.norm(rad, axis=1)
        near = (np.abs(rr - cyl_r) < h) & (rr > 0)
        p = centers[near].copy()
        p[:, t] = c + rad[near] / rr[near, None] * cyl_r
        out.append(thin(p, 0.3 * h))
    pts = np.vstack(out)
    pts = thin(pts, 0.05 * h)
    # no wall point on top of a grain centre
    if len(centers):
        dist, _ = cKDTree(centers).query(pts)
        pts = pts[dist > 1e-6 * h]
    return pts


# ----------------------------------------------------------------------------- triangulation

def triangulate(x: np.ndarray, w: np.ndarray, kind: str):
    """Simplices (S, d+1) and neighbours (S, d+1; -1 = hull) of normalised points ``x`` with radii ``w``."""
    dim = x.shape[1]
    try:
        if kind == "delaunay":
            tri = Delaunay(x)
            return tri.simplices.astype(np.int64), tri.neighbors.astype(np.int64)
        lifted = np.column_stack([x, np.einsum("ij,ij->i", x, x) - w * w])
        hull = ConvexHull(lifted)
    except QhullError as exc:
        raise InputError(f"triangulation of {len(x)} points failed ({str(exc).splitlines()[0][:80]}): "
                         "give a pack with non-coplanar, distinct centres") from None
    lower = hull.equations[:, dim] < -1e-10
    new = -np.ones(len(lower), np.int64)
    new[lower] = np.arange(lower.sum())
    simp = hull.simplices[lower].astype(np.int64)
    nbr = hull.neighbors[lower]
    nbr = np.where(nbr >= 0, new[np.maximum(nbr, 0)], -1)
    return simp, nbr


def power_centres(x, w, simp):
    """Orthogonal (power) centres of simplices; NaN for flat ones. 2 (x_k - x_0).c = |x_k|^2 - w_k^2 - |x_0|^2 + w_0^2."""
    p = x[simp]
    a = 2 * (p[:, 1:] - p[:, :1])
    q = np.einsum("ijk,ijk->ij", p, p) - w[simp] ** 2
    b = q[:, 1:] - q[:, :1]
    det = np.linalg.det(a)
    out = np.full((len(simp), x.shape[1]), np.nan)
    ok = np.abs(det) > 1e-12 * np.max(np.abs(a), axis=(1, 2)) ** x.shape[1]
    if ok.any():
        out[ok] = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]
    return out


def simplex_volumes(p):
    dim = p.shape[2]
    m = p[:, 1:] - p[:, :1]
    return np.abs(np.linalg.det(m)) / (2.0 if dim == 2 else 6.0)


def merge_simplices(x, w_orth, simp, nbr, vol_s, merge_dist, flat_vol):
    """Domains of simplices: neighbours with the same orthogonal centre (co-circular points, e.g. a
    lattice square) are one domain, and every flat simplex (no finite orthogonal centre, or
    volume <= ``flat_vol``) joins a non-flat neighbour. ``x``: normalised points, ``w_orth``: their
    weights for the orthogonal centre (zeros: circumcentres), ``merge_dist``: distance (normalised
    units) under which two orthogonal centres coincide. Returns (simplex -> domain, flat mask)."""
    S, dim = len(simp), x.shape[1]
    pc = power_centres(x, w_orth, simp)
    flat = ~np.isfinite(pc[:, 0]) | (vol_s <= flat_vol)
    s_idx = np.repeat(np.arange(S), dim + 1)
    n_idx = nbr.reshape(-1)
    valid = n_idx >= 0
    s_idx, n_idx = s_idx[valid], n_idx[valid]
    same = np.zeros(len(s_idx), bool)
    both = ~flat[s_idx] & ~flat[n_idx]
    same[both] = np.linalg.norm(pc[s_idx[both]] - pc[n_idx[both]], axis=1) < merge_dist
    rows, cols = [s_idx[same]], [n_idx[same]]
    if flat.any():  # attach each flat simplex to its first non-flat neighbour (else any neighbour)
        fs = np.flatnonzero(flat)
        nb = nbr[fs]
        good = (nb >= 0) & ~flat[np.maximum(nb, 0)]
        pick = np.where(good.any(axis=1), nb[np.arange(len(fs)), np.argmax(good, axis=1)], nb.max(axis=1))
        m = pick >= 0
        rows.append(fs[m])
        cols.append(pick[m])
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    g = sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(S, S))
    _, sdom = connected_components(g, directed=False)
    return sdom.astype(np.int64), flat
