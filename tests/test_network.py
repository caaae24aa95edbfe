"""Capillary-network permeability (Eq. 28, 30, 31): analytic lattices, blocking, compaction, output."""

import meshio
import numpy as np
import pytest

from porescale.domains import build_domains
from porescale.network import (
    k_average_eq31,
    network_permeabilities,
    network_permeability,
)
from porescale.network_vtk import write_network_vtk
from porescale.snapshot import Snapshot

A = 1e-4  # lattice spacing [m]


def lattice(n, dim=2, offset=0.0):
    """Square/cubic lattice of touching grains (r0 = a/2) at (i + offset) a, box [0, n a]."""
    m = n + 1 if offset == 0.0 else n
    xs = (np.arange(m) + offset) * A
    c = np.array(np.meshgrid(*[xs] * dim, indexing="ij")).reshape(dim, -1).T
    return Snapshot(centers=c, radii=np.full(len(c), 0.5 * A), lo=np.zeros(dim), hi=np.full(dim, n * A),
                    loading_axis=dim - 1)


def jittered_pack(nx=14, ny=14, seed=0, scale=1.0):
    """Dense, slightly overlapping, polydisperse 2-D pack (hexagonal lattice with jitter)."""
    rng = np.random.default_rng(seed)
    c = np.array([((i + 0.5 * (j % 2) + 0.25) * A, (j * 0.866 + 0.5) * A) for j in range(ny) for i in range(nx)])
    c += rng.normal(0, 0.05 * A, c.shape)
    r = A * rng.uniform(0.45, 0.56, len(c))
    lo, hi = np.zeros(2), np.array([(nx + 0.25) * A, ny * 0.866 * A])
    mid = 0.5 * (lo + hi)
    return Snapshot(centers=mid + scale * (c - mid), radii=r, lo=mid + scale * (lo - mid), hi=mid + scale * (hi - mid))


@pytest.mark.parametrize("triangulation", ["regular", "delaunay"])
def test_square_lattice_matches_series_parallel_resistors(triangulation):
    n = 6
    snap = lattice(n)
    dom = build_domains(snap, triangulation)
    assert dom.n_domains == n * n  # co-circular triangle pairs merged into lattice squares
    rh = 0.9 * 0.5 * A
    t = snap.thickness
    av = A * A - np.pi * rh ** 2  # void area of one square (4 quarter disks)
    por = av / A ** 2
    delta = av / A  # Eq. 27 in section form, d0 = r0 + r0 = A
    k_loc = por * delta ** 2 / 96  # Eq. 26
    w = A - 2 * rh
    mu, dp = 1e-3, 1e6
    for model, g in (("eq28", k_loc * A * t / (mu * A)), ("hydraulic_radius", w ** 3 * t / (12 * mu * A))):
        # n rows in parallel, each a chain of n-1 equal conductances between the fixed inlet/outlet columns
        q_exact = n * g * dp / (n - 1)
        k_exact = q_exact * mu * (n - 1) * A / (n * A * t * dp)
        rx = network_permeability(axis=0, model=model, domains=dom, mu=mu)
        ry = network_permeability(axis=1, model=model, domains=dom, mu=mu)
        assert rx.percolates and ry.percolates
        assert rx.Q == pytest.approx(q_exact, rel=1e-10)
        assert rx.k == pytest.approx(k_exact, rel=1e-10)
        assert ry.k == pytest.approx(rx.k, rel=1e-12)
    assert network_permeability(axis=0, model="eq28", domains=dom).k == pytest.approx(k_loc, rel=1e-10)


def test_offset_lattice_is_isotropic_and_tiles_the_box():
    snap = lattice(5, offset=0.5)  # grains off the walls: wall points tile the boundary layer
    for tri in ("regular", "delaunay"):
        dom = build_domains(snap, tri)
        assert dom.volume.sum() == pytest.approx(25 * A * A * snap.thickness, rel=1e-12)
        assert np.allclose(dom.porosity, dom.porosity[0], rtol=1e-9)  # every domain holds its share of grain
        for model in ("eq28", "hydraulic_radius"):
            kx = network_permeability(axis=0, model=model, domains=dom).k
            ky = network_permeability(axis=1, model=model, domains=dom).k
            assert kx > 0 and ky == pytest.approx(kx, rel=1e-10)


def test_eq31_average_equals_hand_computed_mean():
    # 2x2 grains at (i + 1/2) a in [0, 2a]^2 (Delaunay): 4 corner squares (a/2)^2, 4 edge rectangles a x a/2,
    # 1 centre square; porosity is the same in all, void area 1/4 : 1/2 : 1, d0 = a everywhere.
    snap = lattice(2, offset=0.5)
    dom = build_domains(snap, "delaunay")
    assert dom.n_domains == 9 and dom.n_paths == 12
    rh = 0.45 * A
    av = A * A - np.pi * rh ** 2
    k = (av / A ** 2) * (av / A) ** 2 / 96  # centre-domain k (Eq. 26/27, section form)
    kc, ke = k / 16, k / 4  # k ~ void area^2
    harm = lambda a, b: 2 * a * b / (a + b)
    expected = (8 * harm(kc, ke) + 4 * harm(ke, k)) / 12  # 8 corner-edge paths, 4 edge-centre paths
    assert k_average_eq31(domains=dom) == pytest.approx(expected, rel=1e-10)
    assert network_permeability(axis=0, domains=dom).k_avg_eq31 == pytest.approx(expected, rel=1e-10)


