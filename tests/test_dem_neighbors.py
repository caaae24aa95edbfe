"""Linked-cell Verlet list: exact against brute force for strongly polydisperse packs."""

import numpy as np
import pytest

from dem.neighbors import build_csr, build_pairs
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls


def brute(x, r, skin):
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    cut = r[:, None] + r[None] + skin
    i, j = np.nonzero(np.triu(d < cut, 1))
    return i, j


@pytest.mark.parametrize("dim", [2, 3])
def test_pairs_match_brute_force_radius_ratio_4(dim):
    rng = np.random.default_rng(3)
    n = 600 if dim == 2 else 500
    r = rng.uniform(0.25, 1.0, n) * 1e-4          # ratio 4
    r[:10] = 1e-4                                  # make sure the largest size is present
    L = (n * (np.pi * 0.4e-8 if dim == 2 else 4.2 * 0.3e-12)) ** (1 / dim) * 0.8
    x = rng.uniform(0, L, (n, dim))
    skin = 0.1 * r.min()
    pi, pj = build_pairs(x, r, skin)
    bi, bj = brute(x, r, skin)
    assert len(bi) > n                          # a dense, interacting pack
    np.testing.assert_array_equal(pi, bi)
    np.testing.assert_array_equal(pj, bj)
    # CSR lists each pair once per side, in pair order
    offs, ent = build_csr(pi, pj, n)
    assert offs[-1] == 2 * len(pi)
    p = 7
    rows = ent[offs[p]:offs[p + 1]]
    k = np.where(rows >= 0, rows, -rows - 1)
    assert np.all(np.diff(k) > 0)
    assert set(k) == set(np.flatnonzero((pi == p) | (pj == p)))


def test_history_survives_rebuilds_and_schedule():
    """u_ch and the contact state survive neighbour rebuilds; pairs stay sorted by key."""
    x = np.array([[4e-4, 5e-4], [5.99e-4, 5e-4], [8e-4, 5e-4]])
    r = np.full(3, 1e-4)
    sim = Simulation((x, r), Walls.box([0, 0], [1.5e-3, 1e-3]), Material(E_c=1e8), contact_state=("chemistry",),
                     skin=2e-6)
    sim.set_u_ch([1.5e-6])                      # > overlap (1e-6): the contact carries no force
    sim.set_contact_state([[1.5, -2.0]])
    # drift the whole pack rigidly so the list is rebuilt many times
    sim.p.v[:] = [10.0, 0.0]
    nb = sim.n_rebuilds
    sim.step(200)
    assert sim.n_rebuilds > nb + 3
    c = sim.contacts
    assert len(c) == 1 and (c.i[0], c.j[0]) == (0, 1)
    assert c.u_ch[0] == 1.5e-6 and c.fn[0] == 0.0
    np.testing.assert_array_equal(c.state[0], [1.5, -2.0])
    keys = sim.pairs.i * sim.n + sim.pairs.j
    assert np.all(np.diff(keys) > 0)


@pytest.mark.parametrize("serial", [True, False])
def test_rebuild_carries_every_history_column_exactly(serial):
    """A rebuild keeps each surviving pair's history bit for bit, zeroes new pairs, keeps bonded pairs."""
    from dem.neighbors import rebuild_pairs
    from dem.state import PairStore

    rng = np.random.default_rng(5)
    n, dim, ns = 500, 2, 2
    r = rng.uniform(0.5, 1.0, n) * 1e-4
    x = rng.uniform(0, 3e-3, (n, dim))
    skin = 0.2e-4
    old = rebuild_pairs(x, r, skin, PairStore.empty(0, dim, ns, True), ns, True, serial)
    m = len(old.i)
    old.us[:] = rng.normal(size=(m, dim))
    old.u_ch[:] = rng.uniform(size=m)
    old.state[:] = rng.normal(size=(m, ns))
    old.bond[:] = rng.integers(0, 3, m)
    old.bfn[:] = rng.normal(size=m)
    old.bfs[:] = rng.normal(size=(m, dim + 1))                 # shear force and (2-D) bond moment
    old.barea[:] = rng.uniform(size=m)
    ref = {f: getattr(old, f).copy() for f in ("i", "j", "us", "u_ch", "state", "bond", "bfn", "bfs", "barea")}
    x2 = x + rng.normal(scale=0.3e-4, size=x.shape)          # enough to change the list
    new = rebuild_pairs(x2, r, skin, old, ns, True, serial)
    oldkey = {(a, b): k for k, (a, b) in enumerate(zip(ref["i"], ref["j"]))}
    bi, bj = brute(x2, r, skin)
    cand = set(zip(bi, bj))
    kept_bonded = {key for key, k in oldkey.items() if ref["bond"][k] == 1}
    assert set(zip(new.i, new.j)) == cand | kept_bonded
    assert len(kept_bonded - cand) > 0 and len(cand - set(oldkey)) > 0 and len(set(oldkey) - cand - kept_bonded) > 0
    keys = new.i * n + new.j
    assert np.all(np.diff(keys) > 0)                           # sorted by (i, j)
    for k, key in enumerate(zip(new.i, new.j)):
        o = oldkey.get(key)
        for f in ("us", "u_ch", "state", "bond", "bfn", "bfs", "barea"):
            got = getattr(new, f)[k]
            want = ref[f][o] if o is not None else np.zeros_like(ref[f][0])
            assert np.array_equal(got, want), (f, key)
