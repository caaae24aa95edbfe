"""Stokes-calibrated throat conductances: pore body - throat - pore body conduits.

The ``"calibrated"`` network model (docs/network.md). Every facet between two fluid domains
is a conduit from the centroid of domain ``a`` through the throat (the facet) to the centroid
of domain ``b``. Its resistance is the sum of two halves, one per pore body, each the
resistance from the throat plane out to the centroid's normal distance ``l`` (``l_a``, ``l_b``):

    g_facet = 1 / (R_a + R_b),   R_half(l) = R_base(l) / C(shape, l)

``R_base`` integrates the cross-sections of the conduit along the facet normal ``s`` (a
lubrication / hydraulic-radius integral of the facet's own geometry):

* 2-D (gap between two disks, thickness ``t``): ``R_base = int_0^l 12 mu / (t h(s)^3) ds`` with
  the exact aperture ``h(s) = d - sqrt(r1^2 - s^2) - sqrt(r2^2 - s^2)`` (Reynolds);
* 3-D (constriction between three spheres): ``R_base = int_0^l 2 mu P(s)^2 / A(s)^3 ds`` with
  ``A`` the open area and ``P`` the wetted perimeter of the section of the facet triangle at
  height ``s`` (vertex circles of radius ``sqrt(r_k^2 - s^2)``; a circular tube has
  ``R_h = A / P``, ``alpha = 2``).

``C`` is the hydraulic size factor: the ratio of the conductance of a canonical throat computed
by a FEM Stokes solve (:mod:`porescale.stokes`, Taylor-Hood P2-P1) to ``1 / (2 R_base(l))`` of
the same symmetric cell. It is obtained once by ``benchmarks/throat_factors.py`` on

* 2-D: two disks ``r1 <= r2`` at gap ``w`` with centres on the free-slip walls of a channel
  ``|x| <= l`` (a mirror-symmetric row of throats), as a function of ``w / r1``, ``r2 / r1``,
  ``l / r1``; and a disk at gap ``w`` from a no-slip wall (``w / r``, ``l / r``);
* 3-D: a layer of equal spheres on a centred rectangular lattice, whose throats are isosceles
  triangles (the rectangular mirror cell carries one throat), as a function of the base gap
  and the leg gaps over the radius and ``l / r`` (``isosceles_3d``: base gaps -0.45 r to 1.5 r,
  leg gaps -0.3 r to 1.5 r, from grains overlapping by almost half a radius, as on chemically
  compacted stages, to open packs; a scalene throat is interpolated between its two isosceles
  neighbours, :func:`isosceles_factor`; :func:`isosceles_outside` gives the share of a network's
  throat conductance that falls outside the table); throats with a
  wall-point vertex use the equilateral layer, by ``x = sqrt(A_v / pi) / r`` (``lattice_3d``);

and stored with its FEM settings in ``porescale/data/throat_factors.json``. Between table
points ``log C`` is interpolated linearly; outside, it is held at the nearest edge (as the
gap closes, ``C`` tends to 1: lubrication theory becomes exact).

Side walls (``side_bc``, as the Stokes solver): a throat between a grain and a wall point
on a free-slip wall (and on the inlet/outlet faces, where the Stokes solve imposes normal
flow) is half of the mirrored two-grain throat of gap ``2 w``; on a no-slip side wall it is
the disk-wall throat (2-D); in 3-D a no-slip wall adds the facet edges lying on it to the
wetted perimeter. A 3-D box with free-slip walls has no wall points at all: its network is that
of the pack mirrored across the faces (:mod:`porescale.mirror`).
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from chemcompact_core.errors import require
from chemcompact_core.geometry.lens import lens_area_open
from porescale.domains import MANTLE_BIT
from porescale.snapshot import Cylinder, Snapshot

__all__ = ["L_MIN", "P_FLOOR", "SIDE_BCS", "TABLE_AXES", "TABLE_PATH", "aperture_2d",
           "base_conductance_canonical", "base_resistance_2d", "base_resistance_3d", "calibrated_conductance",
           "canonical_isosceles_3d", "canonical_lattice_3d", "canonical_pair_2d", "canonical_wall_2d",
           "canonical_wall_3d", "facet_conductance", "fem_conductance", "isosceles_factor",
           "isosceles_height", "isosceles_lookup", "isosceles_outside", "isosceles_triangle", "isosceles_valid",
           "load_table", "mirror_wall_factor", "size_factor", "throat_radius_3d", "triangle_section", "triangle_shape"]

TABLE_PATH = Path(__file__).with_name("data") / "throat_factors.json"
#: the coordinates of each size-factor table, in order (``log_``: interpolated in the log)
TABLE_AXES = {"pair_2d": ("log_w", "rho", "ell"), "wall_2d": ("log_w", "ell"), "lattice_3d": ("log_x", "ell"),
              "isosceles_3d": ("beta", "lam", "ell")}
SIDE_BCS = ("free-slip", "no-slip")
L_MIN = 0.05          # smallest conduit half-length, fraction of the grain radius (flat simplices)
P_FLOOR = 0.25        # 3-D section perimeter floor, fraction of the perimeter of a disk of the same area

#: Gauss-Legendre nodes of the conduit integrals: 24 are within 0.15 % of 200 on the canonical cells
#: (the size factors are rebased on the same quadrature, so the table stays consistent)
_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)


# ----------------------------------------------------------------------------- base integrals
def _stretched_nodes(scale, ell):
    """Quadrature nodes (F, n) and weights on [0, ell] clustered within ``scale`` of s = 0.

    Substitution ``s = scale tan(theta)``, Gauss-Legendre in theta: resolves the aperture
    minimum of a narrow throat (width ~ sqrt(2 R w)) and the slow growth further out.
    """
    scale = np.maximum(scale, 1e-12 * np.maximum(ell, 1e-300))
    tmax = np.arctan(ell / scale)
    th = 0.5 * tmax[:, None] * (_GL_X[None, :] + 1.0)
    s = scale[:, None] * np.tan(th)
    ws = 0.5 * tmax[:, None] * _GL_W[None, :] * scale[:, None] / np.cos(th) ** 2
    return s, ws


def aperture_2d(s, w, r1, r2):
    """Aperture h(s) of the gap between two disks (radii r1, r2, gap w) at distance s from the throat."""
    c1 = np.sqrt(np.maximum(r1 * r1 - s * s, 0.0))
    c2 = np.sqrt(np.maximum(r2 * r2 - s * s, 0.0))
    return w + r1 + r2 - c1 - c2


def base_resistance_2d(w, r1, r2, ell):
    """Reynolds half-conduit resistance ``int_0^l 12 / h^3 ds`` (mu = 1, unit thickness), (F,).

    ``r2 = inf`` is a flat no-slip wall (``h = w + r1 - sqrt(r1^2 - s^2)``).
    """
    w, r1, r2, ell = (np.atleast_1d(np.asarray(v, float)) for v in (w, r1, r2, ell))
    flat = ~np.isfinite(r2)
    reff = np.where(flat, r1, r1 * r2 / np.where(flat, 1.0, r1 + r2))
    s, ws = _stretched_nodes(np.sqrt(2.0 * reff * np.maximum(w, 1e-300)), ell)
    r2f = np.where(flat, 0.0, r2)[:, None]
    h = aperture_2d(s, w[:, None], r1[:, None], r2f)
    h = np.where(flat[:, None], w[:, None] + r1[:, None] - np.sqrt(np.maximum(r1[:, None] ** 2 - s * s, 0.0)), h)
    return np.sum(ws * 12.0 / h ** 3, axis=1)


def triangle_section(side, angle, rho, wall_edge=None, clip=True):
    """Open area and wetted perimeter of a triangle minus disks centred on its vertices.

    ``side`` (..., 3): edge lengths, edge ``k`` joining vertices ``k`` and ``k+1``; ``angle``
    (..., 3): interior angles at the vertices; ``rho`` (..., 3): disk radii.
    Sectors ``theta_k rho_k^2 / 2`` minus half of each pairwise lens (the lens straddles the
    edge); perimeter = arcs inside the triangle outside the neighbour disks, plus the open
    part of every edge flagged in ``wall_edge`` (a no-slip wall). ``clip=False`` returns the
    area unclipped (negative where the estimate over-counts overlaps).
    """
    tri_area = 0.5 * side[..., 0] * side[..., 2] * np.sin(angle[..., 0])
    cov = 0.5 * np.sum(angle * rho * rho, axis=-1)
    per = np.zeros(np.shape(tri_area))
    cut = np.zeros(np.shape(rho))
    for k in range(3):
        j = (k + 1) % 3
        d = side[..., k]
        a, b = rho[..., k], rho[..., j]
        cov = cov - 0.5 * lens_area_open(d, a, b)
        # half-angle of the arc of disk k inside disk j (and vice versa)
        ov = (a + b > d) & (a > 0) & (b > 0)
        cka = np.where(ov, np.arccos(np.clip((d * d + a * a - b * b) / np.maximum(2 * d * a, 1e-300), -1, 1)), 0.0)
        ckb = np.where(ov, np.arccos(np.clip((d * d + b * b - a * a) / np.maximum(2 * d * b, 1e-300), -1, 1)), 0.0)
        cut[..., k] += cka
        cut[..., j] += ckb
        if wall_edge is not None:
            per = per + np.where(wall_edge[..., k], np.maximum(d - a - b, 0.0), 0.0)
    per = per + np.sum(rho * np.maximum(angle - cut, 0.0), axis=-1)
    return (np.maximum(tri_area - cov, 0.0) if clip else tri_area - cov), per


def triangle_shape(P):
    """Edge lengths (F, 3) (edge k = vertex k to k+1) and interior angles (F, 3) of triangles P (F, 3, 3)."""
    e = np.stack([P[:, (k + 1) % 3] - P[:, k] for k in range(3)], axis=1)
    side = np.linalg.norm(e, axis=2)
    ang = np.zeros_like(side)
    for k in range(3):
        u, v = e[:, k], -e[:, (k - 1) % 3]
        ang[:, k] = np.arccos(np.clip(np.einsum("ij,ij->i", u, v)
                                      / np.maximum(side[:, k] * side[:, (k - 1) % 3], 1e-300), -1, 1))
    return side, ang


def base_resistance_3d(side, angle, r, ell, open_area=None, wall_edge=None):
    """Hydraulic-radius half-conduit resistance ``int_0^l 2 P^2 / A^3 ds`` (mu = 1), (F,).

    ``r`` (F, 3) vertex sphere radii (0: wall point); ``wall_edge`` (F, 3) no-slip wall edges.
    ``open_area`` (F,): the exact A_v of the facet (every grain crossing it, overlaps once); the
    sections are then ``A(s) = A_v + a(s) - a(0)`` with ``a`` the vertex-disk estimate, so the
    facet itself has its exact area and the conduit opens as the vertex circles shrink. Areas are
    floored at 1e-12 (give lengths in units of the grain radius); the perimeter at ``P_FLOOR``
    times that of a disk of the section's area (only sections whose vertex arcs vanish -- heavy
    overlaps, or the spheres' ends -- reach it; it keeps the integrand finite).
    """
    a0, _ = triangle_section(side, angle, r, wall_edge, clip=False)
    A0 = np.maximum(a0, 0.0) if open_area is None else open_area
    xeq = np.sqrt(np.maximum(A0, 1e-12) / np.pi)
    rbar = np.maximum(r.max(axis=1), 1e-300)
    s, ws = _stretched_nodes(np.sqrt(2.0 * rbar * xeq), ell)
    rho = np.sqrt(np.maximum(r[:, None, :] ** 2 - s[:, :, None] ** 2, 0.0))
    A, P = triangle_section(side[:, None, :], angle[:, None, :], rho,
                            None if wall_edge is None else wall_edge[:, None, :], clip=False)
    A = np.maximum(A0[:, None] + (A - a0[:, None]), 1e-12)
    P = np.maximum(P, P_FLOOR * 2.0 * np.sqrt(np.pi * A))   # sections whose vertex arcs vanish
    return np.sum(ws * 2.0 * P * P / A ** 3, axis=1)


# ----------------------------------------------------------------------------- table
@lru_cache(maxsize=4)
def load_table(path: str | None = None) -> dict:
    """The size-factor table (``porescale/data/throat_factors.json``) with its interpolators."""
    from scipy.interpolate import RegularGridInterpolator

    p = Path(path) if path else TABLE_PATH
    require(p.exists(), f"throat size-factor table {p} is missing: run benchmarks/throat_factors.py to make it")
    t = json.loads(p.read_text())
    out = {"raw": t}
    for name, axes in TABLE_AXES.items():
        if name not in t:
            continue
        tab = t[name]
        grid = tuple(np.log(tab[a[4:]]) if a.startswith("log_") else np.asarray(tab[a], float) for a in axes)
        vals = np.log(np.asarray(tab["C"], float))
        f = RegularGridInterpolator(grid, vals, method="linear", bounds_error=False, fill_value=None)
        out[name] = (f, grid)
    return out


def size_factor(name: str, *coords) -> np.ndarray:
    """Interpolated size factor C of table ``name`` at ``coords`` (given linear; ``log_`` axes are taken log),
    held at the table's edges."""
    tab = load_table()
    require(name in tab, f"throat size-factor table has no {name!r} part: run benchmarks/throat_factors.py")
    f, grid = tab[name]
    cols = []
    for ax, c, g in zip(TABLE_AXES[name], coords, grid):
        c = np.asarray(c, float)
        c = np.log(np.maximum(c, 1e-300)) if ax.startswith("log_") else c
        cols.append(np.clip(c, g[0], g[-1]))
    return np.exp(f(np.column_stack(cols)))


