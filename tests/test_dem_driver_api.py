"""Public engine methods the compaction driver uses (wall chemical overlap, moving walls and grains
without a rebuild, growing the contact state) and the 3-D porosity tracking between exact
union-volume measurements (dem.compaction.sample.pair_solid)."""

import numpy as np
import pytest
from test_dem_util import Crash, crash_at, lattice_pack, servo_sim

from chemcompact_core import geometry as geo
from chemcompact_core.errors import InputError
from dem.compaction.sample import pair_solid
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls


def _loaded3(perturbation):
    sim = servo_sim(3, 3, stress=2e6, seed=perturbation.seed(0))
    sim.relax(tol=1e-3)
    return sim


@pytest.mark.trajectory
def test_add_wall_u_ch_relaxes_wall_forces_only(perturbation):
    sim = _loaded3(perturbation)
    wc = sim.wall_contacts
    assert wc["index"].size > 4 and np.all(wc["overlap"] > 0)
    fn_pairs = sim.contacts.fn.copy()
    elastic = wc["overlap"] - wc["u_ch"]
    sim.add_wall_u_ch(0.5 * elastic, wc["index"])
    wc2 = sim.wall_contacts
    assert np.array_equal(wc2["index"], wc["index"])
    np.testing.assert_allclose(wc2["u_ch"], wc["u_ch"] + 0.5 * elastic)
    # F = k_n (δ − u_ch): half the elastic overlap carries half the force; grain pairs unchanged
    np.testing.assert_allclose(wc2["fn"], 0.5 * wc["fn"], rtol=1e-6, atol=1e-12 * wc["fn"].max())
    np.testing.assert_array_equal(sim.contacts.fn, fn_pairs)
    sim.add_wall_u_ch(-10.0 * wc2["overlap"], wc["index"])      # clipped at 0
    assert np.all(sim.wall_contacts["u_ch"] == 0.0)
    with pytest.raises(InputError, match="wall du_ch has shape"):
        sim.add_wall_u_ch(np.zeros(2), wc["index"])


@pytest.mark.trajectory
def test_set_positions_moves_walls_and_can_defer_the_rebuild(perturbation):
    sim = _loaded3(perturbation)
    lo, hi = sim.box()
    c = 0.5 * (lo + hi)
    f = 0.999
    x = c + (sim.positions - c) * f
    pos = sim.walls.pos.copy()
    for k in range(sim.walls.n):
        pos[k] = c[sim.walls.axis[k]] + (pos[k] - c[sim.walls.axis[k]]) * f
    before = sim.wall_contacts["overlap"].copy()
    nreb = sim.n_rebuilds
    sim.set_positions(x, wall_positions=pos, rebuild=False)
    assert sim.n_rebuilds == nreb and np.array_equal(sim.wall_contacts["overlap"], before)
    np.testing.assert_array_equal(sim.walls.pos, pos)
    sim.set_radii(sim.radii.copy(), compensate=True)      # overlaps of the moved state (at most one rebuild)
    assert sim.n_rebuilds <= nreb + 1
    ref = _loaded3(perturbation)
    ref.set_positions(x, wall_positions=pos)              # default: rebuild at once
    np.testing.assert_allclose(np.sort(sim.wall_contacts["overlap"]), np.sort(ref.wall_contacts["overlap"]))
    # moving the walls past the grains is refused and leaves the walls as they were
    bad = pos.copy()
    bad[1] = pos[0] + 1e-9
    with pytest.raises(InputError, match="outside the walls|empty sample"):
        sim.set_positions(sim.positions.copy(), wall_positions=bad)
    np.testing.assert_array_equal(sim.walls.pos, pos)
    with pytest.raises(InputError, match="wall positions have shape"):
        sim.set_positions(sim.positions.copy(), wall_positions=pos[:2])


def test_add_contact_state_columns_keeps_existing_values():
    x, r, lo, hi = lattice_pack(2, 4, spread=0.0)
    sim = Simulation((x, r * 1.2), Walls.box(lo, hi), Material(), n_contact_state=1)
    c = sim.contacts
    assert len(c) > 0
    sim.set_contact_state(np.arange(len(c), dtype=float)[:, None], c.index)
    sim.add_contact_state_columns(3)
    st = sim.contacts.state
    assert sim.n_state == 3 and st.shape == (len(c), 3)
    np.testing.assert_array_equal(st[:, 0], np.arange(len(c)))
    assert np.all(st[:, 1:] == 0.0)
    sim.add_contact_state_columns(2)          # never shrinks
    assert sim.n_state == 3


