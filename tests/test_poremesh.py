"""Pore-space geometry and meshing (porescale.poremesh): robustness and tagging."""

import numpy as np
import pytest

from porescale.poremesh import G_MIN, build_pore_mesh, prepare_grains
from porescale.synthetic import random_pack


def _pair_gaps(c, r):
    i, j = np.triu_indices(len(r), 1)
    d = np.linalg.norm(c[i] - c[j], axis=1)
    return (d - r[i] - r[j]) / np.minimum(r[i], r[j])


def test_snapping_decides_each_near_pair_once():
    """Pairs (unit radii) at gap 0 (exact tangency), +0.005, +0.015, -0.005 and -0.2 (a
    real contact): the narrow half of the band and shallow overlaps are bridged by a
    filler grain (radii kept), the wide half is opened to +1.05 g_min, the contact is
    left alone; the report counts exactly that."""
    c = np.array([[0, 0], [2, 0], [0, 3], [2.005, 3], [0, 6], [2.015, 6], [0, 9], [1.995, 9],
                  [0, 12], [1.8, 12]], float) + 5
    r = np.ones(10)
    c2, r2, info = prepare_grains(c, r, [0, 0], [30, 30])
    assert info["n_fillers"] == 3 and info["n_pairs_closed"] == 3 and info["n_pairs_opened"] == 1
    assert info["n_near_left"] == 0 and info["n_grains_changed"] == 2
    assert np.all(r2[[0, 1, 2, 3, 6, 7, 8, 9]] == 1.0)          # bridged pairs and the contact keep their radii
    gap45 = np.linalg.norm(c2[4] - c2[5]) - r2[4] - r2[5]
    assert abs(gap45 - 1.05 * G_MIN * 1.0) < 1e-9          # opened (band of the input radius), split evenly
    assert abs(r2[4] - r2[5]) < 1e-12
    # each filler sits on its contact and overlaps both grains at a large angle
    for f, (i, j) in zip(range(10, 13), [(0, 1), (2, 3), (6, 7)]):
        for k in (i, j):
            d = np.linalg.norm(c2[f] - c2[k])
            assert d - r2[f] < r2[k] - 0.1 and d + r2[f] > r2[k] + 0.1    # crosses the circle, far from tangency
    assert 0 < abs(info["porosity_change"]) < 1e-3          # exact box porosity, before vs after


def test_snapping_terminates_on_dense_packs():
    """A pass-by-pass snapping rule flips the same grains until its pass limit (13 pairs of a
    100-sphere pack never leave the band). The joint solve ends with no
    near pair left, changes every radius by < 1.2 g_min and is done in a few seconds."""
    for dim, n in ((2, 1000), (3, 400)):
        snap = random_pack(n, dim=dim, phi=0.45, seed=0, near_tangent=0.2, hydraulic_factor=1.0)
        _, _, info = prepare_grains(snap.centers, snap.hydraulic_radii, snap.lo, snap.hi, porosity=False)
        assert info["n_near_left"] == 0 and info["n_pairs_closed"] + info["n_pairs_opened"] > 20
        assert info["max_rel_dr"] < 1.2 * G_MIN
        assert info["n_grains_changed"] + info["n_fillers"] > 0


def test_grains_outside_box_dropped_and_face_tangency_snapped():
    c = np.array([[5, 5], [30, 5], [5, 1.0075], [5, -0.5], [8, 1.002]], float)
    r = np.array([1, 1, 1, 1.0, 1])
    c2, r2, info = prepare_grains(c, r, [0, 0], [10, 10])
    assert info["n_fillers"] == 1 and info["n_faces_snapped"] == 2
    assert len(r2) == 4 + 1                                  # the grain at x = 30 is gone, one filler
    # at a symmetry plane the flow sees the gap to the mirror image: 2 x (distance - r)
    mirror_gap = 2 * (c2[:, 1] - r2)
    assert abs(mirror_gap[1] - 1.05 * G_MIN) < 1e-9          # 0.015 of the 0.02 band: opened
    assert r2[3] == 1.0 and abs(c2[4, 1]) < 1e-12            # 0.004: bridged by a filler on the face
    # a no-slip wall is judged on the grain-wall gap itself
    c3, r3, _ = prepare_grains(np.array([[5, 1.015]]), np.ones(1), [0, 0], [10, 10], face_factor=1.0)
    assert abs((c3[0, 1] - r3[0]) - 1.05 * G_MIN) < 1e-9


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