def isosceles_lookup(side, r):
    """Table coordinates of 3-D throats of three grains: ``(beta_a, lam_a, beta_b, lam_b, w)``, each (F,).

    The edge gaps ``g1 <= g2 <= g3`` (over the mean radius) are matched to the two isosceles throats they lie
    between -- two close edges and a far one (a: base gap g3, leg gaps (g1 + g2) / 2) and one close edge and
    two far ones (b: base g1, legs (g2 + g3) / 2); ``w`` = where g2 lies in [g1, g3], the weight of b.
    """
    rbar = r.mean(axis=1)
    gap = np.sort(np.stack([side[:, k] - r[:, k] - r[:, (k + 1) % 3] for k in range(3)], axis=1)
                  / rbar[:, None], axis=1)
    g1, g2, g3 = gap[:, 0], gap[:, 1], gap[:, 2]
    spread = g3 - g1
    w = np.where(spread > 1e-12, (g2 - g1) / np.maximum(spread, 1e-12), 0.5)
    return g3, 0.5 * (g1 + g2), g1, 0.5 * (g2 + g3), w


def isosceles_factor(side, r, ell) -> np.ndarray:
    """Size factor (F,) of 3-D throats of three grains from the ``isosceles_3d`` table.

    ``side`` (F, 3) edge lengths (edge k joins vertices k, k+1), ``r`` (F, 3) vertex radii, ``ell`` (F,)
    half-conduit length over the mean vertex radius. log C is interpolated between the two isosceles
    neighbours of :func:`isosceles_lookup` by ``w``; both are the throat itself when it is isosceles, the
    equilateral layer when all gaps are equal.
    """
    ba, la, bb, lb, w = isosceles_lookup(side, r)
    ca = size_factor("isosceles_3d", ba, la, ell)
    cb = size_factor("isosceles_3d", bb, lb, ell)
    return np.exp((1.0 - w) * np.log(ca) + w * np.log(cb))


