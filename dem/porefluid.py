"""Per-pore-domain pore fluid (``pore_fluid = "per-domain"``, docs/chemistry.md §3b).

The pore space is split into domains: the Delaunay triangles (2-D) / tetrahedra (3-D) of the grain
centres, as the paper's Fig. 15a, plus points on the sample walls
(:mod:`chemcompact_core.triangulation`, shared with porescale; co-circular simplices of a lattice are
one domain). Each domain is a well-mixed pore compartment with its own concentration. Plain data:
:class:`PoreDomains` holds the arrays fixed at a (re)build; per step the driver maps contact films
onto domains (:func:`film_weights`), splits the free pore-wall area (:func:`wall_areas`) and calls
:func:`update_concentrations_domains`, the backward-Euler balance (Eq. 11-14) of many films and
many domains coupled by Fick diffusion through shared faces. :func:`remap` carries concentrations
onto a rebuilt triangulation conserving dissolved mass exactly.

Rules (documented choices):

* **Domain fluid volume.** The driver's pore compartment V_p/2 (Eq. 13) is split in proportion to
  each domain's void estimate: simplex volume minus the sectors of its vertex grains (angle/2·r²·t
  in 2-D, solid angle/3·r³ in 3-D), floored at 2 % of the simplex (overlapping sectors are counted
  twice). The shares sum to one, so the total stays the driver's exact pore volume.
* **Film → domains.** A contact film exchanges with the domains around its Delaunay edge (i, j):
  in 2-D the edge borders two triangles, half the film's rim faces each; in 3-D the tetrahedra
  around the edge share the rim circle in proportion to their dihedral angle at the edge (angles
  around an edge sum to 2π). The film conductance D1 (Eq. 11/14) is split with these weights w_kp
  (Σ_p w_kp = 1). A contact whose grains share no edge, and a grain-wall contact, exchanges with
  the one domain of the grain's star whose centroid is nearest to the contact point.
* **Inter-domain diffusion.** Domains p, q sharing faces exchange G_pq (C_p − C_q) with
  G_pq = D_pf · φ_f · A_f / L_pq (m³/s): A_f the shared face area (edge length × t in 2-D), φ_f the
  mean void fraction of the two domains (open part of the face), L_pq the distance between the
  domain centroids, D_pf = ``pore_diffusivity`` (m²/s, configurable; tortuosity ignored).
* **Pore-wall area.** Grain g's free area A_free,g (dem.chemistry.free_surface_area) is split
  among the domains of its star: its full surface in proportion to the vertex angle (solid angle)
  of each simplex, minus the contact caps assigned to the domain with the film weights, clipped at
  0 and rescaled to A_free,g. D2 (Eq. 12) and the reprecipitated mass of a domain (Eq. 15-17) use
  these areas.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from chemcompact_core.errors import ConvergenceError, require
from chemcompact_core.sums import dot
from chemcompact_core.triangulation import (
    merge_simplices,
    simplex_volumes,
    triangulate,
    wall_points,
)
from dem import chemistry as ch

__all__ = ["DEFAULT_PORE_DIFFUSIVITY", "DEFAULT_REBUILD_STEPS", "VOID_FLOOR", "PoreDomains", "build", "film_weights",
           "remap", "update_concentrations_domains", "wall_areas"]

VOID_FLOOR = 0.02            # domain void estimate >= this fraction of its simplex volume
DEFAULT_PORE_DIFFUSIVITY = 1e-9   # m²/s, aqueous silica order of magnitude (assumed)
DEFAULT_REBUILD_STEPS = 20   # chemical steps between rebuilds of the triangulation
_FIELDS = ("points", "simplices", "sdom", "share", "pair", "g_geom", "edge_key", "edge_dom", "edge_w",
           "vert_grain", "vert_dom", "vert_frac", "C")


@dataclass
class PoreDomains:
    """Pore domains at the last (re)build, and their concentrations ``C`` (kg/m³).

    points (V, dim): grain centres (first n_grains, vertex = grain index) then wall points;
    simplices (S, dim+1), sdom (S): simplex → domain; share (D): domain fraction of the pore
    compartment; pair (E, 2), g_geom (E): φ_f A_f / L (m) of neighbouring domains; edge_key (K)
    sorted keys i·N + j (i < j) with edge_dom, edge_w (film weights per edge, sum 1); vert_grain,
    vert_dom, vert_frac: angle fraction of grain g's star inside domain p (sum 1 per grain)."""

    dim: int
    n_grains: int
    points: np.ndarray
    simplices: np.ndarray
    sdom: np.ndarray
    share: np.ndarray
    pair: np.ndarray
    g_geom: np.ndarray
    edge_key: np.ndarray
    edge_dom: np.ndarray
    edge_w: np.ndarray
    vert_grain: np.ndarray
    vert_dom: np.ndarray
    vert_frac: np.ndarray
    C: np.ndarray

    @property
    def n_domains(self) -> int:
        return len(self.share)

    def arrays(self, prefix: str = "cc_pd_") -> dict:
        d = {prefix + k: getattr(self, k) for k in _FIELDS}
        d[prefix + "meta"] = np.array([self.dim, self.n_grains], dtype=np.int64)
        return d

    @classmethod
    def from_arrays(cls, d, prefix: str = "cc_pd_") -> PoreDomains:
        dim, ng = (int(v) for v in d[prefix + "meta"])
        return cls(dim=dim, n_grains=ng, **{k: np.array(d[prefix + k]) for k in _FIELDS})

    def _star(self):
        """Simplices around each grain vertex (CSR) and simplex centroids (cached)."""
        if getattr(self, "_star_cache", None) is None:
            S, k = self.simplices.shape
            v = self.simplices.reshape(-1)
            s = np.repeat(np.arange(S), k)
            m = v < self.n_grains
            order = np.argsort(v[m], kind="stable")
            ptr = np.searchsorted(v[m][order], np.arange(self.n_grains + 1))
            cen = self.points[self.simplices].mean(axis=1)
            self._star_cache = (ptr, s[m][order], cen)
        return self._star_cache


