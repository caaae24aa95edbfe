"""Pore-space geometry and meshing for the Stokes permeability (gmsh OCC, in-process).

The pore space is the sample box (or a window of it) minus the union of the grains,
with the grains at their *hydraulic* radii (``Snapshot.hydraulic_radii``: shrunk by
0.9 in 2-D, where touching disks would otherwise seal every pore; 1.0 in 3-D) -- the
same geometry the capillary network sees (Zheng & Elsworth 2012, sec. 3.3, 4.4).

Robustness rules, applied in :func:`prepare_grains` before any boolean:

* grains not intersecting the box are dropped;
* near contacts (``|gap| < g_min * min(r_i, r_j)``, default ``g_min = 0.02``; at a
  symmetry face the gap to the mirror image) are decided once: the narrow half of the band
  and shallow overlaps are bridged by a filler grain at the contact, the rest opened by a
  joint least change of the radii (:func:`prepare_grains`); every change is reported;
* after the boolean, fragments smaller than ``(0.05 r_min)^d`` are dropped, and pore
  regions that do not touch *both* the inlet and the outlet face are dropped
  (they carry no flow and make the Stokes matrix singular).

Mesh size (one parameter, ``resolution``). 2-D: ``resolution / 2`` elements across the
local channel width (distance to the nearest plus the second-nearest surface), capped at
``r / resolution`` along the grains and ``4 r_med / resolution`` in pore bodies
(:func:`channel_size_2d`, handed to gmsh as a background view). 3-D: ``h0 = r_med /
resolution`` in the bulk, ``h0 / 2`` on grain surfaces (Distance + Threshold), and in each
narrow neck of width ``w`` the size follows the local gap ``(w + s^2 / (2 R_eff)) / n_gap``
with ``n_gap = max(1, 0.75 resolution)`` elements across (one Threshold per width class).

Physical groups: ``inlet`` (face ``lo[axis]``), ``outlet`` (face ``hi[axis]``),
``walls`` (other box faces), ``grains`` (grain surfaces) and ``pore``.
Geometry is built in units of ``r_med`` with the box corner at the origin (OCC's
absolute tolerance 1e-7 would otherwise be 0.1 % of a 100 um grain) and the mesh is
scaled back to metres.
"""

from __future__ import annotations

import atexit
import hashlib
import itertools
import os
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np
import numba
from numba import njit
from scipy.spatial import cKDTree

from chemcompact_core.errors import ChemcompactError, require
from porescale.snapshot import Cylinder

G_MIN = 0.02          # near-tangent band, fraction of the smaller radius
SURFACE_REFINE = {2: True, 3: True}    # h0/2 on grain surfaces (False: curvature rule, more nodes)
SLIVER = 0.05         # fragments smaller than (SLIVER * r_min)^dim are dropped
CURVED = {2: True, 3: False}
#: gmsh 3-D algorithm: 1 Delaunay. HXT (10) meshed a 100-sphere pack with ~25 % less CPU and
#: 13 % fewer tets, but its levels refine less regularly: on the simple cubic array
#: (c = 0.125) converged_permeability's error estimate stayed at 0.63 % after 5 levels
#: (Delaunay: 0.32 % after 4), so Richardson needs more levels and the saving is lost
ALGORITHM_3D = 1
#: gmsh's precision of the size integral along each curve (Mesh.LcIntegrationPrecision): its
#: default 1e-9 made 1-D meshing 15x slower than the whole 2-D meshing, and half of 3-D surface
#: meshing (300 spheres: 14.0 -> 7.5 s, the same mesh to 3 tets in 117,600). The meshes differ a
#: little from the default's (the 100-sphere convergence study, docs/stokes.md)
LC_INTEGRATION_PRECISION = 1e-3
ALGORITHM_2D = {2: 5, 3: 6}          # gmsh 2-D / surface algorithm per dimension           # quadratic (curved-wall) solver mesh, see PoreMesh.to_skfem


@dataclass
class PoreMesh:
    """A simplex mesh of the pore space with named boundary facets (skfem numbering)."""

    points: np.ndarray                 # (dim, n_nodes) [m]
    cells: np.ndarray                  # (dim+1, n_cells)
    boundaries: dict                   # name -> node-index array (n_f, dim) of boundary facets
    lo: np.ndarray
    hi: np.ndarray
    axis: int | None
    percolates: bool
    message: str
    stats: dict = field(default_factory=dict)
    grains: tuple | None = None        # (centers (n, dim), radii (n,)) [m] of the meshed (snapped) grains
    cylinder: Cylinder | None = None   # a cylindrical sample (3-D): the "walls" are its mantle (straight-sided
                                       # like the 3-D grain walls: an O(h^2) error that Richardson removes)

    @property
    def dim(self) -> int:
        return self.points.shape[0]

    def scaled(self, origin, s) -> PoreMesh:
        """The same mesh in the frame ``(x - origin) / s`` (points, box and grains)."""
        origin = np.asarray(origin, float)
        g = None if self.grains is None else ((self.grains[0] - origin) / s, self.grains[1] / s)
        return PoreMesh((self.points - origin[:, None]) / s, self.cells, self.boundaries,
                        (self.lo - origin) / s, (self.hi - origin) / s, self.axis, self.percolates,
                        self.message, self.stats, g,
                        None if self.cylinder is None else self.cylinder.scaled(origin, s))

    def to_skfem(self, curved: bool | None = None):
        """Return the skfem mesh with ``mesh.boundaries`` set from the physical groups.

        ``curved`` (default ``CURVED[dim]``): a quadratic mesh (``MeshTri2``/``MeshTet2``)
        whose grain-facet edge midpoints lie on the grain circles/spheres, so the P2 elements
        see the true curved walls (isoparametric); a straight-chord polygon widens every
        throat by the sag ``h^2 / (8 r)``, an error that otherwise dominates k in narrow necks.
        """
        from skfem import MeshTet, MeshTet2, MeshTri, MeshTri2
        dim = self.dim
        m = (MeshTri if dim == 2 else MeshTet)(self.points, self.cells)
        _set_entities(m)
        b = {k: match_facets(m.facets, v) for k, v in self.boundaries.items()}
        gf = b.get("grains", np.zeros(0, np.int64))
        if curved is None:
            curved = CURVED[dim]
        if curved and self.grains is not None and len(gf) and len(self.grains[1]):
            import dataclasses

            from skfem.quadrature import get_quadrature
            m2 = (MeshTri2 if dim == 2 else MeshTet2).from_mesh(m)
            gc, gr = self.grains
            nv = m.nvertices
            ge = gf if dim == 2 else np.unique(m.f2e[:, gf])     # grain edges (P2 dof = nv + edge)
            X = m2.doflocs[:, nv + ge].T                          # their midpoints
            kk = min(8, len(gr))
            _, ii = cKDTree(gc).query(X, k=kk)
            ii = ii.reshape(len(X), kk)
            dd = np.abs(np.linalg.norm(X[:, None, :] - gc[ii], axis=2) - gr[ii])
            g = ii[np.arange(len(X)), np.argmin(dd, axis=1)]
            v = X - gc[g]
            doflocs = m2.doflocs.copy()
            doflocs[:, nv + ge] = (gc[g] + gr[g, None] * v / np.linalg.norm(v, axis=1)[:, None]).T
            mc = dataclasses.replace(m2, doflocs=doflocs)
            # a thin element whose opposite vertex lies within the sag of its curved edge
            # would fold: keep those few edges straight (Jacobian ratio checked at the
            # vertices, edge midpoints and an interior quadrature rule)
            Xq = np.hstack([get_quadrature(m.refdom, 4)[0], m2.elem.doflocs.T])
            ratio = mc._mapping().detDF(Xq) / m._mapping().detDF(Xq)
            bad = np.flatnonzero(ratio.min(axis=1) < 0.2)
            fb = np.zeros(0, np.int64)
            if len(bad):
                t2e = m.t2f if dim == 2 else m.t2e
                fb = np.intersect1d(t2e[:, bad].ravel(), ge)
                doflocs[:, nv + fb] = m2.doflocs[:, nv + fb]
                mc = dataclasses.replace(m2, doflocs=doflocs)
            self.stats["n_straight_edges"] = int(len(fb))
            m = mc
        mb = m.with_boundaries(b)
        for a in _ENTITY_CACHE:                 # a dataclasses.replace drops skfem's lazy caches
            if a in vars(m):
                setattr(mb, a, getattr(m, a))
        return mb