def isosceles_outside(dom) -> float:
    """Share of the three-grain throat conductance of ``dom`` whose ``isosceles_3d`` lookups lie outside the
    table (held at its edge): each throat counts with the weight (1 - w or w) of each lookup outside."""
    tab = load_table()
    require("isosceles_3d" in tab, "throat size-factor table has no 'isosceles_3d' part")
    gb, gl = tab["isosceles_3d"][1][:2]
    P, rv = dom.points[dom.facet_verts], dom.point_radius[dom.facet_verts]
    three = ((rv > 0).sum(axis=1) == 3) & (dom.facet_open > 0)
    ba, la, bb, lb, w = isosceles_lookup(triangle_shape(P[three])[0], rv[three])
    def out(b, l):
        return (b < gb[0] - 1e-9) | (b > gb[-1] + 1e-9) | (l < gl[0] - 1e-9) | (l > gl[-1] + 1e-9)
    g = facet_conductance(dom)[three]
    return float(np.sum(g * ((1.0 - w) * out(ba, la) + w * out(bb, lb))) / max(np.sum(g), 1e-300))


# ----------------------------------------------------------------------------- conductance
def _facet_lengths(dom):
    """Normal distances (F,), (F,) from each facet to the centroids of its two domains, and the facet points."""
    P = dom.points[dom.facet_verts]
    pa, pb = dom.pair[dom.facet_path, 0], dom.pair[dom.facet_path, 1]
    if dom.dim == 2:
        u = P[:, 1] - P[:, 0]
        n = np.column_stack([-u[:, 1], u[:, 0]])
    else:
        n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    n = n / np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    la = np.abs(np.einsum("ij,ij->i", dom.centroid[pa] - P[:, 0], n))
    lb = np.abs(np.einsum("ij,ij->i", dom.centroid[pb] - P[:, 0], n))
    return la, lb, P


