"""Capillary-network permeability (Zheng & Elsworth 2012, Eq. 26-31, Fig. 15-16).

Pipeline: :func:`porescale.domains.build_domains` tiles the sample with fluid
domains (triangles / tetrahedra of grain centres); adjacent domains are joined
by a flow path across their shared facet. Each path gets a conductance
``g`` (volumetric flow ``q = g * dp``) from one of three models:

``"calibrated"`` (default; Stokes-calibrated, :mod:`porescale.throats`)
    Every facet is a pore body - throat - pore body conduit from one domain centroid to
    the other; its resistance integrates the facet's own cross-sections along the normal
    (2-D: Reynolds with the exact aperture between the two disks; 3-D: hydraulic radius of
    the sections of the three-sphere constriction), times hydraulic size factors tabulated
    once from FEM Stokes solves of canonical throats (``porescale/data/throat_factors.json``,
    made by ``benchmarks/throat_factors.py``). Side walls as in the Stokes solver
    (``side_bc``: free-slip = mirror, no-slip = wall throats); a 3-D box is solved on its pack
    mirrored across the faces (:mod:`porescale.mirror`, ``mirror``; a cylinder radially across its
    mantle), no-slip side walls then wetting the throats they cut (:func:`porescale.throats.mirror_wall_factor`).

``"eq28"`` (the paper)
    Local permeability per domain, Eq. 28, ``k = n V_void / (24 pi d0)``,
    with ``n`` and ``V_void`` of the domain and ``d0`` the pre-deformation
    centre distance of the facet's grain pair(s) (``r0_i + r0_j``). In 2-D the
    literal Eq. 28 scales with the disk thickness ``t`` (``V_void = A_void t``),
    so by default (``eq28_2d="section"``) the capillary diameter of Eq. 27 is
    taken from the 2-D section of the capillary, ``delta = A_void / d0``, and
    Eq. 26 gives ``k = n delta^2 / 96`` (independent of ``t``);
    ``eq28_2d="literal"`` uses ``V_void = A_void t`` as written. The path
    permeability is the harmonic mean of the two domains' k (two half-paths in
    series); it is 0 when the void cross-section A_v of the facet is 0 (Sec.
    3.3). Conductance ``g = k_path A_f / (mu L)`` with ``A_f`` the full facet
    cross-section (the local k is a Darcy permeability of the domain) and
    ``L`` the centroid-to-centroid distance.
``"hydraulic_radius"`` (pore finite-volume style, cf. Yade PFV, Chareyre et al. 2012)
    Poiseuille throat ``g = A_v R_h^2 / (alpha mu L)``, ``R_h = A_v / P`` the
    hydraulic radius (open area over wetted perimeter). 2-D: slit of aperture
    ``w = d - r_i - r_j`` and thickness ``t``, ``R_h = w/2``, ``alpha = 3`` (so
    ``g = w^3 t / (12 mu L)``); 3-D: ``A_v`` = facet triangle minus the three
    grain disks, ``P`` = their arcs inside it, ``alpha = 2`` (circular tube),
    ``R_h`` capped by that of a disk of area ``A_v``.

Darcy experiment (Fig. 15b): pressure ``p_in`` (1 MPa) on the domains touching
the inlet face, ``p_out`` (0) on those touching the opposite face, no flow
elsewhere. Domains not connected by open paths to both an inlet and an outlet
domain are dropped; the symmetric Laplacian of the rest is solved directly.
Eq. 30: ``k = Q mu L / (A dp)`` with ``Q`` the outflow, ``A`` the macroscopic
cross-section (2-D: width x thickness), and ``L`` the distance between the
mean centroids of the inlet and outlet domains (where the pressures are
imposed; ``L_sample``, the box length, is reported too). Eq. 31: the mean
local permeability over active (open) paths.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import spsolve

from chemcompact_core.errors import require
from porescale.conductance import CONDUCTANCE_MODELS, DEFAULT_MODEL, local_permeability_eq28
from porescale.domains import Domains, build_domains
from porescale.mirror import cylinder_mirror_domains, mirror_domains
from porescale.snapshot import Cylinder
from porescale.throats import mirror_wall_factor

__all__ = ["AXIS_NAMES", "MODELS", "NetworkResult", "flow_faces", "k_average_eq31", "mirror_applies",
           "mirror_domains_of", "network_permeabilities", "network_permeability", "path_conductance"]

MODELS = tuple(CONDUCTANCE_MODELS)
AXIS_NAMES = "xyz"


@dataclass
class NetworkResult:
    """Outcome of one Darcy flow-through experiment on the network (Eq. 30)."""

    k: float                 # network permeability, Eq. 30 [m^2] (0 when it does not percolate)
    Q: float                 # total outflow [m^3/s]
    dp: float                # p_in - p_out [Pa]
    L: float                 # distance between the pressure-imposing domain layers [m]
    A: float                 # macroscopic cross-section [m^2]
    n_domains: int           # domains in the solved (percolating) network
    n_paths_active: int      # open paths (A_v > 0) in the sample (Eq. 31's n_f)
    percolates: bool
    message: str             # "" when fine, one line otherwise
    k_avg_eq31: float        # mean local permeability over active paths, Eq. 31 [m^2]
    pressures: np.ndarray    # (D,) domain pressures [Pa], NaN where not solved
    axis: int = 0
    model: str = DEFAULT_MODEL
    mu: float = 1e-3
    Q_in: float = 0.0
    L_sample: float = 0.0
    n_domains_total: int = 0
    n_inlet: int = 0
    n_outlet: int = 0
    flows: np.ndarray = field(default=None, repr=False)        # (P,) q from pair[:,0] to pair[:,1] [m^3/s]
    conductance: np.ndarray = field(default=None, repr=False)  # (P,) g [m^3/(s Pa)]
    k_local: np.ndarray = field(default=None, repr=False)      # (P,) path permeability [m^2]
    domains: Domains = field(default=None, repr=False)
    timings: dict = field(default_factory=dict)
    side_bc: str = "free-slip"
    mirror: bool = False     # solved on the mirror-extended domains (porescale.mirror)

    def summary(self) -> dict:
        """JSON-friendly scalars."""
        return {"axis": self.axis, "model": self.model, "k": self.k, "Q": self.Q, "Q_in": self.Q_in,
                "dp": self.dp, "L": self.L, "L_sample": self.L_sample, "A": self.A, "mu": self.mu,
                "n_domains": self.n_domains, "n_domains_total": self.n_domains_total,
                "n_paths_active": self.n_paths_active, "percolates": self.percolates,
                "message": self.message, "k_avg_eq31": self.k_avg_eq31, "side_bc": self.side_bc,
                "mirror": self.mirror}


# ----------------------------------------------------------------------------- conductance of the paths

def path_conductance(dom: Domains, model: str = DEFAULT_MODEL, mu: float = 1e-3, eq28_2d: str = "section",
                     axis: int = 0, side_bc: str = "free-slip"):
    """Conductance g (P,) [m^3/(s Pa)] and equivalent local permeability (P,) [m^2] of every path,
    by the model ``model`` of :data:`porescale.conductance.CONDUCTANCE_MODELS`.

    ``axis`` and ``side_bc`` matter only to ``"calibrated"`` with no-slip side walls (the walls of
    the other axes bound the boundary throats); Eq. 28 and the hydraulic radius know no walls.
    """
    require(model in MODELS, f"network model {model!r} is unknown: use one of {', '.join(MODELS)}")
    require(mu > 0, f"viscosity mu={mu} Pa s is not positive: give mu > 0 (water 1e-3)")
    g, k = CONDUCTANCE_MODELS[model](dom, mu=mu, axis=axis, side_bc=side_bc, eq28_2d=eq28_2d)
    if dom.path_weight is not None:   # mirror domains: a path in a symmetry plane is shared with its image
        g = g * dom.path_weight
        if model == "calibrated" and side_bc == "no-slip":
            g = g * mirror_wall_factor(dom, axis)
    return g, k


# ----------------------------------------------------------------------------- sample region

def _region(dom: Domains, axis: int):
    """Selected domains, inlet and outlet masks, cross-section A and sample length along ``axis``."""
    lo, hi, dim = dom.lo, dom.hi, dom.dim
    ext = hi - lo
    inl = (dom.touch >> (2 * axis)) & 1 == 1
    out = (dom.touch >> (2 * axis + 1)) & 1 == 1
    if dom.shape != "cylinder":
        sel = np.ones(dom.n_domains, bool)
        A = float(np.prod(np.delete(ext, axis))) * (dom.thickness if dim == 2 else 1.0)
        return sel, inl, out, A, float(ext[axis])
    la, R = dom.loading_axis, dom.cylinder_radius
    if axis == la:
        return dom.inside, inl & dom.inside, out & dom.inside, float(np.pi * R * R), float(ext[axis])
    # transverse flow in a cylinder: the inscribed square prism (side s = sqrt(2) R) is the sample;
    # inlet/outlet = its domains that cross the planes x_axis = c -/+ s/2
    other = next(a for a in range(dim) if a not in (axis, la))
    c = 0.5 * (lo + hi)
    s = np.sqrt(2.0) * R
    cen = dom.centroid
    sel = dom.inside & (np.abs(cen[:, axis] - c[axis]) <= s / 2) & (np.abs(cen[:, other] - c[other]) <= s / 2)
    inl = sel & (dom.vlo[:, axis] <= c[axis] - s / 2)
    out = sel & (dom.vhi[:, axis] >= c[axis] + s / 2)
    return sel, inl, out, float(s * ext[la]), float(s)


def flow_faces(dom: Domains, axis: int):
    """Sample region, inlet and outlet domains of a flow-through experiment along ``axis``.

    Returns ``(sel, inlet, outlet, A, L_sample)``: as :func:`_region`, except that a domain
    touching both faces (a sample one domain thick) is neither inlet nor outlet: it would join
    the two pressures directly.
    """
    sel, inl, out, A, Ls = _region(dom, axis)
    both = inl & out
    return sel, inl & ~both, out & ~both, A, Ls


# ----------------------------------------------------------------------------- solve

def _darcy(n, pair, g, inl, out, p_in, p_out):
    """Solve the network; return pressures (NaN = dropped), Q_in, Q_out, kept mask."""
    p = np.full(n, np.nan)
    # throats below 1e-14 of the largest conductance carry nothing at double precision; treating them as
    # open only makes the matrix ill-conditioned (near-tangent grains), so they count as closed
    open_ = g > 1e-14 * (g.max() if len(g) else 0.0)
    pa, pb, go = pair[open_, 0], pair[open_, 1], g[open_]
    adj = sparse.coo_matrix((np.ones(len(pa)), (pa, pb)), shape=(n, n))
    ncomp, lab = connected_components(adj, directed=False)
    has_in = np.zeros(ncomp, bool)
    has_out = np.zeros(ncomp, bool)
    has_in[lab[inl]] = True
    has_out[lab[out]] = True
    keep = (has_in & has_out)[lab]
    if not keep.any():
        return p, 0.0, 0.0, keep
    fixed = keep & (inl | out)
    pfix = np.where(inl, p_in, p_out)
    unk = keep & ~fixed
    gscale = float(go.max())
    gn = go / gscale
    m = keep[pa]  # both ends share the component
    pa, pb, gn = pa[m], pb[m], gn[m]
    p[fixed] = pfix[fixed]
    if unk.any():
        idx = -np.ones(n, np.int64)
        idx[unk] = np.arange(unk.sum())
        nu = int(unk.sum())
        ua, ub = unk[pa], unk[pb]
        diag = np.bincount(idx[pa[ua]], gn[ua], nu) + np.bincount(idx[pb[ub]], gn[ub], nu)
        both = ua & ub
        off_r = np.concatenate([idx[pa[both]], idx[pb[both]]])
        off_c = np.concatenate([idx[pb[both]], idx[pa[both]]])
        off_v = -np.concatenate([gn[both], gn[both]])
        Luu = sparse.csr_matrix((np.concatenate([diag, off_v]),
                                 (np.concatenate([np.arange(nu), off_r]), np.concatenate([np.arange(nu), off_c]))),
                                shape=(nu, nu))
        rhs = np.zeros(nu)
        fa = ua & ~ub  # pb fixed
        np.add.at(rhs, idx[pa[fa]], gn[fa] * p[pb[fa]])
        fb = ub & ~ua
        np.add.at(rhs, idx[pb[fb]], gn[fb] * p[pa[fb]])
        # solve for the deviation from p_out, symmetrically Jacobi-scaled (D^-1/2 L D^-1/2) for accuracy
        b = rhs - p_out * np.asarray(Luu.sum(axis=1)).ravel()
        s = 1.0 / np.sqrt(diag)
        Ds = sparse.diags(s)
        y = spsolve((Ds @ Luu @ Ds).tocsc(), s * b)
        p[unk] = s * y + p_out
    q = gn * (p[pa] - p[pb]) * gscale  # flow a -> b
    ia, ib = inl[pa], inl[pb]
    Q_in = float(q[ia & ~ib].sum() - q[ib & ~ia].sum())
    oa, ob = out[pa], out[pb]
    Q_out = float(q[ob & ~oa].sum() - q[oa & ~ob].sum())
    return p, Q_in, Q_out, keep


def mirror_applies(dom: Domains, model: str, side_bc: str) -> bool:
    """Whether the ``mirror=None`` default mirrors the sample: the calibrated model wherever the mirror applies."""
    return model == "calibrated" and _mirror_refusal(dom, side_bc) is None


def _mirror_refusal(dom: Domains, side_bc: str) -> str | None:
    """Why the mirror would not apply to ``dom`` (a one-line error), or None: it needs a 3-D box or cylinder
    whose grain centres all lie in it (a grain centred outside would be mirrored into it). A box with free-slip
    side walls is exact; no-slip walls wet the throats they cut (:func:`porescale.throats.mirror_wall_factor`);
    a cylinder's radial mirror is exact only as r / R -> 0 (:func:`porescale.mirror.cylinder_mirror_domains`)."""
    if dom.dim != 3:
        return "mirror=True needs a 3-D box or cylinder: use mirror=False (wall points) otherwise"
    s = dom.source
    if s is None:
        return "these domains do not know their snapshot: build them with build_domains"
    tol = 1e-9 * float(np.max(s.hi - s.lo))
    inside = np.all((s.centers >= s.lo - tol) & (s.centers <= s.hi + tol), axis=1)
    if dom.shape == "cylinder":
        inside &= Cylinder.of(dom).radial(s.centers)[0] <= dom.cylinder_radius + tol
    if not np.all(inside):
        return ("mirror=True needs every grain centre inside the sample (a grain centred outside would be "
                "mirrored into it): use mirror=False (wall points)")
    return None