_ENTITY_CACHE = ("_facets", "_t2f", "_edges", "_t2e", "_f2t", "_f2e")


def _entity_keys(idx):
    """One int64 key per column of the column-sorted index array ``idx`` (k, n): the
    number in base ``max + 1``, so that key order is the lexicographic column order."""
    base = np.int64(int(idx.max()) + 1 if idx.size else 1)
    key = idx[0].astype(np.int64)
    for row in idx[1:]:
        key = key * base + row
    return key


def _build_entities(t, local):
    """skfem's ``Mesh.build_entities(t, local)`` (sorted entities and the element-to-entity
    map, identical arrays) by one 1-D ``np.unique`` of int64 keys instead of
    ``np.unique(axis=1)``, which sorts rows as opaque records (on a 1,000-sphere pack's
    1.5 M tets the entity builds took ~15 s of a 114-s level)."""
    idx = np.sort(np.hstack([t[ix] for ix in local]), axis=0)
    _, ixa, ixb = np.unique(_entity_keys(idx), return_index=True, return_inverse=True)
    return np.ascontiguousarray(idx[:, ixa]), ixb.reshape((len(local), t.shape[1]))


def _set_entities(m):
    """Fill skfem's lazy facet, edge and facet-to-edge caches of ``m`` with
    :func:`_build_entities`, each where its keys fit in int64 (vertices^(nodes per entity)
    < 2^62: facets of a tet mesh up to ~1.6 M vertices). The bound is per entity: tested
    on the element's node count it skipped every mesh above 46 k vertices (1,000 spheres:
    ~9 s of skfem's ``np.unique(axis=1)`` per million unknowns)."""
    def fits(local):
        return float(m.nvertices) ** len(local[0]) < 2.0 ** 62

    if fits(m.elem.refdom.facets):
        m._facets, m._t2f = _build_entities(m.t, m.elem.refdom.facets)
        if m.dim() == 3 and fits(m.bndelem.refdom.facets):
            m._f2e = _build_entities(m._facets, m.bndelem.refdom.facets)[1]
    if m.elem.refdom.edges is not None and m.dim() == 3 and fits(m.elem.refdom.edges):
        m._edges, m._t2e = _build_entities(m.t, m.elem.refdom.edges)


def match_facets(facets: np.ndarray, nodesets: np.ndarray) -> np.ndarray:
    """Indices into ``facets`` (dim, nf) of the facets given as node sets (n, dim)."""
    if len(nodesets) == 0:
        return np.zeros(0, dtype=np.int64)
    f = np.sort(facets, axis=0)
    g = np.sort(np.asarray(nodesets).T, axis=0)
    keys = _entity_keys(np.hstack([f, g]))
    kf, kg = keys[:f.shape[1]], keys[f.shape[1]:]
    order = np.argsort(kf, kind="stable")
    pos = np.minimum(np.searchsorted(kf[order], kg), len(kf) - 1)
    out = order[pos]
    require(bool(np.all(kf[out] == kg)), "a tagged boundary facet is not a mesh facet: report this mesh as a bug")
    return np.unique(out)


# ----------------------------------------------------------------------------- geometry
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
        # distance from centre to box (0 inside); a cap thinner than g_min r is left out
        out_box = np.maximum(0, np.maximum(lo - centers, centers - hi))
        if cylinder is not None:
            out_box[:, cylinder.perp] = 0.0
            out_box[:, cylinder.perp[0]] = np.maximum(0, cylinder.radial(centers)[0] - cylinder.radius)
        d_out = np.linalg.norm(out_box, axis=1)
        keep = d_out < radii * (1 - g_min)
        info["n_caps_dropped"] = int(np.count_nonzero(~keep & (d_out < radii)))
        centers, radii = centers[keep], radii[keep]
    n = len(radii)
    r0 = radii.copy()
    if n == 0 or g_min == 0:
        return centers, radii, info
    reach = WIDEN_REACH * g_min               # pairs whose gap a change may matter to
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
    feet = np.vstack(feet)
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
    tol = 1e-9 * float(np.min(m)) if len(m) else 0.0
    n_redecided = 0
    ia, ib = ia.astype(np.int64), ib.astype(np.int64)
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
    info["n_pairs_redecided"] = n_redecided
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
    """Exact porosity of the box or cylinder (2-D union area; 3-D slab quadrature to 1e-5)."""
    from chemcompact_core.geometry import porosity_2d, porosity_3d_box, porosity_3d_cylinder
    if cylinder is not None:
        require(cylinder.axis == 2, "a cylinder sample needs its axis along z (axis 2)")
        return float(porosity_3d_cylinder(centers, radii, cylinder.center, cylinder.radius, lo[2], hi[2],
                                          rel_tol=1e-5))
    if periodic:
        centers, radii = periodic_images(centers, radii, lo, hi)
    if len(lo) == 2:
        return float(porosity_2d(centers, radii, lo, hi))
    return float(porosity_3d_box(centers, radii, lo, hi, rel_tol=1e-5))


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


def find_necks(centers, radii, lo, hi, wmax, side_axes, cylinder: Cylinder | None = None):
    """Narrow gaps (width ``0 < w < wmax``) between grains and between grains and the
    faces normal to ``side_axes`` (and the mantle of ``cylinder``). Returns (points (m, dim),
    widths (m,), R_eff (m,))."""
    pts, ws, rs = [], [], []
    if len(radii) > 1:
        tree = cKDTree(centers)
        pairs = tree.query_pairs(2 * radii.max() + wmax, output_type="ndarray")
        if len(pairs):
            ci, cj = centers[pairs[:, 0]], centers[pairs[:, 1]]
            ri, rj = radii[pairs[:, 0]], radii[pairs[:, 1]]
            dv = cj - ci
            d = np.linalg.norm(dv, axis=1)
            w = d - ri - rj
            ok = (w > 0) & (w < wmax)
            u = dv[ok] / d[ok, None]
            pts.append(ci[ok] + u * (ri[ok] + 0.5 * w[ok])[:, None])
            ws.append(w[ok])
            rs.append(ri[ok] * rj[ok] / (ri[ok] + rj[ok]))
    for a in side_axes:
        for face, sign in ((lo[a], 1.0), (hi[a], -1.0)):
            w = sign * (centers[:, a] - face) - radii
            ok = (w > 0) & (w < wmax)
            p = centers[ok].copy()
            p[:, a] = face + sign * 0.5 * w[ok]
            pts.append(p)
            ws.append(w[ok])
            rs.append(radii[ok])
    if cylinder is not None and len(radii):
        rr, u = cylinder.radial(centers)
        w = cylinder.radius - rr - radii
        ok = (w > 0) & (w < wmax)
        p = centers[ok].copy()
        p[:, cylinder.perp] = np.asarray(cylinder.center) + (cylinder.radius - 0.5 * w[ok])[:, None] * u[ok]
        pts.append(p)
        ws.append(w[ok])
        rs.append(radii[ok])
    if not pts:
        return np.zeros((0, centers.shape[1])), np.zeros(0), np.zeros(0)
    return np.vstack(pts), np.concatenate(ws), np.concatenate(rs)


