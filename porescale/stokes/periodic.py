"""The full 2-D permeability tensor of a periodic cell driven by a body force.

The cell's mesh is periodic (gmsh ``setPeriodic``; grains crossing a face imaged on the
other side) and the DOFs on opposite faces are identified, so a unit body force ``e_j``
gives the superficial velocity ``<u>`` and ``k_ij = mu <u_i> / f_j`` without inlet or
outlet; closed pore pockets carry no mean flow and are removed from the system.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from chemcompact_core.errors import require

from ..poremesh import build_pore_mesh
from ..snapshot import Snapshot
from .direct import direct_solve
from .dofs import dof_nodes, saddle_nodes, velocity_dofs
from .linalg import blas_threads
from .result import factor_note

__all__ = ["periodic_map", "periodic_regions", "stokes_tensor_periodic_2d"]


def periodic_map(X, lo, hi, axes, tol):
    """Map each DOF location (dim, n) on face hi[a] to its partner on lo[a]."""
    n = X.shape[1]
    m = np.arange(n)
    for a in axes:
        hi_side = np.flatnonzero(np.abs(X[a] - hi[a]) < tol)
        lo_side = np.flatnonzero(np.abs(X[a] - lo[a]) < tol)
        if len(hi_side) == 0:
            continue
        Y = X[:, hi_side].copy()
        Y[a] -= hi[a] - lo[a]
        d, j = cKDTree(X[:, lo_side].T).query(Y.T)
        require(bool(np.all(d < 10 * tol)), "periodic mesh faces do not match: report this geometry as a bug")
        m[hi_side] = lo_side[j]
    for _ in range(3):
        m = m[m]
    return m


def stokes_tensor_periodic_2d(snap_or_cell, resolution: float = 6.0, mu: float = 1e-3,
                              return_info: bool = False, curved: bool = True):
    """Full 2-D permeability tensor [m^2] of a periodic cell driven by a body force.

    ``snap_or_cell``: a :class:`Snapshot` (its box is the cell) or a tuple
    ``(centers, radii, lo, hi)`` (radii used as given). Grains crossing a face are imaged
    on the opposite side (:func:`porescale.poremesh.periodic_images`), the mesh is made
    periodic with gmsh ``setPeriodic`` and DOFs on opposite faces are identified. For a
    DEM snapshot (not periodic) this imposes periodicity by wrapping the pack.
    ``k_ij = mu <u_i> / f_j`` with ``<u>`` the superficial (cell-averaged) velocity for a
    unit body force ``f = e_j``; both loads share one factorisation (:func:`porescale.stokes.direct.direct_solve`,
    PARDISO where installed). Grains are snapped once through their periodic images
    (:func:`porescale.poremesh.prepare_grains`), so every image changes with its grain;
    the mesh size sees all images. Walls are curved (``curved``, as in the flow-through
    solve); pore regions that do not wrap around the cell (closed pockets) are removed
    from the system (``u = 0``), one pressure DOF is pinned per open region.
    ``k`` does not depend on ``mu`` (kept for a uniform signature). A cell with no pore
    space, or only closed pockets, gives a zero tensor.
    """
    from .forms import assemble_2d

    t0 = time.perf_counter()
    if isinstance(snap_or_cell, Snapshot):
        require(snap_or_cell.dim == 2, "stokes_tensor_periodic_2d needs a 2-D snapshot: use stokes_permeability in 3-D")
        c, r, lo, hi = snap_or_cell.centers, snap_or_cell.hydraulic_radii, snap_or_cell.lo, snap_or_cell.hi
        hf = float(snap_or_cell.hydraulic_factor)
    else:
        c, r, lo, hi = snap_or_cell
        hf = 1.0                                  # radii used as given
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    pm = build_pore_mesh(c, r, lo, hi, axis=0, resolution=resolution, periodic=True)
    if not pm.percolates:                       # no pore space at all
        kt = np.zeros((2, 2))
        info = dict(n_unknowns=0, n_elements=0, n_regions=0, wall_time=time.perf_counter() - t0,
                    n_regions_open=0, solver="none", mesh_stats=pm.stats, message=pm.message, hydraulic_factor=hf)
        return (kt, info) if return_info else kt
    s = float((hi - lo).max())
    L_hat = (hi - lo) / s
    mesh = pm.scaled(lo, s).to_skfem(curved=curved)
    bu, bp, A, B, _ = assemble_2d(mesh, 2)
    tol = 1e-9
    uu, u_red, pu, p_red, Pu, Pp = _identify_faces(bu, bp, L_hat, tol)
    Ar = (Pu.T @ A @ Pu).tocsr()
    Br = (Pp.T @ B @ Pu).tocsr()
    nb = mesh.boundaries
    D = [u_red[velocity_dofs(bu, nb["grains"], (0, 1))]] if "grains" in nb else []
    # pore regions after identification; those that do not wrap around the cell (closed
    # pockets) carry no flow: u = 0 and no pressure unknowns there, one pin per open region
    lab, open_ = periodic_regions(mesh, p_red, L_hat, tol)
    ncomp = len(open_)
    closed_p = np.flatnonzero(~open_[lab])
    if len(closed_p):
        cells_closed = np.flatnonzero(~open_[lab[p_red[mesh.t[0]]]])
        D.append(u_red[np.unique(bu.element_dofs[:, cells_closed])])
    D = np.unique(np.concatenate(D)) if D else np.zeros(0, int)
    _, pins = np.unique(lab, return_index=True)
    keep_p = np.setdiff1d(np.arange(len(pu)), np.concatenate([pins, closed_p]))
    free = np.setdiff1d(np.arange(len(uu)), D)
    kt = np.zeros((2, 2))
    solver = "none"
    n_unknowns = 0
    if len(free):
        kt, solver, n_unknowns = _body_force_solves(bu, bp, Ar, Br[keep_p], Pu, uu, pu, free, keep_p,
                                                    float(np.prod(L_hat)))
    kt *= s * s                                       # k_hat (mu = f = 1) -> m^2
    if return_info:
        return kt, dict(n_unknowns=int(n_unknowns), n_elements=int(mesh.t.shape[1]), n_regions=int(ncomp),
                        n_regions_open=int(np.count_nonzero(open_)), solver=solver, hydraulic_factor=hf,
                        wall_time=time.perf_counter() - t0, mesh_stats=pm.stats,
                        message=pm.message + factor_note(hf))
    return kt


def _identify_faces(bu, bp, L_hat, tol):
    """DOFs on opposite faces of the unit-scaled cell identified: ``(uu, u_red, pu, p_red, Pu,
    Pp)``, the kept velocity / pressure DOFs, each DOF's reduced index and the (full x
    reduced) maps. The velocity is matched per component through the scalar P2 layout."""
    X = bu.doflocs
    comp = np.empty(bu.N, dtype=int)
    for k_, ix in enumerate(bu.split_indices()):
        comp[ix] = k_
    mu_ = np.arange(bu.N)
    for k_ in range(2):
        ix = np.flatnonzero(comp == k_)
        mloc = periodic_map(X[:, ix], np.zeros(2), L_hat, (0, 1), tol)
        mu_[ix] = ix[mloc]
    mp_ = periodic_map(bp.doflocs, np.zeros(2), L_hat, (0, 1), tol)
    uu, u_red = np.unique(mu_, return_inverse=True)
    pu, p_red = np.unique(mp_, return_inverse=True)
    Pu = sp.csr_matrix((np.ones(bu.N), (np.arange(bu.N), u_red)), shape=(bu.N, len(uu)))
    Pp = sp.csr_matrix((np.ones(bp.N), (np.arange(bp.N), p_red)), shape=(bp.N, len(pu)))
    return uu, u_red, pu, p_red, Pu, Pp


def _body_force_solves(bu, bp, Ar, Brk, Pu, uu, pu, free, keep_p, area):
    """The two unit body-force loads on one factorisation of the identified saddle matrix
    (``Brk``: divergence rows of the kept pressures): ``(k_hat (2, 2), solver, unknowns)``
    with ``k_hat[i, j]`` the mean of ``u_i`` under ``f = e_j``."""
    from skfem import asm

    from .forms import component_load
    K = sp.bmat([[Ar[free][:, free], -Brk[:, free].T], [-Brk[:, free], None]], format="csr")
    F = np.zeros((K.shape[0], 2))
    for j in range(2):
        F[: len(free), j] = (Pu.T @ asm(component_load(j), bu))[free]
    node_u, node_p = dof_nodes(bu, bp)
    node_of, late = saddle_nodes(node_u[uu][free], node_p[pu][keep_p])
    with blas_threads(1):
        x, solver = direct_solve(K, F, node_of=node_of, late=late)
    kt = np.zeros((2, 2))
    for j in range(2):
        ur = np.zeros(len(uu))
        ur[free] = x[: len(free), j]
        u = Pu @ ur
        for i in range(2):
            kt[i, j] = float(asm(component_load(i), bu) @ u) / area
    return kt, solver, K.shape[0]


def periodic_regions(mesh, p_red, L_hat, tol):
    """Pore regions of a periodic mesh and whether each one is open (wraps around the cell).

    ``lab``: region of every identified vertex (``p_red`` numbering). A region is open when
    following its pieces across the identified faces returns to a piece at another lattice
    offset (a path of non-zero winding: fluid can cross the cell); a closed pocket cannot
    carry a mean flow. Returns ``(lab (n_identified,), open (n_regions,) bool)``.
    """
    nv = len(p_red)                  # P1 DOFs = the mesh vertices
    t = mesh.t
    rows = np.concatenate([t[0], t[1], t[2]])
    cols = np.concatenate([t[1], t[2], t[0]])
    G = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(nv, nv))
    npiece, piece = connected_components(G, directed=False)
    # links piece(hi vertex) -> piece(its lo partner), partner one cell over along +a
    links = []
    x = mesh.doflocs[:, :nv]
    for a in range(2):
        # the partner across this face only (mp_ maps a corner to (0, 0) in one go)
        hi_v = np.flatnonzero(np.abs(x[a] - L_hat[a]) < tol)
        lo_all = np.flatnonzero(np.abs(x[a]) < tol)
        if len(hi_v) == 0 or len(lo_all) == 0:
            continue
        y = x[:, hi_v].copy()
        y[a] -= L_hat[a]
        _, jj = cKDTree(x[:, lo_all].T).query(y.T)
        lo_v = lo_all[jj]
        e = np.zeros((len(hi_v), 2), int)
        e[:, a] = 1
        links.append(np.column_stack([piece[hi_v], piece[lo_v], e]))
    links = np.unique(np.vstack(links), axis=0) if links else np.zeros((0, 4), int)
    off = np.full((npiece, 2), np.iinfo(np.int64).min)
    region = np.full(npiece, -1)
    open_r = []
    adj = [[] for _ in range(npiece)]
    for pa, pb, ex, ey in links:
        adj[pa].append((pb, ex, ey))
        adj[pb].append((pa, -ex, -ey))
    for s0 in range(npiece):
        if region[s0] >= 0:
            continue
        rid = len(open_r)
        open_r.append(False)
        region[s0] = rid
        off[s0] = 0
        stack = [s0]
        while stack:
            pa = stack.pop()
            for pb, ex, ey in adj[pa]:
                o = off[pa] + (ex, ey)
                if region[pb] < 0:
                    region[pb] = rid
                    off[pb] = o
                    stack.append(pb)
                elif np.any(off[pb] != o):
                    open_r[rid] = True
    lab = np.zeros(int(p_red.max()) + 1, int)
    lab[p_red[:nv]] = region[piece]
    return lab, np.array(open_r, bool)
