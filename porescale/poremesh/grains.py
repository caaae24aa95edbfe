"""The grains that are meshed: the ones meeting the box, with every near contact decided once.

A near pair (a grain pair, or a grain and a box face or mantle, with ``|gap| < g_min m``, ``m``
the smaller radius) is either bridged by a filler grain at the contact or opened by a joint
least change of the radii (:func:`prepare_grains`); every change is reported
(:func:`snap_message`).
"""

from __future__ import annotations

import itertools

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from chemcompact_core.errors import require
from chemcompact_core.region import Region, porosity as exact_porosity
from porescale.snapshot import Cylinder

from .model import G_MIN
from .periodic import periodic_images

__all__ = ["BRIDGE_BELOW", "SNAP_TARGET", "WIDEN_MAX", "WIDEN_REACH", "prepare_grains", "snap_message"]

SNAP_TARGET = 1.05    # a decided near pair ends at |gap| = SNAP_TARGET * g_min * min(r_i, r_j)
BRIDGE_BELOW = 0.5    # open near pairs with gap < BRIDGE_BELOW * g_min * m are bridged, not opened
WIDEN_MAX = 0.25      # snapping may widen another open throat by at most this fraction of its gap
WIDEN_REACH = 10.0    # ... for throats narrower than WIDEN_REACH * g_min * min(r_i, r_j)


@njit(cache=True)
def _hildreth(ia, ib, ca, cb, h, w, tol, max_sweeps):
    """Least change of the radii meeting every near-pair constraint (Hildreth's method).

    Minimises ``sum(delta_k^2 / w_k)`` (``w_k = r_k^2``: relative changes) subject to
    ``ca_l delta[ia_l] + cb_l delta[ib_l] <= h_l`` (``ib_l = -1``: one grain only) by
    cyclic coordinate ascent on the dual (exact projection onto one half-space at a time,
    convergent for any feasible set). Returns ``(delta, max violation, sweeps)``.
    """
    n = w.shape[0]
    m = h.shape[0]
    d = np.zeros(n)
    lam = np.zeros(m)
    viol = 0.0
    sweeps = 0
    for s in range(max_sweeps):
        sweeps = s + 1
        viol = 0.0
        for l in range(m):
            i, j = ia[l], ib[l]
            g = ca[l] * d[i] - h[l]
            q = ca[l] * ca[l] * w[i]
            if j >= 0:
                g += cb[l] * d[j]
                q += cb[l] * cb[l] * w[j]
            viol = max(viol, g)
            new = max(0.0, lam[l] + g / q)
            dl = new - lam[l]
            if dl != 0.0:
                lam[l] = new
                d[i] -= w[i] * ca[l] * dl
                if j >= 0:
                    d[j] -= w[j] * cb[l] * dl
        if viol <= tol:
            break
    return d, viol, sweeps


def _grain_pairs(centers, radii, lo, hi, reach, periodic):
    """Grain pairs whose gap is below ``reach * min(r_i, r_j)``: ``(i, j, dist, centre of
    j's copy)``; in a periodic cell through the nearest images, a grain paired with its
    own image included."""
    n = len(radii)
    empty = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros((0, centers.shape[1]))
    if n == 0:
        return empty
    cut = 2 * radii.max() * (1 + reach) + 1e-300
    if not periodic:
        if n < 2:
            return empty
        pr = cKDTree(centers).query_pairs(cut, output_type="ndarray")
        i, j = (pr[:, 0], pr[:, 1]) if len(pr) else (np.zeros(0, np.int64), np.zeros(0, np.int64))
        pj = centers[j]
        dist = np.linalg.norm(centers[i] - pj, axis=1)
    else:
        span = hi - lo
        dim = len(lo)
        shifts = np.array([s for s in itertools.product((-1, 0, 1), repeat=dim)], float) * span
        img = (centers[None, :, :] + shifts[:, None, :]).reshape(-1, dim)
        owner = np.tile(np.arange(n), len(shifts))
        sid = np.repeat(np.arange(len(shifts)), n)
        zero = int(np.flatnonzero(np.all(shifts == 0, axis=1))[0])
        lst = cKDTree(img).query_ball_point(centers, cut)
        ii, kk = [], []
        for a, nb in enumerate(lst):
            nb = np.asarray(nb, np.int64)
            ii.append(np.full(len(nb), a))
            kk.append(nb)
        i = np.concatenate(ii)
        k = np.concatenate(kk)
        j = owner[k]
        # each unordered pair once: i < j, or a grain and its own image with the shift's
        # index above the zero shift (the opposite shift is the same pair)
        ok = (i < j) | ((i == j) & (sid[k] > zero))
        i, j, k = i[ok], j[ok], k[ok]
        pj = img[k]
        dist = np.linalg.norm(centers[i] - pj, axis=1)
    gap = dist - radii[i] - radii[j]
    sel = gap < reach * np.minimum(radii[i], radii[j])
    return i[sel], j[sel], dist[sel], pj[sel]