def test_blocking_column_gives_zero_k_across_and_positive_k_along():
    base = jittered_pack(14, 14, seed=1)
    xc = 0.5 * (base.lo[0] + base.hi[0])
    keep = np.abs(base.centers[:, 0] - xc) > 0.7 * A
    ys = np.arange(0.1 * A, base.hi[1], 0.3 * A)  # overlapping grains from wall to wall
    col = np.column_stack([np.full(len(ys), xc), ys])
    snap = Snapshot(centers=np.vstack([base.centers[keep], col]),
                    radii=np.concatenate([base.radii[keep], np.full(len(ys), 0.5 * A)]), lo=base.lo, hi=base.hi)
    res = network_permeabilities(snap)
    for model in res:
        rx, ry = res[model][0], res[model][1]
        assert rx.k == 0.0 and rx.percolates is False and "does not percolate" in rx.message
        assert "\n" not in rx.message
        assert ry.percolates and ry.k > 0 and ry.message == ""


def test_fully_closed_pack_returns_zero_without_error():
    snap = lattice(4)
    snap = Snapshot(centers=snap.centers, radii=snap.radii * 1.6, lo=snap.lo, hi=snap.hi)
    for model in ("eq28", "hydraulic_radius"):
        r = network_permeability(snap, axis=1, model=model)
        assert r.k == 0.0 and not r.percolates and r.n_paths_active == 0 and r.k_avg_eq31 == 0.0


def test_compaction_lowers_permeability():
    loose = network_permeabilities(jittered_pack(scale=1.0))
    dense = network_permeabilities(jittered_pack(scale=0.96))  # centres 4 % closer, same grains: more overlap
    for model in loose:
        for axis in (0, 1):
            assert 0 < dense[model][axis].k < loose[model][axis].k
    assert dense["eq28"][0].k_avg_eq31 < loose["eq28"][0].k_avg_eq31


def test_flow_is_conserved():
    res = network_permeabilities(jittered_pack(seed=3))
    for model in res:
        for r in res[model].values():
            assert r.percolates
            assert abs(r.Q_in - r.Q) <= 1e-10 * r.Q
            # every interior solved domain balances its in- and outflow
            dom = r.domains
            net = np.bincount(dom.pair[:, 0], r.flows, dom.n_domains) - np.bincount(dom.pair[:, 1], r.flows, dom.n_domains)
            solved = np.isfinite(r.pressures) & (r.pressures > 0) & (r.pressures < r.dp)
            assert np.max(np.abs(net[solved])) <= 1e-10 * r.Q


@pytest.mark.parametrize("dim", [2, 3])
def test_regular_triangulation_equals_delaunay_for_equal_radii(dim):
    rng = np.random.default_rng(5)
    snap = Snapshot(centers=rng.random((60, dim)), radii=np.full(60, 0.05), lo=np.zeros(dim), hi=np.ones(dim))
    a = build_domains(snap, "regular")
    b = build_domains(snap, "delaunay")
    assert domain_vertex_sets(a) == domain_vertex_sets(b)  # (co-spherical wall points: compare merged domains)
    np.testing.assert_allclose(np.sort(a.volume), np.sort(b.volume), rtol=1e-12)


def domain_vertex_sets(dom):
    out = [set() for _ in range(dom.n_domains)]
    for s, d in zip(dom.simplices.tolist(), dom.simplex_domain.tolist()):
        out[d].update(s)
    return {frozenset(v) for v in out}


def test_regular_triangulation_differs_for_polydisperse_pack():
    rng = np.random.default_rng(6)
    snap = Snapshot(centers=rng.random((80, 2)), radii=rng.uniform(0.01, 0.08, 80), lo=[0, 0], hi=[1, 1])
    a = build_domains(snap, "regular")
    b = build_domains(snap, "delaunay")
    assert domain_vertex_sets(a) != domain_vertex_sets(b)
    assert a.volume.sum() == pytest.approx(1.0, rel=1e-12) and b.volume.sum() == pytest.approx(1.0, rel=1e-12)


def test_cubic_lattice_3d_matches_local_permeability():
    n = 3
    snap = lattice(n, dim=3)
    dom = build_domains(snap)
    assert dom.n_domains == n ** 3
    rh = 0.5 * A  # 3-D hydraulic factor 1
    vv = A ** 3 - 4 / 3 * np.pi * rh ** 3
    k28 = (vv / A ** 3) * vv / (24 * np.pi * A)  # Eq. 28, d0 = A
    av = A * A - np.pi * rh ** 2
    k_hyd = av * (av / (2 * np.pi * rh)) ** 2 / (2 * A * A)  # tube, R_h = A_v / (2 pi r)
    for model, k in (("eq28", k28), ("hydraulic_radius", k_hyd)):
        for axis in range(3):
            assert network_permeability(axis=axis, model=model, domains=dom).k == pytest.approx(k, rel=1e-8)