def _side_wall_mask(dom, axis, side_bc):
    """(N,) bool: the vertex is a wall point on a no-slip side wall of flow ``axis`` (a cylinder's
    mantle is one for every axis: across the cylinder the sample is its inscribed prism)."""
    if side_bc == "free-slip":
        return np.zeros(len(dom.points), bool)
    side_bits = MANTLE_BIT
    for a in range(dom.dim):
        if a != axis:
            side_bits |= (1 << (2 * a)) | (1 << (2 * a + 1))
    wall = np.arange(len(dom.points)) >= dom.n_grains
    return wall & ((dom.point_bits & side_bits) != 0)


def facet_conductance(dom, axis: int = 0, mu: float = 1e-3, side_bc: str = "free-slip") -> np.ndarray:
    """Calibrated conductance (F,) [m^3/(s Pa)] of every facet of ``dom`` (:class:`porescale.domains.Domains`)."""
    require(side_bc in SIDE_BCS, f"side_bc {side_bc!r} is unknown: use 'free-slip' or 'no-slip'")
    require(dom.facet_verts is not None, "domains carry no facet data: build them with porescale.domains.build_domains")
    la, lb, P = _facet_lengths(dom)
    rv = dom.point_radius[dom.facet_verts]
    noslip = _side_wall_mask(dom, axis, side_bc)[dom.facet_verts]
    g = np.zeros(len(la))
    open_ = dom.facet_open > 0
    if dom.dim == 2:
        t = dom.thickness
        w = np.cbrt(dom.facet_gap3)
        r1, r2 = rv.min(axis=1), rv.max(axis=1)
        pair = open_ & (r1 > 0)
        wall = open_ & (r1 == 0) & (r2 > 0)
        wns = wall & noslip.any(axis=1)
        wsl = wall & ~wns
        both_wall = open_ & (r2 == 0)
        R = np.zeros(len(la))
        for m, rr1, rr2, ww, tab in ((pair, r1, r2, w, "pair"), (wsl, r2, r2, 2 * w, "pair"),
                                     (wns, r2, np.inf, w, "wall")):
            if not m.any():
                continue
            a1, a2, aw = rr1[m], (rr2[m] if np.ndim(rr2) else np.full(m.sum(), rr2)), ww[m]
            res = 0.0
            for ell in (la[m], lb[m]):
                # dimensionless (lengths / r1) so that tiny gaps cannot under- or overflow
                e = np.maximum(ell / a1, L_MIN)
                base = base_resistance_2d(aw / a1, 1.0, a2 / a1, e) / a1 ** 2
                if tab == "pair":
                    c = size_factor("pair_2d", aw / a1, a2 / a1, e)
                else:
                    c = size_factor("wall_2d", aw / a1, e)
                res = res + base / c
            R[m] = res
        g[pair | wns] = t / (mu * R[pair | wns])
        g[wsl] = 0.5 * t / (mu * R[wsl])          # half of the mirrored throat of gap 2w
        # facets joining two wall points (no grain on either end): a slit over the conduit length
        if both_wall.any():
            L = la[both_wall] + lb[both_wall]
            g[both_wall] = dom.facet_gap3[both_wall] * t / (12.0 * mu * np.maximum(L, 1e-300))
        return g
    side, ang = triangle_shape(P)
    wall_edge = np.stack([noslip[:, k] & noslip[:, (k + 1) % 3] for k in range(3)], axis=1)
    m = open_
    ng = (rv > 0).sum(axis=1)
    rbar = np.where(ng > 0, rv.sum(axis=1) / np.maximum(ng, 1), 0.0)
    has_grain = rbar > 0
    mg = m & has_grain
    R = np.zeros(len(la))
    rb = rbar[mg]
    xeq = np.sqrt(dom.facet_open[mg] / np.pi) / rb
    three = ng[mg] == 3          # throats of three grains: isosceles table; with a wall point: equilateral by x
    for ell in (la, lb):
        # dimensionless (lengths / rbar): R = R_hat / rbar^3; a section area is floored at 1e-12 rbar^2
        e = np.maximum(ell[mg] / rb, L_MIN)
        base = base_resistance_3d(side[mg] / rb[:, None], ang[mg], rv[mg] / rb[:, None], e,
                                  dom.facet_open[mg] / rb ** 2, wall_edge[mg]) / rb ** 3
        c = np.empty(len(e))
        if three.any():
            c[three] = isosceles_factor(side[mg][three], rv[mg][three], e[three])
        if (~three).any():
            c[~three] = size_factor("lattice_3d", xeq[~three], e[~three])
        R[mg] += base / c
    g[mg] = 1.0 / (mu * R[mg])
    # facets of wall points only (no grain): a tube of the facet's open area over the conduit length
    mw = m & ~has_grain
    if mw.any():
        aw = dom.facet_open[mw]
        g[mw] = aw * aw / (8.0 * np.pi * mu * np.maximum(la[mw] + lb[mw], 1e-300))
    return g


