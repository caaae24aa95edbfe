"""Pore-space geometry and meshing for the Stokes permeability (gmsh OCC, in-process).

The pore space is the sample box (or a window of it) minus the union of the grains,
with the grains at their *hydraulic* radii (``Snapshot.hydraulic_radii``: shrunk by
0.9 in 2-D, where touching disks would otherwise seal every pore; 1.0 in 3-D) -- the
same geometry the capillary network sees (Zheng & Elsworth 2012, sec. 3.3, 4.4).

Robustness rules, applied in :func:`prepare_grains` before any boolean:

* grains not intersecting the box are dropped;
* near-tangent pairs (``|gap| < g_min * min(r_i, r_j)``, default ``g_min = 0.02``) are
  snapped by changing the smaller radius: a small positive gap opens to ``+g_min r``,
  a shallow overlap deepens to ``-g_min r`` (contacts stay closed). The same rule
  applies between a grain and a box face. Iterated until no pair is in the band;
* after the boolean, fragments smaller than ``(0.05 r_min)^d`` are dropped, and pore
  regions that do not touch *both* the inlet and the outlet face are dropped
  (they carry no flow and make the Stokes matrix singular).

Mesh size (one parameter, ``resolution``). 2-D: ``resolution / 2`` elements across the
local channel width (distance to the nearest plus the second-nearest surface), capped at
``r / resolution`` along the grains and ``4 r_med / resolution`` in pore bodies
(:func:`channel_size_2d`, handed to gmsh as a background view). 3-D: ``h0 = r_med /
resolution`` in the bulk, ``h0 / 2`` on grain surfaces (Distance + Threshold), and in each
narrow neck of width ``w`` the size follows the local gap ``(w + s^2 / (2 R_eff)) / n_gap``
with ``n_gap = max(1.5, resolution / 2)`` elements across (one Threshold per width class).

Physical groups: ``inlet`` (face ``lo[axis]``), ``outlet`` (face ``hi[axis]``),
``walls`` (other box faces), ``grains`` (grain surfaces) and ``pore``.
Geometry is built in units of ``r_med`` with the box corner at the origin (OCC's
absolute tolerance 1e-7 would otherwise be 0.1 % of a 100 um grain) and the mesh is
scaled back to metres.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from chemcompact.errors import InputError, require

G_MIN = 0.02          # near-tangent band, fraction of the smaller radius
SURFACE_REFINE = {2: True, 3: True}    # h0/2 on grain surfaces (False: curvature rule, more nodes)
SLIVER = 0.05         # fragments smaller than (SLIVER * r_min)^dim are dropped
CURVED = {2: True, 3: False}           # quadratic (curved-wall) solver mesh, see PoreMesh.to_skfem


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

    @property
    def dim(self) -> int:
        return self.points.shape[0]

    def scaled(self, origin, s) -> PoreMesh:
        """The same mesh in the frame ``(x - origin) / s`` (points, box and grains)."""
        origin = np.asarray(origin, float)
        g = None if self.grains is None else ((self.grains[0] - origin) / s, self.grains[1] / s)
        return PoreMesh((self.points - origin[:, None]) / s, self.cells, self.boundaries,
                        (self.lo - origin) / s, (self.hi - origin) / s, self.axis, self.percolates,
                        self.message, self.stats, g)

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
        return m.with_boundaries(b)


def match_facets(facets: np.ndarray, nodesets: np.ndarray) -> np.ndarray:
    """Indices into ``facets`` (dim, nf) of the facets given as node sets (n, dim)."""
    if len(nodesets) == 0:
        return np.zeros(0, dtype=np.int64)
    f = np.sort(facets.T, axis=1)
    g = np.sort(nodesets, axis=1)
    allf = np.vstack([f, g])
    _, inv = np.unique(allf, axis=0, return_inverse=True)
    inv = inv.ravel()
    where = np.full(inv.max() + 1, -1, dtype=np.int64)
    where[inv[: len(f)]] = np.arange(len(f))
    out = where[inv[len(f):]]
    require(bool(np.all(out >= 0)), "a tagged boundary facet is not a mesh facet: report this mesh as a bug")
    return np.unique(out)


# ----------------------------------------------------------------------------- geometry
def prepare_grains(centers, radii, lo, hi, g_min=G_MIN, max_passes=60):
    """Select grains meeting the box ``[lo, hi]`` and snap near-tangent pairs.

    Returns ``(centers, radii, n_snapped)``. See the module docstring for the rule.
    """
    centers = np.asarray(centers, float)
    radii = np.asarray(radii, float).copy()
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    require(g_min >= 0, f"g_min {g_min} is negative: give g_min >= 0")
    # distance from centre to box (0 inside)
    d_out = np.linalg.norm(np.maximum(0, np.maximum(lo - centers, centers - hi)), axis=1)
    keep = d_out < radii * (1 - g_min)
    # grains covering the whole box are not handled (no pore space at all)
    centers, radii = centers[keep], radii[keep]
    n_snapped = 0
    if len(radii) == 0:
        return centers, radii, 0
    tree = cKDTree(centers)
    pairs = tree.query_pairs(2 * radii.max() * (1 + 2 * g_min) + 1e-300, output_type="ndarray")
    if len(pairs):
        dist = np.linalg.norm(centers[pairs[:, 0]] - centers[pairs[:, 1]], axis=1)
    else:
        dist = np.zeros(0)
    for _ in range(max_passes):
        changed = False
        if len(pairs):
            ri, rj = radii[pairs[:, 0]], radii[pairs[:, 1]]
            gap = dist - ri - rj
            tol = g_min * np.minimum(ri, rj)
            bad = np.flatnonzero(np.abs(gap) < tol)
            # one change per grain per pass (the others are re-checked next pass)
            seen = set()
            for b in bad:
                i, j = pairs[b]
                s = i if radii[i] <= radii[j] else j
                if s in seen:
                    continue
                seen.add(s)
                g = dist[b] - radii[i] - radii[j]
                t = 1.05 * g_min * min(radii[i], radii[j])
                radii[s] += (g - t) if g >= 0 else (g + t)
                changed = True
                n_snapped += 1
        # grain / box-face near tangency
        for a in range(centers.shape[1]):
            for face, sign in ((lo[a], 1.0), (hi[a], -1.0)):
                gap = sign * (centers[:, a] - face) - radii
                tol = g_min * radii
                bad = np.flatnonzero(np.abs(gap) < tol)
                if len(bad):
                    g = gap[bad]
                    t = 1.05 * g_min * radii[bad] / (1 + 1.05 * g_min)
                    radii[bad] += np.where(g >= 0, g - t, g + t)
                    changed = True
                    n_snapped += len(bad)
        if not changed:
            break
    require(bool(np.all(radii > 0)), "snapping near-tangent grains produced a non-positive radius: lower g_min")
    return centers, radii, n_snapped


def find_necks(centers, radii, lo, hi, wmax, side_axes):
    """Narrow gaps (width ``0 < w < wmax``) between grains and between grains and the
    faces normal to ``side_axes``. Returns (points (m, dim), widths (m,), R_eff (m,))."""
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


def size_background_2d(C, R, L, side_axes, resolution):
    """Background triangulation (points (m, 2), triangles (nt, 3), sizes (m,)) of
    :func:`channel_size_2d`: points on every grain circle and box edge spaced by the
    local size, plus a coarse grid in the pore bodies; gmsh interpolates it linearly
    (a PostView field, one octree lookup per evaluation instead of many Distance fields)."""
    from scipy.spatial import Delaunay
    tree = cKDTree(C) if len(R) else None

    def hfun(x):
        return channel_size_2d(x, C, R, L, side_axes, resolution, tree)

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
        G = G[dd - R[ii] > 0.25 * hg]
    pts.append(G)
    P = np.vstack(pts)
    P = np.unique(np.round(P, 9), axis=0)
    H = hfun(P)
    tri = Delaunay(P).simplices
    return P, tri, H


def _on_face(bb, dim, a, value, eps):
    return abs(bb[a] - value) < eps and abs(bb[a + 3] - value) < eps


def build_pore_mesh(centers, radii, lo, hi, axis=0, resolution=6.0, g_min=G_MIN,
                    side_axes=None, periodic=False, order_check=True, verbose=False,
                    surface_refine: bool | None = None) -> PoreMesh:
    """Mesh box ``[lo, hi]`` minus the grains (already at hydraulic radii).

    ``axis``: flow axis (inlet at ``lo[axis]``, outlet at ``hi[axis]``); regions not
    touching both are dropped. With ``periodic=True`` (2-D only) the cell's opposite
    faces get matching meshes (gmsh ``setPeriodic``); grains crossing a face must
    already be imaged by the caller; only regions touching no face are dropped.
    """
    import gmsh

    t0 = time.perf_counter()
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    dim = len(lo)
    require(dim in (2, 3), f"dimension {dim} is not supported: give 2-D or 3-D geometry")
    require(resolution > 0, f"resolution {resolution} is not positive: give elements per median radius > 0")
    require(periodic or 0 <= axis < dim, f"flow axis {axis} is out of range: use 0..{dim - 1}")
    if periodic:
        c, r, n_snapped = prepare_grains(centers, radii, lo - 2 * np.max(radii), hi + 2 * np.max(radii), g_min)
    else:
        c, r, n_snapped = prepare_grains(centers, radii, lo, hi, g_min)
    r_med = float(np.median(radii)) if len(radii) else float(np.min(hi - lo)) / 10
    s = r_med                      # length scale of the OCC model
    C = (c - lo) / s
    R = r / s
    L = (hi - lo) / s
    h0 = 1.0 / resolution
    n_gap = max(1.5, resolution / 2.0)
    if side_axes is None:
        side_axes = [] if periodic else [a for a in range(dim) if a != axis]
    stats = dict(n_grains=int(len(r)), n_snapped=int(n_snapped), resolution=float(resolution), h0=h0 * s)

    # interruptible=False: gmsh would set SIGINT to SIG_DFL (kill without a word, never restored) and
    # fail outside the main thread (Dask workers); Python's handler stays, Ctrl-C raises on return.
    gmsh.initialize(["", "-nt", "1"], readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 1 if verbose else 0)
        gmsh.option.setNumber("General.Verbosity", 2 if verbose else 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.model.add("pore")
        occ = gmsh.model.occ
        if dim == 2:
            box = occ.addRectangle(0, 0, 0, L[0], L[1])
            tools = [(2, occ.addDisk(C[k, 0], C[k, 1], 0, R[k], R[k])) for k in range(len(R))]
        else:
            box = occ.addBox(0, 0, 0, L[0], L[1], L[2])
            tools = [(3, occ.addSphere(C[k, 0], C[k, 1], C[k, 2], R[k])) for k in range(len(R))]
        if tools:
            out, _ = occ.cut([(dim, box)], tools, removeObject=True, removeTool=True)
        else:
            out = [(dim, box)]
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
            for a in range(dim):
                if _on_face(bb, dim, a, 0.0, eps):
                    name = ("inlet" if (not periodic and a == axis) else f"lo{a}")
                elif _on_face(bb, dim, a, L[a], eps):
                    name = ("outlet" if (not periodic and a == axis) else f"hi{a}")
            if name.startswith(("lo", "hi")) and not periodic:
                name = "walls"
            face_of[(bdim, btag)] = name
            return name

        for e in ents:
            mass = occ.getMass(*e)
            bnd = gmsh.model.getBoundary([e], combined=False, oriented=False, recursive=False)
            names = {classify(*b) for b in bnd}
            if mass < tiny:
                drop.append(e)
                n_sliver += 1
            elif periodic:
                if any(n != "grains" for n in names):
                    keep.append(e)
                else:
                    drop.append(e)
                    n_isolated += 1
            elif "inlet" in names and "outlet" in names:
                keep.append(e)
            else:
                drop.append(e)
                n_isolated += 1
        stats.update(n_regions=len(ents), n_regions_kept=len(keep), n_regions_isolated=n_isolated,
                     n_slivers=n_sliver, t_geometry=time.perf_counter() - t0)
        if not keep:
            msg = (f"pore space does not percolate along axis {axis}: no pore region touches both "
                   f"the inlet and the outlet face ({len(ents)} regions)")
            return PoreMesh(np.zeros((dim, 0)), np.zeros((dim + 1, 0), int), {}, lo, hi, axis,
                            False, msg, stats)
        if drop:
            occ.remove(drop, recursive=True)
            occ.synchronize()
        bnd = gmsh.model.getBoundary(keep, combined=False, oriented=False, recursive=False)
        groups: dict[str, list[int]] = {}
        for b in bnd:
            groups.setdefault(classify(*b), []).append(abs(b[1]))
        for name, tags in groups.items():
            gmsh.model.addPhysicalGroup(dim - 1, sorted(set(tags)), name=name)
        gmsh.model.addPhysicalGroup(dim, [e[1] for e in keep], name="pore")

        if periodic:
            _set_periodic_2d(groups, L, eps)

        # ---- mesh size
        fld = gmsh.model.mesh.field
        if dim == 2:
            t_s = time.perf_counter()
            P, tri, H = size_background_2d(C, R, L, side_axes, resolution)
            vtag = gmsh.view.add("size")
            nt = len(tri)
            data = np.column_stack([P[tri, 0], P[tri, 1], np.zeros((nt, 3)), H[tri]]).ravel()
            gmsh.view.addListData(vtag, "ST", nt, data)
            fpv = fld.add("PostView")
            fld.setNumber(fpv, "ViewTag", vtag)
            fld.setAsBackgroundMesh(fpv)
            stats.update(n_background=int(len(P)), t_size=time.perf_counter() - t_s)
            gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
            gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
            gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
            gmsh.option.setNumber("Mesh.MeshSizeMax", 4.0 / resolution)
            gmsh.option.setNumber("Mesh.MeshSizeMin", 1e-4 / resolution)
            # 1-D meshing integrates the size along each curve; the default precision
            # (1e-9) made it 15x slower than the whole 2-D meshing
            gmsh.option.setNumber("Mesh.LcIntegrationPrecision", 1e-3)
        else:
            _size_fields_3d(fld, occ, groups, C, R, L, h0, n_gap, side_axes, dim, resolution,
                            surface_refine, stats)
        gmsh.option.setNumber("Mesh.Algorithm", 5 if dim == 2 else 6)
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)
        gmsh.option.setNumber("Mesh.Optimize", 1)
        gmsh.option.setNumber("Mesh.SaveAll", 0)
        t1 = time.perf_counter()
        gmsh.model.mesh.generate(dim)
        stats["t_mesh"] = time.perf_counter() - t1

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

    # renumber to the used nodes
    tag_to_row = np.full(int(ntags.max()) + 1, -1, dtype=np.int64)
    tag_to_row[ntags] = np.arange(len(ntags))
    used = np.unique(cells)
    new = np.full(int(ntags.max()) + 1, -1, dtype=np.int64)
    new[used] = np.arange(len(used))
    pts = coords[tag_to_row[used]].T * s + lo[:, None]
    t_ = new[cells].T
    bfac = {k: new[v] for k, v in bfac.items()}
    for k, v in bfac.items():
        require(bool(np.all(v >= 0)), f"boundary '{k}' has nodes outside the pore mesh: report this geometry as a bug")
    stats.update(n_nodes=int(pts.shape[1]), n_cells=int(t_.shape[1]), t_total=time.perf_counter() - t0)
    if quality is not None:
        stats.update(min_quality=float(quality.min()), q01=float(np.quantile(quality, 0.01)))
    msg = "ok" if periodic else f"pore space percolates along axis {axis} ({len(keep)} of {len(ents)} regions kept)"
    return PoreMesh(np.ascontiguousarray(pts), np.ascontiguousarray(t_), bfac, lo, hi,
                    None if periodic else axis, True, msg, stats, (c.copy(), r.copy()))


def _size_fields_3d(fld, occ, groups, C, R, L, h0, n_gap, side_axes, dim, resolution, surface_refine, stats):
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
        occ.synchronize()
        fld.setNumbers(fd, "PointsList", ptags)
        ft = fld.add("Threshold")
        fld.setNumber(ft, "InField", fd)
        fld.setNumber(ft, "SizeMin", h0 / 2)
        fld.setNumber(ft, "SizeMax", h0)
        fld.setNumber(ft, "DistMin", 0.0)
        fld.setNumber(ft, "DistMax", h0)
        mins.append(ft)
    npts, nw, nr = find_necks(C, R, np.zeros(dim), L, n_gap * h0, side_axes)
    stats["n_necks"] = int(len(nw))
    if len(nw):
        # width classes: factor 2 apart
        cls = np.floor(np.log2(nw / nw.min())).astype(int)
        for k in np.unique(cls):
            sel = cls == k
            w_k, r_k = nw[sel].min(), nr[sel].min()
            ptags = [occ.addPoint(*(list(p) + [0.0] * (3 - dim))) for p in npts[sel]]
            occ.synchronize()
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