def _tet_volume(pm):
    p = pm.points.T[pm.cells.T]
    return np.abs(np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]))).sum() / 6


def test_3d_pore_solid_is_reused_per_pack_only():
    """The OCC boolean is made once per pack and reused across levels (solid3d.pore_solid_3d):
    each mesh fills box minus spheres (flat facets inside the spheres: +0 to +2 %), and another
    pack gets its own solid, not the cached one."""
    from porescale.poremesh import solid3d
    g = np.array([0.25, 0.75])
    c = np.array([[x, y, z] for x in g for y in g for z in g])
    vols = {}
    for r in (0.2, 0.15):
        exact = 1.0 - 8 * 4 / 3 * np.pi * r ** 3
        for res in (1.5, 2.0):
            pm = build_pore_mesh(c, np.full(8, r), np.zeros(3), np.ones(3), axis=0, resolution=res)
            assert pm.percolates and pm.stats["n_grains"] == 8
            vols[(r, res)] = _tet_volume(pm)
            assert 0 <= vols[(r, res)] / exact - 1 < 0.02
        assert len(solid3d._SOLID_CACHE) == 1
    assert vols[(0.15, 1.5)] > vols[(0.2, 2.0)] + 0.01


def test_3d_mesh_is_reproducible_from_the_cached_solid():
    """Meshing the same pack again (the pore solid now read from the cache) gives the identical mesh:
    with the default one gmsh thread the mesh is bit-reproducible (porescale.poremesh.build.MESH_THREADS)."""
    from porescale.poremesh import solid3d
    snap = random_pack(20, dim=3, phi=0.35, seed=2, hydraulic_factor=1.0)
    solid3d._SOLID_CACHE.clear()
    a = build_pore_mesh(snap.centers, snap.radii, snap.lo, snap.hi, axis=0, resolution=1.2)
    b = build_pore_mesh(snap.centers, snap.radii, snap.lo, snap.hi, axis=0, resolution=1.2)
    assert a.stats["mesh_threads"] == 1
    assert np.array_equal(a.points, b.points) and np.array_equal(a.cells, b.cells)


def test_subbox_counts_and_split_planes_avoid_tangent_planes():
    """Large 3-D packs are cut as sub-boxes (solid3d.subbox_counts): one box up to
    SUBBOX_MIN_GRAINS grains, and no sub-box above about SUBBOX_GRAINS; each interior plane
    stays inside its +-20 % window and keeps clear of every grain's tangent plane (c +- r), where
    the cut would leave a vanishing circle for the mesher."""
    from porescale.poremesh.solid3d import SUBBOX_GRAINS, SUBBOX_MIN_GRAINS, split_planes, subbox_counts
    L = np.ones(3)
    assert subbox_counts(1000, L) == (1, 1, 1) and subbox_counts(SUBBOX_MIN_GRAINS, L) == (1, 1, 1)
    for n in (3000, 6000, 20_000):
        m = subbox_counts(n, L)
        assert n / np.prod(m) <= SUBBOX_GRAINS and max(m) - min(m) <= 1
    assert subbox_counts(3000, np.array([2.0, 1.0, 1.0]))[0] > 1
    snap = random_pack(400, dim=3, phi=0.45, seed=1, hydraulic_factor=1.0)
    C, R = snap.centers / snap.radii.mean(), snap.radii / snap.radii.mean()
    Lm = (snap.hi - snap.lo) / snap.radii.mean()
    C = C - snap.lo / snap.radii.mean()
    planes = split_planes(C, R, Lm, (3, 2, 2))
    assert [len(p) for p in planes] == [2, 1, 1]
    for a, p in enumerate(planes):
        step = Lm[a] / (len(p) + 1)
        for j, x in enumerate(p, start=1):
            assert abs(x - j * step) <= 0.2 * step + 1e-12
            gap = np.min(np.abs(np.concatenate([C[:, a] - R, C[:, a] + R]) - x))
            assert gap > 1e-3      # a uniform plane would come within ~1e-4 of some tangent plane