def _in_sample(centers, radii, lo, hi, g_min, cylinder):
    """Which grains meet the box (or ``cylinder``) by at least ``g_min r``, and how many reach
    into it by less (caps left out)."""
    # distance from centre to box (0 inside); a cap thinner than g_min r is left out
    out_box = np.maximum(0, np.maximum(lo - centers, centers - hi))
    if cylinder is not None:
        out_box[:, cylinder.perp] = 0.0
        out_box[:, cylinder.perp[0]] = np.maximum(0, cylinder.radial(centers)[0] - cylinder.radius)
    d_out = np.linalg.norm(out_box, axis=1)
    keep = d_out < radii * (1 - g_min)
    return keep, int(np.count_nonzero(~keep & (d_out < radii)))


def _constraints(centers, radii, lo, hi, reach, ff, periodic, cylinder):
    """Every grain pair and grain-wall pair within ``reach`` of the smaller radius, as rows of the
    least-change problem: ``(ia, ib, ca, cb, gap, m, kind, reff, feet)`` -- the grains (``ib = -1``:
    a wall), the coefficients of their radius changes in the gap, the gap, the smaller radius, the
    kind (0 pair, 1 wall), the effective radius and the contact (foot) point."""
    dim = len(lo)
    gi, gj, dist, pj = _grain_pairs(centers, radii, lo, hi, reach, periodic)
    gap = dist - radii[gi] - radii[gj]
    m = np.minimum(radii[gi], radii[gj])
    feet, reff = [centers[gi] + (pj - centers[gi]) * ((dist * dist + radii[gi] ** 2 - radii[gj] ** 2)
                                                      / (2 * dist * dist))[:, None]], \
        [radii[gi] * radii[gj] / (radii[gi] + radii[gj])]
    ia, ib = [gi], [np.where(gi == gj, -1, gj)]
    ca, cb = [np.where(gi == gj, 2.0, 1.0)], [np.ones(len(gi))]
    gaps, ms = [gap], [m]
    kinds = [np.zeros(len(gi), np.int64)]

    def wall(d, factor, foot):
        """A wall constraint per grain at distance ``d`` from it (inside > 0): gap ``factor (d - r)``,
        foot points ``foot`` (n, dim) of every grain."""
        fg = factor * (d - radii)
        sel = np.flatnonzero((d > 0) & (np.abs(fg) < reach * radii))
        ia.append(sel)
        ib.append(np.full(len(sel), -1))
        ca.append(np.full(len(sel), factor))
        cb.append(np.zeros(len(sel)))
        gaps.append(fg[sel])
        ms.append(radii[sel])
        kinds.append(np.ones(len(sel), np.int64))
        feet.append(foot[sel])
        reff.append(radii[sel] / factor)

    if not periodic:
        for a in range(dim):
            if ff[a] == 0:
                continue
            for face, sign in ((lo[a], 1.0), (hi[a], -1.0)):
                ft = centers.copy()
                ft[:, a] = face
                wall(sign * (centers[:, a] - face), ff[a], ft)
        if cylinder is not None:               # the mantle: a no-slip wall, gap R - rho - r
            rr, u = cylinder.radial(centers)
            ft = centers.copy()
            ft[:, cylinder.perp] = np.asarray(cylinder.center) + cylinder.radius * u
            wall(cylinder.radius - rr, 1.0, ft)
    ia, ib, ca, cb, gap, m, kind, reff = (np.concatenate(x) for x in (ia, ib, ca, cb, gaps, ms, kinds, reff))
    return ia.astype(np.int64), ib.astype(np.int64), ca, cb, gap, m, kind, reff, np.vstack(feet)


