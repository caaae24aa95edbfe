"""Mirror-extended 3-D networks (porescale.mirror, docs/network.md "Mirror domains").

The fold is exact: facts of the mirrored pack (a symmetric array, the box tiling, conservation)
get tight tolerances; only the comparison with FEM is an emergent quantity.
"""

import numpy as np
import pytest

from chemcompact_core.errors import InputError
from chemcompact.crosscheck import box_snapshot, dem_pack
from porescale.domains import build_domains
from porescale.mirror import ghost_snapshot, mirror_domains
from porescale.network import network_permeability
from porescale.snapshot import Snapshot


def _cubic(n=3, c=0.216, a=1e-4, on_faces=True):
    """Simple cubic array, spacing a, solid fraction c; grains centred on the faces or half a cell in."""
    r = a * (c * 3 / (4 * np.pi)) ** (1 / 3)
    g = np.arange(n) * a + (0.0 if on_faces else 0.5 * a)
    C = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T
    L = (n - 1) * a if on_faces else n * a
    return Snapshot(centers=C, radii=np.full(len(C), r), lo=np.zeros(3), hi=np.full(3, L), loading_axis=2,
                    hydraulic_factor=1.0)


@pytest.fixture(scope="module")
def pack():
    p = dem_pack(40, 0.40, seed=3, dim=3)
    return box_snapshot(p.centers, p.radii, p.lo, p.hi)


def test_cubic_array_on_the_faces_equals_the_exact_wall_point_network():
    """Grains centred on the faces: the wall-point network is already the infinite array's (its facets
    lie in the faces), so the mirror network must give the same k -- through its face paths -- to
    round-off, along every axis; a cell-centred array (no facet in a face) must give it too."""
    on = _cubic(on_faces=True)
    for ax in (0, 2):
        km = network_permeability(on, ax, model="calibrated")
        kw = network_permeability(on, ax, model="calibrated", mirror=False)
        assert km.mirror and not kw.mirror
        assert km.k == pytest.approx(kw.k, rel=1e-10)
    centred = network_permeability(_cubic(on_faces=False), 2, model="calibrated")
    assert centred.k == pytest.approx(km.k, rel=1e-10)


def test_mirror_domains_tile_the_box_and_no_path_crosses_a_face(pack):
    md = mirror_domains(pack)
    assert md.timings["n_crossing"] == 0
    assert md.volume.sum() == pytest.approx(np.prod(pack.hi - pack.lo), rel=1e-12)
    # the grain volume inside the box: the same as the wall-point domains' (quadrature tolerance 1e-3)
    assert md.grain_volume.sum() == pytest.approx(build_domains(pack).grain_volume.sum(), rel=2e-3)
    assert np.all(md.centroid >= pack.lo - 1e-12) and np.all(md.centroid <= pack.hi + 1e-12)
    # every vertex is a grain of the pack or its image: same radius, centre = a reflection of it
    g = md.grain_index
    assert np.allclose(md.point_radius[:md.n_grains], pack.hydraulic_radii[g])
    d = np.abs(md.points[:md.n_grains] - pack.centers[g])
    refl = [np.minimum(np.abs(md.points[:md.n_grains, a] + pack.centers[g, a] - 2 * pack.lo[a]),
                       np.abs(md.points[:md.n_grains, a] + pack.centers[g, a] - 2 * pack.hi[a])) for a in range(3)]
    assert np.all(np.minimum(d, np.column_stack(refl)) < 1e-12)


