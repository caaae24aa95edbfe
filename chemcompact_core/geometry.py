"""Exact geometry of overlapping grain packs: solid area / volume inside a region.

Grains overlap in the DEM (the pressure-solution interpenetration of Zheng &
Elsworth 2012, Appendix A), so the solid is the *union* of the disks / spheres;
every overlap, triple overlaps included, is counted once.

2-D (exact to rounding)
    The area of (union of disks) ∩ (convex region) is obtained with Green's
    theorem, A = ∮ (x dy − y dx)/2 over the boundary of the clipped union. That
    boundary consists of

    * the arcs of every circle that lie outside all other disks and inside the
      region (their integral is analytic), and
    * the pieces of the region's boundary (polygon edges, or the clip circle of
      a cylinder cross-section) that lie inside the union.

    Disks inside other disks, disks containing the whole region, tangencies and
    identical circles (only the lowest index is kept) are handled explicitly.

3-D (quadrature of exact slices)
    V = ∫ A(z) dz where the cross-section A(z) is a union of disks of radius
    sqrt(r² − (z − z_c)²) clipped to the cross-section of the region, computed
    exactly by the 2-D kernel. A(z) is piecewise analytic; its breakpoints
    (sphere poles, the z-extremes of every sphere–sphere intersection circle,
    of every sphere–face circle and sphere–edge crossings, region vertices)
    are collected and each piece is integrated with a 3-point Gauss rule and
    its 7-point Kronrod extension; |K7 − G3| is the (pessimistic) error
    estimate and pieces are bisected until it meets the tolerance. Box and
    cylinder start from uniform ~r/4 slabs (``breakpoints="events"`` adds the
    breakpoints, reference mode); tetrahedra always split at their breakpoints.

All inputs are SI and numpy arrays; bad input raises :class:`InputError`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from chemcompact_core.errors import require

__all__ = [
    "disk_intersection_area",
    "disk_union_area_in_disk",
    "disk_union_area_in_polygon",
    "disk_union_area_in_rect",
    "union_area_in_rect_at",
    "disk_union_area_in_triangles",
    "lens_area",
    "lens_volume",
    "porosity_2d",
    "porosity_3d_box",
    "porosity_3d_cylinder",
    "sphere_union_volume_in_box",
    "sphere_union_volume_in_cylinder",
    "sphere_union_volume_in_tetrahedra",
    "three_circle_overlap_area",
]

TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------------------------
# Numba kernels: angular interval bookkeeping
# _NOT_LITERAL: a jitted caller that passes a constant (``m = 0`` before a loop of ``m = _push(..m..)``,
# or a ``False`` flag) makes Numba compile the callee, and everything it calls, once more for
# Literal[int](0) / Literal[bool](False). ``int(0)`` and ``bool(False)`` are plain int64 / bool: one
# compile per kernel (tests/test_numba_compile.py checks that no kernel has a literal signature).
# --------------------------------------------------------------------------------------
@njit(cache=True)
def _arc(cx, cy, r, a, b):
    """∫ (x dy − y dx)/2 along the circle (cx, cy, r) counter-clockwise from angle a to b."""
    return 0.5 * (r * r * (b - a) + r * cx * (math.sin(b) - math.sin(a)) - r * cy * (math.cos(b) - math.cos(a)))


@njit(cache=True)
def _push(lo, hi, m, center, half):
    """Append the angular interval [center − half, center + half] (split at 0/2π); return new count."""
    if half <= 0.0:
        return m
    if half >= math.pi:
        lo[m] = 0.0
        hi[m] = TWO_PI
        return m + 1
    a = (center - half) % TWO_PI
    b = a + 2.0 * half
    if b <= TWO_PI:
        lo[m] = a
        hi[m] = b
        return m + 1
    lo[m] = a
    hi[m] = TWO_PI
    lo[m + 1] = 0.0
    hi[m + 1] = b - TWO_PI
    return m + 2


@njit(cache=True)
def _sort_pairs(lo, hi, m):
    """Sort the first m (lo, hi) pairs by lo in place (insertion sort: m is small)."""
    for k in range(1, m):
        a = lo[k]
        b = hi[k]
        q = k - 1
        while q >= 0 and lo[q] > a:
            lo[q + 1] = lo[q]
            hi[q + 1] = hi[q]
            q -= 1
        lo[q + 1] = a
        hi[q + 1] = b


@njit(cache=True)
def _sort_pairs_any(lo, hi, m):
    if m <= 48:
        _sort_pairs(lo, hi, m)
    else:
        o = np.argsort(lo[:m])
        a = lo[:m][o]
        b = hi[:m][o]
        lo[:m] = a
        hi[:m] = b


@njit(cache=True)
def _covered_integral(cx, cy, r, lo, hi, m):
    """Green integral over the union of the m angular intervals of circle (cx, cy, r) (sorts them)."""
    if m == 0:
        return 0.0
    _sort_pairs_any(lo, hi, m)
    tot = 0.0
    ca = lo[0]
    cb = hi[0]
    for k in range(1, m):
        a = lo[k]
        b = hi[k]
        if a > cb:
            tot += _arc(cx, cy, r, ca, cb)
            ca = a
            cb = b
        elif b > cb:
            cb = b
    if cb - ca >= TWO_PI:
        return math.pi * r * r
    tot += _arc(cx, cy, r, ca, cb)
    return tot


@njit(cache=True)
def _clipc(c):
    if c > 1.0:
        return 1.0
    if c < -1.0:
        return -1.0
    return c


# --------------------------------------------------------------------------------------
# Numba kernel: area of union of disks ∩ (convex polygon | disk)
# --------------------------------------------------------------------------------------
@njit(cache=True)
def _ws_size(n, K):
    """Workspace sizes (float, int) needed by _union_area_ws for n disks and K edges."""
    return 3 * K + 3 * n + 4 * (n + K + 2) + 2 * (2 * n + 2) + 8, 5 * n + 8 + 4 * n * 8


@njit(cache=True)
def _union_area_core(x, y, r, px, py, disk_mode, Cx, Cy, R):
    """Exact area of (∪ disks) ∩ region by Green's theorem (allocating wrapper)."""
    n = r.shape[0]
    K = px.shape[0]
    nf, ni = _ws_size(n, K)
    return _union_area_ws(x, y, r, px, py, disk_mode, Cx, Cy, R, np.empty(nf), np.empty(ni, np.int64))


