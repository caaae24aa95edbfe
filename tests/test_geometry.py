"""Exact grain-pack geometry: each test checks an analytic or independently computed value."""

import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull, Delaunay

from chemcompact_core import geometry as G
from chemcompact_core.errors import InputError


def _grid_union_fraction(c, r, lo, hi, n):
    """Fraction of an n×n cell-centre grid over [lo, hi] covered by the union of disks."""
    gx = lo[0] + (np.arange(n) + 0.5) * (hi[0] - lo[0]) / n
    gy = lo[1] + (np.arange(n) + 0.5) * (hi[1] - lo[1]) / n
    X, Y = np.meshgrid(gx, gy, indexing="ij")
    inside = np.zeros(X.shape, bool)
    for (a, b), rr in zip(c, r):
        inside |= (X - a) ** 2 + (Y - b) ** 2 < rr * rr
    return inside.mean()


def _circular_triangle_area(c, r):
    """Independent area of a genuine circular triangle (Appendix A, Fig. A1): triangle of the three
    arc-vertices plus the three circular segments (minor or major)."""
    verts = {}
    for i, j in ((0, 1), (0, 2), (1, 2)):
        k = 3 - i - j
        d = np.linalg.norm(c[j] - c[i])
        a = (d * d + r[i] ** 2 - r[j] ** 2) / (2 * d)
        h = math.sqrt(r[i] ** 2 - a * a)
        u = (c[j] - c[i]) / d
        nrm = np.array([-u[1], u[0]])
        cand = [c[i] + a * u + s * h * nrm for s in (1, -1)]
        inside = [np.linalg.norm(p - c[k]) < r[k] for p in cand]
        assert sum(inside) == 1, "not a circular-triangle configuration"
        verts[(i, j)] = cand[inside.index(True)]
    p01, p02, p12 = verts[(0, 1)], verts[(0, 2)], verts[(1, 2)]
    tri = 0.5 * abs((p02[0] - p01[0]) * (p12[1] - p01[1]) - (p02[1] - p01[1]) * (p12[0] - p01[0]))
    area = tri
    for k, (pa, pb, third) in enumerate(((p01, p02, p12), (p01, p12, p02), (p02, p12, p01))):
        chord = np.linalg.norm(pb - pa)
        phi = 2 * math.asin(min(chord / (2 * r[k]), 1.0))
        # the arc bulges away from the triangle: minor iff the centre is on the third vertex's side
        e = pb - pa
        s_centre = e[0] * (c[k][1] - pa[1]) - e[1] * (c[k][0] - pa[0])
        s_third = e[0] * (third[1] - pa[1]) - e[1] * (third[0] - pa[0])
        if s_centre * s_third < 0:
            phi = 2 * math.pi - phi
        area += 0.5 * r[k] ** 2 * (phi - math.sin(phi))
    return area


# ---------------------------------------------------------------------------- 2-D basics
def test_single_disk_inside_rect_is_pi_r2():
    assert G.disk_union_area_in_rect([[0.5, 0.5]], [0.2], [0, 0], [1, 1]) == pytest.approx(math.pi * 0.04, rel=1e-14)


def test_disk_cut_by_edge_equals_circular_segment():
    r, h = 0.2, 0.07  # centre 0.07 inside the left edge
    seg = r * r * math.acos(h / r) - h * math.sqrt(r * r - h * h)
    a = G.disk_union_area_in_rect([[h, 0.5]], [r], [0, 0], [1, 1])
    assert a == pytest.approx(math.pi * r * r - seg, rel=1e-13)
    # quarter disk at a corner
    assert G.disk_union_area_in_rect([[0, 0]], [r], [0, 0], [1, 1]) == pytest.approx(math.pi * r * r / 4, rel=1e-13)


