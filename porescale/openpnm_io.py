"""Exchange a stage's capillary network with OpenPNM (Gostick et al. 2016).

The network of :mod:`porescale.network` is a pore network in all but name: each
fluid domain (triangle / tetrahedron of grain centres) is a pore body, each flow
path across shared facets a throat. This module writes it in OpenPNM's own
vocabulary -- a flat dict of ``pore.*`` / ``throat.*`` arrays, which is what an
``openpnm.network.Network`` *is* -- so that any OpenPNM algorithm (Stokes flow,
drainage, diffusion) can run on our stages, and reads such a dict back.

Arrays written (SI units; ``Np`` pores, ``Nt`` throats)::

    pore.coords                 (Np, 3)  domain centroid [m] (z = 0 in 2-D)
    pore.volume                 (Np,)    void volume of the domain [m^3]
    pore.bulk_volume            (Np,)    domain volume, grains included [m^3]
    pore.porosity               (Np,)    void / bulk [-]
    pore.diameter               (Np,)    equivalent diameter of the void [m]
                                         (sphere in 3-D; disk of the void area in 2-D)
    pore.inlet, pore.outlet     (Np,)    bool: the faces of the exported flow axis
    throat.conns                (Nt, 2)  pore indices, conns[:, 0] < conns[:, 1]
    throat.length               (Nt,)    centroid-to-centroid distance [m]
    throat.cross_sectional_area (Nt,)    open facet area A_v [m^2]
    throat.diameter             (Nt,)    equivalent diameter of A_v [m]
                                         (circle in 3-D; A_v / thickness, the slit aperture, in 2-D)
    throat.hydraulic_conductance (Nt,)   g of the chosen model [m^3/(s Pa)], q = g dp

plus the experiment that goes with it, as scalars: ``axis``, ``model``, ``mu``,
``dp``, ``A`` (macroscopic cross-section) and ``L`` (distance between the
pressure-imposing layers), so that ``k = Q mu L / (A dp)`` (Eq. 30) follows from
the outflow ``Q`` of any solver.

By default only the pores that carry flow along the axis are exported (the
percolating cluster that :func:`porescale.network.network_permeability` solves,
with its open throats): OpenPNM's solvers, like ours, need a connected network,
and this is the network whose ``k`` the project reports. ``percolating_only=False``
exports every domain and path of the sample region (closed throats with g = 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import spsolve

from chemcompact_core.errors import InputError, require
from chemcompact_core.npz import NpzFormat, read_npz, write_npz
from porescale.network import NetworkResult, flow_faces

__all__ = ["SCALARS", "NETWORK_FORMAT", "PoreNetwork", "to_openpnm_dict", "save_openpnm", "load_openpnm",
           "from_openpnm", "to_openpnm", "solve_darcy"]

SCALARS = ("axis", "model", "mu", "dp", "A", "L", "k")
# the network file: OpenPNM's arrays plus the experiment's scalars (no format tag: any such npz loads)
NETWORK_FORMAT = NpzFormat(what="network", writer="save_openpnm",
                           required=("pore.coords", "throat.conns", "throat.hydraulic_conductance", *SCALARS))


@dataclass
class PoreNetwork:
    """A pore network in OpenPNM's naming (``arrays``) and the flow experiment it was made for."""

    arrays: dict          # {"pore.coords": ..., "throat.conns": ..., ...}
    axis: int
    model: str
    mu: float             # viscosity [Pa s]
    dp: float             # p_in - p_out [Pa]
    A: float              # macroscopic cross-section [m^2]
    L: float              # distance between the pressure-imposing layers [m]
    k: float              # the project's network permeability for this experiment [m^2]

    @property
    def n_pores(self) -> int:
        return len(self.arrays["pore.coords"])

    @property
    def n_throats(self) -> int:
        return len(self.arrays["throat.conns"])

    def permeability(self, Q: float) -> float:
        """Eq. 30 from an outflow ``Q`` [m^3/s] of this network."""
        return float(abs(Q) * self.mu * self.L / (self.A * self.dp))