def _open_chord(e0, e1, C, r):
    """Length (F,) of the segments ``e0 -> e1`` (F, 3) outside the spheres ``C`` (F, 3, 3), ``r`` (F, 3)
    (the union of the three sphere chords, by inclusion-exclusion of intervals)."""
    d = e1 - e0
    ln = np.linalg.norm(d, axis=1)
    u = d / np.maximum(ln, 1e-300)[:, None]
    tc = np.einsum("fkj,fj->fk", C - e0[:, None, :], u)
    q = np.sum((C - e0[:, None, :]) ** 2, axis=2) - tc ** 2
    half = np.sqrt(np.maximum(r * r - q, 0.0))
    a = np.clip(tc - half, 0.0, ln[:, None])
    b = np.clip(tc + half, 0.0, ln[:, None])
    cover = np.sum(b - a, axis=1)
    for i, j in ((0, 1), (0, 2), (1, 2)):
        cover -= np.maximum(np.minimum(b[:, i], b[:, j]) - np.maximum(a[:, i], a[:, j]), 0.0)
    cover += np.maximum(b.min(axis=1) - a.max(axis=1), 0.0)
    return np.maximum(ln - cover, 0.0)


def _wall_functions(dom, axis: int) -> list:
    """Level sets ``phi(x) (n, 3) -> (n,)`` (< 0 inside the sample) of the no-slip walls of flow ``axis``:
    a box's side faces; a cylinder's mantle, and for flow across it also its end faces."""
    lo, hi = dom.lo, dom.hi
    walls = []
    planes = [a for a in range(3) if a != axis]
    if dom.shape == "cylinder":
        cyl = Cylinder.of(dom)
        walls.append(lambda x: cyl.radial(x)[0] - cyl.radius)
        planes = [cyl.axis] if axis != cyl.axis else []
    for a in planes:
        walls.append(lambda x, a=a: lo[a] - x[:, a])
        walls.append(lambda x, a=a: x[:, a] - hi[a])
    return walls