@njit(cache=True)
def _union_area_ws(x, y, r, px, py, disk_mode, Cx, Cy, R, wf, wi):
    """Exact area of (∪ disks) ∩ region by Green's theorem.

    Region: the convex CCW polygon (px, py) if not disk_mode, else the disk (Cx, Cy, R).
    Coordinates should be local (origin near the region) for accuracy. wf/wi are
    scratch arrays of at least _ws_size(n, K) entries (no allocation in the hot path).
    """
    n = r.shape[0]
    K = px.shape[0]
    if n == 0:
        return 0.0
    nf, ni = _ws_size(n, K)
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
    poly_area = 0.0
    if not disk_mode:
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
        if poly_area <= 0.0:
            return 0.0
        for i in range(n):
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
                    return poly_area
    else:
        for i in range(n):
            d = math.hypot(x[i] - Cx, y[i] - Cy)
            if d >= R + r[i]:
                alive[i] = 0
            elif d + R <= r[i]:
                return math.pi * R * R

    # ---- candidate pairs by a sweep in x --------------------------------------------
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
    maxdeg = 0
    for i in range(n):
        maxdeg = max(maxdeg, deg[i + 1] - deg[i])

    # ---- disks inside other disks (identical circles: keep the lowest index) ---------
    for i in range(n):
        if not alive[i]:
            continue
        for p in range(deg[i], deg[i + 1]):
            j = nbr[p]
            d = math.hypot(x[j] - x[i], y[j] - y[i])
            if d + r[i] <= r[j]:
                if d + r[j] <= r[i]:  # identical circles
                    if j < i:
                        alive[i] = 0
                        break
                else:
                    alive[i] = 0
                    break

    # ---- arcs of every circle outside the other disks and inside the region ----------
    total = 0.0
    for i in range(n):
        if not alive[i]:
            continue
        ri = r[i]
        m = int(0)  # not a literal 0: see _NOT_LITERAL
        skip = False
        for p in range(deg[i], deg[i + 1]):
            j = nbr[p]
            if not alive[j]:
                continue
            dx = x[j] - x[i]
            dy = y[j] - y[i]
            d = math.hypot(dx, dy)
            if d >= ri + r[j] or d + r[j] <= ri:
                continue
            c = _clipc((ri * ri + d * d - r[j] * r[j]) / (2.0 * ri * d))
            m = _push(lo, hi, m, math.atan2(dy, dx), math.acos(c))
        if not disk_mode:
            for k in range(K):
                if nx[k] == 0.0 and ny[k] == 0.0:  # zero-length edge (repeated vertex)
                    continue
                s = nx[k] * x[i] + ny[k] * y[i] - off[k]
                if s >= ri:
                    continue
                m = _push(lo, hi, m, math.atan2(-ny[k], -nx[k]), math.acos(_clipc(s / ri)))
        else:
            dx = x[i] - Cx
            dy = y[i] - Cy
            d = math.hypot(dx, dy)
            if d + R <= ri:
                skip = True
            elif d + ri > R:
                c = _clipc((R * R - d * d - ri * ri) / (2.0 * ri * d))
                m = _push(lo, hi, m, math.atan2(dy, dx), math.acos(c))
        if skip:
            continue
        total += math.pi * ri * ri - _covered_integral(x[i], y[i], ri, lo, hi, m)

    # ---- region boundary inside the union --------------------------------------------
    if not disk_mode:
        for k in range(K):
            k1 = (k + 1) % K
            ax = px[k]
            ay = py[k]
            ex = px[k1] - ax
            ey = py[k1] - ay
            A = ex * ex + ey * ey
            if A <= 0.0:
                continue
            m = int(0)  # not a literal 0: see _NOT_LITERAL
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
            _sort_pairs_any(t0, t1, m)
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
        total = min(total, poly_area)
    else:
        m = int(0)  # not a literal 0: see _NOT_LITERAL
        for i in range(n):
            if not alive[i]:
                continue
            dx = x[i] - Cx
            dy = y[i] - Cy
            d = math.hypot(dx, dy)
            if d + r[i] <= R or d >= R + r[i]:
                continue
            c = _clipc((R * R + d * d - r[i] * r[i]) / (2.0 * R * d))
            m = _push(lo2, hi2, m, math.atan2(dy, dx), math.acos(c))
        total += _covered_integral(Cx, Cy, R, lo2, hi2, m)
        total = min(total, math.pi * R * R)
    total = max(total, 0.0)
    return total


@njit(cache=True)
def _intersection_area_core(x, y, r):
    """Exact area of the common intersection of all disks (Green's theorem on the arcs)."""
    n = r.shape[0]
    lo = np.empty(2 * n + 2)
    hi = np.empty(2 * n + 2)
    total = 0.0
    for k in range(n):
        m = int(0)  # not a literal 0: see _NOT_LITERAL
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
            c = _clipc((r[k] * r[k] + d * d - r[j] * r[j]) / (2.0 * r[k] * d))
            m = _push(lo, hi, m, math.atan2(dy, dx) + math.pi, math.pi - math.acos(c))
        if skip:
            continue
        total += math.pi * r[k] * r[k] - _covered_integral(x[k], y[k], r[k], lo, hi, m)
    return max(total, 0.0)


# --------------------------------------------------------------------------------------
# Numba kernel: batch over triangles with a cell grid of disk centres
# --------------------------------------------------------------------------------------
@njit(cache=True)
def _build_grid(x, y, x0, y0, h, gx, gy):
    n = x.shape[0]
    cell = np.empty(n, np.int64)
    start = np.zeros(gx * gy + 1, np.int64)
    for i in range(n):
        ix = min(max(int((x[i] - x0) / h), 0), gx - 1)
        iy = min(max(int((y[i] - y0) / h), 0), gy - 1)
        cell[i] = ix * gy + iy
        start[cell[i] + 1] += 1
    for c in range(gx * gy):
        start[c + 1] += start[c]
    items = np.empty(n, np.int64)
    fill = start[:-1].copy()
    for i in range(n):
        items[fill[cell[i]]] = i
        fill[cell[i]] += 1
    return start, items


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
        out[p] = _union_area_core(lx, ly, lr, px, py, bool(False), 0.0, 0.0, 0.0)
    return out


# --------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------
def _as_disks(centers, radii, dim=2):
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


def _check_box(lo, hi, dim):
    lo = np.asarray(lo, dtype=np.float64).reshape(-1)
    hi = np.asarray(hi, dtype=np.float64).reshape(-1)
    require(lo.shape == (dim,) and hi.shape == (dim,), f"lo/hi have shapes {lo.shape}/{hi.shape}: give {dim} coordinates each")
    require(bool(np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))), "lo/hi contain NaN or inf: give finite box corners")
    require(bool(np.all(hi > lo)), f"box lo={lo.tolist()} hi={hi.tolist()} is empty: give hi > lo in every axis")
    return lo, hi


def _check_polygon(polygon):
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


def _prefilter_bbox(c, r, lo, hi):
    """Indices of disks (or spheres) whose bounding box meets the box [lo, hi]."""
    m = np.all((c + r[:, None] > lo) & (c - r[:, None] < hi), axis=1)
    return np.nonzero(m)[0]