def to_openpnm_dict(result: NetworkResult, percolating_only: bool = True) -> PoreNetwork:
    """The network of one Darcy experiment (``result``) in OpenPNM's array names."""
    require(isinstance(result, NetworkResult), f"result is a {type(result).__name__}: give a NetworkResult "
                                               "from porescale.network.network_permeability")
    dom = result.domains
    require(dom is not None, "the NetworkResult holds no domains: compute it with network_permeability")
    sel, inl, out, _, _ = flow_faces(dom, result.axis)
    g = np.asarray(result.conductance, float)
    pair = dom.pair
    if percolating_only:
        require(result.percolates, f"the pore space does not percolate along axis {result.axis}: "
                                   "nothing to export (use percolating_only=False for the whole network)")
        keep = np.isfinite(result.pressures)
        open_ = g > 1e-14 * g.max()  # the same closure rule as the Darcy solve
        tmask = keep[pair[:, 0]] & keep[pair[:, 1]] & open_
    else:
        keep = sel.copy()
        tmask = sel[pair[:, 0]] & sel[pair[:, 1]]
    new = -np.ones(dom.n_domains, np.int64)
    new[keep] = np.arange(int(keep.sum()))
    conns = np.sort(new[pair[tmask]], axis=1)
    coords = np.zeros((int(keep.sum()), 3))
    coords[:, :dom.dim] = dom.centroid[keep]
    void = dom.void_volume[keep]
    A_v = dom.open_area[tmask]
    if dom.dim == 3:
        p_diam = np.cbrt(6.0 * void / np.pi)
        t_diam = 2.0 * np.sqrt(A_v / np.pi)
    else:
        p_diam = 2.0 * np.sqrt(void / dom.thickness / np.pi)
        t_diam = A_v / dom.thickness
    arrays = {
        "pore.coords": coords,
        "pore.volume": void,
        "pore.bulk_volume": dom.volume[keep].copy(),
        "pore.porosity": dom.porosity[keep],
        "pore.diameter": p_diam,
        "pore.inlet": inl[keep].copy(),
        "pore.outlet": out[keep].copy(),
        "throat.conns": conns,
        "throat.length": dom.length[tmask].copy(),
        "throat.cross_sectional_area": A_v.copy(),
        "throat.diameter": t_diam,
        "throat.hydraulic_conductance": g[tmask].copy(),
    }
    return PoreNetwork(arrays=arrays, axis=int(result.axis), model=result.model, mu=float(result.mu),
                       dp=float(result.dp), A=float(result.A), L=float(result.L), k=float(result.k))


def save_openpnm(path: str | Path, net: PoreNetwork) -> Path:
    """Write ``net`` atomically as ``.npz`` (the arrays under their OpenPNM names, plus the scalars)."""
    return write_npz(path, NETWORK_FORMAT, {**net.arrays, **{k: getattr(net, k) for k in SCALARS}})


def load_openpnm(path: str | Path) -> PoreNetwork:
    """Read a network written by :func:`save_openpnm` (or any npz of OpenPNM arrays plus the scalars)."""
    z = read_npz(path, NETWORK_FORMAT)
    arrays = {k: v for k, v in z.items() if k.startswith(("pore.", "throat."))}
    sc = {k: z[k].item() for k in SCALARS}
    return PoreNetwork(arrays=arrays, axis=int(sc["axis"]), model=str(sc["model"]), mu=float(sc["mu"]),
                       dp=float(sc["dp"]), A=float(sc["A"]), L=float(sc["L"]), k=float(sc["k"]))


def from_openpnm(network, like: PoreNetwork) -> PoreNetwork:
    """Read an ``openpnm.network.Network`` (or any mapping of its arrays) back, with ``like``'s experiment."""
    keys = [k for k in network.keys() if k.startswith(("pore.", "throat."))]
    arrays = {k: np.asarray(network[k]) for k in keys}
    require("throat.hydraulic_conductance" in arrays or "throat.hydraulic_conductance" in like.arrays,
            "the network has no throat.hydraulic_conductance: assign one before reading it back")
    arrays.setdefault("throat.hydraulic_conductance", like.arrays["throat.hydraulic_conductance"])
    return PoreNetwork(arrays=arrays, axis=like.axis, model=like.model, mu=like.mu, dp=like.dp, A=like.A,
                       L=like.L, k=like.k)


def to_openpnm(net: PoreNetwork):
    """An ``openpnm.network.Network`` holding ``net``'s arrays (needs the optional ``openpnm`` package)."""
    try:
        import openpnm as op
    except ImportError as e:  # optional dependency
        raise InputError("OpenPNM is not installed: pip install openpnm (an optional extra)") from e
    pn = op.network.Network(coords=net.arrays["pore.coords"], conns=net.arrays["throat.conns"])
    for k, v in net.arrays.items():
        if k not in ("pore.coords", "throat.conns"):
            pn[k] = v
    return pn


def solve_darcy(net: PoreNetwork) -> float:
    """Outflow Q [m^3/s] of ``net`` with p_in on ``pore.inlet`` and 0 on ``pore.outlet`` (plain Laplacian).

    An independent check of an exported or read-back network; the project's own solve is
    :func:`porescale.network.network_permeability`.
    """
    a = net.arrays
    n = net.n_pores
    c = a["throat.conns"]
    g = a["throat.hydraulic_conductance"]
    inl, out = a["pore.inlet"].astype(bool), a["pore.outlet"].astype(bool)
    L = sparse.coo_matrix((np.concatenate([-g, -g, g, g]),
                           (np.concatenate([c[:, 0], c[:, 1], c[:, 0], c[:, 1]]),
                            np.concatenate([c[:, 1], c[:, 0], c[:, 0], c[:, 1]]))), shape=(n, n)).tocsr()
    fixed = inl | out
    p = np.where(inl, net.dp, 0.0)
    free = ~fixed
    if free.any():
        p[free] = spsolve(L[free][:, free].tocsc(), -L[free][:, fixed] @ p[fixed])
    return float(-(L @ p)[out].sum())