def _sphere_samples(C, R, spacing, lo, hi):
    """Points on the grain circles/spheres, about ``spacing`` apart, near the box."""
    dim = C.shape[1]
    out = []
    for c, r in zip(C, R):
        if dim == 2:
            m = max(8, int(np.ceil(2 * np.pi * r / spacing)))
            t = 2 * np.pi * np.arange(m) / m
            p = c + r * np.column_stack([np.cos(t), np.sin(t)])
        else:
            m = max(20, int(np.ceil(4 * np.pi * r * r / spacing ** 2)))
            k = np.arange(m) + 0.5                      # Fibonacci sphere
            z = 1 - 2 * k / m
            phi = np.pi * (1 + 5 ** 0.5) * k
            rho = np.sqrt(1 - z * z)
            p = c + r * np.column_stack([rho * np.cos(phi), rho * np.sin(phi), z])
        ok = np.all((p >= lo - spacing) & (p <= hi + spacing), axis=1)
        out.append(p[ok])
    return np.vstack(out) if out else np.zeros((0, dim))


# ----------------------------------------------------------------------------- 2-D size function
GAP_ELEMENTS = 0.5    # 2-D: P2 elements across a local channel width, per unit resolution
CIRC_ELEMENTS = 1.0   # 2-D: elements per radian of a grain surface, per unit resolution
WEDGE_WIDTH = 0.5     # 2-D: channel width (x r_med) below which a wedge between overlapping grains stops refining


def channel_size_2d(X, C, R, L, side_axes, resolution, tree=None):
    """Mesh size [model units] at points ``X`` (m, 2) from the local channel width.

    ``W = d1 + d2``, the distances to the nearest and the second-nearest surface (grain
    or side wall), is the local width of the pore channel; the size is
    ``W / (GAP_ELEMENTS * resolution)`` -- a fixed number of P2 elements across every
    throat and pore, which is what controls the error of the throat conductances --
    capped by ``r / (CIRC_ELEMENTS * resolution)`` (surface curvature, r of the nearest
    grain) and ``4 / resolution`` in pore bodies (r_med = 1). In the wedge between two overlapping grains
    the width goes to zero but carries no flow, so there it stops refining at
    ``WEDGE_WIDTH``.
    """
    X = np.asarray(X, float)
    n = len(R)
    h_max = 4.0 / resolution
    if n == 0:
        return np.full(len(X), h_max)
    if tree is None:
        tree = cKDTree(C)
    k = min(8, n)
    dist, idx = tree.query(X, k=k)
    dist = dist.reshape(len(X), k)
    idx = idx.reshape(len(X), k)
    d = dist - R[idx]
    o = np.argsort(d, axis=1)
    d = np.take_along_axis(d, o, 1)
    idx = np.take_along_axis(idx, o, 1)
    d1 = np.maximum(d[:, 0], 0.0)
    i1 = idx[:, 0]
    if k > 1:
        d2 = np.maximum(d[:, 1], 0.0)
        wedge = np.linalg.norm(C[i1] - C[idx[:, 1]], axis=1) < R[i1] + R[idx[:, 1]]
    else:
        d2 = np.full(len(X), np.inf)
        wedge = np.zeros(len(X), bool)
    for a in side_axes:
        dw = np.maximum(np.minimum(X[:, a], L[a] - X[:, a]), 0.0)
        cw = np.minimum(C[i1, a], L[a] - C[i1, a]) < R[i1]       # nearest grain cuts this wall
        closer = dw < d2
        wedge = np.where(closer, cw, wedge)
        d2 = np.where(closer, dw, d2)
    W = d1 + d2
    W = np.where(wedge, np.maximum(W, WEDGE_WIDTH), W)
    h = W / (GAP_ELEMENTS * resolution)
    h = np.minimum(h, R[i1] / (CIRC_ELEMENTS * resolution))
    return np.minimum(h, h_max)


def _points_along(curve, hfun, n_probe):
    """Points along a parametrised closed/open curve spaced by the local size."""
    t = np.linspace(0.0, 1.0, n_probe)
    x = curve(t)
    h = hfun(x)
    ds = np.linalg.norm(np.diff(x, axis=0), axis=1)
    hm = 0.5 * (h[1:] + h[:-1])
    cum = np.concatenate([[0.0], np.cumsum(ds / hm)])
    m = max(int(np.ceil(cum[-1] * 1.5)), 4)
    tt = np.interp(np.linspace(0, cum[-1], m + 1), cum, t)
    return curve(tt)


def size_background_2d(C, R, L, side_axes, resolution, C_size=None, R_size=None):
    """Background triangulation (points (m, 2), triangles (nt, 3), sizes (m,)) of
    :func:`channel_size_2d`: points on every grain circle and box edge spaced by the
    local size, plus a coarse grid in the pore bodies; gmsh interpolates it linearly
    (a PostView field, one octree lookup per evaluation instead of many Distance fields).
    ``C_size, R_size`` (default ``C, R``): the grains the channel width is measured to --
    in a periodic cell every image around it, so that the gap between a grain and the
    neighbouring image across a face is refined even where that image is outside."""
    from scipy.spatial import Delaunay
    if C_size is None:
        C_size, R_size = C, R
    tree = cKDTree(C_size) if len(R_size) else None

    def hfun(x):
        return channel_size_2d(x, C_size, R_size, L, side_axes, resolution, tree)

    pts = []
    n_probe = 256
    if len(R):
        th = np.linspace(0, 2 * np.pi, n_probe)
        ring = np.column_stack([np.cos(th), np.sin(th)])
        # probe all circles at once, then place points per circle by the size integral
        Xp = (C[:, None, :] + R[:, None, None] * ring[None]).reshape(-1, 2)
        inside = np.all((Xp > -0.5) & (Xp < L + 0.5), axis=1)
        hp = np.full(len(Xp), np.inf)
        hp[inside] = hfun(Xp[inside])
        hp = hp.reshape(len(R), n_probe)
        hmin = np.minimum(hp[:, 1:], hp[:, :-1])
        cum = np.concatenate([np.zeros((len(R), 1)), np.cumsum((2 * np.pi / (n_probe - 1)) * R[:, None] / hmin, axis=1)], axis=1)
        for g in np.flatnonzero(np.isfinite(cum[:, -1])):
            m = max(int(np.ceil(cum[g, -1] * 1.5)), 8)
            tt = np.interp(np.linspace(0, cum[g, -1], m, endpoint=False), cum[g], th)
            pts.append(C[g] + R[g] * np.column_stack([np.cos(tt), np.sin(tt)]))
    corners = np.array([[0, 0], [L[0], 0], [L[0], L[1]], [0, L[1]], [0, 0]], float)
    for a, b in itertools.pairwise(corners):
        pts.append(_points_along(lambda t, a=a, b=b: a + t[:, None] * (b - a), hfun, 4 * int(np.ceil(np.linalg.norm(b - a) * resolution * 8)) + 2))
    hg = 2.0 / resolution
    gx = np.arange(-hg, L[0] + 2 * hg, hg)
    gy = np.arange(-hg, L[1] + 2 * hg, hg)
    G = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)
    if tree is not None:
        dd, ii = tree.query(G)
        G = G[dd - R_size[ii] > 0.25 * hg]
    pts.append(G)
    P = np.vstack(pts)
    P = np.unique(np.round(P, 9), axis=0)
    H = hfun(P)
    tri = Delaunay(P).simplices
    return P, tri, H


_SOLID_CACHE: dict = {}     # key -> (BREP path, sub-box report) of the last 3-D pore solid (one entry)

#: 3-D packs of more than SUBBOX_MIN_GRAINS grains are cut as sub-boxes of about SUBBOX_GRAINS
#: grains each, glued by an OCC fragment: the cut time grows faster than the grain count (1,299
#: grains in one piece 10.9 s; 3,877 grains fused then cut 264 s, per 2x2x2 sub-box 3-10 s each)
#: (docs/stokes.md, "3,000 spheres").
SUBBOX_MIN_GRAINS = 1500
SUBBOX_GRAINS = 600