# --------------------------------------------------------------------------------------
# Public 2-D API
# --------------------------------------------------------------------------------------
def disk_union_area_in_polygon(centers, radii, polygon) -> float:
    """Exact area (m²) of (union of disks) ∩ convex CCW polygon, overlaps counted once.

    Green's theorem on the boundary of the clipped union (arcs + polygon edge pieces);
    the pairwise and triple overlaps of Appendix A (Eq. A1–A9) are implied exactly.
    """
    c, r = _as_disks(centers, radii, 2)
    P = _check_polygon(polygon)
    sel = _prefilter_bbox(c, r, P.min(axis=0), P.max(axis=0))
    if sel.size == 0:
        return 0.0
    o = P.mean(axis=0)
    loc = c[sel] - o
    Q = P - o
    return float(_union_area_core(np.ascontiguousarray(loc[:, 0]), np.ascontiguousarray(loc[:, 1]),
                                  np.ascontiguousarray(r[sel]), np.ascontiguousarray(Q[:, 0]),
                                  np.ascontiguousarray(Q[:, 1]), False, 0.0, 0.0, 0.0))


def disk_union_area_in_rect(centers, radii, lo, hi) -> float:
    """Exact area (m²) of (union of disks) ∩ axis-aligned rectangle [lo, hi]."""
    lo, hi = _check_box(lo, hi, 2)
    poly = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    return disk_union_area_in_polygon(centers, radii, poly)


def union_area_in_rect_at(centers, lo, hi):
    """``r -> disk_union_area_in_rect(centers, r, lo, hi)`` at fixed centres, checked once: the
    measure the growth step evaluates a dozen times per chemical step (dem.compaction), without
    re-validating the centres and the box on every call. Radii are still checked positive."""
    c, _ = _as_disks(centers, np.ones(len(centers)), 2)
    lo, hi = _check_box(lo, hi, 2)
    o = 0.5 * (lo + hi)
    qx = np.array([lo[0], hi[0], hi[0], lo[0]]) - o[0]
    qy = np.array([lo[1], lo[1], hi[1], hi[1]]) - o[1]
    loc = c - o

    def area(radii) -> float:
        r = np.ascontiguousarray(np.asarray(radii, dtype=np.float64).reshape(-1))
        require(r.shape[0] == c.shape[0], f"radii has {r.shape[0]} entries for {c.shape[0]} centres: give one radius per centre")
        require(bool(np.all(r > 0)) and bool(np.all(np.isfinite(r))), "a radius is not positive: give radii > 0")
        sel = np.nonzero(np.all((loc + r[:, None] > lo - o) & (loc - r[:, None] < hi - o), axis=1))[0]
        if sel.size == 0:
            return 0.0
        return float(_union_area_core(np.ascontiguousarray(loc[sel, 0]), np.ascontiguousarray(loc[sel, 1]),
                                      np.ascontiguousarray(r[sel]), qx, qy, False, 0.0, 0.0, 0.0))

    return area


def disk_union_area_in_disk(centers, radii, center, radius) -> float:
    """Exact area (m²) of (union of disks) ∩ the disk (center, radius) — a cylinder's cross-section."""
    c, r = _as_disks(centers, radii, 2)
    C = np.asarray(center, dtype=np.float64).reshape(-1)
    require(C.shape == (2,) and bool(np.all(np.isfinite(C))), f"center has shape {C.shape}: give 2 finite coordinates")
    require(float(radius) > 0 and math.isfinite(float(radius)), f"clip radius {radius} m is not positive: give radius > 0")
    R = float(radius)
    sel = _prefilter_bbox(c, r, C - R, C + R)
    if sel.size == 0:
        return 0.0
    loc = c[sel] - C
    e = np.empty(0)
    return float(_union_area_core(np.ascontiguousarray(loc[:, 0]), np.ascontiguousarray(loc[:, 1]),
                                  np.ascontiguousarray(r[sel]), e, e, True, 0.0, 0.0, R))


def disk_union_area_in_triangles(centers, radii, triangles, vertices=None) -> np.ndarray:
    """Exact solid area (m²) of the disk union inside each triangle, shape (P,).

    ``triangles`` is either (P, 3) int indices into ``centers`` (Delaunay pore domains
    whose corners are grain centres) or (P, 3, 2) vertex coordinates. Orientation is
    free; degenerate triangles give 0. Areas are additive over a triangulation.
    ``vertices`` (optional (M, 2)) gives the coordinates the indices refer to when they
    are not the grain centres.
    """
    c, r = _as_disks(centers, radii, 2)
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
    start, items = _build_grid(x, y, lo[0], lo[1], h, gx, gy)
    return _triangles_kernel(x, y, r, V, lo[0], lo[1], h, gx, gy, start, items, float(r.max()))


def disk_intersection_area(centers, radii) -> float:
    """Exact area (m²) of the common intersection of all given disks (Green's theorem)."""
    c, r = _as_disks(centers, radii, 2)
    require(c.shape[0] >= 1, "no disks given: give at least one disk")
    o = c.mean(axis=0)
    loc = c - o
    return float(_intersection_area_core(np.ascontiguousarray(loc[:, 0]), np.ascontiguousarray(loc[:, 1]), r))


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


def lens_area(r1, r2, d):
    """Area (m²) of the overlap lens of two disks of radii r1, r2 at centre distance d (vectorised)."""
    r1 = np.asarray(r1, dtype=np.float64)
    r2 = np.asarray(r2, dtype=np.float64)
    d = np.abs(np.asarray(d, dtype=np.float64))
    require(bool(np.all(r1 > 0) and np.all(r2 > 0)), "lens_area radius is not positive: give r1, r2 > 0")
    r1, r2, d = np.broadcast_arrays(r1, r2, d)
    out = np.zeros(r1.shape)
    inside = d <= np.abs(r1 - r2)
    out[inside] = np.pi * np.minimum(r1, r2)[inside] ** 2
    part = (~inside) & (d < r1 + r2)
    a, b, s = r1[part], r2[part], d[part]
    ca = np.clip((s * s + a * a - b * b) / (2 * s * a), -1, 1)
    cb = np.clip((s * s + b * b - a * a) / (2 * s * b), -1, 1)
    k = np.clip((-s + a + b) * (s + a - b) * (s - a + b) * (s + a + b), 0, None)
    out[part] = a * a * np.arccos(ca) + b * b * np.arccos(cb) - 0.5 * np.sqrt(k)
    return out if out.ndim else float(out)


def lens_volume(r1, r2, d):
    """Volume (m³) of the overlap lens of two spheres of radii r1, r2 at centre distance d (vectorised)."""
    r1 = np.asarray(r1, dtype=np.float64)
    r2 = np.asarray(r2, dtype=np.float64)
    d = np.abs(np.asarray(d, dtype=np.float64))
    require(bool(np.all(r1 > 0) and np.all(r2 > 0)), "lens_volume radius is not positive: give r1, r2 > 0")
    r1, r2, d = np.broadcast_arrays(r1, r2, d)
    out = np.zeros(r1.shape)
    inside = d <= np.abs(r1 - r2)
    out[inside] = 4.0 / 3.0 * np.pi * np.minimum(r1, r2)[inside] ** 3
    part = (~inside) & (d < r1 + r2)
    a, b, s = r1[part], r2[part], d[part]
    out[part] = np.pi * (a + b - s) ** 2 * (s * s + 2 * s * b - 3 * b * b + 2 * s * a + 6 * a * b - 3 * a * a) / (12 * s)
    return out if out.ndim else float(out)


