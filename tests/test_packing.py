"""Pack generation: target porosity (exact measure), reproducibility, containment, errors."""

import numpy as np
import pytest

from chemcompact_core.errors import InputError
from dem import measure
from dem.packing import Pack, generate_pack, pack_from_config
from dem.psd import distribution_from_diameters, grain_measure


@pytest.fixture(scope="module")
def gauss2d(perturbation):
    g = distribution_from_diameters("gaussian", d_lo=160e-6, d_hi=320e-6)
    return generate_pack(g, 0.16, n=300, seed=perturbation.seed(7))


@pytest.mark.trajectory
def test_2d_pack_reaches_target_porosity(gauss2d, perturbation):
    """Over seeds 7, 1007, .., 4007 (p0-p4): coordination 3.83 .. 4.05 (> 3), mean overlap
    0.0146 .. 0.0181 (< 0.05); porosity and containment are generate_pack's stated tolerances."""
    p = gauss2d
    assert p.n == 300 and p.dim == 2 and p.shape == "box"
    # re-measured independently with the exact union area
    phi = measure.porosity(p.centers, p.radii, p.lo, p.hi)
    assert abs(phi - 0.16) <= 0.002 and phi == pytest.approx(p.porosity)
    # keep="radii" (only n given): the radii are the sampled Gaussian radii, untouched
    assert p.radii.min() >= 80e-6 and p.radii.max() <= 160e-6
    # at 16 % the disks form a contact network (grains touch), overlaps stay small
    assert perturbation.measure("coordination", p.coordination) > 3.0
    assert perturbation.measure("mean_overlap", p.mean_overlap) < 0.05
    # every grain inside the box up to its overlap with the wall
    slack = 0.1 * p.radii
    assert np.all(p.centers - p.radii[:, None] >= p.lo - slack[:, None])
    assert np.all(p.centers + p.radii[:, None] <= p.hi + slack[:, None])


@pytest.mark.trajectory
def test_same_seed_same_pack_other_seed_other_pack(gauss2d, perturbation):
    g = distribution_from_diameters("gaussian", d_lo=160e-6, d_hi=320e-6)
    again = generate_pack(g, 0.16, n=300, seed=perturbation.seed(7))
    assert np.array_equal(again.centers, gauss2d.centers) and np.array_equal(again.radii, gauss2d.radii)
    other = generate_pack(g, 0.16, n=300, seed=perturbation.seed(7) + 1)
    assert not np.allclose(other.radii, gauss2d.radii)


@pytest.mark.trajectory
def test_2d_box_given_bimodal_keeps_volume_fraction(perturbation):
    b = distribution_from_diameters("bimodal", diameters=[100e-6, 180e-6], fractions=[0.3, 0.7])
    p = generate_pack(b, 0.20, hi=[2.5e-3, 2.5e-3], seed=perturbation.seed(3), thickness=1e-3)
    assert abs(p.porosity - 0.20) <= 0.002
    assert np.allclose(p.hi - p.lo, 2.5e-3)  # keep="box": the region is as given
    small = p.radii == p.radii.min()
    v = grain_measure(p.radii, 2)
    assert abs(v[small].sum() / v.sum() - 0.3) <= v.max() / v.sum()
    assert len(np.unique(p.radii)) == 2 and p.radii.max() / p.radii.min() == pytest.approx(1.8)


@pytest.mark.trajectory
def test_3d_cylinder_and_box_reach_target(perturbation, tmp_path):
    """The wall overlap is generate_pack's stated tolerance (10 % of r). Without generate_pack's
    stiffer wall springs and wall re-relaxation, seeds 2, 1002, .., 4002 (p0-p4) give 0.110 .. 0.137
    (every seed fails)."""
    g = distribution_from_diameters("gaussian", d_lo=180e-6, d_hi=250e-6)
    p = generate_pack(g, 0.38, dim=3, shape="cylinder", cylinder_radius=0.8e-3, cylinder_height=1.6e-3,
                      seed=perturbation.seed(2))
    assert 200 < p.n < 500
    phi = measure.porosity(p.centers, p.radii, p.lo, p.hi, shape="cylinder", cylinder_radius=p.cylinder_radius)
    assert abs(phi - 0.38) <= 0.002 + 1e-4
    rho = np.linalg.norm(p.centers[:, :2] - p.center_xy, axis=1)
    # wall overlap < 10 % of r
    assert perturbation.measure("max_wall_overlap/r", np.max((rho + p.radii - p.cylinder_radius) / p.radii)) <= 0.1
    q = generate_pack(g, 0.37, dim=3, n=300, seed=perturbation.seed(2))
    assert abs(q.porosity - 0.37) <= 0.002 and q.n == 300
    # save / load round trip
    q2 = Pack.load(q.save(tmp_path / "pack.npz"))
    assert np.array_equal(q2.centers, q.centers) and q2.porosity == q.porosity and q2.dim == 3
    import meshio
    p.write_vtk(tmp_path / "pack.vtu", tmp_path / "walls.vtu")
    assert np.allclose(meshio.read(tmp_path / "pack.vtu").point_data["radius"], p.radii)
    assert meshio.read(tmp_path / "walls.vtu").points[:, 2].max() == pytest.approx(p.hi[2])