def subbox_counts(n_grains: int, L) -> tuple[int, ...]:
    """Sub-boxes per axis for a pack of ``n_grains`` in a box of extent ``L``: one up to
    :data:`SUBBOX_MIN_GRAINS` grains; else the axis with the longest sub-box edge gets one more
    sub-box until each holds at most about :data:`SUBBOX_GRAINS` grains."""
    m = np.ones(len(L), int)
    if n_grains <= SUBBOX_MIN_GRAINS:
        return tuple(int(v) for v in m)
    while n_grains / np.prod(m) > SUBBOX_GRAINS:
        m[int(np.argmax(np.asarray(L, float) / m))] += 1
    return tuple(int(v) for v in m)


def split_planes(C, R, L, counts, window=0.2, n_try=201):
    """Interior cut planes per axis for :func:`subbox_counts` sub-boxes (model units).

    Each plane sits within ``window`` of a sub-box edge from its uniform position, where it is
    farthest from every grain's tangent plane (``c_a +- r``: no tiny circle or cap) and from
    every narrow neck (centre gap below 0.25 r: no two nearly touching circles on the plane).
    The union of the sub-boxes is the box, so the pore space is exactly the same.
    """
    tree = cKDTree(C)
    pairs = tree.query_pairs(2.5 * float(R.max()), output_type="ndarray") if len(R) > 1 else np.zeros((0, 2), int)
    if len(pairs):
        gap = np.linalg.norm(C[pairs[:, 0]] - C[pairs[:, 1]], axis=1) - R[pairs[:, 0]] - R[pairs[:, 1]]
        pairs = pairs[gap < 0.25 * np.minimum(R[pairs[:, 0]], R[pairs[:, 1]])]
    out = []
    for a, m in enumerate(counts):
        step = L[a] / m
        avoid = np.concatenate([C[:, a] - R, C[:, a] + R]
                               + ([0.5 * (C[pairs[:, 0], a] + C[pairs[:, 1], a])] if len(pairs) else []))
        avoid = np.sort(avoid)
        planes = []
        for j in range(1, m):
            cand = j * step + np.linspace(-window, window, n_try) * step
            i = np.clip(np.searchsorted(avoid, cand), 1, len(avoid) - 1) if len(avoid) > 1 else None
            dist = (np.minimum(np.abs(cand - avoid[i - 1]), np.abs(cand - avoid[i])) if i is not None
                    else np.abs(cand - (avoid[0] if len(avoid) else -np.inf)))
            planes.append(float(cand[int(np.argmax(dist))]))
        out.append(np.array(planes))
    return out


#: retries for an OCC cut that comes back broken (a box minus spheres with negative-volume pieces:
#: the sub-box of 619 grains of the 3,000-sphere pack in docs/stokes.md); each is tried in turn
CUT_STRATEGIES = ("one cut", "4 chunks", "fuse then cut", "fuzzy 1e-5")


def _reaching(C, R, blo, bhi):
    """Indices of the spheres whose bounding cubes reach into the box ``[blo, bhi]``."""
    return np.nonzero(np.all((C + R[:, None] > blo) & (C - R[:, None] < bhi), axis=1))[0]


def _cut_box(occ, blo, bhi, C, R, strategy, cyl: Cylinder | None = None):
    """Box ``[blo, bhi]`` (or the cylinder ``cyl`` between its faces normal to the axis) minus the
    spheres that reach into it, in the current OCC model, by one of :data:`CUT_STRATEGIES`;
    returns the result's volume tags."""
    import gmsh
    near = _reaching(C, R, blo, bhi)
    if cyl is None:
        obj = [(3, occ.addBox(*blo, *(bhi - blo)))]
    else:
        base = np.zeros(3)
        base[cyl.perp] = cyl.center
        base[cyl.axis] = blo[cyl.axis]
        along = np.zeros(3)
        along[cyl.axis] = bhi[cyl.axis] - blo[cyl.axis]
        obj = [(3, occ.addCylinder(*base, *along, cyl.radius))]
    if not len(near):
        return obj
    parts = np.array_split(near, 4) if strategy == "4 chunks" else [near]
    if strategy == "fuzzy 1e-5":
        gmsh.option.setNumber("Geometry.ToleranceBoolean", 1e-5)
    try:
        for part in parts:
            tools = [(3, occ.addSphere(C[k, 0], C[k, 1], C[k, 2], R[k])) for k in part]
            if strategy == "fuse then cut" and len(tools) > 1:
                tools, _ = occ.fuse(tools[:1], tools[1:])
            obj, _ = occ.cut(obj, tools, removeObject=True, removeTool=True)
    finally:
        gmsh.option.setNumber("Geometry.ToleranceBoolean", 0.0)
    return obj


def _pore_volume_mc(blo, bhi, C, R, n_points=40_000, cyl: Cylinder | None = None):
    """Pore volume of the box ``[blo, bhi]`` (or of the cylinder ``cyl`` in it) from ``n_points``
    fixed random points (standard error ~0.5 % for a pore fraction near 0.5): the reference of
    :func:`_valid_cut`."""
    box = float(np.prod(bhi - blo))
    X = blo + np.random.default_rng(0).random((n_points, len(blo))) * (bhi - blo)
    if cyl is not None:
        box = float(np.pi * cyl.radius ** 2 * (bhi[cyl.axis] - blo[cyl.axis]))
        X = X[cyl.radial(X)[0] <= cyl.radius]
    near = _reaching(C, R, blo, bhi)
    if not len(near) or not len(X):
        return box
    d, i = cKDTree(C[near]).query(X, k=min(16, len(near)))
    d, i = d.reshape(len(X), -1), i.reshape(len(X), -1)
    return box * (1.0 - np.any(d < R[near][i], axis=1).mean())


def _valid_cut(occ, vols, box, pore):
    """A cut of a box of volume ``box`` is sound when no piece has negative volume and the total
    is within 3 % of the estimated pore volume ``pore`` (:func:`_pore_volume_mc`; a broken cut is
    off by far more)."""
    m = np.array([occ.getMass(*v) for v in vols])
    return bool(len(m) and m.min() >= -1e-9 * box and abs(m.sum() - pore) <= 0.03 * pore)


def _cut_pieces(occ, C, R, L, planes, cyl: Cylinder | None = None):
    """Box minus spheres as sub-box pieces glued by an OCC fragment (one piece: a plain cut).

    Each sub-box is cut in a model of its own (the OCC cut slows down with every shape already
    in the model: 3.3 -> 46 s per sub-box of the 3,000-sphere pack in one model, 3-10 s each
    alone), checked by :func:`_valid_cut` and retried by the next of :data:`CUT_STRATEGIES`
    when broken, then written as BREP and read into the caller's model. Returns the strategy
    used per sub-box."""
    import gmsh
    edges = [np.concatenate([[0.0], p, [L[a]]]) for a, p in enumerate(planes)]
    main = gmsh.model.getCurrent()
    pieces, used, paths = [], [], []
    try:
        for idx in itertools.product(*(range(len(e) - 1) for e in edges)):
            blo = np.array([edges[a][i] for a, i in enumerate(idx)])
            bhi = np.array([edges[a][i + 1] for a, i in enumerate(idx)])
            box = float(np.prod(bhi - blo)) if cyl is None else float(np.pi * cyl.radius ** 2 * L[cyl.axis])
            pore = _pore_volume_mc(blo, bhi, C, R, cyl=cyl)
            for strategy in CUT_STRATEGIES:
                gmsh.model.add(f"subbox-{len(paths)}")
                vols = _cut_box(occ, blo, bhi, C, R, strategy, cyl)
                occ.synchronize()
                ok = _valid_cut(occ, vols, box, pore)
                if ok:
                    fd, path = tempfile.mkstemp(prefix="chemcompact-subbox-", suffix=".brep")
                    os.close(fd)
                    paths.append(path)
                    gmsh.write(path)
                gmsh.model.remove()
                gmsh.model.setCurrent(main)
                if ok:
                    used.append(strategy)
                    break
            else:
                raise ChemcompactError(
                    f"the OCC boolean (box minus spheres) failed on sub-box {list(idx)} of "
                    f"{[len(e) - 1 for e in edges]} with every strategy {list(CUT_STRATEGIES)}: "
                    "perturb the pack slightly or report it")
        for path in paths:
            pieces += occ.importShapes(path)
    finally:
        for path in paths:
            if os.path.exists(path):
                os.remove(path)
    if len(pieces) > 1 and any(len(p) for p in planes):
        # conformal interfaces between the sub-boxes. The pieces only touch on the planes, so
        # OCC's full glue mode applies (faces coincide or are apart): 98 s against 280 s on the
        # 3,000-sphere pack, the same 10 volumes and 24 shared faces
        gmsh.option.setNumber("Geometry.OCCBooleanGlue", 2)
        try:
            occ.fragment(pieces[:1], pieces[1:])
        finally:
            gmsh.option.setNumber("Geometry.OCCBooleanGlue", 0)
    return used