def test_k_does_not_depend_on_a_certified_margin_and_flow_is_conserved(pack):
    """Once every simplex of the box is certified (its orthogonal sphere inside the mirrored margin),
    a wider margin changes nothing; a margin too narrow for it is detected (on this pack 1.0 mean
    diameters leaves 134 of ~610 simplices uncertified and changes k by up to 32 %)."""
    d = 2.0 * float(np.mean(pack.radii))
    a = mirror_domains(pack)
    b = mirror_domains(pack, margin=a.timings["margin_m"] + 1.0 * d)
    assert a.timings["n_uncertified"] == 0 and b.timings["n_uncertified"] == 0
    assert mirror_domains(pack, margin=1.0 * d).timings["n_uncertified"] > 0
    for ax in range(3):
        ra = network_permeability(axis=ax, model="calibrated", domains=a)
        rb = network_permeability(axis=ax, model="calibrated", domains=b)
        assert ra.percolates and ra.k > 0
        assert ra.k == pytest.approx(rb.k, rel=1e-9)
        assert ra.Q_in == pytest.approx(ra.Q, rel=1e-9)
        assert ra.L == pytest.approx(float(pack.hi[ax] - pack.lo[ax]), rel=1e-14)


def test_default_uses_the_mirror_wherever_it_applies(pack):
    """Calibrated model of a 3-D box or cylinder with its centres inside: mirrored, with either side wall
    (no-slip walls wet the throats they cut, which only lowers k); Eq. 28 and 2-D keep wall points."""
    dom = build_domains(pack)
    free = network_permeability(axis=2, model="calibrated", domains=dom)
    noslip = network_permeability(axis=2, model="calibrated", domains=dom, side_bc="no-slip")
    assert free.mirror and noslip.mirror and 0 < noslip.k < free.k
    assert not network_permeability(axis=2, model="eq28", domains=dom).mirror
    p2 = dem_pack(30, 0.2, seed=1, dim=2)
    flat = build_domains(box_snapshot(p2.centers, p2.radii, p2.lo, p2.hi))
    assert not network_permeability(axis=1, model="calibrated", domains=flat).mirror
    with pytest.raises(InputError, match="mirror=True needs a 3-D"):
        network_permeability(axis=1, model="calibrated", domains=flat, mirror=True)
    # a grain centred outside the box (a cut sample) would be mirrored into it: wall points instead
    c = pack.centers.copy()
    c[0, 0] = pack.lo[0] - 0.5 * pack.radii[0]
    cut = build_domains(Snapshot(centers=c, radii=pack.radii, lo=pack.lo, hi=pack.hi, loading_axis=2))
    assert not network_permeability(axis=2, model="calibrated", domains=cut).mirror
    with pytest.raises(InputError, match="every grain centre inside the sample"):
        network_permeability(axis=2, model="calibrated", domains=cut, mirror=True)


def test_margin_wider_than_the_box_is_a_one_line_error(pack):
    with pytest.raises(InputError, match="mirror margin"):
        ghost_snapshot(pack, 2.0 * float(np.max(pack.hi - pack.lo)))


def _array(kind, f, cells):
    """FCC / BCC array of spheres r = 0.1 mm at nearest-neighbour distance 2 r / f in [0, cells a]^3."""
    r = 1e-4
    nn = 2 * r / f
    a = nn * np.sqrt(2) if kind == "fcc" else nn * 2 / np.sqrt(3)
    base = [(0, 0, 0), (0.5, 0.5, 0), (0.5, 0, 0.5), (0, 0.5, 0.5)] if kind == "fcc" else [(0, 0, 0), (0.5, 0.5, 0.5)]
    g = range(-1, int(np.ceil(cells)) + 2)
    C = np.array([(i + b[0], j + b[1], k + b[2]) for i in g for j in g for k in g for b in base], float) * a
    L = cells * a
    gap = np.linalg.norm(np.maximum(0, np.maximum(-C, C - L)), axis=1)
    keep = gap < r * (1 - 1e-9)
    return Snapshot(centers=C[keep], radii=np.full(int(keep.sum()), r), lo=np.zeros(3), hi=np.full(3, L),
                    loading_axis=2, hydraulic_factor=1.0)