def test_two_overlapping_disks_count_the_lens_once():
    r1, r2, d = 0.2, 0.15, 0.25
    a = G.disk_union_area_in_rect([[0.4, 0.5], [0.4 + d, 0.5]], [r1, r2], [0, 0], [1, 1])
    assert a == pytest.approx(math.pi * (r1 * r1 + r2 * r2) - G.lens_area(r1, r2, d), rel=1e-13)
    # lens formula itself vs the symmetric-lens closed form
    r = 0.3
    assert G.lens_area(r, r, 0.3) == pytest.approx(2 * r * r * math.acos(0.5) - 0.3 / 2 * math.sqrt(4 * r * r - 0.09), rel=1e-13)


def test_three_mutually_overlapping_disks_inclusion_exclusion():
    c = np.array([[0.40, 0.40], [0.62, 0.42], [0.50, 0.60]])
    r = np.array([0.20, 0.17, 0.15])
    d = lambda i, j: float(np.linalg.norm(c[i] - c[j]))
    triple = G.three_circle_overlap_area(c, r)
    # independent checks of the Appendix-A circular triangle
    assert triple == pytest.approx(_circular_triangle_area(c, r), rel=1e-12)
    n = 2000
    gx = (np.arange(n) + 0.5) / n
    X, Y = np.meshgrid(gx, gx, indexing="ij")
    common = np.ones(X.shape, bool)
    for (a, b), rr in zip(c, r):
        common &= (X - a) ** 2 + (Y - b) ** 2 < rr * rr
    grid = common.mean()
    assert triple == pytest.approx(grid, abs=4 * 2 * sum(r) * 2 * math.pi / n)  # boundary-cell bound
    union = math.pi * float(np.sum(r * r)) - G.lens_area(r[0], r[1], d(0, 1)) - G.lens_area(r[0], r[2], d(0, 2)) \
        - G.lens_area(r[1], r[2], d(1, 2)) + triple
    assert G.disk_union_area_in_rect(c, r, [0, 0], [1, 1]) == pytest.approx(union, rel=1e-12)


def test_degenerate_configurations():
    lo, hi = [0, 0], [1, 1]
    # disk inside another disk, identical circles, disk outside, tangent disks
    a = G.disk_union_area_in_rect([[0.5, 0.5], [0.55, 0.5], [0.5, 0.5], [3, 3]], [0.2, 0.1, 0.2, 0.5], lo, hi)
    assert a == pytest.approx(math.pi * 0.04, rel=1e-13)
    a = G.disk_union_area_in_rect([[0.3, 0.5], [0.7, 0.5]], [0.2, 0.2], lo, hi)
    assert a == pytest.approx(2 * math.pi * 0.04, rel=1e-13)
    # internally tangent
    a = G.disk_union_area_in_rect([[0.5, 0.5], [0.6, 0.5]], [0.2, 0.1], lo, hi)
    assert a == pytest.approx(math.pi * 0.04, rel=1e-13)
    # disk containing the whole polygon
    assert G.disk_union_area_in_rect([[0.5, 0.5]], [5.0], lo, hi) == pytest.approx(1.0, rel=1e-14)
    tri = np.array([[0, 0], [1, 0], [0, 1.0]])
    assert G.disk_union_area_in_polygon([[0.2, 0.2]], [3.0], tri) == pytest.approx(0.5, rel=1e-14)
    # a repeated polygon vertex (zero-length edge) changes nothing
    sq = np.array([[0, 0], [1, 0], [1, 0], [1, 1], [0, 1.0]])
    cs, rs = [[0.9, 0.1], [0.4, 0.6]], [0.2, 0.3]
    assert G.disk_union_area_in_polygon(cs, rs, sq) == pytest.approx(G.disk_union_area_in_rect(cs, rs, lo, hi), rel=1e-13)
    # no disks at all / all outside
    assert G.disk_union_area_in_rect(np.zeros((0, 2)), np.zeros(0), lo, hi) == 0.0
    assert G.disk_union_area_in_rect([[2.0, 2.0]], [0.5], lo, hi) == 0.0
    # disk tangent to an edge from outside / inside
    assert G.disk_union_area_in_rect([[-0.2, 0.5]], [0.2], lo, hi) == 0.0
    assert G.disk_union_area_in_rect([[0.2, 0.5]], [0.2], lo, hi) == pytest.approx(math.pi * 0.04, rel=1e-13)
    # three identical circles in the Appendix-A function: the common part is one disk
    assert G.three_circle_overlap_area(np.zeros((3, 2)), np.ones(3)) == pytest.approx(math.pi, rel=1e-14)
    assert G.three_circle_overlap_area(np.array([[0, 0], [3, 0], [0, 3.0]]), np.ones(3)) == 0.0