def mirror_domains_of(dom: Domains) -> Domains:
    """The mirror domains (:func:`porescale.mirror.mirror_domains`, :func:`~porescale.mirror.cylinder_mirror_domains`)
    of the box or cylinder ``dom`` was built from, cached."""
    if "mirror" not in dom.cache:
        require(dom.source is not None, "these domains do not know their snapshot: build them with build_domains")
        make = cylinder_mirror_domains if dom.shape == "cylinder" else mirror_domains
        dom.cache["mirror"] = make(dom.source, triangulation=dom.triangulation)
    return dom.cache["mirror"]


def network_permeability(snap=None, axis: int = 0, model: str = DEFAULT_MODEL, mu: float = 1e-3, *,
                         triangulation: str = "regular", p_in: float = 1e6, p_out: float = 0.0,
                         eq28_2d: str = "section", side_bc: str = "free-slip",
                         domains: Domains | None = None, mirror: bool | None = None) -> NetworkResult:
    """Darcy flow-through permeability along ``axis`` (Eq. 30) and the Eq. 31 average.

    Give ``snap`` (a :class:`porescale.snapshot.Snapshot`) or prebuilt ``domains``
    (from :func:`porescale.domains.build_domains`, reused across axes/models).
    ``mirror``: solve on the mirror-extended domains of the box (:mod:`porescale.mirror`: its faces
    as symmetry planes, as in the Stokes solve) instead of closing it with wall points; ``None``
    (default) does so for the calibrated model of a 3-D box or cylinder whose grain centres lie in
    it, with either side wall (:func:`mirror_applies`; no-slip walls wet the throats they bisect,
    :func:`porescale.throats.mirror_wall_factor`). Eq. 31 is always that of the wall-point
    domains (the paper's).
    Never raises for a non-percolating pack: returns ``k = 0``,
    ``percolates=False`` and a one-line ``message``.
    """
    require(snap is not None or domains is not None, "network_permeability got no pack: give snap or domains")
    dom = domains if domains is not None else build_domains(snap, triangulation)
    require(isinstance(axis, (int, np.integer)) and 0 <= axis < dom.dim,
            f"flow axis {axis!r} is out of range: use 0..{dom.dim - 1}")
    require(p_in != p_out, f"p_in = p_out = {p_in} Pa gives no flow: give different pressures")
    if dom.path_weight is None and (mirror_applies(dom, model, side_bc) if mirror is None else mirror):
        refusal = _mirror_refusal(dom, side_bc)
        require(refusal is None, refusal or "")
        res = network_permeability(axis=axis, model=model, mu=mu, p_in=p_in, p_out=p_out, eq28_2d=eq28_2d,
                                   side_bc=side_bc, domains=mirror_domains_of(dom), mirror=False)
        res.k_avg_eq31, res.n_paths_active = _eq31(dom, eq28_2d)
        res.mirror = True
        return res
    t0 = time.perf_counter()
    g, kl = path_conductance(dom, model, mu, eq28_2d, axis, side_bc)
    sel, inl, out, A, Ls = flow_faces(dom, axis)
    # restrict paths to the sample region
    insel = sel[dom.pair[:, 0]] & sel[dom.pair[:, 1]]
    gs = np.where(insel, g, 0.0)
    # Eq. 31 is a property of the whole sample (not of the flow direction): all active paths inside it
    k_avg, n_act = _eq31(dom, eq28_2d, kl if model == "eq28" else None)
    t1 = time.perf_counter()
    dp = float(p_in - p_out)
    name = AXIS_NAMES[axis]
    base = {"dp": dp, "A": A, "n_paths_active": n_act, "k_avg_eq31": k_avg, "axis": int(axis), "model": model,
            "mu": mu, "L_sample": Ls, "n_domains_total": int(sel.sum()), "n_inlet": int(inl.sum()),
            "n_outlet": int(out.sum()), "conductance": gs, "k_local": np.where(insel, kl, 0.0), "domains": dom,
            "side_bc": side_bc}
    if not inl.any() or not out.any():
        return NetworkResult(k=0.0, Q=0.0, L=Ls, n_domains=0, percolates=False,
                             message=f"no domain touches the {name}-faces: k_{name} = 0 (sample too small?)",
                             pressures=np.full(dom.n_domains, np.nan), flows=np.zeros(dom.n_paths), **base)
    p, Q_in, Q_out, keep = _darcy(dom.n_domains, dom.pair, gs, inl, out, p_in, p_out)
    t2 = time.perf_counter()
    flows = np.where(np.isfinite(p[dom.pair[:, 0]]) & np.isfinite(p[dom.pair[:, 1]]),
                     gs * (p[dom.pair[:, 0]] - p[dom.pair[:, 1]]), 0.0)
    timings = {"conductance_s": t1 - t0, "solve_s": t2 - t1}
    if not keep.any() or Q_out <= 0:
        return NetworkResult(k=0.0, Q=0.0, L=Ls, n_domains=0, percolates=False, pressures=p, flows=flows,
                             message=f"pore space does not percolate along {name}: k_{name} = 0 "
                                     f"(no open path joins the inlet and outlet faces)", timings=timings, **base)
    if dom.path_weight is None:
        L = float(dom.centroid[out & keep, axis].mean() - dom.centroid[inl & keep, axis].mean())
    else:   # mirror domains: the pressures are imposed on the faces themselves
        L = Ls
    k = Q_out * mu * L / (A * dp)  # Eq. 30 (sign: Q is the outflow for p_in > p_out)
    return NetworkResult(k=float(k), Q=Q_out, Q_in=Q_in, L=L, n_domains=int(keep.sum()), percolates=True,
                         message="", pressures=p, flows=flows, timings=timings, **base)


