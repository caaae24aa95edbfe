"""Area of (union of disks) ∩ (convex polygon | disk) and of the common intersection of disks,
exact by Green's theorem: ``A = ∮ (x dy - y dx)/2`` over the boundary of the clipped union, made of
the free arcs of the circles and the pieces of the region's boundary inside the union.

Disks inside other disks, disks containing the whole region, tangencies and identical circles
(only the lowest index is kept) are handled explicitly.

The overlapping pairs come from a sweep in x for a few disks (no allocation: the slices of the 3-D
volumes and the triangle domains) and from a cell grid from GRID_MIN_DISKS disks on (O(n) instead
of the sweep's O(n^1.5), :mod:`.pairs2d`). Both find the same pair set and the area depends only on
that set (the arcs of a circle are sorted before they are merged), so both give the same bits.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .arcs import clip_unit, covered_integral, push_interval, sort_pairs_any
from .pairs2d import GRID_MIN_DISKS, overlap_pairs_grid, pairs_to_rows

__all__ = ["SEARCH_AUTO", "SEARCH_SWEEP", "SEARCH_GRID", "ws_size", "union_area", "union_area_ws",
           "union_area_search", "union_from_rows", "clip_region", "intersection_area"]

#: neighbour search of the union area: the grid from GRID_MIN_DISKS alive disks on (auto), the sweep in x
#: (O(n^1.5)), the cell grid (O(n), :mod:`.pairs2d`); all three give the same pair set, so the same bits
SEARCH_AUTO, SEARCH_SWEEP, SEARCH_GRID = 0, 1, 2

# --------------------------------------------------------------------------------------
# Numba kernel: area of union of disks ∩ (convex polygon | disk)
# --------------------------------------------------------------------------------------
@njit(cache=True)
def ws_size(n, K):
    """Workspace sizes (float, int) needed by union_area_ws for n disks and K edges."""
    return 3 * K + 3 * n + 4 * (n + K + 2) + 2 * (2 * n + 2) + 8, 5 * n + 8 + 4 * n * 8


@njit(cache=True)
def union_area(x, y, r, px, py, disk_mode, Cx, Cy, R):
    """Exact area of (∪ disks) ∩ region by Green's theorem (allocating wrapper)."""
    n = r.shape[0]
    K = px.shape[0]
    nf, ni = ws_size(n, K)
    return union_area_ws(x, y, r, px, py, disk_mode, Cx, Cy, R, np.empty(nf), np.empty(ni, np.int64))


@njit(cache=True)
def union_area_search(x, y, r, px, py, disk_mode, Cx, Cy, R, search):
    """:func:`union_area` with the neighbour search chosen: SEARCH_AUTO, SEARCH_SWEEP or SEARCH_GRID
    (the same bits; for comparisons and timings)."""
    n = r.shape[0]
    K = px.shape[0]
    nf, ni = ws_size(n, K)
    return _union_area(x, y, r, px, py, disk_mode, Cx, Cy, R, np.empty(nf), np.empty(ni, np.int64), search)


@njit(cache=True)
def union_area_ws(x, y, r, px, py, disk_mode, Cx, Cy, R, wf, wi):
    """Exact area of (∪ disks) ∩ region by Green's theorem.

    Region: the convex CCW polygon (px, py) if not disk_mode, else the disk (Cx, Cy, R).
    Coordinates should be local (origin near the region) for accuracy. wf/wi are
    scratch arrays of at least ws_size(n, K) entries (no allocation in the hot path below
    GRID_MIN_DISKS disks).
    """
    return _union_area(x, y, r, px, py, disk_mode, Cx, Cy, R, wf, wi, int(SEARCH_AUTO))  # not a literal: _NOT_LITERAL