def test_union_in_disk_clip_matches_grid():
    rng = np.random.default_rng(3)
    c = rng.random((60, 2))
    r = 0.03 + 0.06 * rng.random(60)
    n = 2000
    gx = (np.arange(n) + 0.5) / n
    X, Y = np.meshgrid(gx, gx, indexing="ij")
    inside = (X - 0.5) ** 2 + (Y - 0.5) ** 2 < 0.4 ** 2
    cov = np.zeros(X.shape, bool)
    for (a, b), rr in zip(c, r):
        cov |= (X - a) ** 2 + (Y - b) ** 2 < rr * rr
    exact = G.disk_union_area_in_disk(c, r, [0.5, 0.5], 0.4)
    assert exact == pytest.approx((cov & inside).mean(), abs=2e-4)
    # a disk containing the clip disk, and a concentric equal disk
    assert G.disk_union_area_in_disk([[0.5, 0.5]], [2.0], [0.5, 0.5], 0.4) == pytest.approx(math.pi * 0.16, rel=1e-14)
    assert G.disk_union_area_in_disk([[0.5, 0.5]], [0.4], [0.5, 0.5], 0.4) == pytest.approx(math.pi * 0.16, rel=1e-14)


@pytest.mark.parametrize("seed", [0, 1])
def test_random_pack_matches_4e6_point_grid(seed):
    rng = np.random.default_rng(seed)
    n = 150
    c = rng.random((n, 2)) * 1.2 - 0.1
    r = 0.02 + 0.06 * rng.random(n)
    lo, hi = np.array([0.05, 0.1]), np.array([0.95, 0.9])
    exact = G.disk_union_area_in_rect(c, r, lo, hi)
    ng = 2000  # 4e6 points
    frac = _grid_union_fraction(c, r, lo, hi, ng)
    box = float(np.prod(hi - lo))
    # the grid error is ~ (boundary length × cell size) / sqrt-ish; bound it by the perimeter sum
    perim = 2 * math.pi * r.sum()
    cell = (hi - lo).max() / ng
    assert exact == pytest.approx(frac * box, abs=0.05 * perim * cell)
    assert abs(exact - frac * box) < 3e-4 * box
    assert G.porosity_2d(c, r, lo, hi) == pytest.approx(1 - exact / box, rel=1e-14)
    # the fixed-centre measure of the growth step is the same computation, to the bit, at any radii
    area = G.union_area_in_rect_at(c, lo, hi)
    for scale in (1.0, 1.01, 0.5):
        assert area(scale * r) == G.disk_union_area_in_rect(c, scale * r, lo, hi)
    with pytest.raises(InputError, match="not positive"):
        area(-r)