def porosity_2d(centers, radii, lo, hi) -> float:
    """Porosity of the rectangle [lo, hi]: 1 − (exact solid area)/(box area)."""
    lo_, hi_ = _check_box(lo, hi, 2)
    return 1.0 - disk_union_area_in_rect(centers, radii, lo_, hi_) / float(np.prod(hi_ - lo_))


# ======================================================================================
# 3-D: quadrature over z of exact 2-D cross-sections
# ======================================================================================
# Gauss 3-point rule embedded in its 7-point Kronrod extension on [-1, 1].
_XK = np.array([-0.960491268708020283423507092629080, -0.774596669241483377035853079956480,
                -0.434243749346802558002071502844628, 0.0,
                0.434243749346802558002071502844628, 0.774596669241483377035853079956480,
                0.960491268708020283423507092629080])
_WK = np.array([0.104656226026467265193823857192073, 0.268488089868333440728569280666710,
                0.401397414775962222905051818618432, 0.450916538658474142345110087045571,
                0.401397414775962222905051818618432, 0.268488089868333440728569280666710,
                0.104656226026467265193823857192073])
_WG = np.array([0.0, 5.0 / 9.0, 0.0, 8.0 / 9.0, 0.0, 5.0 / 9.0, 0.0])


@njit(cache=True)
def _pair_events(x, y, z, r, out, inside_fn_kind, b0, b1, b2, b3, b4, b5):
    """Append the z-extremes of every sphere–sphere intersection circle that lie in the region.

    inside_fn_kind 0: box [b0,b1]×[b2,b3]×[b4,b5]; 1: cylinder axis (b0, b1), radius b2, z in [b4, b5].
    """
    n = r.shape[0]
    zl = z - r
    order = np.argsort(zl)
    tolr = 1e-9
    for a in range(n):
        i = order[a]
        ztop = z[i] + r[i]
        for bb in range(a + 1, n):
            j = order[bb]
            if z[j] - r[j] >= ztop:
                break
            dx = x[j] - x[i]
            dy = y[j] - y[i]
            dz = z[j] - z[i]
            D = math.sqrt(dx * dx + dy * dy + dz * dz)
            if D >= r[i] + r[j] or D <= abs(r[i] - r[j]):
                continue
            nx_ = dx / D
            ny_ = dy / D
            nz_ = dz / D
            aa = (D * D + r[i] * r[i] - r[j] * r[j]) / (2.0 * D)
            h = math.sqrt(max(r[i] * r[i] - aa * aa, 0.0))
            c0x = x[i] + aa * nx_
            c0y = y[i] + aa * ny_
            c0z = z[i] + aa * nz_
            wl = math.sqrt(max(1.0 - nz_ * nz_, 0.0))
            for sgn in (-1.0, 1.0):
                if wl < 1e-12:
                    px_, py_, pz_ = c0x, c0y, c0z
                else:
                    wx = -nz_ * nx_ / wl
                    wy = -nz_ * ny_ / wl
                    wz = (1.0 - nz_ * nz_) / wl
                    px_ = c0x + sgn * h * wx
                    py_ = c0y + sgn * h * wy
                    pz_ = c0z + sgn * h * wz
                s = tolr * (r[i] + r[j])
                if inside_fn_kind == 0:
                    ok = b0 - s <= px_ <= b1 + s and b2 - s <= py_ <= b3 + s and b4 - s <= pz_ <= b5 + s
                else:
                    ok = math.hypot(px_ - b0, py_ - b1) <= b2 + s and b4 - s <= pz_ <= b5 + s
                if wl < 1e-12:
                    # horizontal intersection circle: any part of it in the region counts
                    if inside_fn_kind == 0:
                        ok = b0 - h <= px_ <= b1 + h and b2 - h <= py_ <= b3 + h and b4 <= pz_ <= b5
                    else:
                        ok = math.hypot(px_ - b0, py_ - b1) <= b2 + h and b4 <= pz_ <= b5
                if ok:
                    out.append(pz_)


@njit(cache=True)
def _events_box(x, y, z, r, lo0, hi0, lo1, hi1, zlo, zhi):
    out = [zlo, zhi]
    n = r.shape[0]
    for i in range(n):
        s = 1e-9 * r[i]
        inxy = lo0 - s <= x[i] <= hi0 + s and lo1 - s <= y[i] <= hi1 + s
        if inxy:
            out.append(z[i] - r[i])
            out.append(z[i] + r[i])
        for X in (lo0, hi0):
            d = x[i] - X
            if abs(d) < r[i] and lo1 - s <= y[i] <= hi1 + s:
                q = math.sqrt(r[i] * r[i] - d * d)
                out.append(z[i] - q)
                out.append(z[i] + q)
        for Y in (lo1, hi1):
            d = y[i] - Y
            if abs(d) < r[i] and lo0 - s <= x[i] <= hi0 + s:
                q = math.sqrt(r[i] * r[i] - d * d)
                out.append(z[i] - q)
                out.append(z[i] + q)
        for X in (lo0, hi0):
            for Y in (lo1, hi1):
                d2 = (x[i] - X) ** 2 + (y[i] - Y) ** 2
                if d2 < r[i] * r[i]:
                    q = math.sqrt(r[i] * r[i] - d2)
                    out.append(z[i] - q)
                    out.append(z[i] + q)
    _pair_events(x, y, z, r, out, int(0), lo0, hi0, lo1, hi1, zlo, zhi)
    return np.array(out)


@njit(cache=True)
def _events_cyl(x, y, z, r, ax, ay, R, zlo, zhi):
    out = [zlo, zhi]
    n = r.shape[0]
    for i in range(n):
        s = math.hypot(x[i] - ax, y[i] - ay)
        if s <= R * (1 + 1e-9):
            out.append(z[i] - r[i])
            out.append(z[i] + r[i])
        for g in (abs(s - R), s + R):
            if g < r[i]:
                q = math.sqrt(r[i] * r[i] - g * g)
                out.append(z[i] - q)
                out.append(z[i] + q)
    _pair_events(x, y, z, r, out, int(1), ax, ay, R, 0.0, zlo, zhi)
    return np.array(out)


@njit(cache=True, parallel=True)
def _slice_areas(x, y, z, r, zs, px, py, disk_mode, R, rmax):
    """Exact union area of the sphere cross-sections at each height zs (x, y local, z sorted)."""
    S = zs.shape[0]
    out = np.empty(S)
    for s in prange(S):
        zz = zs[s]
        a = np.searchsorted(z, zz - rmax)
        b = np.searchsorted(z, zz + rmax, side="right")
        cnt = 0
        for i in range(a, b):
            if abs(zz - z[i]) < r[i]:
                cnt += 1
        lx = np.empty(cnt)
        ly = np.empty(cnt)
        lr = np.empty(cnt)
        cnt = 0
        for i in range(a, b):
            dz = zz - z[i]
            if abs(dz) < r[i]:
                lx[cnt] = x[i]
                ly[cnt] = y[i]
                lr[cnt] = math.sqrt(r[i] * r[i] - dz * dz)
                cnt += 1
        ok = np.ones(cnt, np.bool_)
        for i in range(cnt):
            if not lr[i] > 0.0:
                ok[i] = False
        out[s] = _union_area_core(lx[ok], ly[ok], lr[ok], px, py, disk_mode, 0.0, 0.0, R)
    return out


