"""Numba kernels of pack generation (units of the mean radius): random sequential addition on a cell
grid, the generation contact law (linear repulsive springs, grain-grain and grain-wall), FIRE
energy minimisation, the largest wall overlap and the overlapping pairs."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from chemcompact_core.cells import cell_index

from ..neighbors import build_pairs_serial as _build_pairs

__all__ = ["rsa_place", "spring_forces", "wall_overlap", "fire_relax", "contact_stats"]


@njit(cache=True)
def rsa_place(radii, lo, hi, is_cyl, cxy, R, cand, pos, state, head, nxt, glo, h, ncell, max_attempts):
    """Place grains ``state[0]..`` using trial points ``cand[state[1]:]`` (uniform in [0,1)^dim).

    ``state`` = [next grain, next candidate, attempts on this grain]. Returns 0 when the
    candidates ran out (call again with fresh ones), 1 when all grains are placed, 2 when a
    grain failed ``max_attempts`` times.
    """
    n, dim = pos.shape
    k, ic, att = state[0], state[1], state[2]
    x = np.empty(dim)
    cc = np.zeros(3, np.int64)
    while k < n:
        if ic >= cand.shape[0]:
            state[0], state[1], state[2] = k, ic, att
            return 0
        r = radii[k]
        ok = True
        if is_cyl:
            rr = R - r
            x[0] = cxy[0] + rr * (2.0 * cand[ic, 0] - 1.0)
            x[1] = cxy[1] + rr * (2.0 * cand[ic, 1] - 1.0)
            dx0 = x[0] - cxy[0]
            dx1 = x[1] - cxy[1]
            if dx0 * dx0 + dx1 * dx1 > rr * rr:
                ok = False
            x[2] = lo[2] + r + (hi[2] - lo[2] - 2 * r) * cand[ic, 2]
        else:
            for a in range(dim):
                x[a] = lo[a] + r + (hi[a] - lo[a] - 2 * r) * cand[ic, a]
        ic += 1
        if ok:
            # cell coordinates of the trial point
            for a in range(dim):
                ia = int((x[a] - glo[a]) / h)
                if ia < 0:
                    ia = 0
                if ia >= ncell[a]:
                    ia = ncell[a] - 1
                cc[a] = ia
            z0, z1 = 0, 0
            if dim == 3:
                z0, z1 = -1, 1
            for ox in range(-1, 2):
                if not ok:
                    break
                ix = cc[0] + ox
                if ix < 0 or ix >= ncell[0]:
                    continue
                for oy in range(-1, 2):
                    if not ok:
                        break
                    iy = cc[1] + oy
                    if iy < 0 or iy >= ncell[1]:
                        continue
                    for oz in range(z0, z1 + 1):
                        c = ix * ncell[1] + iy
                        if dim == 3:
                            iz = cc[2] + oz
                            if iz < 0 or iz >= ncell[2]:
                                continue
                            c = c * ncell[2] + iz
                        j = head[c]
                        while j >= 0:
                            d2 = 0.0
                            for a in range(dim):
                                t = x[a] - pos[j, a]
                                d2 += t * t
                            s = r + radii[j]
                            if d2 < s * s:
                                ok = False
                                break
                            j = nxt[j]
                        if not ok:
                            break
        if ok:
            for a in range(dim):
                pos[k, a] = x[a]
            c = cell_index(x, glo, h, ncell)
            nxt[k] = head[c]
            head[c] = k
            k += 1
            att = 0
        else:
            att += 1
            if att >= max_attempts:
                state[0], state[1], state[2] = k, ic, att
                return 2
    state[0], state[1], state[2] = k, ic, att
    return 1


@njit(cache=True)
def spring_forces(pos, radii, pi, pj, lo, hi, is_cyl, cxy, R, kw, F):
    """Linear repulsive springs: k = 1 grain-grain, ``kw`` grain-wall. Returns
    (number of grain contacts, sum of grain contact forces, max relative overlap)."""
    n, dim = pos.shape
    F[:] = 0.0
    nc = 0
    fsum = 0.0
    omax = 0.0
    for c in range(pi.size):
        i, j = pi[c], pj[c]
        d2 = 0.0
        for a in range(dim):
            t = pos[j, a] - pos[i, a]
            d2 += t * t
        s = radii[i] + radii[j]
        if d2 < s * s:
            d = math.sqrt(d2)
            ov = s - d
            if d > 0:
                for a in range(dim):
                    f = ov * (pos[j, a] - pos[i, a]) / d
                    F[i, a] -= f
                    F[j, a] += f
            nc += 1
            fsum += ov
            rel = ov / min(radii[i], radii[j])
            if rel > omax:
                omax = rel
    for i in range(n):
        r = radii[i]
        if is_cyl:
            dx = pos[i, 0] - cxy[0]
            dy = pos[i, 1] - cxy[1]
            rho = math.sqrt(dx * dx + dy * dy)
            ov = rho + r - R
            if ov > 0 and rho > 0:
                F[i, 0] -= kw * ov * dx / rho
                F[i, 1] -= kw * ov * dy / rho
            a0 = 2
        else:
            a0 = 0
        for a in range(a0, dim):
            ov = r - (pos[i, a] - lo[a])
            if ov > 0:
                F[i, a] += kw * ov
            ov = r - (hi[a] - pos[i, a])
            if ov > 0:
                F[i, a] -= kw * ov
    return nc, fsum, omax


@njit(cache=True)
def wall_overlap(pos, radii, lo, hi, is_cyl, cxy, R):
    """(largest grain-wall overlap / the grain's radius, that grain); (0, -1) if none touches."""
    n, dim = pos.shape
    worst, k = 0.0, -1
    for i in range(n):
        r = radii[i]
        a0 = 0
        if is_cyl:
            dx = pos[i, 0] - cxy[0]
            dy = pos[i, 1] - cxy[1]
            ov = (math.sqrt(dx * dx + dy * dy) + r - R) / r
            if ov > worst:
                worst, k = ov, i
            a0 = 2
        for a in range(a0, dim):
            ov = max(r - (pos[i, a] - lo[a]), r - (hi[a] - pos[i, a])) / r
            if ov > worst:
                worst, k = ov, i
    return worst, k


@njit(cache=True)
def fire_relax(pos, radii, mass, lo, hi, is_cyl, cxy, R, kw, skin, ftol_abs, ftol_rel, max_iter):
    """FIRE minimisation (Bitzek et al. 2006) of the overlap energy. Returns
    (iterations, converged, contacts, sum of contact forces, max relative overlap)."""
    n, dim = pos.shape
    F = np.zeros((n, dim))
    v = np.zeros((n, dim))
    ref = pos.copy()
    pi, pj = _build_pairs(pos, radii, skin)
    nc, fsum, omax = spring_forces(pos, radii, pi, pj, lo, hi, is_cyl, cxy, R, kw, F)
    dt, dtmax = 0.05, 0.25
    alpha, alpha0 = 0.1, 0.1
    npos = 0
    it = 0
    conv = False
    half2 = 0.25 * skin * skin
    while it < max_iter:
        fmax2 = 0.0
        for i in range(n):
            f2 = 0.0
            for a in range(dim):
                f2 += F[i, a] * F[i, a]
            if f2 > fmax2:
                fmax2 = f2
        tol = ftol_abs
        if nc > 0:
            tol = max(tol, ftol_rel * fsum / nc)
        if fmax2 <= tol * tol:
            conv = True
            break
        P = 0.0
        for i in range(n):
            for a in range(dim):
                P += F[i, a] * v[i, a]
        if P > 0:
            npos += 1
            if npos > 5:
                dt = min(dt * 1.1, dtmax)
                alpha *= 0.99
        else:
            npos = 0
            dt *= 0.5
            alpha = alpha0
            for i in range(n):
                for a in range(dim):
                    pos[i, a] -= 0.5 * dt * v[i, a]
                    v[i, a] = 0.0
        vn2 = 0.0
        fn2 = 0.0
        for i in range(n):
            for a in range(dim):
                v[i, a] += dt * F[i, a] / mass[i]
                vn2 += v[i, a] * v[i, a]
                fn2 += F[i, a] * F[i, a]
        if fn2 > 0:
            sc = alpha * math.sqrt(vn2 / fn2)
            for i in range(n):
                for a in range(dim):
                    v[i, a] = (1 - alpha) * v[i, a] + sc * F[i, a]
        dmax2 = 0.0
        for i in range(n):
            d2 = 0.0
            for a in range(dim):
                pos[i, a] += dt * v[i, a]
                t = pos[i, a] - ref[i, a]
                d2 += t * t
            if d2 > dmax2:
                dmax2 = d2
        if dmax2 > half2:
            pi, pj = _build_pairs(pos, radii, skin)
            ref[:, :] = pos
        nc, fsum, omax = spring_forces(pos, radii, pi, pj, lo, hi, is_cyl, cxy, R, kw, F)
        it += 1
    return it, conv, nc, fsum, omax


@njit(cache=True)
def contact_stats(pos, radii, skin):
    """(contact pairs (C, 2), relative overlaps) of grains that overlap."""
    pi, pj = _build_pairs(pos, radii, skin)
    n, dim = pos.shape
    keep = np.zeros(pi.size, np.bool_)
    rel = np.zeros(pi.size)
    for c in range(pi.size):
        i, j = pi[c], pj[c]
        d2 = 0.0
        for a in range(dim):
            t = pos[j, a] - pos[i, a]
            d2 += t * t
        s = radii[i] + radii[j]
        if d2 < s * s:
            keep[c] = True
            rel[c] = (s - math.sqrt(d2)) / min(radii[i], radii[j])
    out = np.empty((keep.sum(), 2), np.int64)
    ov = np.empty(keep.sum())
    m = 0
    for c in range(pi.size):
        if keep[c]:
            out[m, 0] = pi[c]
            out[m, 1] = pj[c]
            ov[m] = rel[c]
            m += 1
    return out, ov