# ============================================================================ geometry
def _vertex_angles(p):
    """Angle (2-D, rad) or solid angle (3-D, sr) of simplices p (S, d+1, d) at each vertex."""
    S, k, dim = p.shape
    out = np.empty((S, k))
    for v in range(k):
        o = [u for u in range(k) if u != v]
        e = p[:, o] - p[:, v:v + 1]
        if dim == 2:
            a, b = e[:, 0], e[:, 1]
            out[:, v] = np.abs(np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], np.einsum("ij,ij->i", a, b)))
        else:
            a, b, c = e[:, 0], e[:, 1], e[:, 2]
            la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
            num = np.abs(np.einsum("ij,ij->i", a, np.cross(b, c)))
            den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", a, c) * lb
                   + np.einsum("ij,ij->i", b, c) * la)
            out[:, v] = 2.0 * np.arctan2(num, den)
    return out


def _edge_weights(p, simp, n_grains):
    """Per simplex and grain-grain edge: (key-pair a, b, weight). 2-D: 1 per triangle side; 3-D:
    the dihedral angle of the tetrahedron at the edge."""
    S, k, dim = p.shape
    A, B, W, Sidx = [], [], [], []
    for u in range(k):
        for v in range(u + 1, k):
            a, b = simp[:, u], simp[:, v]
            if dim == 2:
                w = np.ones(S)
            else:
                c, d = [x for x in range(k) if x not in (u, v)]
                e = p[:, v] - p[:, u]
                n1 = np.cross(e, p[:, c] - p[:, u])
                n2 = np.cross(e, p[:, d] - p[:, u])
                cs = np.einsum("ij,ij->i", n1, n2) / np.maximum(np.linalg.norm(n1, axis=1)
                                                                * np.linalg.norm(n2, axis=1), 1e-300)
                w = np.arccos(np.clip(cs, -1.0, 1.0))
            m = (a < n_grains) & (b < n_grains)
            A.append(np.minimum(a, b)[m])
            B.append(np.maximum(a, b)[m])
            W.append(w[m])
            Sidx.append(np.flatnonzero(m))
    return np.concatenate(A), np.concatenate(B), np.concatenate(W), np.concatenate(Sidx)