def random_pack_3d(n=250, seed=2, shape="box"):
    rng = np.random.default_rng(seed)
    c = rng.random((n, 3)) * 1e-3
    if shape == "cylinder":
        keep = np.linalg.norm(c[:, :2] - 5e-4, axis=1) < 4.9e-4
        c = c[keep]
    return Snapshot(centers=c, radii=np.full(len(c), 0.09e-3), lo=[0, 0, 0], hi=[1e-3] * 3, loading_axis=2,
                    shape=shape, cylinder_radius=5e-4 if shape == "cylinder" else 0.0)


@pytest.mark.parametrize("shape", ["box", "cylinder"])
def test_random_3d_pack_has_finite_positive_k_on_all_axes(shape):
    res = network_permeabilities(random_pack_3d(shape=shape))
    for model in res:
        for r in res[model].values():
            assert r.percolates, r.message
            assert np.isfinite(r.k) and r.k > 0
            assert abs(r.Q_in - r.Q) <= 1e-10 * r.Q


def test_vtk_reads_back_with_expected_arrays(tmp_path):
    r = network_permeability(jittered_pack(8, 8), axis=1, model="hydraulic_radius")
    path = write_network_vtk(tmp_path / "net" / "network.vtu", r)
    m = meshio.read(path)
    dom = r.domains
    assert m.points.shape == (dom.n_domains, 3)
    np.testing.assert_array_equal(m.cells_dict["line"], dom.pair)
    np.testing.assert_allclose(m.point_data["pressure"], r.pressures)
    for name, ref in (("conductance", r.conductance), ("k_local", r.k_local), ("flow", r.flows)):
        np.testing.assert_allclose(m.cell_data[name][0], ref)
    assert not list((tmp_path / "net").glob(".*"))  # no temporary left behind


def test_a_third_grain_across_a_2d_facet_is_counted_once():
    from porescale.domains import facet_sections_2d
    pts = np.array([[0.0, 0.0], [1.0, 0.0]])
    centers = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.05], [0.55, 0.0]])
    radii = np.array([0.2, 0.2, 0.1, 0.02])  # the last grain lies inside the third: no extra cover
    w, w3 = facet_sections_2d(pts, np.array([[0, 1]]), centers, radii)
    half = np.sqrt(0.1 ** 2 - 0.05 ** 2)
    gap = 0.5 - half - 0.2
    assert w[0] == pytest.approx(2 * gap, rel=1e-12) and w3[0] == pytest.approx(2 * gap ** 3, rel=1e-12)
    w, _ = facet_sections_2d(pts, np.array([[0, 1]]), centers[:2], np.array([0.6, 0.5]))
    assert w[0] == 0.0  # overlapping end grains close the facet


def test_grains_poking_out_of_the_box_still_tile_it_and_bad_options_are_one_line_errors():
    from chemcompact_core.errors import InputError
    base = jittered_pack(8, 8, seed=4)
    c = base.centers.copy()
    c[0] = [-0.3 * A, 0.5 * base.hi[1]]  # centre outside the box: solid only, not a vertex
    snap = Snapshot(centers=c, radii=base.radii, lo=base.lo, hi=base.hi)
    for tri in ("regular", "delaunay"):
        dom = build_domains(snap, tri)
        assert dom.volume.sum() == pytest.approx(np.prod(snap.hi - snap.lo), rel=1e-12)
        assert 0 not in dom.grain_index
    r = network_permeability(snap, axis=0)
    assert r.percolates and r.k > 0
    for kw, word in (({"model": "darcy"}, "model"), ({"triangulation": "voronoi"}, "triangulation"),
                     ({"mu": -1.0}, "viscosity"), ({"axis": 2}, "axis")):
        with pytest.raises(InputError, match=word) as e:
            network_permeability(snap, **{"axis": 0, **kw})
        assert "\n" not in str(e.value)


def test_2d_permeability_does_not_depend_on_disk_thickness_but_on_hydraulic_radii():
    base = jittered_pack(8, 8, seed=7)
    ks = {}
    for t, f in ((1.0, 0.9), (1e-3, 0.9), (1.0, 0.8)):
        snap = Snapshot(centers=base.centers, radii=base.radii, lo=base.lo, hi=base.hi, thickness=t,
                        hydraulic_factor=f)
        res = network_permeabilities(snap)
        ks[t, f] = {m: res[m][0].k for m in res}
    for m in ("calibrated", "eq28", "hydraulic_radius"):
        assert ks[1e-3, 0.9][m] == pytest.approx(ks[1.0, 0.9][m], rel=1e-9)
        assert ks[1.0, 0.8][m] > ks[1.0, 0.9][m]  # thinner grains for flow: more permeable