def test_triangle_areas_are_additive_over_delaunay_of_hull():
    rng = np.random.default_rng(4)
    n = 400
    c = rng.random((n, 2))
    r = 0.015 + 0.03 * rng.random(n)
    tri = Delaunay(c)
    per = G.disk_union_area_in_triangles(c, r, tri.simplices)
    assert np.array_equal(per, G.disk_union_area_in_triangles(c, r, tri.simplices))  # deterministic (prange)
    hull = c[ConvexHull(c).vertices]
    whole = G.disk_union_area_in_polygon(c, r, hull)
    assert per.sum() == pytest.approx(whole, rel=1e-11)
    # each triangle: 0 <= solid <= triangle area, and vertex-array form agrees with index form
    V = c[tri.simplices]
    tarea = 0.5 * np.abs((V[:, 1, 0] - V[:, 0, 0]) * (V[:, 2, 1] - V[:, 0, 1])
                         - (V[:, 1, 1] - V[:, 0, 1]) * (V[:, 2, 0] - V[:, 0, 0]))
    assert np.all(per >= 0) and np.all(per <= tarea * (1 + 1e-12))
    np.testing.assert_allclose(G.disk_union_area_in_triangles(c, r, V[:, ::-1]), per, rtol=1e-12, atol=1e-18)
    # a few triangles against the single-polygon function with CCW orientation
    for p in range(0, len(V), 97):
        e1, e2 = V[p, 1] - V[p, 0], V[p, 2] - V[p, 0]
        T = V[p] if e1[0] * e2[1] - e1[1] * e2[0] > 0 else V[p, ::-1]
        assert per[p] == pytest.approx(G.disk_union_area_in_polygon(c, r, T), rel=1e-12, abs=1e-18)


def test_input_errors_are_one_line():
    with pytest.raises(InputError, match="not positive"):
        G.disk_union_area_in_rect([[0, 0]], [-1e-4], [0, 0], [1, 1])
    with pytest.raises(InputError, match="counter-clockwise"):
        G.disk_union_area_in_polygon([[0, 0]], [1.0], [[0, 0], [0, 1], [1, 0]])
    with pytest.raises(InputError, match="not convex"):
        G.disk_union_area_in_polygon([[0, 0]], [1.0], [[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]])
    with pytest.raises(InputError, match="shape"):
        G.disk_union_area_in_rect(np.zeros((3, 3)), np.ones(3), [0, 0], [1, 1])
    with pytest.raises(InputError, match="hi > lo"):
        G.disk_union_area_in_rect([[0, 0]], [1.0], [0, 0], [0, 1])
    with pytest.raises(InputError, match="out of range"):
        G.disk_union_area_in_triangles([[0, 0], [1, 0], [0, 1]], [0.1] * 3, np.array([[0, 1, 3]]))
    with pytest.raises(InputError) as e:
        G.disk_union_area_in_rect([[0, 0]], [0.0], [0, 0], [1, 1])
    assert "\n" not in str(e.value)


# ---------------------------------------------------------------------------- 3-D
def test_single_sphere_in_box_and_cylinder():
    v, e = G.sphere_union_volume_in_box([[0.5, 0.5, 0.5]], [0.2], [0, 0, 0], [1, 1, 1], rel_tol=1e-8)
    assert v == pytest.approx(4 / 3 * math.pi * 0.008, rel=1e-9) and e < 1e-8
    v, e = G.sphere_union_volume_in_cylinder([[0.5, 0.5, 0.5]], [0.2], [0.5, 0.5], 0.3, 0, 1, rel_tol=1e-8)
    assert v == pytest.approx(4 / 3 * math.pi * 0.008, rel=1e-9)


def test_sphere_cut_by_planes_equals_cap_formula():
    r, h = 0.2, 0.05  # centre 0.05 above the bottom face: a cap of height r - h is cut off
    cap = math.pi * (r - h) ** 2 * (2 * r + h) / 3
    v, _ = G.sphere_union_volume_in_box([[0.5, 0.5, h]], [r], [0, 0, 0], [1, 1, 1], rel_tol=1e-8)
    assert v == pytest.approx(4 / 3 * math.pi * r ** 3 - cap, rel=1e-9)
    # cut by a side face (x = 0): same cap, exercises the 2-D edge clipping in every slice
    v, _ = G.sphere_union_volume_in_box([[h, 0.5, 0.5]], [r], [0, 0, 0], [1, 1, 1], rel_tol=1e-8)
    assert v == pytest.approx(4 / 3 * math.pi * r ** 3 - cap, rel=1e-8)
    # sphere on the cylinder axis cut by the cylinder wall: V = ∫ π min(ρ², R²) dz
    R = 0.1
    zc = math.sqrt(r * r - R * R)
    exact = 2 * (math.pi * R * R * zc + math.pi * (r * r * (r - zc) - (r ** 3 - zc ** 3) / 3))
    v, _ = G.sphere_union_volume_in_cylinder([[0.5, 0.5, 0.5]], [r], [0.5, 0.5], R, 0, 1, rel_tol=1e-8)
    assert v == pytest.approx(exact, rel=1e-8)