@njit(cache=True)
def _union_area(x, y, r, px, py, disk_mode, Cx, Cy, R, wf, wi, search):
    n = r.shape[0]
    K = px.shape[0]
    if n == 0:
        return 0.0
    nf, ni = ws_size(n, K)
    if wf.shape[0] < nf or wi.shape[0] < ni:
        wf = np.empty(nf)
        wi = np.empty(ni, np.int64)
    p0 = 0
    nx = wf[p0:p0 + K]
    p0 += K
    ny = wf[p0:p0 + K]
    p0 += K
    off = wf[p0:p0 + K]
    p0 += K
    xl = wf[p0:p0 + n]
    p0 += n
    t0 = wf[p0:p0 + n]
    p0 += n
    t1 = wf[p0:p0 + n]
    p0 += n
    L1 = 2 * (n + K + 2)
    lo = wf[p0:p0 + L1]
    p0 += L1
    hi = wf[p0:p0 + L1]
    p0 += L1
    lo2 = wf[p0:p0 + 2 * n + 2]
    p0 += 2 * n + 2
    hi2 = wf[p0:p0 + 2 * n + 2]
    q0 = 0
    alive = wi[q0:q0 + n]
    q0 += n
    idx = wi[q0:q0 + n]
    q0 += n
    deg = wi[q0:q0 + n + 1]
    q0 += n + 1
    fill = wi[q0:q0 + n]
    q0 += n
    nbr_ws = wi[q0:]
    for i in range(n):
        alive[i] = 1
    poly_area, done = clip_region(x, y, r, px, py, disk_mode, Cx, Cy, R, nx, ny, off, alive)
    if done >= 0.0:
        return done
    if search == SEARCH_GRID or (search == SEARCH_AUTO and _count(alive) >= GRID_MIN_DISKS):
        pi, pj = overlap_pairs_grid(x, y, r, alive, float(0.0))
        nbr = pairs_to_rows(n, pi, pj, deg)
    else:
        nbr = _overlap_graph(x, y, r, alive, idx, xl, deg, fill, nbr_ws)
    none = wf[:0]   # no cached distances: computed in place
    return union_from_rows(x, y, r, alive, deg, nbr, none, none, px, py, nx, ny, off, poly_area, disk_mode,
                           Cx, Cy, R, lo, hi, t0, t1, lo2, hi2)


@njit(cache=True)
def _count(alive):
    c = 0
    for i in range(alive.shape[0]):
        c += alive[i]
    return c


@njit(cache=True)
def clip_region(x, y, r, px, py, disk_mode, Cx, Cy, R, nx, ny, off, alive):
    """The polygon's inward edge normals and offsets into (nx, ny, off), and the disks outside the
    region marked dead (a dead disk stays dead). Returns (the polygon's area, 0 in disk mode; the
    area when it is settled here: 0 for a degenerate polygon, the region's area when a disk contains
    it; else -1)."""
    if not disk_mode:
        poly_area = _polygon_edges(px, py, nx, ny, off)
        if poly_area <= 0.0:
            return poly_area, 0.0
        if _cull_polygon(x, y, r, px, py, nx, ny, off, alive):
            return poly_area, poly_area
        return poly_area, -1.0
    if _cull_disk(x, y, r, Cx, Cy, R, alive):
        return 0.0, math.pi * R * R
    return 0.0, -1.0


@njit(cache=True)
def union_from_rows(x, y, r, alive, deg, nbr, dnb, anb, px, py, nx, ny, off, poly_area, disk_mode, Cx, Cy, R,
                    lo, hi, t0, t1, lo2, hi2):
    """The union area from the culled disks (``alive``) and their overlapping pairs as compressed rows
    (``nbr[deg[i]:deg[i + 1]]``, any order, a pair in both rows): drop contained disks, integrate the
    free arcs and the region's boundary inside the union. ``dnb``, ``anb``: per row entry (i, j),
    ``hypot(x_j − x_i, y_j − y_i)`` and ``atan2(y_j − y_i, x_j − x_i)`` (kept from a prepared search,
    :mod:`.prepared2d`), or empty arrays (computed here). lo/hi: 2 (n + K + 2) floats, t0/t1: n,
    lo2/hi2: 2 n + 2 (scratch)."""
    _drop_contained(x, y, r, alive, deg, nbr, dnb)
    total = _free_arcs(x, y, r, alive, deg, nbr, dnb, anb, nx, ny, off, disk_mode, Cx, Cy, R, lo, hi)
    if not disk_mode:
        total = _polygon_boundary_in_union(x, y, r, alive, px, py, t0, t1, total)
        total = min(total, poly_area)
    else:
        total = _circle_boundary_in_union(x, y, r, alive, Cx, Cy, R, lo2, hi2, total)
        total = min(total, math.pi * R * R)
    total = max(total, 0.0)
    return total