def _integrate_z(evaluate, breaks, tol_abs, max_rounds=40):
    """Adaptive G3/K7 over the pieces between sorted breakpoints; returns (integral, error estimate)."""
    a = breaks[:-1]
    b = breaks[1:]
    keep = b > a
    a, b = a[keep], b[keep]
    L = float(b.sum() - a.sum()) if a.size else 0.0
    total = 0.0
    err_total = 0.0
    for rnd in range(max_rounds):
        if a.size == 0:
            break
        mid = 0.5 * (a + b)
        half = 0.5 * (b - a)
        nodes = mid[:, None] + half[:, None] * _XK[None, :]
        f = evaluate(np.ascontiguousarray(nodes.ravel())).reshape(nodes.shape)
        K = half * (f @ _WK)
        Gs = half * (f @ _WG)
        err = np.abs(K - Gs)
        local = tol_abs * (b - a) / L
        done = (err <= local) | (rnd == max_rounds - 1) | (half <= 1e-14 * max(abs(mid).max(), L))
        total += float(K[done].sum())
        err_total += float(err[done].sum())
        a, b = a[~done], b[~done]
        if a.size:
            m = 0.5 * (a + b)
            a, b = np.concatenate([a, m]), np.concatenate([m, b])
    return total, err_total


def _prep_spheres(c, r, lo, hi, shift):
    sel = _prefilter_bbox(c, r, lo, hi)
    c = c[sel]
    r = r[sel]
    order = np.argsort(c[:, 2], kind="stable")
    c = c[order]
    r = r[order]
    x = np.ascontiguousarray(c[:, 0] - shift[0])
    y = np.ascontiguousarray(c[:, 1] - shift[1])
    z = np.ascontiguousarray(c[:, 2])
    return x, y, z, np.ascontiguousarray(r)


def _clean_breaks(ev, zlo, zhi):
    ev = np.unique(np.clip(ev, zlo, zhi))
    if ev.size > 1:
        keep = np.concatenate([[True], np.diff(ev) > 1e-13 * (zhi - zlo)])
        ev = ev[keep]
        ev[-1] = zhi
    return ev


def _initial_breaks(z, r, zlo, zhi, breakpoints):
    require(breakpoints in ("uniform", "events"), f"breakpoints={breakpoints!r} is unknown: give 'uniform' or 'events'")
    M = int(min(max(32, math.ceil(4.0 * (zhi - zlo) / float(np.mean(r)))), 4096))
    return np.linspace(zlo, zhi, M + 1)


def sphere_union_volume_in_box(centers, radii, lo, hi, rel_tol=1e-3, breakpoints="uniform"):
    """Volume (m³) of (union of spheres) ∩ box [lo, hi] and an error estimate (m³).

    V = ∫ A(z) dz with A(z) exact (Green's theorem on the disk union in the rectangle),
    adaptive Gauss–Kronrod (G3/K7) from a uniform partition of ~r/4 slabs. The returned
    error is Σ|K7 − G3| (in tests 3–30× the true error of the K7 value returned); it is
    driven below ``rel_tol/4 × box volume`` so the porosity is good to ``rel_tol``.
    ``breakpoints="events"`` also splits at every breakpoint of A(z) (sphere poles,
    sphere–sphere intersection-circle and sphere–face z-extremes): slower, but A(z)
    is analytic inside each piece, for reference values to ~1e-10.
    """
    c, r = _as_disks(centers, radii, 3)
    lo, hi = _check_box(lo, hi, 3)
    require(0 < float(rel_tol) < 1, f"rel_tol {rel_tol} is not in (0, 1): give e.g. 1e-3")
    box = float(np.prod(hi - lo))
    sh = 0.5 * (lo[:2] + hi[:2])
    x, y, z, r = _prep_spheres(c, r, lo, hi, sh)
    if r.size == 0:
        return 0.0, 0.0
    l0, h0 = lo[:2] - sh, hi[:2] - sh
    px = np.array([l0[0], h0[0], h0[0], l0[0]])
    py = np.array([l0[1], l0[1], h0[1], h0[1]])
    ev = _initial_breaks(z, r, lo[2], hi[2], breakpoints)
    if breakpoints == "events":
        ev = _clean_breaks(np.concatenate([ev, _events_box(x, y, z, r, l0[0], h0[0], l0[1], h0[1], lo[2], hi[2])]),
                           lo[2], hi[2])
    rmax = float(r.max())
    V, E = _integrate_z(lambda zs: _slice_areas(x, y, z, r, zs, px, py, False, 0.0, rmax), ev,
                        0.25 * float(rel_tol) * box)
    return min(max(V, 0.0), box), E


def sphere_union_volume_in_cylinder(centers, radii, center_xy, radius, zlo, zhi, rel_tol=1e-3, breakpoints="uniform"):
    """Volume (m³) of (union of spheres) ∩ vertical cylinder and an error estimate (m³).

    Same method as :func:`sphere_union_volume_in_box`; the cross-section is the disk
    union clipped to the cylinder's circle, exact by Green's theorem (clip-circle arcs).
    """
    c, r = _as_disks(centers, radii, 3)
    C = np.asarray(center_xy, dtype=np.float64).reshape(-1)
    require(C.shape == (2,) and bool(np.all(np.isfinite(C))), f"center_xy has shape {C.shape}: give 2 finite coordinates")
    R = float(radius)
    require(R > 0 and math.isfinite(R), f"cylinder radius {radius} m is not positive: give radius > 0")
    zlo, zhi = float(zlo), float(zhi)
    require(zhi > zlo, f"cylinder zlo={zlo} zhi={zhi} is empty: give zhi > zlo")
    require(0 < float(rel_tol) < 1, f"rel_tol {rel_tol} is not in (0, 1): give e.g. 1e-3")
    vol = math.pi * R * R * (zhi - zlo)
    lo = np.array([C[0] - R, C[1] - R, zlo])
    hi = np.array([C[0] + R, C[1] + R, zhi])
    x, y, z, r = _prep_spheres(c, r, lo, hi, C)
    if r.size == 0:
        return 0.0, 0.0
    ev = _initial_breaks(z, r, zlo, zhi, breakpoints)
    if breakpoints == "events":
        ev = _clean_breaks(np.concatenate([ev, _events_cyl(x, y, z, r, 0.0, 0.0, R, zlo, zhi)]), zlo, zhi)
    rmax = float(r.max())
    e = np.empty(0)
    V, E = _integrate_z(lambda zs: _slice_areas(x, y, z, r, zs, e, e, True, R, rmax), ev,
                        0.25 * float(rel_tol) * vol)
    return min(max(V, 0.0), vol), E


