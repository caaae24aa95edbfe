"""Spatial sorting (``Simulation(..., sort=True)``) reorders the grains but leaves the physics unchanged."""

import numpy as np
import pytest
from test_dem_util import lattice_pack

from dem.neighbors import build_pairs
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls


def _pair(dim, n_side, perturbation, seed=1):
    x, r, lo, hi = lattice_pack(dim, n_side, seed=seed)
    x = perturbation.jitter(x)
    perm = np.random.default_rng(seed).permutation(len(r))    # input order unrelated to space
    x, r = x[perm], r[perm]
    sims = []
    for sort in (False, True):
        sim = Simulation((x, r), Walls.box(lo, hi), Material(E_c=1e9, friction=0.3), sort=sort)
        sim.set_loading("oedometric", 1e6)
        sims.append(sim)
    return sims


@pytest.mark.trajectory
@pytest.mark.parametrize("dim,n_side", [(2, 14), (3, 5)])
def test_sorting_leaves_trajectory_and_contacts_unchanged(dim, n_side, perturbation, tmp_path):
    """Perturbed by a 1e-12 jitter of the lattice (another seed leaves the 2-D lattice without any
    contact after 400 steps at seed 3001: nothing to compare). The equalities hold for every variant."""
    seed = 1
    a, b = _pair(dim, n_side, perturbation, seed)
    ids = b.ids
    assert np.array_equal(np.sort(ids), np.arange(a.n)) and not np.array_equal(ids, np.arange(a.n))
    assert np.array_equal(a.ids, np.arange(a.n))
    # sorted by cell: pair partners are close in memory (the point of sorting)
    def span(s):
        pi, pj = build_pairs(s.positions, s.radii, s.radii.max())
        return np.mean(pj - pi)

    assert span(b) < 0.5 * span(a)
    np.testing.assert_array_equal(b.radii, a.radii[ids])
    np.testing.assert_allclose(b.p.f, a.p.f[ids], rtol=0, atol=1e-12 * np.abs(a.p.f).max())
    a.step(400)
    b.step(400)
    assert a.n_rebuilds == b.n_rebuilds > 2                  # the run crossed neighbour rebuilds
    r = a.radii.min()
    # forces are summed in another order: equal to round-off, not bit for bit
    np.testing.assert_allclose(b.positions, a.positions[ids], rtol=0, atol=1e-9 * r)
    moved = np.abs(a.positions - lattice_pack(dim, n_side, seed=seed)[0][np.random.default_rng(seed).permutation(a.n)]).max()
    assert moved > 1e3 * 1e-9 * r                            # the comparison is not trivial
    ca, cb = a.contacts, b.contacts
    assert len(ca) > 0
    ka = {(min(i, j), max(i, j)): f for i, j, f in zip(ca.i, ca.j, ca.fn)}
    kb = {(min(ids[i], ids[j]), max(ids[i], ids[j])): f for i, j, f in zip(cb.i, cb.j, cb.fn)}
    assert ka.keys() == kb.keys()
    fa = np.array([ka[k] for k in ka])
    fb = np.array([kb[k] for k in ka])
    np.testing.assert_allclose(fb, fa, rtol=0, atol=1e-7 * fa.max())
    assert a.wall_stress() == pytest.approx(b.wall_stress(), rel=1e-9)
    # the permutation is part of the checkpoint
    b.save(tmp_path / "b.npz")
    c = Simulation.load(tmp_path / "b.npz")
    assert np.array_equal(c.ids, ids)