@njit(cache=True)
def _polygon_edges(px, py, nx, ny, off):
    """Unit inward normals (nx, ny) and offsets of the polygon's edges (zero for a repeated vertex);
    returns the polygon's area."""
    K = px.shape[0]
    poly_area = 0.0
    for k in range(K):
        k1 = (k + 1) % K
        ex = px[k1] - px[k]
        ey = py[k1] - py[k]
        L = math.sqrt(ex * ex + ey * ey)
        if L > 0.0:
            nx[k] = -ey / L
            ny[k] = ex / L
        else:
            nx[k] = 0.0
            ny[k] = 0.0
        off[k] = nx[k] * px[k] + ny[k] * py[k]
        poly_area += 0.5 * (px[k] * py[k1] - px[k1] * py[k])
    return poly_area


@njit(cache=True)
def _cull_polygon(x, y, r, px, py, nx, ny, off, alive):
    """Mark dead the alive disks beyond an edge of the polygon; True as soon as an alive disk contains
    every vertex (it contains the polygon)."""
    n = r.shape[0]
    K = px.shape[0]
    for i in range(n):
        if not alive[i]:
            continue
        for k in range(K):
            s = nx[k] * x[i] + ny[k] * y[i] - off[k]
            if s <= -r[i]:
                alive[i] = 0
                break
        if alive[i]:
            # a disk containing every vertex contains the polygon
            full = True
            for k in range(K):
                dx = px[k] - x[i]
                dy = py[k] - y[i]
                if dx * dx + dy * dy > r[i] * r[i]:
                    full = False
                    break
            if full:
                return True
    return False


@njit(cache=True)
def _cull_disk(x, y, r, Cx, Cy, R, alive):
    """Mark dead the alive disks outside the clip disk (Cx, Cy, R); True as soon as one contains it."""
    n = r.shape[0]
    for i in range(n):
        if not alive[i]:
            continue
        d = math.hypot(x[i] - Cx, y[i] - Cy)
        if d >= R + r[i]:
            alive[i] = 0
        elif d + R <= r[i]:
            return True
    return False


@njit(cache=True)
def _overlap_graph(x, y, r, alive, idx, xl, deg, fill, nbr_ws):
    """Overlapping pairs of alive disks by a sweep in x, as compressed rows: the neighbours of i are
    ``nbr[deg[i]:deg[i + 1]]`` (``nbr`` in ``nbr_ws`` when it fits)."""
    n = r.shape[0]
    na = 0
    for i in range(n):
        if alive[i]:
            idx[na] = i
            xl[na] = x[i] - r[i]
            na += 1
    if na <= 48:
        for k in range(1, na):
            kv = xl[k]
            ki = idx[k]
            q = k - 1
            while q >= 0 and xl[q] > kv:
                xl[q + 1] = xl[q]
                idx[q + 1] = idx[q]
                q -= 1
            xl[q + 1] = kv
            idx[q + 1] = ki
        order = idx[:na]
    else:
        order = idx[:na][np.argsort(xl[:na])]
    for i in range(n + 1):
        deg[i] = 0
    for a in range(na):
        i = order[a]
        xr = x[i] + r[i]
        for b in range(a + 1, na):
            j = order[b]
            if x[j] - r[j] >= xr:
                break
            dx = x[j] - x[i]
            dy = y[j] - y[i]
            s = r[i] + r[j]
            if dx * dx + dy * dy < s * s:
                deg[i + 1] += 1
                deg[j + 1] += 1
    for i in range(n):
        deg[i + 1] += deg[i]
    if deg[n] <= nbr_ws.shape[0]:
        nbr = nbr_ws[:deg[n]]
    else:
        nbr = np.empty(deg[n], np.int64)
    for i in range(n):
        fill[i] = deg[i]
    for a in range(na):
        i = order[a]
        xr = x[i] + r[i]
        for b in range(a + 1, na):
            j = order[b]
            if x[j] - r[j] >= xr:
                break
            dx = x[j] - x[i]
            dy = y[j] - y[i]
            s = r[i] + r[j]
            if dx * dx + dy * dy < s * s:
                nbr[fill[i]] = j
                fill[i] += 1
                nbr[fill[j]] = i
                fill[j] += 1
    return nbr