@pytest.mark.trajectory
def test_config_section(perturbation):
    cfg = {"dim": 2, "distribution": "linear", "d_lo": 160e-6, "d_hi": 320e-6, "n_grains": 120,
           "porosity": 0.18, "seed": perturbation.seed(1), "shape": "box", "aspect": 2.0, "thickness": 1.0}
    p = pack_from_config(cfg)
    assert p.n == 120 and abs(p.porosity - 0.18) <= 0.002
    w, h = p.hi - p.lo
    assert h / w == pytest.approx(2.0)


@pytest.mark.parametrize("kw, words", [
    (dict(porosity=0.0), "not in (0, 1)"),
    (dict(porosity=1.2), "not in (0, 1)"),
    (dict(porosity=0.02), "unreachable"),
    (dict(porosity=0.2, hi=[3e-4, 3e-4], n=None), "does not fit"),
    (dict(porosity=0.2, shape="sphere"), "not 'box' or 'cylinder'"),
    (dict(porosity=0.2, shape="cylinder", hi=None), "needs dim=3"),
])
def test_bad_input(kw, words):
    g = distribution_from_diameters("uniform", d=360e-6)
    args = dict(n=60, seed=1)
    args.update(kw)
    if args.get("hi") is None:
        args.pop("hi", None)
    if args.get("n") is None:
        args.pop("n")
    phi = args.pop("porosity")
    with pytest.raises(InputError) as e:
        generate_pack(g, phi, **args)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_unknown_distribution_in_config():
    with pytest.raises(InputError, match="unknown distribution"):
        pack_from_config({"distribution": "weibull", "porosity": 0.2})


@pytest.mark.trajectory
def test_to_simulation_and_love_weber_equals_wall_stress(gauss2d, perturbation):
    """Over seeds 7, 1007, .., 4007 (p0-p4): porosity change under relax 1.8e-7 .. 1.0e-5
    (tolerance 5e-5, 5x); Love-Weber vs wall stress 4.5e-6 .. 2.9e-5 relative (tolerance 1.5e-4, 5x)."""
    from dem.measure import simulation_particle_stress, simulation_stress
    from dem.state import Material

    sim = gauss2d.to_simulation(Material(friction=0.5), relax=True)
    assert sim.n == 300 and np.allclose(sim.radii, gauss2d.radii)
    lo, hi = sim.box()
    assert np.allclose(lo, gauss2d.lo) and np.allclose(hi, gauss2d.hi)
    # the DEM contact law keeps the pack where it is: porosity unchanged to 1e-3
    assert perturbation.measure("porosity_change", abs(measure.porosity(sim.positions, sim.radii, lo, hi)
                                                       - gauss2d.porosity)) < 5e-5
    # at equilibrium the Love-Weber average (grain + wall contacts) equals the wall stresses;
    # a 16 % pack is below jamming porosity, so it carries a prestress from its overlaps
    s = simulation_stress(sim)
    ws = sim.wall_stress()
    assert s[1, 1] > 0 and s[0, 0] > 0
    assert perturbation.measure("love_weber_yy/walls-1", abs(s[1, 1] / (0.5 * (ws["y-"] + ws["y+"])) - 1)) < 1.5e-4
    assert perturbation.measure("love_weber_xx/walls-1", abs(s[0, 0] / (0.5 * (ws["x-"] + ws["x+"])) - 1)) < 1.5e-4
    assert s[0, 1] == pytest.approx(s[1, 0], abs=0.01 * s[1, 1])  # moment balance: symmetric
    # per-grain stresses add up to the average: sum V_p sigma_p = V sigma
    sp = simulation_particle_stress(sim)
    vp = measure.particle_volumes(sim.radii, 2, sim.mat.thickness)
    V = np.prod(hi - lo) * sim.mat.thickness
    assert np.allclose((vp[:, None, None] * sp).sum(0), V * s, rtol=1e-9, atol=1e-12 * V * s[1, 1])


