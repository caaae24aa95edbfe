"""Fluid domains of the capillary network (Zheng & Elsworth 2012, Sec. 4.4, Fig. 15a).

A fluid domain is a triangle (2-D) or tetrahedron (3-D) of grain centres.
Two triangulations are available:

* ``"delaunay"``: Delaunay triangulation of the centres (the paper's Fig. 15a);
* ``"regular"`` (default): the weighted (regular, power) triangulation with
  weights r^2, built as the lower convex hull of the lifted points
  (x, |x|^2 - r^2) -- what Yade's pore finite-volume (PFV) scheme uses. For
  polydisperse packs its facets separate neighbouring grains better. For equal
  radii it is the Delaunay triangulation.

All radii are the *hydraulic* radii (``snap.hydraulic_radii``, the same as the
Stokes solver sees).

**Sample boundary.** Points are added on the walls of the sample box: every
corner, and the projection onto each wall (edge in 3-D) of every grain closer
than one mean diameter to it, thinned to at least 0.3 diameters apart, plus a
coarse filler grid where a wall has no grain near it. These *wall points* carry
no grain (zero radius for all geometry); in the regular triangulation they are
weighted with the radius of the nearest grain (the wall acts as a mirror), so
equal radii still give exactly the Delaunay triangulation. With them the
triangulation tiles exactly the box.
A domain *touches* a face when one of its simplices has a facet whose vertices
all lie on that face; those are the Darcy inlet/outlet domains. For a
``"cylinder"`` sample, grains near the mantle are also projected radially onto
it, and only domains whose centroid lies inside the cylinder are *inside*.

**Degenerate packs.** On a lattice, 4 (2-D) or more points are co-circular and
the triangulation is not unique; simplices whose power centres (orthogonal
centres) coincide are merged into one domain (a lattice square / cube), so
results do not depend on Qhull's arbitrary split. Flat simplices are merged
into one neighbour.

The triangulation itself (wall points, Qhull, merging) lives in :mod:`chemcompact_core.triangulation`,
shared with the DEM pore-fluid domains (dem.porefluid). Geometry (grain area/volume inside
simplices, facet cross-sections) comes from
:mod:`chemcompact_core.geometry` (exact unions: overlaps counted once).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from chemcompact_core.errors import require
from chemcompact_core.geometry import disk_union_area_in_triangles, sphere_union_volume_in_tetrahedra
from chemcompact_core.triangulation import merge_simplices
from chemcompact_core.triangulation import simplex_volumes as _simplex_volumes
from chemcompact_core.triangulation import triangulate as _triangulate
from chemcompact_core.triangulation import wall_points as _wall_points
from porescale.snapshot import Cylinder

__all__ = ["Domains", "MANTLE_BIT", "TRIANGULATIONS", "build_domains", "face_bits", "facet_sections_2d"]

TRIANGULATIONS = ("regular", "delaunay")


def _area_in_triangles(centers, radii, tris, vertices):
    """Exact grain area inside each triangle (chemcompact_core.geometry)."""
    return disk_union_area_in_triangles(centers, radii, tris, vertices=vertices)


def _volume_in_tets(centers, radii, tets, vertices, rel_tol=1e-3):
    """Grain volume inside each tetrahedron (exact union; chemcompact_core.geometry)."""
    return sphere_union_volume_in_tetrahedra(centers, radii, tets, vertices=vertices, rel_tol=rel_tol)


@dataclass
class Domains:
    """Fluid domains and the flow paths between them (struct of arrays).

    Vertices ``points`` are the grains with centres in the box (first
    ``n_grains``, indices into the snapshot in ``grain_index``) then wall points.
    Per domain (``D``): ``volume``, ``grain_volume``, ``void_volume``,
    ``porosity``, ``centroid``, ``touch`` (bitmask of faces touched, bit
    ``2*axis + side``), ``inside`` (cylinder), ``vlo``/``vhi`` (vertex bounds).
    Per path (``P``, adjacent domain pair across one or more shared facets):
    ``pair`` (P, 2), ``facet_area`` (full cross-section of the shared facet,
    2-D: length * thickness), ``open_area`` (A_v: facet minus grains),
    ``hyd_coeff`` (sum over facets of A_open R_h^2 / alpha, for the
    hydraulic-radius conductance), ``d0`` (pre-deformation centre distance of
    the facet's grain pairs), ``length`` (centroid distance).
    Per facet (``F``, the pieces of the paths; the calibrated conductance of
    :mod:`porescale.throats` works on them): ``facet_verts`` (F, dim) vertex
    indices, ``facet_path`` (F,) path index, ``facet_open`` (F,) A_v of the facet,
    ``facet_gap3`` (F,) 2-D sum of cubed open gaps (0 in 3-D); per vertex:
    ``point_radius`` (hydraulic radius, 0 for wall points) and ``point_bits``
    (faces the vertex lies on, bit ``2*axis + side``; a wall point on a cylinder's mantle
    also :data:`MANTLE_BIT`).
    """

    dim: int
    thickness: float
    lo: np.ndarray
    hi: np.ndarray
    triangulation: str
    points: np.ndarray
    n_grains: int
    grain_index: np.ndarray
    simplices: np.ndarray
    simplex_domain: np.ndarray
    volume: np.ndarray
    grain_volume: np.ndarray
    centroid: np.ndarray
    touch: np.ndarray
    inside: np.ndarray
    vlo: np.ndarray
    vhi: np.ndarray
    pair: np.ndarray
    facet_area: np.ndarray
    open_area: np.ndarray
    hyd_coeff: np.ndarray
    d0: np.ndarray
    length: np.ndarray
    shape: str = "box"
    cylinder_radius: float = 0.0
    loading_axis: int = 0
    timings: dict = field(default_factory=dict)
    facet_verts: np.ndarray = field(default=None, repr=False)
    facet_path: np.ndarray = field(default=None, repr=False)
    facet_open: np.ndarray = field(default=None, repr=False)
    facet_gap3: np.ndarray = field(default=None, repr=False)
    point_radius: np.ndarray = field(default=None, repr=False)
    point_bits: np.ndarray = field(default=None, repr=False)
    cache: dict = field(default_factory=dict, repr=False)   # derived per-path arrays (porescale.throats)
    source: object = field(default=None, repr=False)        # the Snapshot they were built from
    path_weight: np.ndarray = field(default=None, repr=False)  # (P,) share of each path in the sample (None: 1)

    @property
    def n_domains(self) -> int:
        return len(self.volume)

    @property
    def n_paths(self) -> int:
        return len(self.pair)

    @property
    def void_volume(self) -> np.ndarray:
        return np.maximum(self.volume - self.grain_volume, 0.0)

    @property
    def porosity(self) -> np.ndarray:
        return self.void_volume / np.maximum(self.volume, 1e-300)


# ----------------------------------------------------------------------------- facets

def _candidates(centers, query, radius):
    """Flattened (query index, grain index) pairs with |centre - query| <= radius."""
    lists = cKDTree(centers).query_ball_point(query, radius, workers=-1)
    lens = np.fromiter((len(x) for x in lists), np.int64, count=len(lists))
    idx = np.concatenate([np.asarray(x, np.int64) for x in lists]) if lens.sum() else np.zeros(0, np.int64)
    return np.repeat(np.arange(len(lists)), lens), idx


@njit(cache=True)
def _segment_gaps(fid, t0, t1, nf, length):
    """Per segment: open length and sum of cubed open gaps, given covered intervals [t0, t1] sorted by (fid, t0)."""
    open_len = length.copy()
    cube = length ** 3
    i = 0
    n = len(fid)
    while i < n:
        f = fid[i]
        L = length[f]
        tot = 0.0
        c3 = 0.0
        pos = 0.0  # end of the covered part so far
        while i < n and fid[i] == f:
            a = min(max(t0[i], 0.0), L)
            b = min(max(t1[i], 0.0), L)
            if b > pos:
                if a > pos:
                    g = a - pos
                    tot += g
                    c3 += g * g * g
                    pos = b
                else:
                    pos = b
            i += 1
        if L > pos:
            g = L - pos
            tot += g
            c3 += g * g * g
        open_len[f] = tot
        cube[f] = c3
    return open_len, cube


def facet_sections_2d(pts, tri, centers, radii):
    """Open length and sum of cubed gap widths of 2-D facets (segments ``tri`` (F, 2)).

    Every grain that crosses the segment covers an interval of it (exact union:
    overlaps once), so a third grain lying across a facet closes it too.
    """
    p, q = pts[tri[:, 0]], pts[tri[:, 1]]
    L = np.linalg.norm(q - p, axis=1)
    if not len(tri):
        return L, L
    u = (q - p) / np.maximum(L, 1e-300)[:, None]
    fid, g = _candidates(centers, 0.5 * (p + q), 0.5 * L + radii.max())
    rel = centers[g] - p[fid]
    tc = np.einsum("ij,ij->i", rel, u[fid])
    d2 = np.einsum("ij,ij->i", rel, rel) - tc * tc
    half2 = radii[g] ** 2 - d2
    m = half2 > 0
    fid, tc, half = fid[m], tc[m], np.sqrt(half2[m])
    t0, t1 = tc - half, tc + half
    order = np.lexsort((t0, fid))
    return _segment_gaps(fid[order], t0[order], t1[order], len(tri), L)


def _facet_sections_3d(pts, rad, tri, centers, radii):
    """Open area, full area and wetted perimeter of 3-D facet triangles ``tri`` (F, 3).

    Every grain sphere that crosses the facet plane cuts it in a disk (radius
    sqrt(r^2 - h^2) at the projected centre); the open area is the triangle
    minus the union of these disks, computed exactly with
    ``disk_union_area_in_triangles`` in the facet's own plane (facets laid out
    on a far-apart 2-D grid so their disks never interact). The wetted
    perimeter is approximate: the arcs of the three vertex disks inside the
    triangle, less arcs inside a neighbour vertex disk (pairwise).
    """
    a, b, c = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    ab, ac = b - a, c - a
    lab = np.linalg.norm(ab, axis=1)
    e1 = ab / lab[:, None]
    n = np.cross(ab, ac)
    area = 0.5 * np.linalg.norm(n, axis=1)
    nhat = n / np.maximum(2 * area, 1e-300)[:, None]
    e2 = np.cross(nhat, e1)
    loc = np.zeros((len(tri), 3, 2))
    loc[:, 1, 0] = lab
    loc[:, 2, 0] = np.einsum("ij,ij->i", ac, e1)
    loc[:, 2, 1] = np.einsum("ij,ij->i", ac, e2)
    r = rad[tri]
    rmax = float(radii.max())
    cen = (a + b + c) / 3
    reach = np.max(np.linalg.norm(pts[tri] - cen[:, None], axis=2), axis=1) + rmax
    fid, g = _candidates(centers, cen, reach)
    rel = centers[g] - a[fid]
    hgt = np.einsum("ij,ij->i", rel, nhat[fid])
    rho2 = radii[g] ** 2 - hgt ** 2
    m = rho2 > 0
    fid, rel, rho = fid[m], rel[m], np.sqrt(rho2[m])
    span = 4.0 * (float(np.max(np.abs(loc))) + float(reach.max()) + rmax) if len(tri) else 1.0
    side = int(np.ceil(np.sqrt(max(len(tri), 1))))
    idx = np.arange(len(tri))
    off = np.column_stack([(idx % side) * span, (idx // side) * span])
    dc = np.column_stack([np.einsum("ij,ij->i", rel, e1[fid]), np.einsum("ij,ij->i", rel, e2[fid])]) + off[fid]
    ok = area > 1e-14 * np.maximum(lab, 1e-300) ** 2
    covered = np.zeros(len(tri))
    if ok.any() and len(rho):
        covered[ok] = _area_in_triangles(dc, rho, (loc + off[:, None, :])[ok], None)
    open_area = np.clip(area - covered, 0.0, area)
    # wetted perimeter: arcs of the vertex disks inside the triangle (pairwise overlap corrected)
    per = np.zeros(len(tri))
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        u, v = loc[:, i] - loc[:, k], loc[:, j] - loc[:, k]
        lu, lv = np.linalg.norm(u, axis=1), np.linalg.norm(v, axis=1)
        theta = np.arccos(np.clip(np.einsum("ij,ij->i", u, v) / np.maximum(lu * lv, 1e-300), -1, 1))
        rk = r[:, k]
        cut = np.zeros(len(tri))
        for other, d in ((i, lu), (j, lv)):
            ro = r[:, other]
            cosp = (d * d + rk * rk - ro * ro) / np.maximum(2 * d * rk, 1e-300)
            cut += np.where((rk + ro > d) & (rk > 0), np.arccos(np.clip(cosp, -1, 1)), 0.0)
        per += rk * np.maximum(theta - cut, 0.0)
    return open_area, area, per


# ----------------------------------------------------------------------------- build

#: ``point_bits`` flag of a wall point on the mantle of a cylinder (above the six face bits)
MANTLE_BIT = 1 << 6


def face_bits(x, lo, hi, tol):
    """(N,) bitmask of the box faces the points ``x`` lie on (within ``tol``): bit 2 a for the lo face of
    axis a, 2 a + 1 for the hi face."""
    bits = np.zeros(len(x), np.int64)
    for a in range(x.shape[1]):
        bits |= np.where(np.abs(x[:, a] - lo[a]) <= tol, 1 << (2 * a), 0)
        bits |= np.where(np.abs(x[:, a] - hi[a]) <= tol, 1 << (2 * a + 1), 0)
    return bits


def build_domains(snap, triangulation: str = "regular", merge_tol: float = 1e-8,
                  tet_rel_tol: float = 1e-3, grain_volumes: bool = True) -> Domains:
    """Triangulate ``snap`` into fluid domains and flow paths (see module docstring).

    ``merge_tol``: power centres closer than this times the mean diameter are one
    domain. ``tet_rel_tol``: quadrature tolerance of the 3-D grain volume per
    tetrahedron (relative to the tetrahedron volume; 1e-3 keeps porosity within
    ~1e-3 and is ~3x faster than 1e-4). ``grain_volumes=False`` skips the grain volume
    per domain (left 0: porosity 1), which only conductance-only networks may do
    (:mod:`porescale.mirror`).
    """
    require(triangulation in TRIANGULATIONS,
            f"triangulation {triangulation!r} is unknown: use one of {', '.join(TRIANGULATIONS)}")
    require(snap.n >= snap.dim + 1, f"pack has {snap.n} grains: give at least {snap.dim + 1} for a network")
    t0 = time.perf_counter()
    dim = snap.dim
    lo, hi = snap.lo, snap.hi
    thick = float(snap.thickness) if dim == 2 else 1.0
    rh = snap.hydraulic_radii
    r0 = snap.initial_radii
    h = 2.0 * float(np.mean(r0))  # mean diameter: wall-point spacing scale
    axis = int(snap.loading_axis)
    # vertices: grains whose centre is inside the box (grains outside still count as solid), then wall points
    eps = 1e-9 * h
    vg = np.flatnonzero(np.all((snap.centers >= lo - eps) & (snap.centers <= hi + eps), axis=1))
    require(len(vg) >= dim + 1, f"only {len(vg)} grain centres lie inside the sample box: give centres within lo..hi")
    cin = np.clip(snap.centers[vg], lo, hi)
    wall = _wall_points(cin, lo, hi, h, snap.shape, float(snap.cylinder_radius), axis)
    pts = np.vstack([cin, wall])
    ng = len(vg)
    rad = np.concatenate([rh[vg], np.zeros(len(wall))])
    r0v = np.concatenate([r0[vg], np.zeros(len(wall))])
    # triangulation weights: grains their hydraulic radius, wall points that of the nearest grain
    # (the wall acts as a mirror), so equal radii give exactly the Delaunay triangulation
    wt = rad.copy()
    if len(wall):
        wt[ng:] = rad[cKDTree(cin).query(wall)[1]]
    scale = float(np.max(hi - lo))
    x = (pts - lo) / scale
    simp, nbr = _triangulate(x, wt / scale, triangulation)
    t1 = time.perf_counter()

    # --- merge co-circular simplices (same power centre) and flat ones
    S = len(simp)
    psimp = pts[simp]
    vol_s = _simplex_volumes(psimp) * thick
    # merge test on orthogonal centres: power centres (regular) or circumcentres (Delaunay)
    sdom, flat = merge_simplices(x, wt / scale if triangulation == "regular" else np.zeros(len(x)), simp, nbr,
                                 vol_s, merge_tol * h / scale, 1e-13 * h ** dim * thick)
    D = int(sdom.max()) + 1 if S else 0
    # --- grain volume per simplex (exact union of all grains, hydraulic radii, overlaps once)
    gv = np.zeros(S)
    ok = ~flat
    if ok.any() and grain_volumes:
        if dim == 2:
            gv[ok] = _area_in_triangles(snap.centers, rh, simp[ok], pts) * thick
        else:
            gv[ok] = _volume_in_tets(snap.centers, rh, simp[ok], pts, tet_rel_tol)
    gv = np.minimum(gv, vol_s)
    t2 = time.perf_counter()

    volume = np.bincount(sdom, vol_s, D)
    grain_volume = np.bincount(sdom, gv, D)
    cent_s = psimp.mean(axis=1)
    centroid = np.column_stack([np.bincount(sdom, vol_s * cent_s[:, a], D) for a in range(dim)])
    centroid /= np.maximum(volume, 1e-300)[:, None]
    vlo = np.full((D, dim), np.inf)
    vhi = np.full((D, dim), -np.inf)
    for k in range(dim + 1):
        np.minimum.at(vlo, sdom, psimp[:, k])
        np.maximum.at(vhi, sdom, psimp[:, k])

    # --- face bits of every vertex
    bits = face_bits(pts, lo, hi, 1e-9 * h)
    if snap.shape == "cylinder":
        rr = Cylinder.of(snap).radial(pts[ng:])[0]
        bits[ng:] |= np.where(np.abs(rr - snap.cylinder_radius) <= 1e-9 * h, MANTLE_BIT, 0)

    # --- facets: (simplex, local vertex k) -> facet opposite k
    fs = np.repeat(np.arange(S), dim + 1)
    fk = np.tile(np.arange(dim + 1), S)
    fn = nbr.reshape(-1)
    opp = np.array([[j for j in range(dim + 1) if j != k] for k in range(dim + 1)])
    fverts = simp[fs[:, None], opp[fk]]  # (S*(d+1), d)
    touch = np.zeros(D, np.int64)
    hullf = fn < 0
    fb = np.bitwise_and.reduce(bits[fverts[hullf]], axis=1)
    np.bitwise_or.at(touch, sdom[fs[hullf]], fb)
    inner = (fn > fs) & (sdom[fs] != sdom[np.maximum(fn, 0)])
    fs, fn, fverts = fs[inner], fn[inner], fverts[inner]
    if dim == 2:
        w, w3 = facet_sections_2d(pts, fverts, snap.centers, rh)  # open length (A_v / t), sum of gap^3
        gap3 = w3
        farea = np.linalg.norm(pts[fverts[:, 0]] - pts[fverts[:, 1]], axis=1) * thick
        oarea = w * thick
        hyd = w3 * thick / 12.0  # slits: R_h = w/2, alpha = 3  ->  sum w^3 t / 12
    else:
        oarea, farea, per = _facet_sections_3d(pts, rad, fverts, snap.centers, rh)
        rh_iso = np.sqrt(oarea / np.pi) / 2.0  # largest R_h any shape of that area can have (a disk)
        rhf = np.where(per > 0, np.minimum(oarea / np.maximum(per, 1e-300), rh_iso), rh_iso)
        hyd = oarea * rhf ** 2 / 2.0  # circular tube: alpha = 2
        gap3 = np.zeros(len(oarea))
    # d0: pre-deformation contact distance r0_i + r0_j of the facet's grain pairs (mean over pairs);
    # wall points act as mirrors (d0 = 2 r0 of the grain); facets of wall points only: mean 2 r0.
    isg = fverts < ng
    ngr = isg.sum(axis=1)
    d0f = np.where(ngr > 0, 2.0 * (r0v[fverts] * isg).sum(axis=1) / np.maximum(ngr, 1), 2.0 * float(np.mean(r0)))

    da, db = sdom[fs], sdom[fn]
    key = np.column_stack([np.minimum(da, db), np.maximum(da, db)])
    pair, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    P = len(pair)
    facet_area = np.bincount(inv, farea, P)
    open_area = np.bincount(inv, oarea, P)
    hyd_coeff = np.bincount(inv, hyd, P)
    d0 = np.bincount(inv, d0f * farea, P) / np.maximum(facet_area, 1e-300)
    length = np.linalg.norm(centroid[pair[:, 0]] - centroid[pair[:, 1]], axis=1)
    length = np.maximum(length, 1e-6 * h)

    if snap.shape == "cylinder":
        t = [a for a in range(dim) if a != axis]
        c = 0.5 * (lo[t] + hi[t])
        inside = np.linalg.norm(centroid[:, t] - c, axis=1) <= snap.cylinder_radius
    else:
        inside = np.ones(D, bool)
    t3 = time.perf_counter()
    return Domains(
        dim=dim, thickness=thick, lo=lo.copy(), hi=hi.copy(), triangulation=triangulation, points=pts,
        n_grains=ng, grain_index=vg, simplices=simp, simplex_domain=sdom, volume=volume, grain_volume=grain_volume,
        centroid=centroid, touch=touch, inside=inside, vlo=vlo, vhi=vhi, pair=pair.astype(np.int64),
        facet_area=facet_area, open_area=open_area, hyd_coeff=hyd_coeff, d0=d0, length=length,
        shape=snap.shape, cylinder_radius=float(snap.cylinder_radius), loading_axis=axis,
        timings={"triangulation_s": t1 - t0, "geometry_s": (t2 - t1) + (t3 - t2)},
        facet_verts=fverts.astype(np.int64), facet_path=inv.astype(np.int64), facet_open=oarea, facet_gap3=gap3,
        point_radius=rad, point_bits=bits, source=snap,
    )
