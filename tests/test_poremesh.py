"""Pore-space geometry and meshing (porescale.poremesh): robustness and tagging."""

import numpy as np
import pytest

from porescale.poremesh import G_MIN, build_pore_mesh, prepare_grains, random_pack


def _pair_gaps(c, r):
    i, j = np.triu_indices(len(r), 1)
    d = np.linalg.norm(c[i] - c[j], axis=1)
    return (d - r[i] - r[j]) / np.minimum(r[i], r[j])


def test_snapping_clears_the_near_tangent_band():
    # exact tangent, tiny gap, tiny overlap, and a clear overlap left alone
    c = np.array([[0, 0], [2, 0], [0, 3], [2.005, 3], [0, 6], [1.995, 6], [0, 9], [1.8, 9.0]], float) + 5
    r = np.ones(8)
    c2, r2, n = prepare_grains(c, r, [0, 0], [20, 20])
    g = _pair_gaps(c2, r2)
    assert np.all(np.abs(g) >= G_MIN * 0.999)
    assert n >= 3
    assert r2[7] == 1.0 and r2[6] == 1.0             # the 10 % overlap was not touched
    # signs kept: touching/overlapping pairs stay closed, the open gap stays open
    assert _pair_gaps(c2[[0, 1]], r2[[0, 1]])[0] > 0          # exact tangency (gap 0) opens
    assert _pair_gaps(c2[[2, 3]], r2[[2, 3]])[0] > 0
    assert _pair_gaps(c2[[4, 5]], r2[[4, 5]])[0] < 0


def test_grains_outside_box_dropped_and_face_tangency_snapped():
    c = np.array([[5, 5], [30, 5], [5, 1.0005], [5, -0.5]], float)
    r = np.array([1, 1, 1, 1.0])
    c2, r2, _ = prepare_grains(c, r, [0, 0], [10, 10])
    assert len(r2) == 3                                 # the grain at x = 30 is gone
    face_gap = c2[:, 1] - r2                             # distance to y = 0 face
    assert np.all(np.abs(face_gap) >= G_MIN * r2 * 0.999)


@pytest.mark.parametrize("seed", range(4))
def test_random_packs_with_tangents_and_overlaps_mesh(seed):
    snap = random_pack(40, phi=0.55, seed=seed, max_overlap=0.1, near_tangent=0.3, hydraulic_factor=1.0)
    pm = build_pore_mesh(snap.centers, snap.hydraulic_radii, snap.lo, snap.hi, axis=seed % 2, resolution=2)
    if pm.percolates:
        assert pm.stats["min_quality"] > 0.01                # no inverted/degenerate elements
        assert set(pm.boundaries) >= {"inlet", "outlet", "grains"}
        m = pm.to_skfem()
        # tagged boundaries are exactly the mesh's boundary facets
        tagged = np.concatenate([m.boundaries[k] for k in m.boundaries])
        assert len(np.unique(tagged)) == len(tagged) == len(m.boundary_facets())


def test_enclosed_pocket_is_dropped():
    """A ring of overlapping grains encloses a pocket: it touches neither face and is dropped."""
    th = np.linspace(0, 2 * np.pi, 13)[:-1]
    c = np.column_stack([5 + 2 * np.cos(th), 5 + 2 * np.sin(th)])
    pm = build_pore_mesh(c, np.full(12, 0.7), [0, 0], [10, 10], axis=0, resolution=2)
    assert pm.percolates
    assert pm.stats["n_regions"] == 2 and pm.stats["n_regions_isolated"] == 1
    # no mesh vertex inside the ring
    rr = np.linalg.norm(pm.points.T - 5, axis=1)
    assert np.all(rr > 1.2)


def test_grain_cut_by_box_boundary():
    pm = build_pore_mesh(np.array([[0.0, 5.0], [10.0, 3.0]]), np.array([1.5, 2.0]), [0, 0], [10, 10],
                         axis=1, resolution=2)
    from skfem import Basis, ElementTriP1, Functional, asm
    e1 = (pm.points[:, pm.cells[1]] - pm.points[:, pm.cells[0]]).T
    e2 = (pm.points[:, pm.cells[2]] - pm.points[:, pm.cells[0]]).T
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
    exact = 100 - 0.5 * np.pi * (1.5 ** 2 + 2.0 ** 2)
    assert 0 < area / exact - 1 < 1e-2                         # straight chords cut a little off the arcs
    # the solver's quadratic mesh puts the grain-facet midpoints on the circles: area ~exact
    curved = asm(Functional(lambda w: 1.0 + 0 * w.x[0]), Basis(pm.to_skfem(), ElementTriP1(), intorder=4))
    assert abs(curved / exact - 1) < 1e-4
    assert {"inlet", "outlet", "walls", "grains"} <= set(pm.boundaries)