def build(positions, radii, lo, hi, thickness: float = 1.0, shape: str = "box", cyl_center=None,
          cyl_radius: float = 0.0, C=None) -> PoreDomains:
    """Pore domains of the current pack (see the module docstring). ``C``: concentration of every
    new domain (default 0); use :func:`remap` to carry concentrations over from old domains."""
    x0 = np.asarray(positions, dtype=float)
    r = np.asarray(radii, dtype=float)
    n, dim = x0.shape
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    require(n >= dim + 1, f"{n} grains cannot form pore domains: give at least {dim + 1} or use pore_fluid='well-mixed'")
    thick = float(thickness) if dim == 2 else 1.0
    h = 2.0 * float(np.mean(r))
    cin = np.clip(x0, lo, hi)
    axis = dim - 1
    wall = wall_points(cin, lo, hi, h, shape, float(cyl_radius), axis)
    pts = np.vstack([cin, wall])
    scale = float(np.max(hi - lo))
    xn = (pts - lo) / scale
    simp, nbr = triangulate(xn, np.zeros(len(pts)), "delaunay")
    p = pts[simp]
    vol_s = simplex_volumes(p) * thick
    sdom, _ = merge_simplices(xn, np.zeros(len(pts)), simp, nbr, vol_s, 1e-8 * h / scale, 1e-13 * h ** dim * thick)
    cen_s = p.mean(axis=1)
    keep = np.ones(len(simp), bool)
    if shape == "cylinder":   # simplices between the mantle and the box corners are outside the sample
        c = np.asarray(cyl_center, float)
        keep = np.linalg.norm(cen_s[:, :2] - c, axis=1) <= cyl_radius
    # relabel domains among kept simplices
    used = np.unique(sdom[keep])
    lab = -np.ones(int(sdom.max()) + 1, np.int64)
    lab[used] = np.arange(used.size)
    sdom = np.where(keep, lab[sdom], -1)
    D = used.size
    # void estimate per simplex: volume minus vertex sectors
    ang = _vertex_angles(p)
    rv = np.concatenate([r, np.zeros(len(wall))])[simp]
    sect = 0.5 * ang * rv ** 2 * thick if dim == 2 else ang * rv ** 3 / 3.0
    void_s = np.maximum(vol_s - sect.sum(axis=1), VOID_FLOOR * vol_s)
    void_s[~keep] = 0.0
    ks = np.flatnonzero(keep)
    void_d = np.bincount(sdom[ks], void_s[ks], D)
    vol_d = np.bincount(sdom[ks], vol_s[ks], D)
    require(np.all(void_d > 0), "a pore domain has no volume: the pack is degenerate (coincident centres)")
    share = void_d / void_d.sum()
    phi = void_d / vol_d
    cen_d = np.column_stack([np.bincount(sdom[ks], vol_s[ks] * cen_s[ks, a], D) for a in range(dim)]) / vol_d[:, None]
    # faces between different domains
    S = len(simp)
    fs = np.repeat(np.arange(S), dim + 1)
    fk = np.tile(np.arange(dim + 1), S)
    fn = nbr.reshape(-1)
    m = (fn > fs) & keep[fs] & keep[np.maximum(fn, 0)]
    m &= sdom[fs] != sdom[np.maximum(fn, 0)]
    fs, fk, fn = fs[m], fk[m], fn[m]
    opp = np.array([[j for j in range(dim + 1) if j != k] for k in range(dim + 1)])
    fv = pts[simp[fs[:, None], opp[fk]]]
    if dim == 2:
        area = np.linalg.norm(fv[:, 1] - fv[:, 0], axis=1) * thick
    else:
        area = 0.5 * np.linalg.norm(np.cross(fv[:, 1] - fv[:, 0], fv[:, 2] - fv[:, 0]), axis=1)
    da, db = sdom[fs], sdom[fn]
    key = np.column_stack([np.minimum(da, db), np.maximum(da, db)])
    if len(key):
        pair, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        A = np.bincount(inv, area, len(pair))
    else:
        pair, A = np.zeros((0, 2), np.int64), np.zeros(0)
    L = np.maximum(np.linalg.norm(cen_d[pair[:, 0]] - cen_d[pair[:, 1]], axis=1), 1e-6 * h)
    g_geom = 0.5 * (phi[pair[:, 0]] + phi[pair[:, 1]]) * A / L
    # film weights per grain-grain edge
    ea, eb, ew, es = _edge_weights(p, simp, n)
    k = keep[es]
    ekey = ea[k] * n + eb[k]
    edom = sdom[es[k]]
    ew = ew[k]
    u, inv = np.unique(ekey * D + edom, return_inverse=True)
    w = np.bincount(inv.reshape(-1), ew, len(u))
    ekey, edom = u // D, u % D
    ke = np.unique(ekey, return_inverse=True)[1].reshape(-1)
    w = w / np.bincount(ke, w)[ke]
    # vertex angle fractions of grains per domain
    vg = simp.reshape(-1)
    vd = np.repeat(sdom, dim + 1)
    va = ang.reshape(-1)
    m = (vg < n) & (vd >= 0)
    vk = vg[m] * D + vd[m]
    u2, inv2 = np.unique(vk, return_inverse=True)
    fr = np.bincount(inv2.reshape(-1), va[m], len(u2))
    vgr, vdo = u2 // D, u2 % D
    gs = np.bincount(vgr, fr, n)
    fr = fr / np.where(gs[vgr] > 0, gs[vgr], 1.0)
    C0 = np.zeros(D) if C is None else np.broadcast_to(np.asarray(C, float), (D,)).copy()
    return PoreDomains(dim=dim, n_grains=n, points=pts, simplices=simp, sdom=sdom, share=share,
                       pair=pair.astype(np.int64), g_geom=g_geom, edge_key=ekey.astype(np.int64),
                       edge_dom=edom.astype(np.int64), edge_w=w, vert_grain=vgr.astype(np.int64),
                       vert_dom=vdo.astype(np.int64), vert_frac=fr, C=C0)


