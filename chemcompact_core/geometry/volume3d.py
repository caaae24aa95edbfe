"""Sphere-union volume inside a box or a vertical cylinder, by quadrature of exact cross-sections.

``V = ∫ A(z) dz`` where the cross-section ``A(z)`` is a union of disks of radius
``sqrt(r² - (z - z_c)²)`` clipped to the region's cross-section, exact by the 2-D kernel
(:mod:`.union2d`). Each piece is integrated with a 3-point Gauss rule and its 7-point Kronrod
extension; ``|K7 - G3|`` is the (pessimistic) error estimate and pieces are bisected until it meets
the tolerance. Also the two-sphere lens volume.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from chemcompact_core.errors import require

from .checks import as_disks, check_box, prefilter_bbox
from .lens import lens_volume  # noqa: F401  (re-exported: the 3-D lens lives in .lens)
from .union2d import union_area

__all__ = ["XK", "WK", "WG", "sphere_union_volume_in_box", "sphere_union_volume_in_cylinder",
           "porosity_3d_box", "porosity_3d_cylinder"]

# Gauss 3-point rule embedded in its 7-point Kronrod extension on [-1, 1].
XK = np.array([-0.960491268708020283423507092629080, -0.774596669241483377035853079956480,
               -0.434243749346802558002071502844628, 0.0,
               0.434243749346802558002071502844628, 0.774596669241483377035853079956480,
               0.960491268708020283423507092629080])
WK = np.array([0.104656226026467265193823857192073, 0.268488089868333440728569280666710,
               0.401397414775962222905051818618432, 0.450916538658474142345110087045571,
               0.401397414775962222905051818618432, 0.268488089868333440728569280666710,
               0.104656226026467265193823857192073])
WG = np.array([0.0, 5.0 / 9.0, 0.0, 8.0 / 9.0, 0.0, 5.0 / 9.0, 0.0])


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
        out[s] = union_area(lx[ok], ly[ok], lr[ok], px, py, disk_mode, 0.0, 0.0, R)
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
        nodes = mid[:, None] + half[:, None] * XK[None, :]
        f = evaluate(np.ascontiguousarray(nodes.ravel())).reshape(nodes.shape)
        K = half * (f @ WK)
        Gs = half * (f @ WG)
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
    sel = prefilter_bbox(c, r, lo, hi)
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
    c, r = as_disks(centers, radii, 3)
    lo, hi = check_box(lo, hi, 3)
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
    c, r = as_disks(centers, radii, 3)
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
    lo_, hi_ = check_box(lo, hi, 3)
    V, _ = sphere_union_volume_in_box(centers, radii, lo_, hi_, rel_tol)
    return 1.0 - V / float(np.prod(hi_ - lo_))


def porosity_3d_cylinder(centers, radii, center_xy, radius, zlo, zhi, rel_tol=1e-3) -> float:
    """Porosity of a vertical cylinder: 1 − (union volume)/(π R² H), good to ``rel_tol``."""
    V, _ = sphere_union_volume_in_cylinder(centers, radii, center_xy, radius, zlo, zhi, rel_tol)
    return 1.0 - V / (math.pi * float(radius) ** 2 * (float(zhi) - float(zlo)))