def mirror_wall_factor(dom, axis: int) -> np.ndarray:
    """Multiplier (P,) of the paths of mirror domains (:mod:`porescale.mirror`) for no-slip side walls.

    A path whose throat a wall of flow ``axis`` cuts (in a box: between two cells centred on a face,
    a symmetric quad of a grain, its image and another such pair) keeps the share ``Domains.path_weight``
    of the whole throat's conductance, the part inside the sample. A no-slip wall also wets the open
    chord ``w`` it cuts through the throat, as far as the chord lies inside the sample (on an edge of
    two walls, half of each chord). The hydraulic-radius rule (conductance ~ A^3 / P^2 at the
    same area) scales that share by ``(f P)^2 / (f P + w)^2``, ``P`` the wetted perimeter of the
    whole throat (its grain arcs) and ``f`` the share (1/2 on a face, 1/4 on an edge). On the
    semicircular duct this rule gives 0.373 of the free-slip half against the exact 0.379 (fRe 15.77
    against 16 for the circle). Every other path keeps 1: the wall's effect on the pore bodies of
    the cells it cuts is not modelled.
    """
    out = np.ones(dom.n_paths)
    walls = _wall_functions(dom, axis)
    Pv_all = dom.points[dom.facet_verts]                   # (F, 3, 3)
    chord = np.zeros(len(Pv_all))
    for iw, phi in enumerate(walls):
        f = phi(Pv_all.reshape(-1, 3)).reshape(-1, 3)
        cut = np.flatnonzero((f.min(axis=1) < 0) & (f.max(axis=1) > 0))
        if not len(cut):
            continue
        Pv, fv = Pv_all[cut], f[cut]
        # the segment where the wall cuts each triangle: on the two edges whose ends lie on either side
        e = np.zeros((2, len(cut), 3))
        got = np.zeros(len(cut), np.int64)
        for k in range(3):
            j = (k + 1) % 3
            cross = fv[:, k] * fv[:, j] < 0
            a, b = Pv[:, k].copy(), Pv[:, j].copy()        # bisection on the edge (any level set)
            fa = fv[:, k].copy()
            for _ in range(40):
                m = 0.5 * (a + b)
                fm = phi(m)
                left = np.sign(fm) == np.sign(fa)
                a = np.where(left[:, None], m, a)
                fa = np.where(left, fm, fa)
                b = np.where(left[:, None], b, m)
            x = 0.5 * (a + b)
            first, second = cross & (got == 0), cross & (got == 1)
            e[0][first], e[1][second] = x[first], x[second]
            got += cross
        ok = got >= 2
        w = _open_chord(e[0][ok], e[1][ok], Pv[ok], dom.point_radius[dom.facet_verts[cut[ok]]])
        # only the part of the chord inside the sample wets it (on an edge of two walls: half of each)
        ts = (np.arange(32) + 0.5) / 32
        X = e[0][ok][:, None, :] + ts[None, :, None] * (e[1][ok] - e[0][ok])[:, None, :]
        inside = np.ones(X.shape[:2], bool)
        for jw, other in enumerate(walls):
            if jw != iw:
                inside &= other(X.reshape(-1, 3)).reshape(X.shape[:2]) <= 0
        chord[cut[ok]] += w * inside.mean(axis=1)
    paths = np.unique(dom.facet_path[chord > 0])
    if not len(paths):
        return out
    fw = np.flatnonzero(np.isin(dom.facet_path, paths))     # the facets of those paths only
    side, ang = triangle_shape(Pv_all[fw])
    _, per = triangle_section(side, ang, dom.point_radius[dom.facet_verts[fw]])
    P = np.bincount(dom.facet_path[fw], per, dom.n_paths)[paths]
    w = np.bincount(dom.facet_path, chord, dom.n_paths)[paths]
    share = (dom.path_weight[paths] if dom.path_weight is not None else np.ones(len(paths))) * P
    out[paths] = np.where(share > 0, (share / np.maximum(share + w, 1e-300)) ** 2, 1.0)
    return out


