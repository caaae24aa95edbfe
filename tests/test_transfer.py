"""Carrying a P2-P1 field to another mesh (porescale.stokes.transfer): the next level's GMRES start."""

import numpy as np
from skfem import MeshTet

from porescale.stokes.transfer import P2Field, interpolate, p2_nodes


def _quadratic(X):
    x, y, z = X
    return np.stack([1 + x * y - 2 * z * z, x - 3 * y * z + 0.5 * x * x, y * y - x * z + z])


def test_p2_p1_fields_are_carried_exactly():
    """A quadratic velocity and a linear pressure are in the P2-P1 spaces of any mesh: carried
    from one tetrahedral mesh of the unit cube to another (different spacing, jittered), they
    come out exact to round-off at the new mesh's P2 nodes."""
    old = MeshTet.init_tensor(*[np.linspace(0, 1, 5)] * 3)
    new = MeshTet.init_tensor(np.linspace(0, 1, 7), np.linspace(0, 1, 6), np.linspace(0, 1, 8))
    rng = np.random.default_rng(1)
    inner = np.all((new.p > 1e-9) & (new.p < 1 - 1e-9), axis=0)
    new = MeshTet(new.p + inner * rng.uniform(-0.02, 0.02, new.p.shape), new.t)
    Xo = p2_nodes(old.p, old.edges)
    field = P2Field(old.p, old.t, old.t2e, _quadratic(Xo), 2 * old.p[0] - old.p[1] + 3 * old.p[2])
    u, p = interpolate(field, new.p, new.edges)
    Xn = p2_nodes(new.p, new.edges)
    assert u.shape == (3, Xn.shape[1]) and p.shape == (new.nvertices,)
    assert np.abs(u - _quadratic(Xn)).max() < 1e-12
    assert np.abs(p - (2 * new.p[0] - new.p[1] + 3 * new.p[2])).max() < 1e-12


def test_points_outside_the_old_mesh_take_the_nearest_cell():
    """A point outside the old mesh (a grain wall resolved otherwise) gets the clamped value
    of the nearest cell: bounded by the old field, never extrapolated."""
    old = MeshTet.init_tensor(*[np.linspace(0, 1, 3)] * 3)
    Xo = p2_nodes(old.p, old.edges)
    field = P2Field(old.p, old.t, old.t2e, np.vstack([Xo[0], Xo[1], Xo[2]]), old.p[0].copy())
    pts = np.array([[1.05, 0.5, 0.5], [-0.1, -0.1, 0.3]]).T
    u, p = interpolate(field, pts, np.zeros((2, 0), np.int64))
    assert np.all(np.isfinite(u)) and np.all((u >= -1e-12) & (u <= 1 + 1e-12))
    assert abs(u[0, 0] - 1.0) < 1e-12 and abs(p[1]) < 1e-12