def _pore_solid_3d(occ, C, R, L, cyl: Cylinder | None = None):
    """Add the 3-D pore solid (box, or the cylinder ``cyl``, minus spheres, model units) to the OCC
    model; returns its sub-box report (``subboxes``, ``split_planes``, ``cut_retries``, ``t_boolean``).
    A cylinder is cut in one piece.

    The boolean is the same at every mesh level of a pack (snapping does not depend on the
    resolution) and costs ~11 s for 1,000 spheres; it is made once, written as BREP and read
    back (0.3 s). Every level, the first included, meshes the read-back shape, so all levels
    mesh the same entities. Packs above :data:`SUBBOX_MIN_GRAINS` grains are cut per sub-box
    (:func:`split_planes`) and glued by a fragment: the pore space is then several volumes
    with shared interface faces, which :func:`build_pore_mesh` joins into regions.
    """
    import gmsh

    counts = subbox_counts(len(R), L) if cyl is None else (1, 1, 1)
    ckey = [] if cyl is None else [cyl.axis, *cyl.center, cyl.radius]
    key = hashlib.sha1(np.ascontiguousarray(np.hstack([C.ravel(), R, L, counts, ckey])).tobytes()).hexdigest()
    path, info = _SOLID_CACHE.get(key, (None, None))
    if path is None or not os.path.exists(path):
        _drop_solid_cache()
        t0 = time.perf_counter()
        planes = split_planes(C, R, L, counts) if max(counts) > 1 else [np.zeros(0)] * 3
        # built in a model of its own, dropped whole once written: removing the entities one by
        # one (occ.remove) took 167 s on the 3,000-sphere solid, dropping the model 0.14 s
        main = gmsh.model.getCurrent()
        gmsh.model.add("pore-solid")
        try:
            strategies = _cut_pieces(occ, C, R, L, planes, cyl)
            fd, path = tempfile.mkstemp(prefix="chemcompact-pore-", suffix=".brep")
            os.close(fd)
            occ.synchronize()
            gmsh.write(path)
        finally:
            gmsh.model.remove()
            gmsh.model.setCurrent(main)
        info = dict(subboxes=list(counts), split_planes=[p.tolist() for p in planes],
                    cut_retries=sum(u != CUT_STRATEGIES[0] for u in strategies),
                    t_boolean=time.perf_counter() - t0)
        _SOLID_CACHE[key] = (path, info)
    occ.importShapes(path)
    return dict(info)


@atexit.register
def _drop_solid_cache():
    """Remove the cached BREP file(s) and forget them (at a new pack, and at exit)."""
    for path, _ in _SOLID_CACHE.values():
        if os.path.exists(path):
            os.remove(path)
    _SOLID_CACHE.clear()


#: gmsh threads for 3-D meshes (0: numba's thread count, what a sweep worker was given; capped at 8).
#: The default 1 keeps every mesh bit-reproducible: with threads gmsh meshes surfaces in parallel
#: (300 spheres: surface meshing 7.5 -> 4.8 s wall on 2 threads), but the mesh then varies by a few
#: elements from run to run (60 spheres: 30,316 or 30,317 tets), so k varies at ~1e-5.
#: 2-D meshes one surface: always one thread.
MESH_THREADS = 1
MAX_MESH_THREADS = 8


def mesh_threads(dim: int) -> int:
    """gmsh threads for a ``dim``-D mesh (:data:`MESH_THREADS`)."""
    if dim != 3:
        return 1
    n = MESH_THREADS if MESH_THREADS > 0 else numba.get_num_threads()
    return int(max(1, min(MAX_MESH_THREADS, n)))


def _on_face(bb, dim, a, value, eps):
    return abs(bb[a] - value) < eps and abs(bb[a + 3] - value) < eps