def _faces_once(cells):
    """Triangles that belong to exactly one tetrahedron (the mesh's boundary), as sorted tuples."""
    f = np.sort(np.concatenate([cells[[1, 2, 3]].T, cells[[0, 2, 3]].T, cells[[0, 1, 3]].T,
                                cells[[0, 1, 2]].T]), axis=1)
    u, c = np.unique(f, axis=0, return_counts=True)
    return {tuple(x) for x in u[c == 1]}


@pytest.mark.parametrize("seed", [2, 3])
def test_subbox_cut_is_the_same_pore_space(monkeypatch, seed):
    """A pack cut as 2x2x2 sub-boxes glued by a fragment (forced here on 24 grains) is the same
    pore space as the one-piece cut: one region of 8 volumes, the tet mesh is conformal across the
    interfaces (its one-sided faces are exactly the named boundary facets: no interface face is a
    boundary and none is left open), its volume is box minus spheres like the one-piece mesh's, and
    k matches. Measured (seeds 2-4, resolution 1.2): mesh volume / exact - 1 = +2.6 % one-piece,
    +2.4-2.5 % split (flat facets inside the spheres; Monte-Carlo exact to ~0.15 %); split / one-piece
    volume -0.15 %, k -0.11, -0.23, -0.15 % (60 spheres at resolution 1.5: +0.22, +0.02 %).
    Tolerances: volume 0.5 % of the one-piece mesh, k 1 %."""
    from scipy.spatial import cKDTree

    from porescale.poremesh import solid3d
    from porescale.stokes import stokes_permeability
    snap = random_pack(24, dim=3, phi=0.4, seed=seed, hydraulic_factor=1.0)
    one = build_pore_mesh(snap.centers, snap.radii, snap.lo, snap.hi, axis=0, resolution=1.2)
    k_one = stokes_permeability(snap, 0, resolution=1.2, keep_fields=False).k
    monkeypatch.setattr(solid3d, "SUBBOX_MIN_GRAINS", 4)      # read by solid3d.subbox_counts
    monkeypatch.setattr(solid3d, "SUBBOX_GRAINS", 4)
    pm = build_pore_mesh(snap.centers, snap.radii, snap.lo, snap.hi, axis=0, resolution=1.2)
    s = pm.stats
    assert pm.percolates and s["subboxes"] == [2, 2, 2] and s["n_volumes"] == 8 and s["n_regions"] == 1
    assert "subboxes" in one.stats and one.stats["n_volumes"] == 1
    named = {tuple(sorted(f)) for faces in pm.boundaries.values() for f in np.asarray(faces)}
    assert named == _faces_once(pm.cells)
    C, R = pm.grains
    X = snap.lo + np.random.default_rng(0).random((400_000, 3)) * (snap.hi - snap.lo)
    d, i = cKDTree(C).query(X, k=8)
    exact = float(np.prod(snap.hi - snap.lo)) * (1 - np.any(d < R[i], axis=1).mean())
    assert 0 < _tet_volume(pm) / exact - 1 < 0.035
    assert abs(_tet_volume(pm) / _tet_volume(one) - 1) < 0.005
    k_split = stokes_permeability(snap, 0, resolution=1.2, keep_fields=False).k
    assert abs(k_split / k_one - 1) < 0.01