@pytest.mark.parametrize("kind", ["fcc", "bcc"])
def test_mirrored_calibrated_network_matches_fem_on_cubic_arrays(kind):
    """FCC and BCC arrays at 0.85 of touching: the FEM k of their symmetry cell [0, a/2]^3 (resolution
    3 and 4.5, Richardson) against the calibrated network of a 2 x 2 x 2-cell box, which the mirror
    makes the infinite array. Measured 1.057 (FCC) and 0.990 (BCC); at 0.75 / 0.95 of touching
    1.004-1.068 (docs/crosscheck.md). The wall-point network gives 1.85 / 1.50 here. Band 0.88-1.12
    (twice the largest deviation measured at this dilation)."""
    from porescale.stokes import stokes_permeability

    ks = [stokes_permeability(_array(kind, 0.85, 0.5), 2, resolution=res, mu=1e-3, g_min=0.0,
                              keep_fields=False).k for res in (3.0, 4.5)]
    k_fem = ks[1] + (ks[1] - ks[0]) / (1.5 ** 2 - 1)
    k_net = network_permeability(_array(kind, 0.85, 2), 2, model="calibrated").k
    assert 0.88 < k_net / k_fem < 1.12


def test_calibrated_network_matches_stokes_on_a_random_pack(pack):
    """The calibrated network's target in 3-D: k_network / k_Stokes in 0.8-1.25 on every axis, anisotropy within 15 %.

    40-sphere DEM pack, Stokes at resolution 2 (one level, ~6 s per axis; it is 2-5 % above the
    converged k). Spread measured (benchmarks/network_3d.py, 5 packs of 60 spheres x 3 axes,
    Richardson-extrapolated Stokes): 0.949-0.986, mean 0.967, sd 0.010, anisotropy error <= 1.3 %;
    the 100-sphere DEM pack 0.87-0.91 (coarser Stokes). The wall-point network gives 1.36-1.66 there.
    """
    from porescale.stokes import stokes_permeability

    dom = build_domains(pack)
    ks = np.array([stokes_permeability(pack, ax, resolution=2.0, keep_fields=False).k for ax in range(3)])
    kn = np.array([network_permeability(axis=ax, domains=dom).k for ax in range(3)])
    assert np.all((kn / ks > 0.8) & (kn / ks < 1.25)), kn / ks
    aniso = (kn[2] / kn[:2].mean()) / (ks[2] / ks[:2].mean())
    assert abs(aniso - 1.0) < 0.15


def test_no_slip_calibrated_network_matches_stokes_on_a_random_pack(pack):
    """The same with no-slip side walls (mirror domains + mirror_wall_factor), along x and z.

    Spread measured (benchmarks/network_3d.py --side-bc no-slip, 5 packs of 60 spheres, 14 pack-axes,
    Richardson Stokes): 0.893-0.937, mean 0.917, sd 0.013; the wall-point network 0.795-1.065 (DEM packs 0.80-0.85,
    RSA 1.00-1.07); the free-slip mirror rule 1.13-2.17 (no-slip Stokes is 0.5 x free-slip on these DEM
    packs). Band: the calibrated network's target 0.8-1.25.
    """
    from porescale.stokes import stokes_permeability

    dom = build_domains(pack)
    for ax in (0, 2):
        ks = stokes_permeability(pack, ax, resolution=2.0, side_bc="no-slip", keep_fields=False).k
        kn = network_permeability(axis=ax, domains=dom, side_bc="no-slip").k
        assert 0.8 < kn / ks < 1.25, (ax, kn / ks)


def test_stage_row_reports_which_network_the_calibrated_k_is(pack):
    """results.csv column cal_mirror: 1 for a 3-D box (either side wall), 0 for a cut sample (wall points)."""
    from porescale.stage import StageSettings, stage_permeability

    row = stage_permeability(pack, StageSettings(stokes=False)).row
    assert row["cal_mirror"] == 1 and row["k_cal_z_m2"] > 0
    row = stage_permeability(pack, StageSettings(stokes=False, side_bc="no-slip")).row
    assert row["cal_mirror"] == 1
    c = pack.centers.copy()
    c[0, 0] = pack.lo[0] - 0.5 * pack.radii[0]
    cut = Snapshot(centers=c, radii=pack.radii, lo=pack.lo, hi=pack.hi, loading_axis=2)
    assert stage_permeability(cut, StageSettings(stokes=False, side_bc="no-slip")).row["cal_mirror"] == 0