def build_pore_mesh(centers, radii, lo, hi, axis=0, resolution=6.0, g_min=G_MIN,
                    side_axes=None, periodic=False, order_check=True, verbose=False,
                    surface_refine: bool | None = None, side_bc: str = "free-slip",
                    cylinder: Cylinder | None = None) -> PoreMesh:
    """Mesh box ``[lo, hi]`` minus the grains (already at hydraulic radii).

    ``axis``: flow axis (inlet at ``lo[axis]``, outlet at ``hi[axis]``); regions not
    touching both are dropped. ``side_bc`` only sets how near-contact snapping judges
    the gap at a side face (:func:`prepare_grains`: to the mirror image for
    ``"free-slip"``, to the wall for ``"no-slip"``). With ``periodic=True`` (2-D only)
    the grains are those of one cell: they are snapped through their periodic images,
    imaged across the faces (:func:`periodic_images`), the size function sees every
    image, and the opposite faces get matching meshes (gmsh ``setPeriodic``); only
    regions touching no face are dropped. ``stats`` holds the snapping report
    (:func:`prepare_grains`) and the message says when any grain was changed.
    ``cylinder`` (3-D, flow along its axis): the sample is that cylinder between the box faces
    normal to ``axis``; its mantle is the boundary ``"walls"``, a no-slip wall (``side_bc`` must be
    ``"no-slip"``); ``stats["cross_section"]`` is its area pi R^2 (the k of the flow-through experiment).
    """
    import gmsh

    t0 = time.perf_counter()
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    dim = len(lo)
    require(dim in (2, 3), f"dimension {dim} is not supported: give 2-D or 3-D geometry")
    require(resolution > 0, f"resolution {resolution} is not positive: give elements per median radius > 0")
    require(periodic or 0 <= axis < dim, f"flow axis {axis} is out of range: use 0..{dim - 1}")
    require(side_bc in ("free-slip", "no-slip"), f"side_bc {side_bc!r} is unknown: use 'free-slip' or 'no-slip'")
    require(not periodic or dim == 2, "periodic meshes are 2-D only: use a flow-through solve in 3-D")
    if cylinder is not None:
        require(dim == 3 and not periodic, "a cylinder sample is 3-D: give a 3-D box around it")
        require(cylinder.axis == axis == 2, f"Stokes on a whole cylinder flows along its axis (z): axis {axis} "
                                            "needs a window (porescale.stokes.cylinder_window)")
        require(side_bc == "no-slip", "the cylinder mantle is a no-slip wall: give side_bc='no-slip' "
                                      "(free-slip needs a window, porescale.stokes.cylinder_window)")
    if periodic:
        c, r, snap = prepare_grains(centers, radii, lo, hi, g_min, periodic=True)
        shift = periodic_shift(c, r, lo, hi, g_min)
        c = lo + np.mod(c - lo - shift, hi - lo)
        snap["periodic_shift"] = shift
        c_size, r_size = tile_images(c, r, lo, hi)      # what the size function sees
        c, r = periodic_images(c, r, lo, hi)             # what is meshed
    else:
        ff = np.full(dim, 2.0 if side_bc == "free-slip" else 1.0)
        if cylinder is not None:
            ff[:] = 0.0           # the box faces along the axis only touch the mantle
        ff[axis] = 2.0            # inlet/outlet: normal inflow is a mirror condition
        c, r, snap = prepare_grains(centers, radii, lo, hi, g_min, face_factor=ff, cylinder=cylinder)
        c_size, r_size = c, r
    snap_msg = snap_message(snap)
    r_med = float(np.median(radii)) if len(radii) else float(np.min(hi - lo)) / 10
    s = r_med                      # length scale of the OCC model
    C = (c - lo) / s
    R = r / s
    L = (hi - lo) / s
    h0 = 1.0 / resolution
    n_gap = max(1.0, 0.75 * resolution)   # elements across a 3-D neck: in proportion, so levels refine alike
    if side_axes is None:
        side_axes = [] if (periodic or cylinder is not None) else [a for a in range(dim) if a != axis]
    cyl_m = None if cylinder is None else cylinder.scaled(lo, s)
    stats = dict(n_grains=int(len(r)), resolution=float(resolution), h0=h0 * s, **snap)
    if cylinder is not None:
        stats["cross_section"] = float(np.pi * cylinder.radius ** 2)

    # interruptible=False: gmsh would set SIGINT to SIG_DFL (kill without a word, never restored) and
    # fail outside the main thread (Dask workers); Python's handler stays, Ctrl-C raises on return.
    nt = mesh_threads(dim)
    gmsh.initialize(["", "-nt", str(nt)], readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 1 if verbose else 0)
        gmsh.option.setNumber("General.Verbosity", 2 if verbose else 0)
        gmsh.option.setNumber("General.NumThreads", nt)
        gmsh.model.add("pore")
        occ = gmsh.model.occ
        if dim == 2:
            box = occ.addRectangle(0, 0, 0, L[0], L[1])
            tools = [(2, occ.addDisk(C[k, 0], C[k, 1], 0, R[k], R[k])) for k in range(len(R))]
            if tools:
                occ.cut([(dim, box)], tools, removeObject=True, removeTool=True)
        else:
            stats.update(_pore_solid_3d(occ, C, R, L, cyl_m))
        occ.synchronize()
        ents = [e for e in gmsh.model.getEntities(dim)]
        eps = 1e-6 * max(1.0, float(L.max()))
        tiny = (SLIVER * (R.min() if len(R) else 1.0)) ** dim
        keep, drop = [], []
        n_isolated = n_sliver = 0
        face_of = {}                 # boundary entity -> ('inlet'|'outlet'|'walls'|'grains')

        def classify(bdim, btag):
            if (bdim, btag) in face_of:
                return face_of[(bdim, btag)]
            bb = gmsh.model.getBoundingBox(bdim, btag)
            name = "grains"
            if cyl_m is not None and bdim == 2 and gmsh.model.getType(bdim, btag) == "Cylinder":
                name = "walls"
            for a in range(dim):
                if _on_face(bb, dim, a, 0.0, eps):
                    name = ("inlet" if (not periodic and a == axis) else f"lo{a}")
                elif _on_face(bb, dim, a, L[a], eps):
                    name = ("outlet" if (not periodic and a == axis) else f"hi{a}")
            if name.startswith(("lo", "hi")) and not periodic:
                name = "walls"
            face_of[(bdim, btag)] = name
            return name

        # regions: volumes joined through shared faces (the sub-box interfaces of a large 3-D pack;
        # a one-piece cut gives one volume per region)
        bnd_of = {e: [(b[0], abs(b[1])) for b in gmsh.model.getBoundary([e], combined=False, oriented=False,
                                                                          recursive=False)] for e in ents}
        parent = list(range(len(ents)))

        def root(i):
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        owner = {}
        for i, e in enumerate(ents):
            for b in bnd_of[e]:
                if b in owner:
                    parent[root(i)] = root(owner[b])
                else:
                    owner[b] = i
        regions: dict[int, list] = {}
        for i, e in enumerate(ents):
            regions.setdefault(root(i), []).append(e)
        for vols in regions.values():
            mass = sum(occ.getMass(*e) for e in vols)
            names = {classify(*b) for e in vols for b in bnd_of[e]}
            # periodic: a small piece on a face is part of a pore wrapped across the cell (a grain
            # passing near a corner); dropping it would leave its face curves unmatched
            if mass < tiny and not (periodic and any(n != "grains" for n in names)):
                drop += vols
                n_sliver += 1
            elif periodic:
                if any(n != "grains" for n in names):
                    keep += vols
                else:
                    drop += vols
                    n_isolated += 1
            elif "inlet" in names and "outlet" in names:
                keep += vols
            else:
                drop += vols
                n_isolated += 1
        n_kept = len(regions) - n_sliver - n_isolated
        stats.update(n_regions=len(regions), n_regions_kept=n_kept, n_regions_isolated=n_isolated,
                     n_slivers=n_sliver, n_volumes=len(ents), t_geometry=time.perf_counter() - t0)
        if not keep:
            msg = ((f"no pore region of the periodic cell reaches a face ({len(regions)} closed regions)" if periodic
                    else f"pore space does not percolate along axis {axis}: no pore region touches both "
                         f"the inlet and the outlet face ({len(regions)} regions)")
                   + (f"; {snap_msg}" if snap_msg else ""))
            return PoreMesh(np.zeros((dim, 0)), np.zeros((dim + 1, 0), int), {}, lo, hi, axis,
                            False, msg, stats, cylinder=cylinder)
        if drop:
            occ.remove(drop, recursive=True)
            occ.synchronize()
        # boundary faces of the kept volumes; a face shared by two of them is an interface, not a boundary
        seen: dict = {}
        for e in keep:
            for b in bnd_of[e]:
                seen[b] = seen.get(b, 0) + 1
        groups: dict[str, list[int]] = {}
        for b, count in seen.items():
            if count == 1:
                groups.setdefault(classify(*b), []).append(b[1])
        for name, tags in groups.items():
            gmsh.model.addPhysicalGroup(dim - 1, sorted(set(tags)), name=name)
        gmsh.model.addPhysicalGroup(dim, [e[1] for e in keep], name="pore")

        if periodic:
            _set_periodic_2d(groups, L, eps)

        # ---- mesh size
        fld = gmsh.model.mesh.field
        if dim == 2:
            t_s = time.perf_counter()
            P, tri, H = size_background_2d(C, R, L, side_axes, resolution,
                                           (c_size - lo) / s, r_size / s)
            vtag = gmsh.view.add("size")
            n_tri = len(tri)
            data = np.column_stack([P[tri, 0], P[tri, 1], np.zeros((n_tri, 3)), H[tri]]).ravel()
            gmsh.view.addListData(vtag, "ST", n_tri, data)
            fpv = fld.add("PostView")
            fld.setNumber(fpv, "ViewTag", vtag)
            fld.setAsBackgroundMesh(fpv)
            stats.update(n_background=int(len(P)), t_size=time.perf_counter() - t_s)
            gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
            gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
            gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
            gmsh.option.setNumber("Mesh.MeshSizeMax", 4.0 / resolution)
            gmsh.option.setNumber("Mesh.MeshSizeMin", 1e-4 / resolution)
        else:
            _size_fields_3d(fld, occ, groups, C, R, L, h0, n_gap, side_axes, dim, resolution,
                            surface_refine, stats, cyl_m)
        gmsh.option.setNumber("Mesh.LcIntegrationPrecision", LC_INTEGRATION_PRECISION)
        stats["mesh_threads"] = nt
        gmsh.option.setNumber("Mesh.Algorithm", ALGORITHM_2D[dim])
        gmsh.option.setNumber("Mesh.Algorithm3D", ALGORITHM_3D)
        gmsh.option.setNumber("Mesh.Optimize", 1)
        gmsh.option.setNumber("Mesh.SaveAll", 0)
        t1, c1 = time.perf_counter(), time.process_time()
        gmsh.model.mesh.generate(dim - 1)
        stats.update(t_mesh_surface=time.perf_counter() - t1, cpu_mesh_surface=time.process_time() - c1)
        gmsh.model.mesh.generate(dim)
        stats.update(t_mesh=time.perf_counter() - t1, cpu_mesh=time.process_time() - c1)

        # ---- extract (only the kept pore entities)
        ntags, coords, _ = gmsh.model.mesh.getNodes()
        coords = coords.reshape(-1, 3)[:, :dim]
        etype = 2 if dim == 2 else 4
        cells = []
        for e in keep:
            types, _, enodes = gmsh.model.mesh.getElements(dim, e[1])
            for ty, en in zip(types, enodes):
                if ty == etype:
                    cells.append(en.reshape(-1, dim + 1))
        cells = np.vstack(cells).astype(np.int64)
        ftype = 1 if dim == 2 else 2
        bfac = {}
        for name, tags in groups.items():
            lst = []
            for tg in sorted(set(tags)):
                types, _, enodes = gmsh.model.mesh.getElements(dim - 1, tg)
                for ty, en in zip(types, enodes):
                    if ty == ftype:
                        lst.append(en.reshape(-1, dim))
            bfac[name] = np.vstack(lst).astype(np.int64) if lst else np.zeros((0, dim), np.int64)
        quality = None
        if order_check:
            q = []
            for e in keep:
                types, etags, _ = gmsh.model.mesh.getElements(dim, e[1])
                for ty, et in zip(types, etags):
                    if ty == etype and len(et):
                        q.append(gmsh.model.mesh.getElementQualities(et, "minSICN"))
            quality = np.concatenate(q)
    finally:
        gmsh.finalize()

    # renumber to the used nodes; in 3-D nodes and cells in Z-order (spatial_order)
    tag_to_row = np.full(int(ntags.max()) + 1, -1, dtype=np.int64)
    tag_to_row[ntags] = np.arange(len(ntags))
    used = np.unique(cells)
    if dim == 3:
        used = used[spatial_order(coords[tag_to_row[used]], np.zeros(dim), L)]
    new = np.full(int(ntags.max()) + 1, -1, dtype=np.int64)
    new[used] = np.arange(len(used))
    pts = coords[tag_to_row[used]].T * s + lo[:, None]
    t_ = new[cells].T
    if dim == 3:
        t_ = np.ascontiguousarray(t_[:, spatial_order(pts[:, t_].mean(axis=1).T, lo, hi)])
    bfac = {k: new[v] for k, v in bfac.items()}
    for k, v in bfac.items():
        require(bool(np.all(v >= 0)), f"boundary '{k}' has nodes outside the pore mesh: report this geometry as a bug")
    stats.update(n_nodes=int(pts.shape[1]), n_cells=int(t_.shape[1]), t_total=time.perf_counter() - t0)
    if quality is not None:
        stats.update(min_quality=float(quality.min()), q01=float(np.quantile(quality, 0.01)))
    msg = ("periodic cell meshed" if periodic else
           f"pore space percolates along axis {axis} ({n_kept} of {len(regions)} regions kept)")
    if snap_msg:
        msg += f"; {snap_msg}"
    return PoreMesh(np.ascontiguousarray(pts), np.ascontiguousarray(t_), bfac, lo, hi,
                    None if periodic else axis, True, msg, stats, (c.copy(), r.copy()), cylinder)


