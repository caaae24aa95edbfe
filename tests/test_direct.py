"""Sparse direct solves of the Stokes saddle systems (porescale.stokes.direct)."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

import porescale.stokes as st
from porescale.poremesh import build_pore_mesh
from porescale.synthetic import random_pack
from porescale.stokes import dofs, solvers
from porescale.stokes.direct import _pardiso, direct_solve, node_graph, node_order, unknown_order
from porescale.stokes.forms import assemble_2d
from porescale.stokes.permeability import mesh_job

needs_pardiso = pytest.mark.skipif(_pardiso() is None, reason="PARDISO (pypardiso + MKL) is not installed")


def _saddle(n_grains=25, seed=4, resolution=3.0):
    """A 2-D flow-through system (K, b, node_of, late) as solve_on_mesh builds it."""
    snap = random_pack(n_grains, phi=0.5, seed=seed, hydraulic_factor=0.9)
    args, kw = mesh_job(snap, 0, resolution)
    pm = build_pore_mesh(*args, **kw)
    mesh = pm.scaled(pm.lo, float(pm.hi[0] - pm.lo[0])).to_skfem()
    bu, bp, A, B, _ = assemble_2d(mesh, 2)
    nb = mesh.boundaries
    D = dofs.fixed_dofs(nb, mesh, 2, 0, "no-slip", "normal-flow", lambda fc, cs: dofs.velocity_dofs(bu, fc, cs))
    D = np.unique(np.concatenate(D))
    free = np.setdiff1d(np.arange(bu.N), D)
    K = sp.bmat([[A[free][:, free], -B[:, free].T], [-B[:, free], None]], format="csr")
    rng = np.random.default_rng(0)
    b = np.concatenate([rng.normal(size=len(free)), np.zeros(bp.N)])
    node_u, node_p = dofs.dof_nodes(bu, bp)
    node_of, late = dofs.saddle_nodes(node_u[free], node_p)
    return K, b, node_of, late, bu, bp


def test_dof_nodes_are_the_mesh_nodes():
    """Both velocity components of a node and the pressure of a vertex sit at the node's
    coordinates (the ordering groups them): skfem numbers vertex DOFs first, by vertex."""
    _, _, _, _, bu, bp = _saddle(12, resolution=2.0)
    node_u, node_p = dofs.dof_nodes(bu, bp)
    xs = bu.with_element(bu.elem.elem).doflocs                     # scalar P2 nodes
    assert np.allclose(bu.doflocs, xs[:, node_u])
    assert np.allclose(bp.doflocs, xs[:, node_p])
    assert np.array_equal(np.bincount(node_u), np.full(xs.shape[1], 2))


def test_unknown_order_groups_each_node_pressure_last():
    node_of = np.array([2, 0, 1, 0, 2, 1, 0])
    late = np.array([0, 0, 0, 0, 1, 1, 1], bool)
    rank = np.array([1, 2, 0])                  # node 2 first, then 0, then 1
    o = unknown_order(node_of, rank, late)
    assert list(node_of[o]) == [2, 2, 0, 0, 0, 1, 1]
    assert list(late[o]) == [False, True, False, False, True, False, True]


@needs_pardiso
def test_symmetric_node_ordering_solves_the_saddle_system():
    """The symmetric indefinite factorisation on the node-graph ordering gives SuperLU's
    solution to round-off (relative 1e-10; measured ~1e-14), and the ordering is a
    permutation of the nodes."""
    K, b, node_of, late, _, _ = _saddle()
    assert abs(K - K.T).max() == 0
    G = node_graph(K, node_of)
    order = node_order(G)
    assert np.array_equal(np.sort(order), np.arange(G.shape[0]))
    x, name = direct_solve(K, b, node_of=node_of, late=late)
    assert "node-graph" in name
    ref = spsolve(sp.csc_matrix(K), b)
    assert np.linalg.norm(x - ref) <= 1e-10 * np.linalg.norm(ref)
    # two right-hand sides, one factorisation
    X, _ = direct_solve(K, np.column_stack([b, 2 * b]), node_of=node_of, late=late)
    assert np.allclose(X[:, 1], 2 * X[:, 0], rtol=0, atol=1e-10 * np.abs(X).max())


@needs_pardiso
def test_residual_check_rejects_a_wrong_symmetric_solve():
    """Given an unsymmetric matrix with node_of, the symmetric path solves the wrong matrix
    (its upper triangle mirrored): the residual check rejects it and the next method gives
    the true solution."""
    K, b, node_of, late, _, _ = _saddle(12, resolution=2.0)
    K = K.tolil()
    K[0, 1] = K[0, 1] + 0.5                     # K no longer symmetric
    K = K.tocsr()
    x, name = direct_solve(K, b, node_of=node_of, late=late)
    assert "node-graph" not in name
    assert np.linalg.norm(K @ x - b) <= 1e-8 * np.linalg.norm(b)


def test_flow_through_k_does_not_depend_on_the_direct_method(monkeypatch):
    """k of a 2-D pack with the node ordering equals k with PARDISO's default (or SuperLU)
    to 1e-9 relative: the same system, solved to round-off (the 2-D solve reads
    ``direct_solve`` in porescale.stokes.solvers, where it is replaced)."""
    snap = random_pack(30, phi=0.5, seed=2, hydraulic_factor=0.9)
    r1 = st.stokes_permeability(snap, 0, resolution=3.0, keep_fields=False)
    calls = []

    def without_nodes(K, b, rtol=1e-8, node_of=None, late=None):
        calls.append(K.shape[0])
        return direct_solve(K, b, rtol)

    monkeypatch.setattr(solvers, "direct_solve", without_nodes)
    r2 = st.stokes_permeability(snap, 0, resolution=3.0, keep_fields=False)
    assert calls == [r2.n_unknowns]
    assert r1.solver != r2.solver or _pardiso() is None
    assert r1.k == pytest.approx(r2.k, rel=1e-9)