def remap(old: PoreDomains, new: PoreDomains, V_old, V_new) -> np.ndarray:
    """Concentrations of ``new`` domains from ``old`` ones (compartment volumes V_old, V_new):
    each new simplex takes the concentration of the old domain whose simplex centroid is nearest
    to its centroid, a new domain the void-weighted mean over its simplices; a single factor then
    makes Σ V_new C_new = Σ V_old C_old exactly (dissolved mass conserved to round-off)."""
    Vo, Vn = np.asarray(V_old, float), np.asarray(V_new, float)
    m_old = float(dot(Vo, old.C))
    ko = old.sdom >= 0
    cen_o = old.points[old.simplices[ko]].mean(axis=1)
    kn = np.flatnonzero(new.sdom >= 0)
    cen_n = new.points[new.simplices[kn]].mean(axis=1)
    _, j = cKDTree(cen_o).query(cen_n)
    c_s = old.C[old.sdom[ko][j]]
    vol = simplex_volumes(new.points[new.simplices[kn]])
    D = new.n_domains
    wsum = np.bincount(new.sdom[kn], vol, D)
    C = np.bincount(new.sdom[kn], vol * c_s, D) / np.maximum(wsum, 1e-300)
    m_new = float(dot(Vn, C))
    if m_new > 0:
        C *= m_old / m_new
    elif m_old > 0:
        C[:] = m_old / float(Vn.sum())
    return C