def porosity_3d_box(centers, radii, lo, hi, rel_tol=1e-3) -> float:
    """Porosity of the box [lo, hi]: 1 − (union volume)/(box volume), good to ``rel_tol``."""
    lo_, hi_ = _check_box(lo, hi, 3)
    V, _ = sphere_union_volume_in_box(centers, radii, lo_, hi_, rel_tol)
    return 1.0 - V / float(np.prod(hi_ - lo_))


def porosity_3d_cylinder(centers, radii, center_xy, radius, zlo, zhi, rel_tol=1e-3) -> float:
    """Porosity of a vertical cylinder: 1 − (union volume)/(π R² H), good to ``rel_tol``."""
    V, _ = sphere_union_volume_in_cylinder(centers, radii, center_xy, radius, zlo, zhi, rel_tol)
    return 1.0 - V / (math.pi * float(radius) ** 2 * (float(zhi) - float(zlo)))


# --------------------------------------------------------------------------------------
# Tetrahedra: per-tetrahedron adaptive slicing (cross-sections are triangles/quads)
# --------------------------------------------------------------------------------------
_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]], dtype=np.int64)


@njit(cache=True)
def _build_grid3(x, y, z, x0, y0, z0, h, gx, gy, gz):
    n = x.shape[0]
    cell = np.empty(n, np.int64)
    start = np.zeros(gx * gy * gz + 1, np.int64)
    for i in range(n):
        ix = min(max(int((x[i] - x0) / h), 0), gx - 1)
        iy = min(max(int((y[i] - y0) / h), 0), gy - 1)
        iz = min(max(int((z[i] - z0) / h), 0), gz - 1)
        cell[i] = (ix * gy + iy) * gz + iz
        start[cell[i] + 1] += 1
    for c in range(gx * gy * gz):
        start[c + 1] += start[c]
    items = np.empty(n, np.int64)
    fill = start[:-1].copy()
    for i in range(n):
        items[fill[cell[i]]] = i
        fill[cell[i]] += 1
    return start, items


@njit(cache=True)
def _tet_slice_area(V, edges, cx, cy, cz, cr, zz, wq, wf, wi):
    """Exact union area of the sphere cross-sections inside the tetrahedron's cross-section at zz.

    wq: float scratch of >= 24 + 3n entries; wf, wi: workspace of _union_area_ws for (n, 4).
    """
    n = cr.shape[0]
    qx = wq[0:4]
    qy = wq[4:8]
    ang = wq[8:12]
    px = wq[12:16]
    py = wq[16:20]
    lx = wq[24:24 + n]
    ly = wq[24 + n:24 + 2 * n]
    lr = wq[24 + 2 * n:24 + 3 * n]
    m = 0
    for e in range(6):
        i = edges[e, 0]
        j = edges[e, 1]
        zi = V[i, 2]
        zj = V[j, 2]
        if (zi - zz) * (zj - zz) < 0.0 and m < 4:
            t = (zz - zi) / (zj - zi)
            qx[m] = V[i, 0] + t * (V[j, 0] - V[i, 0])
            qy[m] = V[i, 1] + t * (V[j, 1] - V[i, 1])
            m += 1
    if m < 3:
        return 0.0
    ox = 0.0
    oy = 0.0
    for k in range(m):
        ox += qx[k]
        oy += qy[k]
    ox /= m
    oy /= m
    for k in range(m):
        ang[k] = math.atan2(qy[k] - oy, qx[k] - ox)
        px[k] = qx[k] - ox
        py[k] = qy[k] - oy
    # order the (3 or 4) vertices counter-clockwise
    for k in range(1, m):
        a = ang[k]
        bx = px[k]
        by = py[k]
        q = k - 1
        while q >= 0 and ang[q] > a:
            ang[q + 1] = ang[q]
            px[q + 1] = px[q]
            py[q + 1] = py[q]
            q -= 1
        ang[q + 1] = a
        px[q + 1] = bx
        py[q + 1] = by
    cnt = 0
    for i in range(n):
        dz = zz - cz[i]
        if abs(dz) < cr[i]:
            rr = math.sqrt(cr[i] * cr[i] - dz * dz)
            if rr > 0.0:
                lx[cnt] = cx[i] - ox
                ly[cnt] = cy[i] - oy
                lr[cnt] = rr
                cnt += 1
    return _union_area_ws(lx[:cnt], ly[:cnt], lr[:cnt], px[:m], py[:m], bool(False), 0.0, 0.0, 0.0, wf, wi)