def morton_keys(X, lo, hi, bits=21):
    """Z-order (Morton) keys of the points ``X`` (n, 3) in the box ``[lo, hi]``: ``bits`` per
    axis, interleaved into one uint64."""
    span = np.maximum(np.asarray(hi, float) - np.asarray(lo, float), 1e-300)
    top = (1 << bits) - 1
    q = np.clip((np.asarray(X, float) - lo) / span * top, 0, top).astype(np.uint64)

    def spread(v):                       # bit i of v -> bit 3 i
        v = v & np.uint64(0x1FFFFF)
        for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                            (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
            v = (v | (v << np.uint64(shift))) & np.uint64(mask)
        return v

    return spread(q[:, 0]) | (spread(q[:, 1]) << np.uint64(1)) | (spread(q[:, 2]) << np.uint64(2))


def spatial_order(X, lo, hi):
    """A permutation that puts the points ``X`` (n, 3) in Z-order.

    Why: gmsh numbers nodes in Delaunay insertion order, so neighbours in the mesh lie far
    apart in memory; every row-wise kernel of the 3-D solve (assembly, sparse products,
    pyamg's set-up) then misses the cache on nearly every access. With nodes and cells in
    Z-order the same mesh assembles and solves in 160 s instead of 220 s (1,000 spheres,
    4.45 M unknowns; assembly 37 -> 23 s, linear solve 172 -> 131 s).
    The mesh is the same one, numbered otherwise: k changes at round-off."""
    return np.argsort(morton_keys(X, lo, hi), kind="stable")


def _size_fields_3d(fld, occ, groups, C, R, L, h0, n_gap, side_axes, dim, resolution, surface_refine, stats,
                    cyl=None):
    """3-D size fields: Threshold on the distance to grain surfaces (``h0/2 -> h0``) and,
    per width class of narrow necks, on the distance to the neck points."""
    import gmsh
    mins = []
    grain_b = sorted(set(groups.get("grains", [])))
    if surface_refine is None:
        surface_refine = SURFACE_REFINE[dim]
    if grain_b and surface_refine:
        fd = fld.add("Distance")
        # distance to points sampled on the spheres (spacing h0/3): gmsh's
        # Distance to surfaces projects with OCC and made 3-D meshing 5x slower
        sp_ = _sphere_samples(C, R, h0 / 3, np.zeros(dim), L)
        ptags = [occ.addPoint(*p) for p in sp_]
        fld.setNumbers(fd, "PointsList", ptags)
        ft = fld.add("Threshold")
        fld.setNumber(ft, "InField", fd)
        fld.setNumber(ft, "SizeMin", h0 / 2)
        fld.setNumber(ft, "SizeMax", h0)
        fld.setNumber(ft, "DistMin", 0.0)
        fld.setNumber(ft, "DistMax", h0)
        mins.append(ft)
    npts, nw, nr = find_necks(C, R, np.zeros(dim), L, n_gap * h0, side_axes, cyl)
    stats["n_necks"] = int(len(nw))
    if len(nw):
        # width classes: factor 2 apart
        cls = np.floor(np.log2(nw / nw.min())).astype(int)
        for k in np.unique(cls):
            sel = cls == k
            w_k, r_k = nw[sel].min(), nr[sel].min()
            ptags = [occ.addPoint(*(list(p) + [0.0] * (3 - dim))) for p in npts[sel]]
            fd = fld.add("Distance")
            fld.setNumbers(fd, "PointsList", ptags)
            # size (w + s^2 / 2R) / n_gap as a Threshold: flat up to the lateral
            # distance where the gap has grown by half, then linear to h0 where the
            # gap reaches n_gap * h0 (a MathEval of the same is ~10x slower in gmsh)
            s_flat = np.sqrt(r_k * w_k)
            s_max = np.sqrt(max(2 * r_k * (n_gap * h0 - w_k), 0.0)) + s_flat
            fm = fld.add("Threshold")
            fld.setNumber(fm, "InField", fd)
            fld.setNumber(fm, "SizeMin", w_k / n_gap)
            fld.setNumber(fm, "SizeMax", h0)
            fld.setNumber(fm, "DistMin", s_flat)
            fld.setNumber(fm, "DistMax", s_max)
            mins.append(fm)
    occ.synchronize()        # once: each synchronize of a 1,000-sphere model costs ~0.4 s
    if mins:
        fmin = fld.add("Min")
        fld.setNumbers(fmin, "FieldsList", mins)
        fld.setAsBackgroundMesh(fmin)
    # without the surface Distance field (surface_refine=False), grain surfaces get h0/2 for a
    # median grain from the curvature rule (2 pi r / size elements per turn), extended
    # into the volume from the surface mesh (faster meshing, ~2x more nodes in packs)
    curv = not surface_refine and bool(grain_b)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 1 if curv else 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 4 * np.pi * resolution if curv else 0)
    gmsh.option.setNumber("Mesh.MeshSizeMax", h0)
    gmsh.option.setNumber("Mesh.MeshSizeMin", 1e-4 * h0)