def test_pairwise_solid_volume_tracks_exact_union_increments():
    """The increments of Σ sphere − Σ lens − Σ wall cap follow the exact union volume in a
    cylinder when the grains grow into each other (what the 3-D porosity tracking relies on)."""
    rng = np.random.default_rng(4)
    R, H, r0 = 6e-4, 1.2e-3, 1e-4
    pts = []
    while len(pts) < 60:
        p = np.r_[rng.uniform(-R, R, 2), rng.uniform(0, H)]
        if np.hypot(*p[:2]) < R - 0.3 * r0 and all(np.linalg.norm(p - q) > 1.7 * r0 for q in pts):
            pts.append(p)
    x = np.array(pts)
    radii = r0 * rng.uniform(0.9, 1.1, len(x))
    sim = Simulation((x, radii * 1.08), Walls.cylinder(R, 0.0, H), Material())

    def exact(s):
        return geo.sphere_union_volume_in_cylinder(s.positions, s.radii, (0.0, 0.0), R, 0.0, H, rel_tol=1e-6)[0]

    V0, P0 = exact(sim), pair_solid(sim, sim.contacts, sim.radii)
    sim.set_radii(radii * 1.12, compensate=False)
    V1, P1 = exact(sim), pair_solid(sim, sim.contacts, sim.radii)
    assert len(sim.contacts) > 20 and sim.wall_contacts["index"].size > 5
    dV = V1 - V0
    assert dV > 0.03 * V0                         # a real change
    assert abs((P1 - P0) - dV) < 0.005 * dV       # tracked to 0.5 % of the change (measured 0.16 %)


@pytest.mark.trajectory
def test_3d_restart_with_tracked_porosity_is_bit_identical(perturbation, tmp_path):
    """3-D: the porosity reference of the tracking (exact measurement + pairwise volume) is part of
    the checkpoint, so a run cut between two exact measurements resumes bit-identically; the
    tracked porosity matches an exact measurement at the end.

    Over lattice seeds 2, 1002, .., 4002 (p0-p4): 201 .. 255 chemical steps (> 30), 24 .. 26 exact
    measurements (>= 3), tracking error 0 .. 3.9e-6 (< 1e-4, 25x); the resume is bit-identical
    for every seed."""
    from chemcompact.results import RUNLOG_COLUMNS, Table
    from dem.compaction import CompactionSettings, compact

    x, r, lo, hi = lattice_pack(3, 3, spread=0.15, gap=1.0, seed=perturbation.seed(2))
    r = r * 1.25

    def sim():
        return Simulation((x, r), Walls.box(lo, hi), Material(friction=0.5), contact_state=("chemistry",))

    s = CompactionSettings(temperature=573.15, stress=20e6, t_end=3e6, frac_overlap=0.3, frac_stress=0.05,
                           relax_tol=1e-3, porosity_refresh=2e-3)
    ref = compact(sim(), s, runlog=Table(tmp_path / "ref.csv", RUNLOG_COLUMNS))
    assert perturbation.measure("n_chem_steps", ref.n_chem_steps) > 30
    assert perturbation.measure("n_porosity_exact", ref.n_porosity_exact) >= 3
    assert perturbation.measure("porosity_track_error", abs(ref.porosity_track_error)) < 1e-4

    ck = tmp_path / "run.ckpt.npz"
    with pytest.raises(Crash):
        compact(sim(), s, runlog=Table(tmp_path / "cut.csv", RUNLOG_COLUMNS), checkpoint=ck,
                checkpoint_every=10, progress=crash_at(23))
    res = compact(None, s, runlog=Table(tmp_path / "cut.csv", RUNLOG_COLUMNS), checkpoint=ck,
                  checkpoint_every=10)
    assert res.resumed_from_step == 20
    assert (tmp_path / "cut.csv").read_text() == (tmp_path / "ref.csv").read_text()
    assert res.porosity_final == ref.porosity_final and res.n_porosity_exact == ref.n_porosity_exact