@pytest.mark.trajectory
def test_radius_expansion_with_the_dem_engine(perturbation):
    from dem.state import Material

    g = distribution_from_diameters("linear", d_lo=160e-6, d_hi=240e-6)
    p = generate_pack(g, 0.17, hi=[2e-3, 2e-3], seed=perturbation.seed(4), method="dem",
                      material=Material(friction=0.4))
    assert abs(p.porosity - 0.17) <= 0.002 and p.info["method"] == "dem"
    sim = p.simulation
    assert sim.mat.friction == 0.4 and sim.unbalanced_ratio() < 1e-3
    assert np.allclose(sim.positions, p.centers)


@pytest.mark.trajectory
def test_generation_overlaps_booked_as_chemical_overlap(gauss2d):
    from dem.state import Material

    elastic = gauss2d.to_simulation(Material(friction=0.5))
    sim = gauss2d.to_simulation(Material(friction=0.5), overlaps="chemical")
    assert max(elastic.wall_stress().values()) > 1e6  # 16 % is below jamming: prestressed
    assert max(abs(v) for v in sim.wall_stress().values()) < 1e-9 * max(elastic.wall_stress().values())
    c = sim.contacts
    assert len(c) > 0 and np.allclose(c.u_ch, c.overlap) and np.all(c.fn <= 1e-12 * elastic.contacts.fn.max())
    sim.relax(tol=1e-4, on_fail="return")
    lo, hi = sim.box()
    assert abs(measure.porosity(sim.positions, sim.radii, lo, hi) - gauss2d.porosity) < 1e-6


_PSDS = {
    "uniform": dict(d=200e-6),
    "linear": dict(d_lo=150e-6, d_hi=300e-6),
    "gaussian": dict(d_lo=150e-6, d_hi=300e-6),
    "bimodal": dict(diameters=[120e-6, 240e-6], fractions=[0.3, 0.7]),
    "list": dict(diameters=[150e-6, 200e-6, 260e-6]),
}
_REGIONS = [(2, "box", 0.22), (3, "box", 0.45), (3, "cylinder", 0.45)]   # tiny packs, walls pressed


def _wall_overlaps(p):
    """Each grain's largest overlap with a wall or the cylinder / its radius (numpy, independent)."""
    r = p.radii
    ov = np.zeros(p.n)
    axes = range(2, 3) if p.shape == "cylinder" else range(p.dim)
    for a in axes:
        ov = np.maximum(ov, r - (p.centers[:, a] - p.lo[a]))
        ov = np.maximum(ov, r - (p.hi[a] - p.centers[:, a]))
    if p.shape == "cylinder":
        rho = np.linalg.norm(p.centers[:, :2] - p.center_xy, axis=1)
        ov = np.maximum(ov, rho + r - p.cylinder_radius)
    return ov / r


def test_no_grain_through_a_wall_for_any_seed():
    """Packing guarantee over 210 seeds: 2-D box, 3-D box, 3-D cylinder x every distribution, 14
    seeds each (tiny packs of 16-60 grains whose walls carry load). Every returned pack is on its
    porosity (tol 0.002) with no grain overlapping a wall by more than max_wall_overlap (0.1 of its
    radius); a target the packer cannot meet stops with a one-line InputError naming the setting
    to change. Measured: 206 packs returned (111 of them after stiffened-wall re-relaxation), 4
    refused; before the guarantee (no check) 114 of 209 returned packs had a wall overlap above
    0.1 (worst 0.22)."""
    from chemcompact_core.errors import InputError
    n_ok = 0
    for seed in range(210):
        dim, shape, phi = _REGIONS[seed % 3]
        kind = list(_PSDS)[(seed // 3) % 5]
        dist = distribution_from_diameters(kind, **_PSDS[kind])
        kw = dict(n=16 if dim == 2 else 30) if shape == "box" else dict(
            shape="cylinder", cylinder_radius=0.45e-3, cylinder_height=0.6e-3)
        try:
            p = generate_pack(dist, phi, dim=dim, seed=seed, **kw)
        except InputError as e:
            msg = str(e)
            assert "\n" not in msg and ("raise the porosity" in msg or "max_" in msg), msg
            continue
        n_ok += 1
        assert abs(p.porosity - phi) <= 0.002
        ov = _wall_overlaps(p)
        assert ov.max() <= 0.1 + 1e-12, (seed, kind, shape, ov.max())
        assert p.info["max_wall_overlap"] == pytest.approx(ov.max(), abs=1e-12)
    assert n_ok >= 170          # the guarantee is exercised, not dodged by errors