def test_two_overlapping_spheres_count_the_lens_once():
    c = np.array([[0.40, 0.50, 0.50], [0.62, 0.55, 0.45]])
    r = np.array([0.20, 0.15])
    d = float(np.linalg.norm(c[1] - c[0]))
    exact = 4 / 3 * math.pi * float(np.sum(r ** 3)) - G.lens_volume(r[0], r[1], d)
    v, _ = G.sphere_union_volume_in_box(c, r, [0, 0, 0], [1, 1, 1], rel_tol=1e-8)
    assert v == pytest.approx(exact, rel=1e-8)
    v, _ = G.sphere_union_volume_in_box(c, r, [0, 0, 0], [1, 1, 1], rel_tol=1e-9, breakpoints="events")
    assert v == pytest.approx(exact, rel=1e-10)
    # lens volume vs direct integration of the symmetric lens: 2 caps of height r - d/2
    rr, dd = 0.3, 0.2
    hcap = rr - dd / 2
    assert G.lens_volume(rr, rr, dd) == pytest.approx(2 * math.pi * hcap ** 2 * (3 * rr - hcap) / 3, rel=1e-13)


def test_random_pack_box_porosity_within_1e3_of_converged():
    rng = np.random.default_rng(5)
    n = 300
    c = rng.random((n, 3))
    r = 0.06 + 0.04 * rng.random(n)
    lo, hi = np.array([0.1, 0.1, 0.1]), np.array([0.9, 0.9, 0.9])
    box = 0.8 ** 3
    ref, eref = G.sphere_union_volume_in_box(c, r, lo, hi, rel_tol=1e-9, breakpoints="events")
    assert eref < 1e-7 * box
    v, e = G.sphere_union_volume_in_box(c, r, lo, hi)  # default rel_tol = 1e-3
    assert abs(v - ref) < 1e-3 * box and abs(v - ref) <= e
    assert G.porosity_3d_box(c, r, lo, hi) == pytest.approx(1 - v / box, abs=1e-12)
    # independent Monte Carlo (2e5 points, ~3 sigma)
    p = lo + (hi - lo) * rng.random((200_000, 3))
    inside = np.zeros(len(p), bool)
    for ci, ri in zip(c, r):
        inside |= np.sum((p - ci) ** 2, axis=1) < ri * ri
    f = inside.mean()
    assert ref / box == pytest.approx(f, abs=3.5 * math.sqrt(f * (1 - f) / len(p)))
    # cylinder: fast vs converged
    refc, _ = G.sphere_union_volume_in_cylinder(c, r, [0.5, 0.5], 0.35, 0.15, 0.85, rel_tol=1e-9, breakpoints="events")
    vc, _ = G.sphere_union_volume_in_cylinder(c, r, [0.5, 0.5], 0.35, 0.15, 0.85)
    volc = math.pi * 0.35 ** 2 * 0.7
    assert abs(vc - refc) < 1e-3 * volc
    assert G.porosity_3d_cylinder(c, r, [0.5, 0.5], 0.35, 0.15, 0.85) == pytest.approx(1 - vc / volc, abs=1e-12)


