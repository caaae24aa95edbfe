"""Contact geometry of two overlapping grains (Zheng & Elsworth 2012, Eq. 3, 8-9, 15-17).

One home for the lens and cap formulas of the pressure-solution law, as Numba kernels on plain
per-contact arrays: the contact chord / diameter d_c, area A_c and φ (Eq. 3); the overlap lens,
whose increment is the dissolved volume of a contact (:func:`creep_closure`, Eq. 8-9, 19); the cap
of a grain's surface inside a contact, which the free pore-wall surface loses (Eq. 15-17).
2-D quantities are per disk of thickness t (areas × t).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from chemcompact_core.errors import require
from chemcompact_core.geometry.lens import lens_measure
from dem.chemistry.checks import as_f64, check_dim

__all__ = ["contact_cap_areas", "contact_geometry", "creep_closure", "free_surface_area"]


@njit(cache=True)
def _half_width2(a, b, dd):
    """(h², d(h²)/d(overlap)) of two circles/spheres of radii a, b at centre distance dd: h = d_c/2."""
    if dd >= a + b:
        return 0.0, 0.0
    if dd <= abs(a - b):
        rmin = min(a, b)
        return rmin * rmin, 0.0  # one grain inside the other: full great circle (clamped)
    x = (dd * dd + a * a - b * b) / (2.0 * dd)  # centre of i to the contact plane
    return max(a * a - x * x, 0.0), x * (1.0 - (a * a - b * b) / (dd * dd))


@njit(cache=True)
def _area_dln(h2, g, dim, t):
    """Contact area (π h² in 3-D, 2 h t in 2-D) and d ln A / d(overlap) from (h², d(h²)/dδ)."""
    if dim == 3:
        return math.pi * h2, (g / h2 if h2 > 0.0 else np.inf)
    return 2.0 * math.sqrt(h2) * t, (0.5 * g / h2 if h2 > 0.0 else np.inf)


@njit(cache=True)
def _geometry_kernel(ri, rj, d, dim, t, h_out, area_out, phi_out, dlnA_out):
    """Half contact width h = d_c/2 of two overlapping circles/spheres, contact area, φ (Eq. 3)
    and d(ln A)/d(overlap) at fixed radii (for the time-step control)."""
    for k in range(ri.size):
        rmin = min(ri[k], rj[k])
        h2, g = _half_width2(ri[k], rj[k], d[k])
        h_out[k] = math.sqrt(h2)
        area_out[k], dlnA_out[k] = _area_dln(h2, g, dim, t)
        phi_out[k] = h2 / (rmin * rmin) if dim == 3 else math.sqrt(h2) / rmin


@njit(cache=True)
def _closure_kernel(V, ri, rj, d, w, dim, t, out):
    """Per contact the approach Δu with lens(d − Δu) − lens(d) = V / w (see creep_closure).
    Returns the index of a dissolving contact without contact area, or -1."""
    for k in range(V.size):
        out[k] = 0.0
        if not V[k] > 0.0:
            continue
        a, b, s0, Vw = ri[k], rj[k], d[k], V[k] / w[k]
        h2, g = _half_width2(a, b, s0)
        A, dln = _area_dln(h2, g, dim, t)
        if not A > 0.0:
            return k
        dln = dln if math.isfinite(dln) else 0.0
        u = Vw / A
        if u * dln < 1e-4:      # quadratic series: A Δu + ½ A' Δu² = V
            out[k] = 2.0 * Vw / (A + math.sqrt(A * A + 2.0 * A * dln * Vw))
            continue
        L0 = lens_measure(a, b, s0, dim, t)
        prev = np.inf
        for _ in range(30):   # Δlens convex in Δu: from the slab value Newton decreases monotonically
            q = max(s0 - u, 1e-300)
            hq, gq = _half_width2(a, b, q)
            Aq, _ = _area_dln(hq, gq, dim, t)
            step = ((lens_measure(a, b, q, dim, t) - L0) - Vw) / Aq
            u -= step
            if abs(step) <= 1e-13 * u or abs(step) >= prev:   # converged, or at the round-off of Δlens
                break
            prev = abs(step)
        out[k] = u
    return -1


def contact_geometry(r_i, r_j, d, dim: int, thickness: float = 1.0):
    """Contact chord/diameter d_c, area A_c (π d_c²/4 in 3-D, d_c·t in 2-D), φ (Eq. 3) and
    d ln A_c / dδ from radii and centre distance. Returns (d_c, area, phi, dlnA_ddelta)."""
    r_i, r_j, d = as_f64(r_i, "r_i"), as_f64(r_j, "r_j"), as_f64(d, "d")
    check_dim(dim)
    require(r_i.shape == r_j.shape == d.shape, "r_i, r_j and d differ in shape: give one entry per contact")
    require(np.all(r_i > 0) and np.all(r_j > 0), "a contact radius is not positive: give radii > 0")
    require(np.all(d > 0), "a centre distance is not positive: give distances > 0")
    require(thickness > 0, f"thickness {thickness:g} m is not positive: give t > 0")
    h = np.empty_like(d)
    area = np.empty_like(d)
    phi = np.empty_like(d)
    dln = np.empty_like(d)
    _geometry_kernel(r_i, r_j, d, int(dim), float(thickness), h, area, phi, dln)
    return 2.0 * h, area, phi, dln




def creep_closure(dissolved_volume, r_i, r_j, d, dim: int, thickness: float = 1.0, weight=None):
    """Approach Δu of each contact that removes exactly ``dissolved_volume`` (m³) of solid from the
    union of the grains (Eq. 8-9, 19 to all orders): lens(d − Δu) − lens(d) = V / w, with the lens
    area × t (2-D) or volume (3-D) at the given radii and centre distance d. ``weight`` w = 1 for
    a pair, 1/2 for a wall half-contact (d = 2 × centre-to-wall distance, the mirror pair: the
    wall cap is half the mirror lens). To first order Δu = V/(w A_c), the slab of Eq. 9; the exact
    increment is smaller by about ½ Δu d ln A_c/dδ (lens widens as it deepens). Small increments
    (Δu d ln A/dδ < 1e-4) use the quadratic series, larger ones Newton on the closed-form lens."""
    V = np.asarray(dissolved_volume, dtype=float)
    ri, rj, dd = as_f64(r_i, "r_i"), as_f64(r_j, "r_j"), as_f64(d, "d")
    w = np.ones_like(dd) if weight is None else np.asarray(weight, dtype=float)
    require(V.shape == ri.shape == rj.shape == dd.shape == w.shape,
            "dissolved_volume, r_i, r_j, d and weight differ in shape: give one entry per contact")
    check_dim(dim)
    require(thickness > 0, f"thickness {thickness:g} m is not positive: give t > 0")
    require(bool(np.all(ri > 0) and np.all(rj > 0)), "a contact radius is not positive: give radii > 0")
    require(bool(np.all(dd > 0)), "a centre distance is not positive: give distances > 0")
    out = np.zeros_like(dd)
    bad = _closure_kernel(np.ascontiguousarray(V), ri, rj, dd, np.ascontiguousarray(w), int(dim), float(thickness), out)
    require(bad < 0, "a contact dissolves without contact area: give overlapping grains")
    return out



@njit(cache=True, inline="always")
def _cap(a, b, dd, dim, t):
    """Surface of grain a (radius a) inside its contact with grain b at centre distance dd: the
    spherical cap (3-D) or the arc inside the lens × t (2-D); 0 when apart."""
    if dd >= a + b:
        return 0.0
    x = (dd * dd + a * a - b * b) / (2.0 * dd)  # centre of grain a to the contact plane
    if x > a:
        return 0.0
    x = max(x, -a)
    if dim == 3:
        return 2.0 * math.pi * a * (a - x)
    h = math.sqrt(max(a * a - x * x, 0.0))
    return 2.0 * a * math.atan2(h, x) * t


@njit(cache=True)
def _free_area_kernel(radii, ci, cj, d, dim, t, out):
    n = radii.size
    for g in range(n):
        r = radii[g]
        out[g] = 4.0 * math.pi * r * r if dim == 3 else 2.0 * math.pi * r * t
    for k in range(ci.size):
        out[ci[k]] -= _cap(radii[ci[k]], radii[cj[k]], d[k], dim, t)
        out[cj[k]] -= _cap(radii[cj[k]], radii[ci[k]], d[k], dim, t)
    for g in range(n):
        out[g] = max(out[g], 0.0)


@njit(cache=True)
def _cap_kernel(ri, rj, d, dim, t, out_i, out_j):
    for k in range(d.size):
        out_i[k] = _cap(ri[k], rj[k], d[k], dim, t)
        out_j[k] = _cap(rj[k], ri[k], d[k], dim, t)


def contact_cap_areas(r_i, r_j, d, dim: int, thickness: float = 1.0):
    """(cap on grain i, cap on grain j) of each contact: the surface free_surface_area subtracts."""
    ri, rj, dd = as_f64(r_i, "r_i"), as_f64(r_j, "r_j"), as_f64(d, "d")
    check_dim(dim)
    require(ri.shape == rj.shape == dd.shape, "r_i, r_j and d differ in shape: give one entry per contact")
    out_i, out_j = np.empty_like(dd), np.empty_like(dd)
    _cap_kernel(ri, rj, dd, int(dim), float(thickness), out_i, out_j)
    return out_i, out_j


def free_surface_area(radii, i, j, d, dim: int, thickness: float = 1.0):
    """Approximate free (pore-wall) surface of each grain: sphere area minus the caps cut off by
    its contacts (3-D), or perimeter·t minus the arcs inside the contact lenses (2-D; the arc is
    the exact derivative dA/dr of the truncated disk, slightly longer than the chord). Overlapping
    caps are not corrected (clipped at >= 0)."""
    rad = as_f64(radii, "radii")
    ci = np.ascontiguousarray(np.asarray(i, dtype=np.int64))
    cj = np.ascontiguousarray(np.asarray(j, dtype=np.int64))
    dd = as_f64(d, "d")
    check_dim(dim)
    require(ci.shape == cj.shape == dd.shape, "i, j and d differ in shape: give one entry per contact")
    if ci.size:
        require(min(ci.min(), cj.min()) >= 0 and max(ci.max(), cj.max()) < rad.size,
                "a contact index is outside the grain list: give i, j in 0..N-1")
    out = np.empty_like(rad)
    _free_area_kernel(rad, ci, cj, dd, int(dim), float(thickness), out)
    return out

