"""Sphere-union volume inside each tetrahedron of a tetrahedralisation (3-D pore domains).

Per tetrahedron, ``V = ∫ A(z) dz`` with ``A(z)`` the exact union area in its triangular or
quadrilateral cross-section, split at the breakpoints of ``A(z)`` located in the tetrahedron and
integrated by adaptive G3/K7 (:mod:`.volume3d`). Volumes are additive over a tetrahedralisation.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from chemcompact_core.cells import bin_points
from chemcompact_core.errors import require

from .checks import as_disks
from .union2d import union_area_ws, ws_size
from .volume3d import WG, WK, XK

__all__ = ["sphere_union_volume_in_tetrahedra"]


_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]], dtype=np.int64)


@njit(cache=True)
def _tet_slice_area(V, edges, cx, cy, cz, cr, zz, wq, wf, wi):
    """Exact union area of the sphere cross-sections inside the tetrahedron's cross-section at zz.

    wq: float scratch of >= 24 + 3n entries; wf, wi: workspace of union_area_ws for (n, 4).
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
    return union_area_ws(lx[:cnt], ly[:cnt], lr[:cnt], px[:m], py[:m], bool(False), 0.0, 0.0, 0.0, wf, wi)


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


@njit(cache=True)
def _face_planes(V):
    """Inward unit normals ``fn`` (4, 3) and offsets ``fo`` (4,) of the four faces (face f opposite vertex f)."""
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
    return fn, fo


@njit(cache=True)
def _spheres_in(x, y, z, r, b0, b1, fn, fo, x0, y0, z0, h, gx, gy, gz, start, items, rmax):
    """Sorted indices of the spheres that meet the bounding box [b0, b1] and reach inside all four
    face planes (cell grid of the centres, cells reached within ``rmax``)."""
    ix0 = max(int((b0[0] - rmax - x0) / h), 0)
    ix1 = min(int((b1[0] + rmax - x0) / h), gx - 1)
    iy0 = max(int((b0[1] - rmax - y0) / h), 0)
    iy1 = min(int((b1[1] + rmax - y0) / h), gy - 1)
    iz0 = max(int((b0[2] - rmax - z0) / h), 0)
    iz1 = min(int((b1[2] + rmax - z0) / h), gz - 1)
    cnt = 0
    sel = np.empty(0, np.int64)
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
    sel.sort()
    return sel


@njit(cache=True)
def _integrate_tet(V, edges, cx, cy, cz, cr, ev, L, tol, hpiece, XK, WK, WG):
    """Adaptive G3/K7 of the slice area over the pieces between the breakpoints ``ev`` (each cut to
    length <= hpiece). Returns (integral, Σ|K7 - G3|, number of slice evaluations)."""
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
    nwf, nwi = ws_size(cr.shape[0], int(4))  # int(): see _NOT_LITERAL in geometry/arcs.py
    wf = np.empty(nwf)
    wi = np.empty(nwi, np.int64)
    wq = np.empty(24 + 3 * cr.shape[0])
    tot = 0.0
    etot = 0.0
    nev = 0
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
        nev += 7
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
    return tot, etot, nev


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
        fn, fo = _face_planes(V)
        sel = _spheres_in(x, y, z, r, b0, b1, fn, fo, x0, y0, z0, h, gx, gy, gz, start, items, rmax)
        if sel.shape[0] == 0:
            continue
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
        tot, etot, n_eval = _integrate_tet(V, edges, cx, cy, cz, cr, ev, L, tol, hpiece, XK, WK, WG)
        nev[p] = n_eval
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
    c, r = as_disks(centers, radii, 3)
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
    start, items, _ = bin_points(c, lo, h, g)
    vol, err, _ = _tets_kernel(x, y, z, r, TV, lo[0], lo[1], lo[2], h, int(g[0]), int(g[1]), int(g[2]), start, items,
                            float(r.max()), float(rel_tol), 0.5 * float(np.mean(r)), XK, WK, WG, _EDGES, 15)
    return (vol, err) if return_error else vol