def _least_change(ia, ib, ca, cb, gap, m, near, side, bound, r0, g_min, max_sweeps, max_rounds, info):
    """The radii ``r0 + delta`` of least ``sum((delta/r0)^2)`` that meet the decided ``side`` of
    every row (``side * (gap - a.delta) >= bound``) and widen no other open throat by more than
    ``WIDEN_MAX`` of its gap (:func:`_hildreth`); where that is infeasible, the violated near pair
    closest to tangency takes the other side and the solve is repeated (at most ``max_rounds``).
    ``side`` and ``bound`` are updated in place; returns ``(radii, number of redecided pairs)``."""
    radii = r0.copy()
    tol = 1e-9 * float(np.min(m)) if len(m) else 0.0
    n_redecided = 0
    # open throats outside the band may widen by at most WIDEN_MAX of their gap (a grain
    # shrunk to open one near pair widens its other throats: that, not the near pair
    # itself, is what moves k); where that cannot be met the near pair is bridged instead
    wide = (~near) & (side > 0)
    xa, xb = ia[wide], ib[wide]
    xca, xcb, xh = -ca[wide], -cb[wide], WIDEN_MAX * gap[wide]
    for _ in range(max_rounds if np.any(near) else 0):
        delta, viol, sweeps = _hildreth(np.concatenate([ia, xa]), np.concatenate([ib, xb]),
                                        np.concatenate([side * ca, xca]), np.concatenate([side * cb, xcb]),
                                        np.concatenate([side * gap - bound, xh]), r0 * r0, tol, int(max_sweeps))
        radii = r0 + delta
        info.update(snap_sweeps=int(sweeps), snap_violation=float(viol))
        if viol <= tol:
            break
        # infeasible: radii alone cannot meet the decisions around a cycle of near pairs
        # with alternating sides; the violated near pair closest to tangency takes the
        # other side (the cheapest change), once, and the least change is solved again
        v = (side * ca * delta[ia] + side * cb * np.where(ib >= 0, delta[np.maximum(ib, 0)], 0.0)
             - (side * gap - bound))
        cand = np.flatnonzero(near & (v > tol))
        if len(cand) == 0:
            break
        f = cand[np.argmin(np.abs(gap[cand]) / m[cand])]
        side[f] = -side[f]
        bound[f] = -gap[f] if side[f] < 0 else SNAP_TARGET * g_min * m[f]
        n_redecided += 1
    return radii, n_redecided