def calibrated_conductance(dom, axis: int = 0, mu: float = 1e-3, side_bc: str = "free-slip") -> np.ndarray:
    """Path conductance (P,) [m^3/(s Pa)]: the facets of each path in parallel (:func:`facet_conductance`).

    Kept in ``dom.cache`` per (mu, side_bc[, axis]): with free-slip walls it does not depend on the
    axis, so the experiments along every axis share one evaluation.
    """
    key = ("calibrated", float(mu), side_bc) + ((int(axis),) if side_bc != "free-slip" else ())
    if key not in dom.cache:
        g = facet_conductance(dom, axis, mu, side_bc)
        dom.cache[key] = np.bincount(dom.facet_path, g, dom.n_paths)
    return dom.cache[key]


# ----------------------------------------------------------------------------- canonical throats (FEM)
def canonical_pair_2d(w: float, rho: float, ell: float, r1: float = 1.0):
    """Snapshot of the 2-D canonical throat: disks r1, rho r1 at gap w r1 on the walls of a channel |x| <= ell r1."""
    r2 = rho * r1
    d = r1 + r2 + w * r1
    return Snapshot(centers=np.array([[0.0, 0.0], [0.0, d]]), radii=np.array([r1, r2]),
                    lo=np.array([-ell * r1, 0.0]), hi=np.array([ell * r1, d]), loading_axis=0, hydraulic_factor=1.0)


def canonical_wall_2d(w: float, ell: float, r: float = 1.0):
    """Snapshot of a disk r centred in a channel |x| <= ell r, |y| <= r + w r (two disk - wall throats)."""
    h = r + w * r
    return Snapshot(centers=np.array([[0.0, 0.0]]), radii=np.array([r]), lo=np.array([-ell * r, -h]),
                    hi=np.array([ell * r, h]), loading_axis=0, hydraulic_factor=1.0)


def throat_radius_3d(d: float, r: float = 1.0) -> float:
    """Equivalent throat radius ``sqrt(A_v / pi)`` of equal spheres r at centre distance d (equilateral)."""
    a, _ = triangle_section(np.full((1, 3), d), np.full((1, 3), np.pi / 3), np.full((1, 3), r))
    return float(np.sqrt(a[0] / np.pi))


def canonical_lattice_3d(d: float, ell: float, r: float = 1.0):
    """Snapshot of the 3-D canonical equilateral throat: the mirror cell [0, d/2] x [0, d sqrt(3)/2] x [-ell, ell]
    (units of r) of a triangular layer of spheres r at centre distance d r; it holds one triangular throat in
    z = 0 (the isosceles cell with equal gaps d - 2)."""
    return canonical_isosceles_3d(d - 2.0, d - 2.0, ell, r)


def isosceles_height(beta: float, lam: float) -> float:
    """Height (units of r) of the isosceles sphere triangle with base gap ``beta`` and leg gaps ``lam``."""
    return float(np.sqrt(max((2.0 + lam) ** 2 - (2.0 + beta) ** 2 / 4.0, 0.0)))


def isosceles_valid(beta: float, lam: float) -> bool:
    """The isosceles cell holds its one throat only if the next row of spheres stays clear: height >= r."""
    return isosceles_height(beta, lam) >= 1.0


def isosceles_triangle(beta: float, lam: float, r: float = 1.0) -> np.ndarray:
    """Vertices (1, 3, 3) of the isosceles throat: base (0, 0)-(a, 0), apex (a/2, h); a = (2 + beta) r."""
    a, h = (2.0 + beta) * r, isosceles_height(beta, lam) * r
    return np.array([[[0.0, 0.0, 0.0], [a, 0.0, 0.0], [a / 2, h, 0.0]]])