def test_tetrahedra_volumes_are_additive():
    rng = np.random.default_rng(6)
    n = 120
    c = rng.random((n, 3))
    r = 0.05 + 0.05 * rng.random(n)
    # the unit cube cut into Delaunay tetrahedra (grain centres on a jittered grid + corners)
    cube = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    pts = np.vstack([cube, 0.1 + 0.8 * rng.random((30, 3))])
    tets = Delaunay(pts).simplices
    ref, _ = G.sphere_union_volume_in_box(c, r, [0, 0, 0], [1, 1, 1], rel_tol=1e-9, breakpoints="events")
    v, e = G.sphere_union_volume_in_tetrahedra(c, r, tets, vertices=pts, rel_tol=1e-5, return_error=True)
    assert np.all(e >= 0) and e.sum() < 1e-5 * 1.0
    assert v.sum() == pytest.approx(ref, rel=1e-4)
    TV = pts[tets]
    tv = np.abs(np.einsum("ij,ij->i", TV[:, 1] - TV[:, 0], np.cross(TV[:, 2] - TV[:, 0], TV[:, 3] - TV[:, 0]))) / 6
    assert np.all(v >= 0) and np.all(v <= tv * (1 + 1e-12))
    # every single tetrahedron is within rel_tol × (its volume) of the converged value
    vfast = G.sphere_union_volume_in_tetrahedra(c, r, tets, vertices=pts)  # default rel_tol = 1e-3
    vconv = G.sphere_union_volume_in_tetrahedra(c, r, tets, vertices=pts, rel_tol=1e-10)
    assert np.all(np.abs(vfast - vconv) <= 1e-3 * tv)
    assert vconv.sum() == pytest.approx(ref, rel=1e-8)
    # vertex-array form, any vertex order, gives the same volumes
    v2 = G.sphere_union_volume_in_tetrahedra(c, r, TV[:, ::-1], rel_tol=1e-5)
    np.testing.assert_allclose(v2, v, rtol=1e-4, atol=1e-4 * tv.max())
    # a single sphere fully inside a big tetrahedron
    big = np.array([[[-3, -3, -3], [9, -3, -3], [-3, 9, -3], [-3, -3, 9.0]]])  # face x+y+z=3
    vs = G.sphere_union_volume_in_tetrahedra([[0.0, 0.0, 0.0]], [0.5], big, rel_tol=1e-8)
    assert vs[0] == pytest.approx(4 / 3 * math.pi * 0.125, rel=1e-8)


def test_3d_input_errors():
    with pytest.raises(InputError, match="not positive"):
        G.sphere_union_volume_in_box([[0, 0, 0]], [-1.0], [0, 0, 0], [1, 1, 1])
    with pytest.raises(InputError, match="shape"):
        G.sphere_union_volume_in_box([[0, 0]], [1.0], [0, 0, 0], [1, 1, 1])
    with pytest.raises(InputError, match="rel_tol"):
        G.sphere_union_volume_in_box([[0, 0, 0]], [1.0], [0, 0, 0], [1, 1, 1], rel_tol=0)
    with pytest.raises(InputError, match="zhi > zlo"):
        G.sphere_union_volume_in_cylinder([[0, 0, 0]], [1.0], [0, 0], 1.0, 1.0, 0.0)
    with pytest.raises(InputError, match="out of range"):
        G.sphere_union_volume_in_tetrahedra([[0, 0, 0]], [1.0], np.array([[0, 1, 2, 3]]))


@pytest.mark.parametrize("eps", [1e-2, 1e-6, 1e-9])
def test_dem_like_tiny_overlaps_are_exact(eps):
    """Square lattice, r = (1 + eps)/2: only neighbour lenses, no triple overlaps, so the
    union is Σπr² − Σ lens exactly, even for overlaps of 1e-9 r (DEM contacts)."""
    g = np.array([[i, j] for i in range(20) for j in range(20)], float)
    r = np.full(len(g), 0.5 * (1 + eps))
    pairs = np.array([(a, b) for a in range(len(g)) for b in range(a + 1, len(g))
                      if np.linalg.norm(g[a] - g[b]) < 1.5])
    d = np.linalg.norm(g[pairs[:, 0]] - g[pairs[:, 1]], axis=1)
    exact = math.pi * float(np.sum(r * r)) - float(np.sum(G.lens_area(r[pairs[:, 0]], r[pairs[:, 1]], d)))
    assert G.disk_union_area_in_rect(g, r, [-5, -5], [25, 25]) == pytest.approx(exact, rel=1e-13)