# ============================================================================ per-step maps
def film_weights(pd: PoreDomains, ci, cj, wall_grain, wall_point, pair_point):
    """Film → domain weights as triplets (film, domain, w) with Σ_p w = 1 per film. Films are the
    grain pairs (ci, cj) then the wall contacts (grain, contact point). Pairs use their Delaunay
    edge; a pair without an edge (pair_point: its contact point) and wall contacts use the domain
    of the grain's star nearest to the contact point (module docstring)."""
    ci, cj = np.asarray(ci, np.int64), np.asarray(cj, np.int64)
    M = ci.size
    n = pd.n_grains
    a, b = np.minimum(ci, cj), np.maximum(ci, cj)
    key = a * n + b
    lo = np.searchsorted(pd.edge_key, key, "left")
    hi = np.searchsorted(pd.edge_key, key, "right")
    cnt = hi - lo
    film = np.repeat(np.arange(M), cnt)
    idx = _ranges(lo, cnt)
    rows, doms, ws = [film], [pd.edge_dom[idx]], [pd.edge_w[idx]]
    miss = np.flatnonzero(cnt == 0)
    qg = np.concatenate([ci[miss], np.asarray(wall_grain, np.int64)])
    qx = np.concatenate([np.asarray(pair_point, float).reshape(-1, pd.dim)[miss],
                         np.asarray(wall_point, float).reshape(-1, pd.dim)])
    qf = np.concatenate([miss, M + np.arange(len(wall_grain))])
    if qg.size:
        rows.append(qf)
        doms.append(_nearest_star_domain(pd, qg, qx))
        ws.append(np.ones(qg.size))
    return np.concatenate(rows).astype(np.int64), np.concatenate(doms).astype(np.int64), np.concatenate(ws)


def _ranges(start, count):
    """Concatenated aranges start[k] .. start[k] + count[k] - 1."""
    start, count = np.asarray(start, np.int64), np.asarray(count, np.int64)
    off = np.cumsum(count) - count
    return np.repeat(start - off, count) + np.arange(int(count.sum()), dtype=np.int64)


def _nearest_star_domain(pd, g, x):
    ptr, sim_of, cen = pd._star()
    cnt = ptr[g + 1] - ptr[g]
    require(np.all(cnt > 0), "a grain is not a vertex of the pore domains: rebuild them")
    q = np.repeat(np.arange(g.size), cnt)
    s = sim_of[_ranges(ptr[g], cnt)]
    keep = pd.sdom[s] >= 0
    q, s = q[keep], s[keep]
    d2 = np.sum((cen[s] - x[q]) ** 2, axis=1)
    order = np.lexsort((d2, q))
    first = np.ones(order.size, bool)
    first[1:] = q[order][1:] != q[order][:-1]
    best = np.full(g.size, -1, np.int64)
    best[q[order][first]] = pd.sdom[s[order][first]]
    require(np.all(best >= 0), "a contact lies in no pore domain: rebuild them")
    return best


def wall_areas(pd: PoreDomains, radii, A_free, film_grains, film_caps, rows, doms, ws, dim, thickness):
    """Free pore-wall area of each grain in each domain as triplets (grain, domain, area):
    full surface × angle fraction − caps (split with the film weights), clipped at 0 and scaled so
    a grain's areas add up to A_free[g]. film_grains / film_caps: list of (grain per film, cap area
    per film) sides."""
    r = np.asarray(radii, float)
    D = pd.n_domains
    full = 4.0 * math.pi * r ** 2 if dim == 3 else 2.0 * math.pi * r * thickness
    key = pd.vert_grain * D + pd.vert_dom
    area = pd.vert_frac * full[pd.vert_grain]
    for g_of_film, cap in zip(film_grains, film_caps):
        k = g_of_film[rows] * D + doms
        pos = np.searchsorted(key, k)
        pos = np.minimum(pos, key.size - 1)
        ok = key[pos] == k
        np.subtract.at(area, pos[ok], (ws * cap[rows])[ok])
    area = np.maximum(area, 0.0)
    tot = np.bincount(pd.vert_grain, area, r.size)
    fb = tot[pd.vert_grain] <= 0
    area = np.where(fb, pd.vert_frac * full[pd.vert_grain], area)
    tot = np.bincount(pd.vert_grain, area, r.size)
    Af = np.asarray(A_free, float)
    area = area * Af[pd.vert_grain] / np.where(tot[pd.vert_grain] > 0, tot[pd.vert_grain], 1.0)
    return pd.vert_grain, pd.vert_dom, area