@pytest.fixture(scope="module")
def cylinder():
    from dem.packing import generate_pack
    from dem.psd import make_distribution
    p = generate_pack(make_distribution("gaussian", r_lo=80e-6, r_hi=160e-6), 0.40, dim=3, shape="cylinder",
                      cylinder_radius=0.6e-3, cylinder_height=1.0e-3, seed=1)
    return Snapshot(p.centers, p.radii, p.lo, p.hi, loading_axis=2, shape="cylinder",
                    cylinder_radius=p.cylinder_radius, hydraulic_factor=1.0)


def test_cylinder_mirror_domains_tile_it_and_do_not_depend_on_a_certified_margin(cylinder):
    """The radially mirrored cylinder: domain volumes sum to pi R^2 H up to the lattice sampling of the cut
    cells (measured 0.992-0.9985 on 5 DEM cylinders; tolerance 1.5 %), every path has a weight in (0, 1],
    the default margin is certified, and a wider one gives the same k (the same cells, sampled alike)."""
    from porescale.mirror import cylinder_mirror_domains
    a = cylinder_mirror_domains(cylinder)
    assert a.timings["n_uncertified"] == 0 and a.timings["n_cut_domains"] > 0
    H = float(cylinder.hi[2] - cylinder.lo[2])
    assert a.volume.sum() == pytest.approx(np.pi * cylinder.cylinder_radius ** 2 * H, rel=0.015)
    assert np.all((a.path_weight > 0) & (a.path_weight <= 1))
    b = cylinder_mirror_domains(cylinder, margin=1.3 * a.timings["margin_m"])
    for side_bc in ("free-slip", "no-slip"):
        ka, kb = (network_permeability(axis=2, domains=d, side_bc=side_bc) for d in (a, b))
        assert ka.percolates and ka.Q_in == pytest.approx(ka.Q, rel=1e-9)
        assert ka.k == pytest.approx(kb.k, rel=1e-6)


def test_cylinder_network_matches_stokes_along_its_axis(cylinder):
    """The calibrated network's target on the default 3-D sample: the calibrated network of a whole DEM cylinder (80 spheres)
    with a no-slip mantle against Stokes of the whole cylinder (porescale.stokes, mantle no-slip), one
    level at resolution 1.5 (~25 s; it lies 6-7 % above the converged k: 0.943 against 0.999 Richardson).

    Spread measured (benchmarks/network_3d.py --cylinder 0.7,1.2, 3 DEM cylinders of 135-142 spheres,
    Richardson Stokes from 1.5 and 2.25): mirror domains 0.954-0.983 (80 and 85 spheres: 0.999, 1.003); the
    wall-point network 0.841-0.878 (0.757, 0.863);
    45-sphere cylinders (R = 4 grain radii, where the radial mirror is crude) 1.15 / 1.18. Band 0.8-1.25.
    """
    from porescale.stokes import stokes_permeability
    ks = stokes_permeability(cylinder, 2, resolution=1.5, side_bc="no-slip", keep_fields=False)
    kn = network_permeability(cylinder, 2, side_bc="no-slip")
    assert kn.mirror and ks.percolates
    assert 0.8 < kn.k / ks.k < 1.25, kn.k / ks.k