def _set_periodic_2d(groups, L, eps):
    """Pair the curves on x=0 with x=Lx and on y=0 with y=Ly (matching by extent)."""
    import gmsh
    for a in range(2):
        los, his = groups.get(f"lo{a}", []), groups.get(f"hi{a}", [])
        require(len(los) == len(his),
                f"periodic faces along axis {a} have {len(los)} and {len(his)} curves: image the grains crossing the faces")
        o = 1 - a
        def key(tag):
            bb = gmsh.model.getBoundingBox(1, tag)
            return (bb[o], bb[o + 3])
        lk = sorted(los, key=key)
        hk = sorted(his, key=key)
        for tl, th in zip(lk, hk):
            kl, kh = key(tl), key(th)
            require(abs(kl[0] - kh[0]) < 1e3 * eps and abs(kl[1] - kh[1]) < 1e3 * eps,
                    "periodic face curves do not match: image the grains crossing the faces")
        tr = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
        tr[3 if a == 0 else 7] = L[a]
        gmsh.model.mesh.setPeriodic(1, hk, lk, tr)


def periodic_images(centers, radii, lo, hi):
    """Add periodic images of grains crossing the faces of the 2-D cell ``[lo, hi]``."""
    centers = np.asarray(centers, float)
    radii = np.asarray(radii, float)
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    span = hi - lo
    # wrap centres into the cell first
    c = lo + np.mod(centers - lo, span)
    cs, rs = [c], [radii]
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            if sx == 0 and sy == 0:
                continue
            sh = np.array([sx * span[0], sy * span[1]])
            cc = c + sh
            d = np.linalg.norm(np.maximum(0, np.maximum(lo - cc, cc - hi)), axis=1)
            ok = d < radii
            cs.append(cc[ok])
            rs.append(radii[ok])
    return np.vstack(cs), np.concatenate(rs)


def periodic_shift(centers, radii, lo, hi, g_min=G_MIN, n_try=97):
    """Translation of a periodic cell's grains that keeps every grain (and its images)
    clear of tangency with the cell faces, ``|distance to a face line - r| >= 2 g_min r``,
    and in 2-D of the cell corners, ``|distance to a corner - r| >= 2 g_min r``.

    The faces of a periodic cell are not walls, only where the mesh is cut, so moving the
    cell changes nothing physical (the tensor is the same) but a grain almost tangent to a
    face line would leave slivers and unmatched face curves. Returns the shift (dim,)
    (zeros when none is needed; the least-bad of ``n_try`` trial shifts otherwise)."""
    centers = np.asarray(centers, float)
    radii = np.asarray(radii, float)
    lo = np.asarray(lo, float)
    span = np.asarray(hi, float) - lo
    shift = np.zeros(len(span))
    if len(radii) == 0:
        return shift
    for a in range(len(span)):
        best, best_t = -np.inf, 0.0
        for t in np.concatenate([[0.0], (np.arange(1, n_try) / n_try) * span[a]]):
            u = np.mod(centers[:, a] - lo[a] - t, span[a])
            k = np.arange(-2, 3)[:, None] * span[a]
            # signed distances from the centre to every face line x = lo + k L
            d = np.abs(np.concatenate([u[None] + k, u[None] - span[a] + k]))
            clear = float(np.min(np.abs(d - radii[None]) / radii[None]))
            if len(span) == 2 and a == 1:
                # and clear of the cell corners: a circle through a corner leaves a piece of
                # pore too small to mesh alike on both faces
                uc = np.column_stack([np.mod(centers[:, 0] - lo[0] - shift[0], span[0]), u])
                kc = np.array(list(itertools.product(range(-1, 3), repeat=2)), float) * span
                dc = np.linalg.norm(uc[:, None, :] - kc[None], axis=2)
                clear = min(clear, float(np.min(np.abs(dc - radii[:, None]) / radii[:, None])))
            if clear >= 2 * g_min:
                best_t = t
                break
            if clear > best:
                best, best_t = clear, t
        shift[a] = best_t
    return shift


def tile_images(centers, radii, lo, hi):
    """The cell's grains and all 3^dim - 1 translated copies around it (periodic tiling)."""
    centers = np.asarray(centers, float)
    span = np.asarray(hi, float) - np.asarray(lo, float)
    dim = len(span)
    shifts = np.array(list(itertools.product((-1, 0, 1), repeat=dim)), float) * span
    return (centers[None] + shifts[:, None]).reshape(-1, dim), np.tile(np.asarray(radii, float), len(shifts))


def random_pack(n, dim=2, phi=0.5, r0=1e-4, polydispersity=0.3, max_overlap=0.1,
                near_tangent=0.2, hydraulic_factor=1.0, seed=0, max_tries=200_000):
    """A random polydisperse pack for tests and benchmarks (not a DEM pack).

    Random sequential addition in a square/cubic box sized for solid fraction ``phi``
    (nominal, overlaps ignored): radii uniform in ``r0 (1 +- polydispersity)``, pairs may
    overlap by up to ``max_overlap`` of the smaller radius; then a fraction
    ``near_tangent`` of the grains is resized to be within +-1 % of a radius of touching
    a neighbour (the hard case for the boolean). Returns a :class:`Snapshot`.
    """
    from .snapshot import Snapshot
    rng = np.random.default_rng(seed)
    radii = r0 * (1 + polydispersity * (2 * rng.random(n) - 1))
    radii = np.sort(radii)[::-1]
    vol = np.pi * radii ** 2 if dim == 2 else 4 / 3 * np.pi * radii ** 3
    side = (vol.sum() / phi) ** (1 / dim)
    lo, hi = np.zeros(dim), np.full(dim, side)
    C = np.zeros((n, dim))
    placed = 0
    tries = 0
    while placed < n:
        tries += 1
        require(tries < max_tries, f"random pack of {n} grains at phi={phi} did not fit: lower phi or raise max_overlap")
        x = lo + rng.random(dim) * side
        if placed:
            d = np.linalg.norm(C[:placed] - x, axis=1)
            rmin = np.minimum(radii[:placed], radii[placed])
            if np.any(d < radii[:placed] + radii[placed] - max_overlap * rmin):
                continue
        C[placed] = x
        placed += 1
    if near_tangent > 0 and n > 1:
        tree = cKDTree(C)
        idx = rng.choice(n, int(near_tangent * n), replace=False)
        for i in idx:
            d, j = tree.query(C[i], k=2)
            j, d = j[1], d[1]
            target = d - radii[j] - radii[i] * rng.uniform(-0.01, 0.01)
            if target > 0.3 * radii[i]:
                radii[i] = min(target, radii[i] * 1.3)
    return Snapshot(C, radii, lo, hi, hydraulic_factor=hydraulic_factor)