@njit(cache=True)
def _drop_contained(x, y, r, alive, deg, nbr, dnb):
    """Mark dead the disks inside another disk (identical circles: keep the lowest index). ``dnb``:
    the centre distances of the rows' entries, or empty (computed here)."""
    n = r.shape[0]
    cached = dnb.shape[0] > 0
    for i in range(n):
        if not alive[i]:
            continue
        for p in range(deg[i], deg[i + 1]):
            j = nbr[p]
            d = dnb[p] if cached else math.hypot(x[j] - x[i], y[j] - y[i])
            if d + r[i] <= r[j]:
                if d + r[j] <= r[i]:  # identical circles
                    if j < i:
                        alive[i] = 0
                        break
                else:
                    alive[i] = 0
                    break


@njit(cache=True)
def _free_arcs(x, y, r, alive, deg, nbr, dnb, anb, nx, ny, off, disk_mode, Cx, Cy, R, lo, hi):
    """Green integral of the arcs of every alive circle outside the other disks and inside the region.
    ``dnb``, ``anb``: distance and direction (atan2) from i to each row entry j, or empty (computed here)."""
    n = r.shape[0]
    K = nx.shape[0]
    cached = dnb.shape[0] > 0
    total = 0.0
    for i in range(n):
        if not alive[i]:
            continue
        ri = r[i]
        m = int(0)  # not a literal 0: see _NOT_LITERAL in geometry/arcs.py
        skip = False
        for p in range(deg[i], deg[i + 1]):
            j = nbr[p]
            if not alive[j]:
                continue
            if cached:
                d = dnb[p]
            else:
                d = math.hypot(x[j] - x[i], y[j] - y[i])
            if d >= ri + r[j] or d + r[j] <= ri:
                continue
            c = clip_unit((ri * ri + d * d - r[j] * r[j]) / (2.0 * ri * d))
            ang = anb[p] if cached else math.atan2(y[j] - y[i], x[j] - x[i])
            m = push_interval(lo, hi, m, ang, math.acos(c))
        if not disk_mode:
            for k in range(K):
                if nx[k] == 0.0 and ny[k] == 0.0:  # zero-length edge (repeated vertex)
                    continue
                s = nx[k] * x[i] + ny[k] * y[i] - off[k]
                if s >= ri:
                    continue
                m = push_interval(lo, hi, m, math.atan2(-ny[k], -nx[k]), math.acos(clip_unit(s / ri)))
        else:
            dx = x[i] - Cx
            dy = y[i] - Cy
            d = math.hypot(dx, dy)
            if d + R <= ri:
                skip = True
            elif d + ri > R:
                c = clip_unit((R * R - d * d - ri * ri) / (2.0 * ri * d))
                m = push_interval(lo, hi, m, math.atan2(dy, dx), math.acos(c))
        if skip:
            continue
        total += math.pi * ri * ri - covered_integral(x[i], y[i], ri, lo, hi, m)
    return total