@njit(cache=True)
def _tet_events(V, fn, fo, ox, oy, oz, cx, cy, cz, cr, edges, zv, mask):
    """Sorted breakpoints of A(z) inside a tetrahedron (local coordinates, V already shifted).

    Vertex heights; poles of spheres inside; z-extremes of sphere–face circles inside the
    face; sphere–edge crossings; z-extremes of sphere–sphere intersection circles inside.
    """
    n = cr.shape[0]
    L = zv[3] - zv[0]
    size = 0.0
    for k in range(4):
        for d in range(3):
            size = max(size, abs(V[k, d]))
    tl = 1e-9 * size
    fol = np.empty(4)
    for f in range(4):
        fol[f] = fo[f] - (fn[f, 0] * ox + fn[f, 1] * oy + fn[f, 2] * oz)
    out = np.empty(4 + 2 * n + 8 * n + 12 * n + n * (n - 1) + 2)
    m = 0
    for k in range(4):
        out[m] = zv[k]
        m += 1
    for i in range(n):
        for sg in (-1.0, 1.0):
            if not (mask & 1):
                break
            pz = cz[i] + sg * cr[i]
            ok = True
            for f in range(4):
                if fn[f, 0] * cx[i] + fn[f, 1] * cy[i] + fn[f, 2] * pz - fol[f] < -tl:
                    ok = False
                    break
            if ok:
                out[m] = pz
                m += 1
        for f in range(4):
            if not (mask & 2):
                break
            s = fn[f, 0] * cx[i] + fn[f, 1] * cy[i] + fn[f, 2] * cz[i] - fol[f]
            if abs(s) >= cr[i]:
                continue
            nz = fn[f, 2]
            wl = math.sqrt(max(1.0 - nz * nz, 0.0))
            if wl < 1e-9:
                continue
            rho = math.sqrt(cr[i] * cr[i] - s * s)
            bx = cx[i] - s * fn[f, 0]
            by = cy[i] - s * fn[f, 1]
            bz = cz[i] - s * fn[f, 2]
            wx = -nz * fn[f, 0] / wl
            wy = -nz * fn[f, 1] / wl
            wz = (1.0 - nz * nz) / wl
            for sg in (-1.0, 1.0):
                px_ = bx + sg * rho * wx
                py_ = by + sg * rho * wy
                pz_ = bz + sg * rho * wz
                ok = True
                for g in range(4):
                    if g != f and fn[g, 0] * px_ + fn[g, 1] * py_ + fn[g, 2] * pz_ - fol[g] < -tl:
                        ok = False
                        break
                if ok:
                    out[m] = pz_
                    m += 1
        for e in range(6):
            if not (mask & 4):
                break
            a = edges[e, 0]
            b = edges[e, 1]
            ex = V[b, 0] - V[a, 0]
            ey = V[b, 1] - V[a, 1]
            ez = V[b, 2] - V[a, 2]
            fx = V[a, 0] - cx[i]
            fy = V[a, 1] - cy[i]
            fz = V[a, 2] - cz[i]
            A = ex * ex + ey * ey + ez * ez
            B = ex * fx + ey * fy + ez * fz
            C = fx * fx + fy * fy + fz * fz - cr[i] * cr[i]
            disc = B * B - A * C
            if disc <= 0.0 or A <= 0.0:
                continue
            sq = math.sqrt(disc)
            for t in ((-B - sq) / A, (-B + sq) / A):
                if 0.0 <= t <= 1.0:
                    out[m] = V[a, 2] + t * ez
                    m += 1
    for i in range(n):
        if not (mask & 8):
            break
        for j in range(i + 1, n):
            dx = cx[j] - cx[i]
            dy = cy[j] - cy[i]
            dz = cz[j] - cz[i]
            D = math.sqrt(dx * dx + dy * dy + dz * dz)
            if D >= cr[i] + cr[j] or D <= abs(cr[i] - cr[j]):
                continue
            nx_ = dx / D
            ny_ = dy / D
            nz_ = dz / D
            aa = (D * D + cr[i] * cr[i] - cr[j] * cr[j]) / (2.0 * D)
            hh = math.sqrt(max(cr[i] * cr[i] - aa * aa, 0.0))
            wl = math.sqrt(max(1.0 - nz_ * nz_, 0.0))
            if wl < 1e-9:
                out[m] = cz[i] + aa * nz_
                m += 1
                continue
            for sg in (-1.0, 1.0):
                px_ = cx[i] + aa * nx_ + sg * hh * (-nz_ * nx_ / wl)
                py_ = cy[i] + aa * ny_ + sg * hh * (-nz_ * ny_ / wl)
                pz_ = cz[i] + aa * nz_ + sg * hh * wl
                ok = True
                for g in range(4):
                    if fn[g, 0] * px_ + fn[g, 1] * py_ + fn[g, 2] * pz_ - fol[g] < -tl:
                        ok = False
                        break
                if ok:
                    out[m] = pz_
                    m += 1
    ev = np.sort(out[:m])
    res = np.empty(m)
    q = 0
    for k in range(m):
        v = min(max(ev[k], zv[0]), zv[3])
        if q == 0 or v - res[q - 1] > 1e-12 * L:
            res[q] = v
            q += 1
    res[q - 1] = zv[3]
    return res[:q]


@njit(cache=True, parallel=True)
def _tets_kernel(x, y, z, r, TV, x0, y0, z0, h, gx, gy, gz, start, items, rmax, rel_tol, hpiece, XK, WK, WG, edges,
                 use_events):
    P = TV.shape[0]
    out = np.zeros(P)
    errs = np.zeros(P)
    nev = np.zeros(P, np.int64)
    for p in prange(P):
        V = TV[p].copy()
        ux, uy, uz = V[1, 0] - V[0, 0], V[1, 1] - V[0, 1], V[1, 2] - V[0, 2]
        vx, vy, vz = V[2, 0] - V[0, 0], V[2, 1] - V[0, 1], V[2, 2] - V[0, 2]
        wx, wy, wz = V[3, 0] - V[0, 0], V[3, 1] - V[0, 1], V[3, 2] - V[0, 2]
        vol = abs(ux * (vy * wz - vz * wy) - uy * (vx * wz - vz * wx) + uz * (vx * wy - vy * wx)) / 6.0
        if vol == 0.0:
            continue
        b0 = np.empty(3)
        b1 = np.empty(3)
        for d in range(3):
            b0[d] = min(min(V[0, d], V[1, d]), min(V[2, d], V[3, d]))
            b1[d] = max(max(V[0, d], V[1, d]), max(V[2, d], V[3, d]))
        # inward unit normals fn and offsets fo of the four faces (face f opposite vertex f)
        fn = np.empty((4, 3))
        fo = np.empty(4)
        for f in range(4):
            i0 = (f + 1) % 4
            i1 = (f + 2) % 4
            i2 = (f + 3) % 4
            e1x, e1y, e1z = V[i1, 0] - V[i0, 0], V[i1, 1] - V[i0, 1], V[i1, 2] - V[i0, 2]
            e2x, e2y, e2z = V[i2, 0] - V[i0, 0], V[i2, 1] - V[i0, 1], V[i2, 2] - V[i0, 2]
            nx_ = e1y * e2z - e1z * e2y
            ny_ = e1z * e2x - e1x * e2z
            nz_ = e1x * e2y - e1y * e2x
            nl = math.sqrt(nx_ * nx_ + ny_ * ny_ + nz_ * nz_)
            nx_ /= nl
            ny_ /= nl
            nz_ /= nl
            o_ = nx_ * V[i0, 0] + ny_ * V[i0, 1] + nz_ * V[i0, 2]
            if nx_ * V[f, 0] + ny_ * V[f, 1] + nz_ * V[f, 2] < o_:
                nx_, ny_, nz_, o_ = -nx_, -ny_, -nz_, -o_
            fn[f, 0] = nx_
            fn[f, 1] = ny_
            fn[f, 2] = nz_
            fo[f] = o_
        ix0 = max(int((b0[0] - rmax - x0) / h), 0)
        ix1 = min(int((b1[0] + rmax - x0) / h), gx - 1)
        iy0 = max(int((b0[1] - rmax - y0) / h), 0)
        iy1 = min(int((b1[1] + rmax - y0) / h), gy - 1)
        iz0 = max(int((b0[2] - rmax - z0) / h), 0)
        iz1 = min(int((b1[2] + rmax - z0) / h), gz - 1)
        cnt = 0
        for pas in range(2):
            if pas == 1:
                sel = np.empty(cnt, np.int64)
                cnt = 0
            for ix in range(ix0, ix1 + 1):
                for iy in range(iy0, iy1 + 1):
                    for iz in range(iz0, iz1 + 1):
                        c = (ix * gy + iy) * gz + iz
                        for q in range(start[c], start[c + 1]):
                            i = items[q]
                            if (x[i] + r[i] > b0[0] and x[i] - r[i] < b1[0] and y[i] + r[i] > b0[1]
                                    and y[i] - r[i] < b1[1] and z[i] + r[i] > b0[2] and z[i] - r[i] < b1[2]):
                                # separating face planes: the sphere must reach inside all four
                                outside = False
                                for f in range(4):
                                    s = fn[f, 0] * x[i] + fn[f, 1] * y[i] + fn[f, 2] * z[i] - fo[f]
                                    if s <= -r[i]:
                                        outside = True
                                        break
                                if outside:
                                    continue
                                if pas == 1:
                                    sel[cnt] = i
                                cnt += 1
            if cnt == 0:
                break
        if cnt == 0:
            continue
        sel.sort()
        # local coordinates (origin at the centroid) for accuracy
        ox = 0.25 * (V[0, 0] + V[1, 0] + V[2, 0] + V[3, 0])
        oy = 0.25 * (V[0, 1] + V[1, 1] + V[2, 1] + V[3, 1])
        oz = 0.25 * (V[0, 2] + V[1, 2] + V[2, 2] + V[3, 2])
        for k in range(4):
            V[k, 0] -= ox
            V[k, 1] -= oy
            V[k, 2] -= oz
        cx = x[sel] - ox
        cy = y[sel] - oy
        cz = z[sel] - oz
        cr = r[sel]
        zv = np.sort(V[:, 2])
        L = zv[3] - zv[0]
        tol = rel_tol * vol
        # breakpoints of A(z): vertex heights and (if use_events) the events located in the tetrahedron
        if use_events > 0:
            ev = _tet_events(V, fn, fo, ox, oy, oz, cx, cy, cz, cr, edges, zv, use_events)
        else:
            ev = zv.copy()
        # pieces between breakpoints, each cut to length <= hpiece
        sa = np.empty(4096)
        sb = np.empty(4096)
        sd = np.empty(4096, np.int64)
        top = 0
        for k in range(ev.shape[0] - 1):
            a = ev[k]
            b = ev[k + 1]
            if b - a <= 1e-12 * L:
                continue
            npc = min(max(int(math.ceil((b - a) / hpiece)), 1), 64)
            if top + npc >= 2048:
                npc = 1
            for q in range(npc):
                sa[top] = a + (b - a) * q / npc
                sb[top] = a + (b - a) * (q + 1) / npc
                sd[top] = 0
                top += 1
        nwf, nwi = _ws_size(cr.shape[0], int(4))  # int(): see _NOT_LITERAL
        wf = np.empty(nwf)
        wi = np.empty(nwi, np.int64)
        wq = np.empty(24 + 3 * cr.shape[0])
        tot = 0.0
        etot = 0.0
        while top > 0:
            top -= 1
            a = sa[top]
            b = sb[top]
            dep = sd[top]
            mid = 0.5 * (a + b)
            half = 0.5 * (b - a)
            K = 0.0
            Gs = 0.0
            for k in range(7):
                f = _tet_slice_area(V, edges, cx, cy, cz, cr, mid + half * XK[k], wq, wf, wi)
                K += WK[k] * f
                Gs += WG[k] * f
            K *= half
            Gs *= half
            nev[p] += 7
            err = abs(K - Gs)
            if err <= tol * (b - a) / L or dep >= 30 or top + 2 >= 4096:
                tot += K
                etot += err
            else:
                sa[top] = a
                sb[top] = mid
                sd[top] = dep + 1
                sa[top + 1] = mid
                sb[top + 1] = b
                sd[top + 1] = dep + 1
                top += 2
        out[p] = min(max(tot, 0.0), vol)
        errs[p] = etot
    return out, errs, nev