def canonical_isosceles_3d(beta: float, lam: float, ell: float, r: float = 1.0):
    """Snapshot of the 3-D isosceles throat: a layer of equal spheres r on a centred rectangular lattice
    (rows ``a = (2 + beta) r`` apart along x, every other row shifted by a/2, rows h apart), whose throats
    are isosceles triangles with base gap ``beta r`` and leg gaps ``lam r``. The mirror cell
    [0, a/2] x [0, h] x [-ell, ell] (its sides are mirror planes of the layer) carries the flow of one
    throat. ``lam = beta`` is the equilateral layer of :func:`canonical_lattice_3d` (d = 2 + beta)."""
    require(isosceles_valid(beta, lam), f"isosceles cell beta={beta}, lam={lam} is too flat (height < r): "
                                        "give a larger leg gap or a smaller base gap")
    a, h = (2.0 + beta) * r, isosceles_height(beta, lam) * r
    c = np.array([[i * a + (j % 2) * a / 2, j * h, 0.0] for i in range(-3, 4) for j in range(-3, 4)])
    lo, hi = np.array([0.0, 0.0, -ell * r]), np.array([a / 2, h, ell * r])
    gap = np.linalg.norm(np.maximum(0, np.maximum(lo[:2] - c[:, :2], c[:, :2] - hi[:2])), axis=1)
    keep = gap < r * (1 - 1e-6)
    return Snapshot(centers=c[keep], radii=np.full(int(keep.sum()), r), lo=lo, hi=hi, loading_axis=2,
                    hydraulic_factor=1.0)


def canonical_wall_3d(d: float, w: float, n: int = 2, r: float = 1.0):
    """Snapshot of a 3-D wall cell: n x n spheres r (spacing d r) in the x-z plane, centred between
    the walls y = 0 and y = 2 (1 + w) r (gap w r to each): every facet of its network has a wall
    point (benchmarks/wall_cell_3d.py; the cell a 3-D wall-throat table would be made on)."""
    d, h = d * r, (1 + w) * r
    c = np.array([[d * (i + 0.5), h, d * (j + 0.5)] for i in range(n) for j in range(n)])
    return Snapshot(centers=c, radii=np.full(len(c), r), lo=np.zeros(3), hi=np.array([n * d, 2 * h, n * d]),
                    loading_axis=2, hydraulic_factor=1.0)


def fem_conductance(snap, resolution: float, side_bc: str = "free-slip") -> tuple[float, int]:
    """Conductance per throat of a canonical cell by the FEM Stokes solve (mu = 1): (g, unknowns).

    2-D per unit thickness; the one-disk wall cell holds two throats (halved; ``side_bc="no-slip"``
    for the no-slip wall throat). ``g = k A / L`` with the cell's cross-section ``A`` and length
    ``L`` (mu = dp = 1); no near-contact snapping (``g_min = 0``): the gaps are meshed as they are.
    """
    from porescale.stokes import stokes_permeability

    ax = snap.loading_axis
    res = stokes_permeability(snap, ax, resolution=resolution, mu=1.0, g_min=0.0, keep_fields=False,
                              side_bc=side_bc)
    ext = snap.hi - snap.lo
    A = float(np.prod(np.delete(ext, ax)))
    g = res.k * A / float(ext[ax])
    if snap.dim == 2 and snap.n == 1:
        g *= 0.5
    return g, res.n_unknowns


def base_conductance_canonical(kind: str, w_or_d: float, rho: float, ell: float) -> float:
    """``1 / (2 R_base(ell))`` of a canonical cell (r = 1, mu = 1): the denominator of the size factor.

    ``w_or_d``: the gap w / r1 (2-D), the centre distance d / r (3-D lattice) or the base gap (3-D
    isosceles; ``rho`` is then the leg gap)."""
    if kind == "isosceles_3d":
        side, ang = triangle_shape(isosceles_triangle(w_or_d, rho))
        return 1.0 / (2.0 * base_resistance_3d(side, ang, np.ones((1, 3)), np.array([ell]))[0])
    if kind == "pair_2d":
        R = base_resistance_2d(w_or_d, 1.0, rho, ell)[0]
    elif kind == "wall_2d":
        R = base_resistance_2d(w_or_d, 1.0, np.inf, ell)[0]
    else:
        R = base_resistance_3d(np.full((1, 3), w_or_d), np.full((1, 3), np.pi / 3), np.ones((1, 3)),
                               np.array([ell]))[0]
    return 1.0 / (2.0 * R)