def prepare_grains(centers, radii, lo, hi, g_min=G_MIN, face_factor=2.0, periodic=False,
                   porosity=True, max_sweeps=5_000, max_rounds=20, bridge_below=None,
                   cylinder: Cylinder | None = None):
    """Select the grains meeting the box ``[lo, hi]`` and snap near contacts, once.

    A *near pair* is a grain pair, or a grain and a box face, with ``|gap| < g_min m``
    (``m``: the smaller radius). Each near pair is decided once from its input gap:

    * ``0 <= gap < bridge_below g_min m`` (default ``BRIDGE_BELOW = 0.5``) or an overlap
      (``gap < 0``): *bridged* -- a filler grain on the contact (the radical point; the
      foot point on a face) of radius ``sqrt(2 R_eff (2 g_min m - gap))`` fills the cusp
      out to where the wedge is ``2 g_min m`` wide and meets both grains at a large angle;
      the radii are kept (the flow in that cusp or sub-0.01 r throat is negligible);
    * the upper half of the band: *opened* to ``+SNAP_TARGET g_min m`` by changing radii.

    All radius changes are solved for *jointly*: the least ``sum((dr/r)^2)`` meeting every
    opening target while no other pair enters the band or changes side, no bridged pair
    gets shallower and no other open throat narrower than ``WIDEN_REACH g_min m`` widens by
    more than ``WIDEN_MAX`` of its gap (:func:`_hildreth`) -- so the rule terminates and
    never flips a grain back. Where radii alone cannot meet the decisions (a cycle of near
    pairs with alternating sides), the violated near pair closest to tangency is given the
    other side and the solve repeated (at most ``max_rounds``; ``n_pairs_redecided``).

    Face gaps: ``face_factor`` (one per axis or a scalar) times the grain-face distance
    minus r: 2 for a symmetry plane (free-slip side, and inlet/outlet with normal inflow),
    where the flow sees the gap to the grain's mirror image, 1 for a no-slip wall.
    ``periodic=True``: centres are wrapped into the cell, pairs are found through the
    periodic images (a grain and its own image too), faces are not constraints; images
    built afterwards from the result are therefore changed consistently.
    ``cylinder``: the sample is that cylinder (3-D) between the box faces normal to its axis;
    its mantle is a no-slip wall (factor 1, foot point the radial projection), the box faces
    parallel to the axis are no constraint, and a grain is selected by its distance to the
    cylinder.

    Returns ``(centers, radii, info)``; ``info``: ``n_grains_changed``, ``max_rel_dr``,
    ``n_fillers`` (appended after the grains in the returned arrays), ``n_pairs_opened``,
    ``n_pairs_closed`` (bridged), ``n_faces_snapped``, ``n_caps_dropped`` (grains
    reaching into the box by less than ``g_min r``, left out), ``n_near_left`` (near pairs
    still in the band: 0 unless the constraints were infeasible), and, with ``porosity``,
    ``porosity_input``, ``porosity_meshed`` and ``porosity_change`` of the box (exact).
    """
    centers = np.asarray(centers, float)
    radii = np.asarray(radii, float).copy()
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    dim = len(lo)
    require(g_min >= 0, f"g_min {g_min} is negative: give g_min >= 0")
    ff = np.broadcast_to(np.asarray(face_factor, float), (dim,))
    require(bool(np.all(ff >= 0)), f"face_factor {face_factor} is negative: give 2 (symmetry plane), 1 (wall) or 0 (none)")
    info = dict(n_grains_changed=0, max_rel_dr=0.0, n_fillers=0, n_pairs_opened=0, n_pairs_closed=0,
                n_faces_snapped=0, n_caps_dropped=0, n_near_left=0, porosity_change=0.0, g_min=float(g_min))
    if periodic:
        centers = lo + np.mod(centers - lo, hi - lo)
    else:
        keep, info["n_caps_dropped"] = _in_sample(centers, radii, lo, hi, g_min, cylinder)
        centers, radii = centers[keep], radii[keep]
    n = len(radii)
    r0 = radii.copy()
    if n == 0 or g_min == 0:
        return centers, radii, info
    reach = WIDEN_REACH * g_min               # pairs whose gap a change may matter to
    ia, ib, ca, cb, gap, m, kind, reff, feet = _constraints(centers, radii, lo, hi, reach, ff, periodic, cylinder)
    side = np.where(gap >= 0, 1.0, -1.0)
    near = np.abs(gap) < g_min * m
    # side * (gap - a.delta) >= bound  <=>  side * a.delta <= side * gap - bound;
    # a closed near pair only may not get shallower (it is bridged by a filler below)
    bound = np.where(near, SNAP_TARGET, 1.0 + 1e-3) * g_min * m
    if bridge_below is None:
        bridge_below = BRIDGE_BELOW
    # an open near pair narrower than bridge_below * g_min m is bridged, not opened
    side = np.where(near & (gap < bridge_below * g_min * m), -1.0, side)
    bound = np.where(near & (side < 0), -gap, bound)
    radii, info["n_pairs_redecided"] = _least_change(ia, ib, ca, cb, gap, m, near, side, bound, r0, g_min,
                                                     max_sweeps, max_rounds, info)
    require(bool(np.all(radii > 0)), "snapping near-tangent grains produced a non-positive radius: lower g_min")
    delta = radii - r0
    g1 = gap - (ca * delta[ia] + cb * np.where(ib >= 0, delta[np.maximum(ib, 0)], 0.0))
    # a shallow contact (closed near pair) keeps its radii and gets a filler grain at the
    # contact: it fills the cusp out to where the wedge is 2 g_min m wide (the flow there
    # is negligible) and meets both grains at a large angle, so no sliver is left
    bridge = near & (side < 0)
    rho = np.sqrt(2 * reff[bridge] * (2 * g_min * m[bridge] - g1[bridge]))
    fill_c = feet[bridge]
    if periodic:
        fill_c = lo + np.mod(fill_c - lo, hi - lo)
    info["n_fillers"] = int(len(rho))
    rel = np.abs(radii - r0) / r0
    changed = rel > 1e-12
    info.update(n_grains_changed=int(np.count_nonzero(changed)), max_rel_dr=float(rel.max()),
                n_pairs_opened=int(np.count_nonzero(near & (side > 0) & (kind == 0))),
                n_pairs_closed=int(np.count_nonzero(near & (side < 0) & (kind == 0))),
                n_faces_snapped=int(np.count_nonzero(near & (kind == 1))))
    # near pairs left: open ones still in the band, closed ones not bridged
    info["n_near_left"] = int(np.count_nonzero((np.abs(g1) < 0.999 * g_min * m) & ~bridge))
    centers = np.vstack([centers, fill_c])
    radii = np.concatenate([radii, rho])
    if porosity and (np.any(changed) or len(rho)):
        phi0 = _box_porosity(centers[:n], r0, lo, hi, periodic, cylinder)
        phi1 = _box_porosity(centers, radii, lo, hi, periodic, cylinder)
        info.update(porosity_input=phi0, porosity_meshed=phi1, porosity_change=phi1 - phi0)
    return centers, radii, info