def test_broken_occ_cut_is_caught_and_retried(monkeypatch):
    """An OCC cut can come back broken (on the 3,000-sphere pack one sub-box of 619 grains gave
    68 pieces of negative volume; docs/stokes.md). solid3d._valid_cut rejects a result whose
    volume is not between box minus all spheres and the box, and the next strategy is used: with
    the first strategy forced to return the spheres instead of the pore space, the retried solid
    has the volume of the normal one; when every strategy fails the error is one line that says so."""
    import gmsh

    from chemcompact_core.errors import ChemcompactError
    from porescale.poremesh import solid3d
    snap = random_pack(24, dim=3, phi=0.4, seed=2, hydraulic_factor=1.0)
    monkeypatch.setattr(solid3d, "SUBBOX_MIN_GRAINS", 4)
    monkeypatch.setattr(solid3d, "SUBBOX_GRAINS", 4)
    solid3d.drop_solid_cache()
    good = build_pore_mesh(snap.centers, snap.radii, snap.lo, snap.hi, axis=0, resolution=1.0)
    assert good.stats["cut_retries"] == 0
    cut = solid3d._cut_box

    def broken(occ, blo, bhi, C, R, strategy, cyl=None, bad=("one cut",)):
        if strategy in bad:            # the spheres themselves: positive volumes, far too little
            return [(3, occ.addSphere(*C[k], R[k])) for k in solid3d._reaching(C, R, blo, bhi)] or [(3, occ.addSphere(*blo, 1e-3))]
        return cut(occ, blo, bhi, C, R, strategy, cyl)

    monkeypatch.setattr(solid3d, "_cut_box", broken)          # called by solid3d._cut_pieces
    solid3d.drop_solid_cache()
    pm = build_pore_mesh(snap.centers, snap.radii, snap.lo, snap.hi, axis=0, resolution=1.0)
    assert pm.percolates and pm.stats["cut_retries"] == 8 and pm.stats["n_regions"] == 1
    assert abs(_tet_volume(pm) / _tet_volume(good) - 1) < 0.005
    monkeypatch.setattr(solid3d, "_cut_box", lambda *a: broken(*a, bad=solid3d.CUT_STRATEGIES))
    solid3d.drop_solid_cache()
    with pytest.raises(ChemcompactError, match="failed on sub-box .* with every strategy") as e:
        build_pore_mesh(snap.centers, snap.radii, snap.lo, snap.hi, axis=0, resolution=1.0)
    assert "\n" not in str(e.value)
    assert not gmsh.isInitialized()
    solid3d.drop_solid_cache()


@pytest.mark.parametrize("dim", [2, 3])
def test_fast_entities_are_skfems(dim):
    """The facet/edge tables that to_skfem puts into skfem's caches (``_build_entities``,
    int64 keys) are skfem's own arrays, element for element, so DOF numbering and every
    result are unchanged; and match_facets finds each boundary facet as a plain
    ``np.unique(axis=0)`` matching does (checked on a shuffled subset)."""
    from skfem import MeshTet, MeshTri

    from porescale.poremesh import match_facets
    from porescale.poremesh.model import _build_entities
    rng = np.random.default_rng(dim)
    m = (MeshTri if dim == 2 else MeshTet).init_tensor(*[np.sort(rng.random(9 if dim == 3 else 30))] * dim)
    tables = [m.elem.refdom.facets] + ([m.elem.refdom.edges] if dim == 3 else [])
    for loc in tables:
        ref, mine = m.build_entities(m.t, loc), _build_entities(m.t, loc)
        assert all(np.array_equal(a, b) and a.dtype == b.dtype for a, b in zip(ref, mine))
    f = rng.choice(m.facets.shape[1], 50, replace=False)
    nodes = rng.permuted(m.facets[:, f].T, axis=1)          # node order within a facet is free
    assert np.array_equal(match_facets(m.facets, nodes), np.sort(f))
    with pytest.raises(Exception, match="not a mesh facet"):
        match_facets(m.facets, np.array([[0, 0, 0][:dim]]))
    if dim == 3:
        ref = m.build_entities(m.facets, m.bndelem.refdom.facets)[1]
        assert np.array_equal(ref, _build_entities(m.facets, m.bndelem.refdom.facets)[1])


def test_fast_entities_above_46k_vertices():
    """``_set_entities`` bounds the int64 key per entity (vertices^3 for the facets of a tet
    mesh), not per element (with the element's four nodes every mesh above 46,341 vertices,
    a 1,000-sphere pack at resolution 0.8, would be left to skfem's slow tables). On a
    50,653-vertex tet mesh the caches are filled and equal skfem's."""
    from skfem import MeshTet

    from porescale.poremesh.model import _set_entities
    m = MeshTet.init_tensor(*[np.linspace(0, 1, 37)] * 3)
    assert m.nvertices > 46_341
    _set_entities(m)
    assert all(a in vars(m) for a in ("_facets", "_t2f", "_edges", "_t2e", "_f2e"))
    ref = MeshTet(m.p, m.t)
    assert np.array_equal(m._facets, ref.facets) and np.array_equal(m._t2f, ref.t2f)
    assert np.array_equal(m._edges, ref.edges) and np.array_equal(m._f2e, ref.f2e)