def sphere_union_volume_in_tetrahedra(centers, radii, tets, vertices=None, rel_tol=1e-3, return_error=False):
    """Solid volume (m³) of the sphere union inside each tetrahedron, shape (P,).

    ``tets`` is (P, 4) int indices into ``centers`` (Delaunay pore domains; or into
    ``vertices`` when given) or (P, 4, 3) vertex coordinates. Per tetrahedron, V = ∫ A(z) dz
    with A(z) the exact union area in the triangular/quadrilateral cross-section. A(z) is
    split at all its breakpoints located in the tetrahedron (vertex heights, sphere poles,
    sphere–face circle extremes, sphere–edge crossings, sphere–sphere intersection-circle
    extremes), then adaptive G3/K7 drives Σ|K7 − G3| ≤ ``rel_tol`` × (tetrahedron volume). ``return_error=True`` also
    returns those per-tetrahedron error estimates. Volumes are additive over a
    tetrahedralisation.
    """
    c, r = _as_disks(centers, radii, 3)
    require(0 < float(rel_tol) < 1, f"rel_tol {rel_tol} is not in (0, 1): give e.g. 1e-4")
    T = np.asarray(tets)
    if T.ndim == 2:
        require(T.shape[1] == 4 and np.issubdtype(T.dtype, np.integer),
                f"tets has shape {T.shape} dtype {T.dtype}: give (P, 4) int indices or (P, 4, 3) vertices")
        pts = c if vertices is None else np.asarray(vertices, dtype=np.float64)
        require(pts.ndim == 2 and pts.shape[1] == 3, f"vertices has shape {pts.shape}: give an (M, 3) array")
        if T.size:
            bad = int(T.max()) if T.max() >= pts.shape[0] else int(T.min())
            require(int(T.min()) >= 0 and int(T.max()) < pts.shape[0],
                    f"tetrahedron index {bad} out of range: give indices in [0, {pts.shape[0]})")
        TV = pts[T]
    else:
        require(T.ndim == 3 and T.shape[1:] == (4, 3), f"tets has shape {T.shape}: give (P, 4) int indices or (P, 4, 3) vertices")
        TV = T.astype(np.float64)
    TV = np.ascontiguousarray(TV, dtype=np.float64)
    require(bool(np.all(np.isfinite(TV))), "tetrahedron vertices contain NaN or inf: give finite coordinates")
    P = TV.shape[0]
    if P == 0 or c.shape[0] == 0:
        z0 = np.zeros(P)
        return (z0, z0.copy()) if return_error else z0
    lo = np.minimum(c.min(axis=0), TV.reshape(-1, 3).min(axis=0))
    hi = np.maximum(c.max(axis=0), TV.reshape(-1, 3).max(axis=0))
    h = max(2.0 * float(np.mean(r)), 1e-300)
    span = hi - lo
    ncell = float(np.prod(np.maximum(np.ceil(span / h), 1)))
    if ncell > 4 * c.shape[0] + 64:
        h *= (ncell / (4 * c.shape[0] + 64)) ** (1 / 3)
    g = np.maximum((span / h).astype(np.int64) + 1, 1)
    x, y, z = (np.ascontiguousarray(c[:, k]) for k in range(3))
    start, items = _build_grid3(x, y, z, lo[0], lo[1], lo[2], h, int(g[0]), int(g[1]), int(g[2]))
    vol, err, _ = _tets_kernel(x, y, z, r, TV, lo[0], lo[1], lo[2], h, int(g[0]), int(g[1]), int(g[2]), start, items,
                            float(r.max()), float(rel_tol), 0.5 * float(np.mean(r)), _XK, _WK, _WG, _EDGES, 15)
    return (vol, err) if return_error else vol