def test_window_network_tiles_its_window_and_matches_the_window_stokes_k():
    """window_domains: the pack's own domains cut by a window (the sample a windowed Stokes solve meshes).
    The volumes tile the window up to the lattice sampling (measured 0.990-0.995; tolerance 1.5 %), flow is
    conserved, and the k is near the window's Stokes k (free-slip faces, resolution 2, one level ~30 s).

    Spread measured (DEM packs of 200 spheres, seeds 21, 22, box_window of 60 grains, 3 axes, Richardson
    Stokes from 2 and 3): 1.06-1.20, mean 1.13; not exact, since Stokes mirrors the window's contents across its faces
    while these domains see the pack beyond them. Band: the calibrated network's target 0.8-1.25.
    """
    from porescale.mirror import window_domains
    from porescale.stokes import box_window, stokes_permeability
    p = dem_pack(200, 0.40, seed=21, dim=3)
    snap = box_snapshot(p.centers, p.radii, p.lo, p.hi)
    wl, wh = box_window(snap, 60)
    wd = window_domains(snap, wl, wh)
    assert wd.volume.sum() == pytest.approx(float(np.prod(wh - wl)), rel=0.015)
    r = network_permeability(axis=2, domains=wd)
    assert r.percolates and r.Q_in == pytest.approx(r.Q, rel=1e-9) and not r.mirror
    assert r.L == pytest.approx(float(wh[2] - wl[2]))
    ks = stokes_permeability(snap, 2, resolution=2.0, window=(wl, wh), keep_fields=False).k
    assert 0.8 < r.k / ks < 1.25, r.k / ks


def test_open_chord_of_a_segment_through_spheres():
    """The wall chord of a throat: a segment of length 10 through spheres at 2 (r 1) and 8 (r 1, 0.5 off
    the line) is open over 10 - 2 - 2 sqrt(0.75); overlapping spheres are counted once; a sphere off
    the segment's ends covers only the part inside it."""
    from porescale.throats import _open_chord
    e0, e1 = np.zeros((1, 3)), np.array([[10.0, 0, 0]])
    far = [100.0, 100, 100]
    C = np.array([[[2.0, 0, 0], [8.0, 0.5, 0], far]])
    assert _open_chord(e0, e1, C, np.array([[1.0, 1.0, 1.0]]))[0] == pytest.approx(8 - 2 * np.sqrt(0.75))
    C = np.array([[[2.0, 0, 0], [3.0, 0, 0], [-0.5, 0, 0]]])
    assert _open_chord(e0, e1, C, np.array([[1.0, 1.0, 1.0]]))[0] == pytest.approx(10 - 3.0 - 0.5)   # [1, 4] and [0, 0.5] covered


def test_no_slip_wall_factor_touches_only_throats_in_the_side_walls(pack):
    """mirror_wall_factor is 1 off the side-wall planes of the flow axis and in (0, 1) on them; the planes
    normal to the flow axis (inlet / outlet) are not walls."""
    from porescale.domains import face_bits
    from porescale.network import mirror_domains_of
    from porescale.throats import mirror_wall_factor
    md = mirror_domains_of(build_domains(pack))
    for ax in range(3):
        f = mirror_wall_factor(md, ax)
        tol = 1e-7 * float(np.mean(pack.radii))
        bits = face_bits(md.centroid, md.lo, md.hi, tol)
        a, b = md.pair[:, 0], md.pair[:, 1]
        side = sum((1 << (2 * k)) | (1 << (2 * k + 1)) for k in range(3) if k != ax)
        inplane = (bits[a] & bits[b] & side) != 0
        assert np.all(f[~inplane] == 1.0)
        assert inplane.sum() > 10 and np.all((f[inplane] > 0) & (f[inplane] < 1.0))


def test_calibrated_network_of_simple_cubic_arrays_vs_zick_homsy():
    """Simple cubic arrays, c = 0.125 ... touching, against Zick & Homsy's exact k (no FEM involved).
    The square throat is two right-isosceles triangles, which the isosceles table holds (its cell at
    base gap 2 sqrt(2) - 2 and leg gap 0 is the square layer). Measured 1.063, 1.074, 1.014, 0.984,
    0.896 (before the isosceles factors 1.26-0.53). Band 0.85-1.15. At c = 0.125 the default margin
    holds no image (spacing 3.2 r): the certification must grow it, else the faces get no domains."""
    from test_stokes_3d import k_simple_cubic

    for c in (0.125, 0.216, 0.343, 0.45, 0.5236):
        s = _cubic(c=c)
        assert 0.85 < network_permeability(s, 2).k / k_simple_cubic(float(s.radii[0]), c) < 1.15