def network_permeabilities(snap=None, models=MODELS, mu: float = 1e-3, *, triangulation: str = "regular",
                           domains: Domains | None = None, **kw) -> dict:
    """All axes and models on one triangulation: ``{model: {axis: NetworkResult}}``.

    ``axis == snap.loading_axis`` is the paper's parallel permeability, the others perpendicular
    (series) permeability.
    """
    dom = domains if domains is not None else build_domains(snap, triangulation)
    return {m: {a: network_permeability(axis=a, model=m, mu=mu, domains=dom, **kw) for a in range(dom.dim)}
            for m in models}


def k_average_eq31(snap=None, *, triangulation: str = "regular", eq28_2d: str = "section",
                   domains: Domains | None = None) -> float:
    """Eq. 31: mean Eq. 28 local permeability over the active (open) flow paths of the sample [m^2]."""
    dom = domains if domains is not None else build_domains(snap, triangulation)
    return _eq31(dom, eq28_2d)[0]


def _eq31(dom: Domains, eq28_2d: str = "section", k_eq28: np.ndarray | None = None) -> tuple[float, int]:
    """Eq. 31 over the active (open) paths inside the sample, and their number (Eq. 31's n_f)."""
    k = local_permeability_eq28(dom, eq28_2d) if k_eq28 is None else k_eq28
    active = dom.inside[dom.pair[:, 0]] & dom.inside[dom.pair[:, 1]] & (dom.open_area > 0)
    n_act = int(active.sum())
    return (float(k[active].mean()) if n_act else 0.0), n_act