@njit(cache=True)
def _polygon_boundary_in_union(x, y, r, alive, px, py, t0, t1, total):
    """``total`` plus the Green integral of the polygon's edge pieces inside the union of the alive disks."""
    n = r.shape[0]
    K = px.shape[0]
    for k in range(K):
        k1 = (k + 1) % K
        ax = px[k]
        ay = py[k]
        ex = px[k1] - ax
        ey = py[k1] - ay
        A = ex * ex + ey * ey
        if A <= 0.0:
            continue
        m = int(0)  # not a literal 0: see _NOT_LITERAL in geometry/arcs.py
        for i in range(n):
            if not alive[i]:
                continue
            fx = ax - x[i]
            fy = ay - y[i]
            B = ex * fx + ey * fy
            C = fx * fx + fy * fy - r[i] * r[i]
            disc = B * B - A * C
            if disc <= 0.0:
                continue
            sq = math.sqrt(disc)
            ta = (-B - sq) / A
            tb = (-B + sq) / A
            ta = max(ta, 0.0)
            tb = min(tb, 1.0)
            if tb <= ta:
                continue
            t0[m] = ta
            t1[m] = tb
            m += 1
        if m == 0:
            continue
        sort_pairs_any(t0, t1, m)
        ca = t0[0]
        cb = t1[0]
        for q in range(1, m + 1):
            if q < m:
                a = t0[q]
                b = t1[q]
                if a <= cb:
                    cb = max(cb, b)
                    continue
            x1 = ax + ca * ex
            y1 = ay + ca * ey
            x2 = ax + cb * ex
            y2 = ay + cb * ey
            total += 0.5 * (x1 * y2 - x2 * y1)
            if q < m:
                ca = a
                cb = b
    return total


@njit(cache=True)
def _circle_boundary_in_union(x, y, r, alive, Cx, Cy, R, lo2, hi2, total):
    """``total`` plus the Green integral of the clip circle's arcs inside the union of the alive disks."""
    n = r.shape[0]
    m = int(0)  # not a literal 0: see _NOT_LITERAL in geometry/arcs.py
    for i in range(n):
        if not alive[i]:
            continue
        dx = x[i] - Cx
        dy = y[i] - Cy
        d = math.hypot(dx, dy)
        if d + r[i] <= R or d >= R + r[i]:
            continue
        c = clip_unit((R * R + d * d - r[i] * r[i]) / (2.0 * R * d))
        m = push_interval(lo2, hi2, m, math.atan2(dy, dx), math.acos(c))
    total += covered_integral(Cx, Cy, R, lo2, hi2, m)
    return total


@njit(cache=True)
def intersection_area(x, y, r):
    """Exact area of the common intersection of all disks (Green's theorem on the arcs)."""
    n = r.shape[0]
    lo = np.empty(2 * n + 2)
    hi = np.empty(2 * n + 2)
    total = 0.0
    for k in range(n):
        m = int(0)  # not a literal 0: see _NOT_LITERAL in geometry/arcs.py
        skip = False
        for j in range(n):
            if j == k:
                continue
            dx = x[j] - x[k]
            dy = y[j] - y[k]
            d = math.hypot(dx, dy)
            if d >= r[k] + r[j]:
                return 0.0
            if d + r[k] <= r[j]:
                if d + r[j] <= r[k] and j < k:  # identical circles: keep the lowest index
                    skip = True
                    break
                continue  # circle k lies inside disk j: no exclusion
            if d + r[j] <= r[k]:
                skip = True  # circle k lies outside disk j entirely
                break
            c = clip_unit((r[k] * r[k] + d * d - r[j] * r[j]) / (2.0 * r[k] * d))
            m = push_interval(lo, hi, m, math.atan2(dy, dx) + math.pi, math.pi - math.acos(c))
        if skip:
            continue
        total += math.pi * r[k] * r[k] - covered_integral(x[k], y[k], r[k], lo, hi, m)
    return max(total, 0.0)