# ============================================================================ concentrations
def update_concentrations_domains(dt, C_int, C_dom, V_int, V_dom, D1, S_max, C_eq_sigma, D2, C_eq_h,
                                  rows, doms, ws, pair, G, exchange_rate=0.0, C_inflow=None,
                                  max_iter: int = 100) -> ch.ConcentrationStep:
    """Backward-Euler step of Eq. 13 for M films and D pore domains (docs/chemistry.md §3b).

    Film k: (V_int/Δt)(C_k' − C_k) = s_k − Σ_p w_kp D1_k (C_k' − C_p'); domain p:
    (V_p/Δt)(C_p' − C_p) = Σ_k w_kp D1_k (C_k' − C_p') − D2_p (C_p' − C_eq^h) − X_p (C_p' − C_in)
    − Σ_q G_pq (C_p' − C_q'), X_p = q V_p. s_k as in dem.chemistry.update_concentrations
    (S_max below C_eq^σ, else held at C_eq^σ, 0 <= s_k <= S_max). Eliminating the films leaves a
    symmetric M-matrix in the domain concentrations; the film states (kinetic / held / off) are
    found by an active-set iteration (exact piecewise-linear solve, no tolerance), and a
    uniform correction of the domains (the mode that fast exchange leaves ill-conditioned; solved
    exactly on the piece of the piecewise-linear balance that holds its root) makes
    ΔM_solution = dissolved − precipitated − exported hold to round-off whatever the conditioning
    (the inter-domain terms cancel exactly in the sum).
    """
    require(isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0,
            f"time step {dt!r} s is not positive and finite: give dt > 0")
    Ci = np.asarray(C_int, float).ravel()
    Cp = np.asarray(C_dom, float).ravel()
    M, D = Ci.size, Cp.size
    b_ = lambda x, n: np.ascontiguousarray(np.broadcast_to(np.asarray(x, float), (n,)), dtype=float)
    Vi, Vp, d1, S, cap = b_(V_int, M), b_(V_dom, D), b_(D1, M), b_(S_max, M), b_(C_eq_sigma, M)
    d2, ceq, q = b_(D2, D), b_(C_eq_h, D), b_(exchange_rate, D)
    cin = b_(ceq if C_inflow is None else C_inflow, D)
    require(np.all(Vi > 0) and np.all(Vp > 0), "a compartment volume is not positive: give V > 0")
    require(np.all(Ci >= 0) and np.all(Cp >= 0), "a concentration is negative: give C >= 0 kg/m3")
    X = q * Vp
    rows, doms, ws = np.asarray(rows, np.int64), np.asarray(doms, np.int64), np.asarray(ws, float)
    require(np.allclose(np.bincount(rows, ws, M), 1.0, rtol=1e-12, atol=1e-12),
            "film weights do not add up to 1 per film: give w with sum 1")
    Wm = sparse.csr_matrix((ws, (rows, doms)), shape=(M, D))
    a = Vi / dt
    Gs = np.asarray(G, float)
    pr = np.asarray(pair, np.int64).reshape(-1, 2)
    Lap = sparse.coo_matrix((np.concatenate([Gs, Gs, -Gs, -Gs]),
                             (np.concatenate([pr[:, 0], pr[:, 1], pr[:, 0], pr[:, 1]]),
                              np.concatenate([pr[:, 0], pr[:, 1], pr[:, 1], pr[:, 0]]))), shape=(D, D)).tocsr()
    diag0 = Vp / dt + d2 + X + np.asarray(Wm.T @ d1).ravel()
    rhs0 = Vp / dt * Cp + d2 * ceq + X * cin
    base = (sparse.diags(diag0) + Lap).tocsc()
    bal = _FilmDomainBalance(dt=dt, Ci=Ci, Vi=Vi, Vp=Vp, d1=d1, S=S, cap=cap, d2=d2, ceq=ceq, X=X, cin=cin, Wm=Wm, a=a,
                             m0=float(dot(Vi, Ci) + dot(Vp, Cp)),
                             rsum=np.asarray(Wm.sum(axis=1)).ravel())   # rsum 1 to round-off: Cbar moves by rsum·δ

    st, _ = bal.states(np.asarray(Wm @ Cp).ravel())
    seen = set()
    for _ in range(max_iter):
        free = st != 1
        s_fix = np.where(st == 0, S, 0.0)
        beta = np.where(free, d1 / (a + d1), 0.0)
        # free film: C' = (aC + s + D1 Cbar)/(a + D1) -> domain p gets w D1 C' = w D1 (aC+s)/(a+D1) + w D1 β Cbar
        src = np.where(free, beta * (a * Ci + s_fix), d1 * cap)
        Wd = Wm.multiply((d1 * beta)[:, None]).tocsr()
        A = base - (Wm.T @ Wd).tocsc()
        rhs = rhs0 + np.asarray(Wm.T @ src).ravel()
        lu = splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                  options={"SymmetricMode": True})
        Cn = lu.solve(rhs)
        Cn += lu.solve(rhs - A @ Cn)        # one refinement step
        Cn = bal.mean_corrected(Cn)
        new, _ = bal.states(np.asarray(Wm @ Cn).ravel())
        if np.array_equal(new, st):
            break
        sig = new.tobytes()
        if sig in seen:
            break   # cycling between two active sets; the films below follow the final concentrations
        seen.add(sig)
        st = new
    else:
        raise ConvergenceError(f"per-domain concentration solve did not settle its film states in {max_iter} "
                               "iterations: reduce the time step")
    Cb = np.asarray(Wm @ Cn).ravel()
    Cf, s, _ = bal.films(Cb)
    return ch.ConcentrationStep(dt=float(dt), C_int=Cf, C_pore=Cn, dissolution_rate=s, dissolved=s * dt,
                                diffused=d1 * (Cf - Cb) * dt, precipitated=d2 * (Cn - ceq) * dt,
                                exported=X * (Cn - cin) * dt, mass_in_solution_before=bal.m0,
                                mass_in_solution_after=float(dot(Vi, Cf) + dot(Vp, Cn)))


