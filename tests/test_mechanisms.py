"""Opt-in mechanism switches (docs/figures.md "Mechanism switches"): the literal
Eq. 9 contact area with its 2-D force normalisation, Table 3's fixed force on the top particles
instead of the stress servo, and the paper's fixed explicit chemical step without the limiter.
Each test asserts what the switch changes, and that the default is unchanged."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from chemcompact.config import validate
from chemcompact_core.errors import InputError
from dem import chemistry as ch
from dem.compaction import CompactionSettings, compact
from dem.packing import generate_pack
from dem.params import load_params
from dem.psd import distribution_from_diameters
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls

P = load_params()
T = 573.15
FAST = {"frac_overlap": 0.1, "frac_stress": 0.05, "relax_tol": 1e-3, "loading": "oedometric"}


def _sim(perturbation, d=150e-6, n=36):
    pk = perturbation.pack(generate_pack(distribution_from_diameters("uniform", d=d), 0.2, dim=2, n=n, seed=3))
    return Simulation((pk.centers, pk.radii), Walls.box(pk.lo, pk.hi), Material(), contact_state=("chemistry",))


def test_eq9_area_stresses_contacts_by_the_stated_normalisation():
    """contact_area "eq9" (2-D): σ_a = (F/t) ℓ_F / ((π/4) d_c²), i.e. the chord stress F/(d_c t) times
    (4/π) ℓ_F/d_c; φ = (d_c/2r_min)²; the dissolved mass stays the 2-D slab ρ (d_c t) U̇; 3-D is
    unchanged. Consequence: two geometrically similar contacts with the force of the same stress
    (F ∝ size in 2-D) have the same σ_a with the chord area and σ_a ∝ 1/size with eq9."""
    ri = np.array([100e-6, 80e-6, 200e-6])
    rj = np.array([100e-6, 120e-6, 200e-6])
    d = np.array([190e-6, 190e-6, 380e-6])          # contact 2 is contact 0 scaled x2
    F = np.array([3000.0, 2000.0, 6000.0])           # N on a disk of thickness t: force ∝ size
    t, ell = 0.5, 150e-6
    a = ch.contact_law(P, T, F, ri, rj, d, 2, thickness=t)
    b = ch.contact_law(P, T, F, ri, rj, d, 2, thickness=t, contact_area="eq9", force_length=ell)
    np.testing.assert_allclose(b.sigma_a, a.sigma_a * (4.0 / math.pi) * ell / a.d_c, rtol=1e-13)
    np.testing.assert_allclose(b.sigma_a, (F / t) * ell / (math.pi / 4.0 * a.d_c ** 2), rtol=1e-13)
    np.testing.assert_allclose(b.phi, (0.5 * a.d_c / np.minimum(ri, rj)) ** 2, rtol=1e-13)
    np.testing.assert_allclose(b.S_max, P.rho_g * a.d_c * t * b.U_dot_kinetic, rtol=1e-13)
    np.testing.assert_array_equal(b.area, a.area)
    assert a.sigma_a[2] == pytest.approx(a.sigma_a[0], rel=1e-12)      # chord: scale-free
    assert b.sigma_a[0] == pytest.approx(2.0 * b.sigma_a[2], rel=1e-12)  # eq9: the finer contact twice the stress
    assert np.all(b.U_dot_kinetic > a.U_dot_kinetic)                   # all above σ_c here, eq9 creeps faster
    a3 = ch.contact_law(P, T, F, ri, rj, d, 3)
    b3 = ch.contact_law(P, T, F, ri, rj, d, 3, contact_area="eq9", force_length=ell)
    np.testing.assert_array_equal(a3.sigma_a, b3.sigma_a)
    with pytest.raises(InputError, match="contact_area 'disk' is unknown"):
        ch.contact_law(P, T, F, ri, rj, d, 2, contact_area="disk")


@pytest.mark.trajectory
def test_top_particle_force_replaces_the_servo(perturbation, tmp_path):
    """load_by "top-particles": after the servo has loaded the pack, a fixed total force σ·A (A = W·t)
    acts on the top layer (shares = the width each grain covers, summing to 1), the top wall is out of
    reach (no force on it) and, in equilibrium, the bottom wall carries the applied force. The box top
    is the share-weighted mean top of the loaded grains, and a checkpoint keeps the load.
    Measured over 5 variants (1e-12 jitter, p0-p4): bottom-wall force / applied force
    after one chemical step and a relax to 1e-4: 0.99967 .. 0.99999 (bound 1e-3)."""
    sim = _sim(perturbation)
    W = float(np.diff(sim.box()[0][:1].tolist() + sim.box()[1][:1].tolist())[0])
    s = CompactionSettings(temperature=T, stress=10e6, load_by="top-particles", max_chem_steps=1, **FAST)
    compact(sim, s)
    F = 10e6 * W * sim.mat.thickness
    assert sim.top_force == pytest.approx(F, rel=1e-12)
    assert np.isnan(sim.walls.target).all()                      # no servo left
    np.testing.assert_allclose(sim.top_weight.sum(), 1.0, rtol=1e-12)
    assert np.all(sim.fext[sim.top_loaded, 1] < 0) and np.count_nonzero(sim.fext) == sim.top_loaded.size
    assert sim.wall_stress()["y+"] == 0.0
    sim.relax(tol=1e-4, rearrange=False)
    bottom = -sim.wall_forces()["y-"][1]
    assert abs(perturbation.measure("bottom/applied", bottom / F) - 1.0) < 1e-3
    x, r = sim.positions, sim.radii
    p = sim.top_loaded
    assert sim.box()[1][1] == pytest.approx(float(np.dot(sim.top_weight, x[p, 1] + r[p])), rel=1e-14)
    sim.save(tmp_path / "s.npz")
    back = Simulation.load(tmp_path / "s.npz")
    np.testing.assert_array_equal(back.fext, sim.fext)
    np.testing.assert_array_equal(back.box()[1], sim.box()[1])
    with pytest.raises(InputError, match="needs fixed lateral walls"):
        compact(_sim(perturbation), CompactionSettings(temperature=T, stress=10e6, load_by="top-particles",
                                                            loading="isotropic"))


@pytest.mark.trajectory
def test_fixed_explicit_step_has_no_limiter(perturbation, tmp_path):
    """fixed_dt: every chemical step is the given Δt and the creep is the forward-Euler U̇Δt with no
    limiter, so one step's dissolved mass is proportional to Δt (film far from saturation) although
    at Δt = 1e6 s U̇Δt is 16-18x (median) to 23.5x (max) the elastic overlap of the creeping contacts.
    Measured over 5 variants (p0-p4): dissolved(1e6 s) / dissolved(1e5 s) = 10 to 5e-15 with
    fixed_dt; the driver's constant-force limiter (limited_rate) would give 1.091 .. 1.096 at the
    same two steps (measured by hand on the same packs)."""
    out = {}
    sim = _sim(perturbation)
    sim.set_loading("oedometric", 10e6)
    sim.relax(tol=FAST["relax_tol"])
    sim.save(tmp_path / "loaded.npz")            # both runs start from the same loaded pack
    for dt in (1e5, 1e6):
        sim = Simulation.load(tmp_path / "loaded.npz")
        res = compact(sim, CompactionSettings(temperature=T, stress=10e6, fixed_dt=dt, max_chem_steps=1,
                                                    **FAST))
        assert res.n_chem_steps == 1 and res.time == dt
        out[dt] = res.mass_dissolved
    ratio = perturbation.measure("dissolved_ratio", out[1e6] / out[1e5])
    assert abs(ratio - 10.0) < 1e-2


def test_switches_are_config_keys_and_default_off():
    """The three switches are [loading] load_by, [numerics] chem_fixed_dt_s, [chemistry] contact_area (+
    eq9_force_length_um, 2-D only); they reach CompactionSettings; defaults are the servo, the adaptive
    step and the chord area; the figure scripts' --mechanism sets them."""
    from chemcompact.pipeline import compaction_settings

    d = compaction_settings(validate({}), [1e6])
    assert (d.load_by, d.fixed_dt, d.contact_area) == ("servo", 0.0, "chord")
    assert d.eq9_force_length == pytest.approx(ch.DEFAULT_EQ9_FORCE_LENGTH, rel=1e-12)
    cfg = validate({"loading": {"load_by": "top-particles"}, "numerics": {"chem_fixed_dt_s": 1e5},
                    "chemistry": {"contact_area": "eq9", "eq9_force_length_um": 100.0}})
    s = compaction_settings(cfg, [1e6])
    assert (s.load_by, s.fixed_dt, s.contact_area) == ("top-particles", 1e5, "eq9")
    assert s.eq9_force_length == pytest.approx(100e-6)
    assert set(s.physics_key()) - set(d.physics_key()) == {"load_by", "fixed_dt", "contact_area", "eq9_force_length"}
    with pytest.raises(InputError, match="eq9_force_length_um is unused"):
        validate({"chemistry": {"eq9_force_length_um": 100.0}})
    with pytest.raises(InputError, match="contact_area is unused"):
        validate({"pack": {"dim": 3}, "chemistry": {"contact_area": "eq9"}})
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "workflows"))
    from _figure import _mechanism

    name, keys = _mechanism("eq9=100")
    assert name == "eq9100" and keys["chemistry"] == {"contact_area": "eq9", "eq9_force_length_um": 100.0}
    assert _mechanism("fixed-dt=1e5")[1] == {"numerics": {"chem_fixed_dt_s": 1e5}}
    assert _mechanism("top-force")[1] == {"loading": {"load_by": "top-particles"}}