def _box_porosity(centers, radii, lo, hi, periodic, cylinder=None):
    """Exact porosity of the box or cylinder (2-D union area; 3-D slab quadrature to 1e-5); a
    periodic cell with the images of the grains crossing its faces."""
    if cylinder is not None:
        require(cylinder.axis == 2, "a cylinder sample needs its axis along z (axis 2)")
        region = Region.from_bounds(lo, hi, shape="cylinder", radius=cylinder.radius, center=cylinder.center, axis=2)
    else:
        region = Region.box(lo, hi)
        if periodic:
            centers, radii = periodic_images(centers, radii, lo, hi)
    return float(exact_porosity(centers, radii, region, rel_tol=1e-5))


def snap_message(info) -> str:
    """One clause for a result's message when snapping changed the geometry ('' if not)."""
    if not (info.get("n_grains_changed") or info.get("n_fillers")):
        return ""
    s = (f"near-contact snapping (g_min {info['g_min']:g}) changed {info['n_grains_changed']} grain radii "
         f"(max |dr|/r {info['max_rel_dr']:.2g}) and bridged {info.get('n_fillers', 0)} near contacts "
         f"with filler grains (porosity {info.get('porosity_change', 0.0):+.2g})")
    if info.get("n_near_left"):
        s += f", {info['n_near_left']} near pairs left in the band"
    return s
