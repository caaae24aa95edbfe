"""The pore mesh: a simplex mesh of the pore space with named boundary facets, and its
scikit-fem form (straight, or quadratic with the grain walls curved)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from chemcompact_core.errors import require
from porescale.snapshot import Cylinder

__all__ = ["CURVED", "G_MIN", "PoreMesh", "match_facets"]

#: near-tangent band, fraction of the smaller radius (:func:`porescale.poremesh.prepare_grains`)
G_MIN = 0.02
#: quadratic (curved-wall) solver mesh per dimension, see :meth:`PoreMesh.to_skfem`
CURVED = {2: True, 3: False}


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
        from skfem import MeshTet, MeshTri
        dim = self.dim
        m = (MeshTri if dim == 2 else MeshTet)(self.points, self.cells)
        _set_entities(m)
        b = {k: match_facets(m.facets, v) for k, v in self.boundaries.items()}
        gf = b.get("grains", np.zeros(0, np.int64))
        if curved is None:
            curved = CURVED[dim]
        if curved and self.grains is not None and len(gf) and len(self.grains[1]):
            m, n_straight = _curved(m, dim, gf, *self.grains)
            self.stats["n_straight_edges"] = n_straight
        mb = m.with_boundaries(b)
        for a in _ENTITY_CACHE:                 # a dataclasses.replace drops skfem's lazy caches
            if a in vars(m):
                setattr(mb, a, getattr(m, a))
        return mb


def _curved(m, dim, gf, gc, gr):
    """The quadratic mesh of the ``dim``-D mesh ``m`` with the midpoints of the grain facets ``gf`` moved onto the
    nearest grain (centres ``gc``, radii ``gr``); returns it and the number of edges kept straight."""
    from skfem import MeshTet2, MeshTri2
    from skfem.quadrature import get_quadrature
    m2 = (MeshTri2 if dim == 2 else MeshTet2).from_mesh(m)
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
    return mc, int(len(fb))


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
    1.5 M tets that is ~15 s of a 114-s level)."""
    idx = np.sort(np.hstack([t[ix] for ix in local]), axis=0)
    _, ixa, ixb = np.unique(_entity_keys(idx), return_index=True, return_inverse=True)
    return np.ascontiguousarray(idx[:, ixa]), ixb.reshape((len(local), t.shape[1]))


def _set_entities(m):
    """Fill skfem's lazy facet, edge and facet-to-edge caches of ``m`` with
    :func:`_build_entities`, each where its keys fit in int64 (vertices^(nodes per entity)
    < 2^62: facets of a tet mesh up to ~1.6 M vertices). The bound is per entity: a bound
    on the element's node count would leave every mesh above 46 k vertices to skfem's
    ``np.unique(axis=1)`` (1,000 spheres: ~9 s per million unknowns)."""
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