@dataclass
class _FilmDomainBalance:
    """The films of one step of :func:`update_concentrations_domains` at given domain
    concentrations: their states, concentrations and sources, and the global mass balance."""

    dt: float
    Ci: np.ndarray       # film concentrations at the start of the step
    Vi: np.ndarray       # film volumes
    Vp: np.ndarray       # domain volumes
    d1: np.ndarray
    S: np.ndarray        # kinetic dissolution rates S_max
    cap: np.ndarray      # C_eq^σ
    d2: np.ndarray
    ceq: np.ndarray
    X: np.ndarray        # open-system exchange q V_p
    cin: np.ndarray
    Wm: object           # films x domains weights (csr)
    a: np.ndarray        # V_int / Δt
    m0: float            # mass in solution at the start of the step
    rsum: np.ndarray     # row sums of Wm (1 to round-off)

    def states(self, Cb):
        """Film states at mean domain concentrations Cb: 0 kinetic, 1 held at C_eq^σ, 2 off; and
        the source each film would need to sit at C_eq^σ."""
        need = self.a * (self.cap - self.Ci) + self.d1 * (self.cap - Cb)
        return np.where(need >= self.S, 0, np.where(need <= 0, 2, 1)), need

    def films(self, Cb):
        """(film concentrations, sources, held mask) at mean domain concentrations Cb."""
        a, d1 = self.a, self.d1
        need = a * (self.cap - self.Ci) + d1 * (self.cap - Cb)
        s = np.clip(need, 0.0, self.S)
        return (a * self.Ci + s + d1 * Cb) / (a + d1), s, (need > 0) & (need < self.S)

    def _mass_error(self, Cn, dl):
        """(E(δ), its round-off): ΔM_solution − (dissolved − precipitated − exported) with the
        domains at Cn + δ."""
        dt = self.dt
        Cs = Cn + dl
        Cf, s, _ = self.films(np.asarray(self.Wm @ Cs).ravel())
        m1 = float(dot(self.Vi, Cf) + dot(self.Vp, Cs))
        ds, dp = float(np.sum(s)) * dt, float(np.sum(self.d2 * (Cs - self.ceq))) * dt
        dx = float(np.sum(self.X * (Cs - self.cin))) * dt
        m0 = self.m0
        return (m1 - m0) - (ds - dp - dx), 1e-15 * max(m0, abs(m1), abs(ds), abs(dp), abs(dx))

    def _slope(self, Cn, dl):
        """dE/dδ on the linear piece at δ (free films dC'/dδ = β, held films ds/dδ = −D1)."""
        dt, a, d1, rsum = self.dt, self.a, self.d1, self.rsum
        held = self.states(np.asarray(self.Wm @ (Cn + dl)).ravel())[0] == 1
        return float(np.sum(self.Vp) + dt * np.sum(self.d2 + self.X)
                     + np.sum(np.where(held, 0.0, self.Vi * d1 * rsum / (a + d1)))
                     + dt * np.sum(np.where(held, d1 * rsum, 0.0)))

    def mean_corrected(self, Cn):
        """Uniform shift δ of the domains that closes the global mass balance E(δ) = 0. The mean is
        the mode the inter-domain Laplacian leaves ill-conditioned when G Δt ≫ V; the inter-domain
        terms cancel exactly from E, so this holds mass to round-off whatever G. E is monotone and
        piecewise linear in δ (free films dC'/dδ = β, held films ds/dδ = −D1), with kinks where a
        film's need crosses S or 0. The piece that holds the root is found by bisection over the
        sorted kinks and solved exactly: a Newton step that jumps over a whole held interval (a
        film from s = S straight to s = 0) is not on one linear piece and loses mass."""
        S = self.S
        E0, tol = self._mass_error(Cn, 0.0)
        if abs(E0) <= tol:
            return Cn
        _, need0 = self.states(np.asarray(self.Wm @ Cn).ravel())
        g = self.d1 * self.rsum         # need(δ) = need0 − g δ
        k = g > 0
        kinks = np.unique(np.concatenate([need0[k] / g[k], (need0[k] - S[k]) / g[k]]))
        lo, hi = 0, kinks.size          # root between kinks[lo - 1] and kinks[lo] after the search
        while lo < hi:
            mid = (lo + hi) // 2
            if self._mass_error(Cn, float(kinks[mid]))[0] <= 0.0:
                lo = mid + 1
            else:
                hi = mid
        left = float(kinks[lo - 1]) if lo > 0 else -math.inf
        right = float(kinks[lo]) if lo < kinks.size else math.inf
        if math.isfinite(left) and math.isfinite(right):
            inner, end = 0.5 * (left + right), left
        elif math.isfinite(left):
            inner, end = left + 1.0 + abs(left), left
        elif math.isfinite(right):
            inner, end = right - 1.0 - abs(right), right
        else:
            inner, end = 0.0, 0.0
        dl = end - self._mass_error(Cn, end)[0] / self._slope(Cn, inner)
        best = (math.inf, dl)
        for _ in range(3):              # round-off polish on the same piece; keep the smallest residual
            E, tol = self._mass_error(Cn, dl)
            best = min(best, (abs(E), dl))
            if abs(E) <= tol:
                break
            dl -= E / self._slope(Cn, dl)
        return Cn + best[1]
