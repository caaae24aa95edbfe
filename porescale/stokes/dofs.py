"""Degrees of freedom of the Taylor-Hood Stokes system: fixed (boundary) DOFs and DOF nodes.

Boundary conditions: no-slip on grains; on the side faces zero normal velocity
(``side_bc="free-slip"``) or no-slip; on inlet/outlet, with ``io_bc="normal-flow"``, zero
tangential velocity, which makes ``p = p_ext`` exact on the faces (``io_bc="traction"``
leaves it free).
"""

from __future__ import annotations

import numpy as np

from .assemble import index_union

__all__ = ["component_fixed_dofs", "dof_nodes", "facet_axis", "fixed_dofs", "nodal_velocity", "saddle_nodes",
           "velocity_dofs"]


def facet_axis(mesh, facets):
    """For axis-aligned planar box facets: the axis their normal points along."""
    x = mesh.p[:, mesh.facets[:, facets]]            # (dim, nv, nf)
    spread = x.max(axis=1) - x.min(axis=1)           # (dim, nf)
    return np.argmin(spread, axis=0)


def velocity_dofs(bu, facets, comps):
    """DOFs of the velocity components ``comps`` of the vector basis ``bu`` on ``facets``."""
    names = [f"u^{c + 1}" for c in comps]
    return bu.get_dofs(facets).all(names)


def dof_nodes(bu, bp):
    """Mesh node (scalar P2 DOF) of each velocity and each pressure DOF: skfem numbers the
    vertex DOFs first, by vertex, so P1 DOF ``i`` and scalar P2 DOF ``i`` sit on vertex ``i``."""
    node_u = np.empty(bu.N, np.int64)
    for ix in bu.split_indices():
        node_u[ix] = np.arange(len(ix))
    return node_u, np.arange(bp.N)


def saddle_nodes(node_u, node_p):
    """``(node_of, late)`` of :func:`porescale.stokes.direct.direct_solve` for ``[u; p]``: pressures late."""
    return (np.concatenate([node_u, node_p]),
            np.concatenate([np.zeros(len(node_u), bool), np.ones(len(node_p), bool)]))


def nodal_velocity(bu, u, dim, nverts):
    """Vertex values of the P2 velocity, (nverts, dim)."""
    return np.column_stack([u[bu.nodal_dofs[c]] for c in range(dim)])[:nverts]


def fixed_dofs(nb, mesh, dim, axis, side_bc, io_bc, dofs_of):
    """Per velocity component, the DOFs fixed to zero: grains (all), side walls (no-slip:
    all; free-slip: the normal component), inlet/outlet (normal-flow: the tangential ones).
    ``nb``: the mesh's named boundary facets; ``dofs_of(facets, comps)`` gives the DOFs of
    those components on those facets."""
    D = [np.zeros(0, dtype=np.int64)]
    if "grains" in nb and len(nb["grains"]):
        D.append(dofs_of(nb["grains"], range(dim)))
    if "walls" in nb and len(nb["walls"]):
        wf = np.asarray(nb["walls"])
        if side_bc == "no-slip":
            D.append(dofs_of(wf, range(dim)))
        else:
            ax = facet_axis(mesh, wf)
            for a in range(dim):
                if np.any(ax == a):
                    D.append(dofs_of(wf[ax == a], [a]))
    if io_bc == "normal-flow":
        tang = [a for a in range(dim) if a != axis]
        for name in ("inlet", "outlet"):
            D.append(dofs_of(nb[name], tang))
    return D


def component_fixed_dofs(ds, nb, mesh, axis, side_bc, io_bc):
    """3-D, one scalar P2 space ``ds`` per velocity component: per component the sorted DOFs
    :func:`fixed_dofs` fixes (a list of 3 index arrays)."""
    comps = [[] for _ in range(3)]

    def dofs_of(facets, cs):
        d = ds.get_facet_dofs(np.asarray(facets)).all()
        for c in cs:
            comps[c].append(d)
        return d

    fixed_dofs(nb, mesh, 3, axis, side_bc, io_bc, dofs_of)
    return [index_union(ds.N, cl) for cl in comps]
