"""The chemical step controls ``step_control = "power"`` (dem.compaction.timestep.power_time_step):
the bounds of the per-contact control on the creep-power weighted mean of the resolved contacts,
and "power-overlap" (the overlap bound on the mean, the stress bound per contact).
Its defining properties: it never takes a shorter step than the worst contact allows, it equals
the per-contact step when one contact carries the compaction, a contact near σ_c that carries
little of the creep work does not set Δt, and on a small pack it reaches the same state in
fewer chemical steps with the mass budget closed as tightly as the default control."""

from __future__ import annotations

import numpy as np
import pytest

from chemcompact_core.errors import InputError
from dem import chemistry as ch
from dem.compaction import CompactionSettings, compact
from dem.compaction.timestep import power_time_step, recording_bounds, time_step
from dem.packing import generate_pack
from dem.params import load_params
from dem.psd import distribution_from_diameters
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls

P, T = load_params(), 573.15


def _law(F, delta, dim=3):
    r = np.full(F.size, 1e-4)
    return ch.contact_law(P, T, F, r, r, 2 * r - delta, dim)


def test_power_step_is_a_weighted_mean_of_the_contact_steps():
    """Δt_power >= the per-contact Δt over the same contacts (a weighted harmonic mean is at least
    the minimum), equal to it for a single contact and for identical contacts."""
    F = np.array([0.08, 0.05, 0.03])
    delta = np.array([2e-6, 1.5e-6, 1e-6])
    law = _law(F, delta)
    assert np.all(law.sigma_a > law.sigma_c)
    elastic = np.array([4e-8, 3e-8, 1e-8])
    res = np.ones(3, bool)
    for fo, fs in ((1.0, 0.05), (0.3, 0.5), (0.02, 0.02)):
        worst = ch.chemical_time_step(law, elastic, frac_overlap=fo, frac_stress=fs)
        assert power_time_step(law, elastic, F, res, fo, fs) >= worst * (1 - 1e-12)
        one = np.array([True, False, False])
        alone = ch.chemical_time_step(law, elastic, U_dot=np.where(one, law.U_dot_kinetic, 0.0),
                                      frac_overlap=fo, frac_stress=fs)
        assert power_time_step(law, elastic, F, one, fo, fs) == pytest.approx(alone, rel=1e-12)
    same = _law(np.full(3, 0.05), np.full(3, 1.5e-6))
    el = np.full(3, 3e-8)
    assert power_time_step(same, el, np.full(3, 0.05), res, 1.0, 0.05) == pytest.approx(
        ch.chemical_time_step(same, el, frac_overlap=1.0, frac_stress=0.05), rel=1e-12)


def test_a_marginal_contact_does_not_set_the_power_step():
    """A young contact (a tenth of the overlap, so 10 × d ln A/dδ) 2 % above σ_c carries little
    creep work but has the shortest stress time (σ_a − σ_c)/(dσ_a/dt) and sets the per-contact
    stress bound; under "power" Δt follows the loaded contact (3 σ_c) and is about 3.4 × longer."""
    sc = P.sigma_c(T)
    delta = np.array([2e-6, 2e-7])
    area = _law(np.ones(2), delta).area
    F = np.array([3.0 * sc * area[0], 1.02 * sc * area[1]])
    law = _law(F, delta)
    elastic = np.array([4e-7, 1e-7])
    s = {"temperature": T, "stress": 1e7, "frac_overlap": 1.0, "frac_stress": 0.05, "dt_resolve_fraction": 1.0,
         "arrest_tol": 1e-3}
    info = []
    with recording_bounds(info.append):
        per_contact = time_step(law, elastic, F, CompactionSettings(**s), 1e6)
    power = time_step(law, elastic, F, CompactionSettings(**s, step_control="power"), 1e6)
    assert info[0]["bound"] == "stress" and info[0]["contact"] == 1
    assert info[0]["sigma_ratio"] == pytest.approx(1.02, rel=1e-9)
    assert info[0]["dt"] == per_contact == pytest.approx(info[0]["dt_stress"], rel=1e-12)
    assert power > 3 * per_contact
    mixed = time_step(law, elastic, F, CompactionSettings(**s, step_control="power-overlap"), 1e6)
    assert mixed == pytest.approx(per_contact, rel=1e-12)      # the stress bound stays per contact


def test_unknown_step_control_is_refused():
    msg = "step_control 'embedded' is unknown: use one of 'contact', 'power', 'power-overlap'"
    with pytest.raises(InputError, match=msg):
        compact(None, CompactionSettings(temperature=T, stress=1e7, step_control="embedded"))
    assert "step_control" not in CompactionSettings(temperature=T, stress=1e7).physics_key()
    assert CompactionSettings(temperature=T, stress=1e7, step_control="power").physics_key()["step_control"] == "power"


@pytest.mark.trajectory
def test_power_control_takes_fewer_steps_on_a_small_pack(perturbation):
    """36 disks (150 µm, porosity 0.2), 10 MPa, 300 °C, open, to arrest, frac_overlap 0.1,
    frac_stress 0.05, relax_tol 1e-3: "power" takes fewer chemical steps than "contact", closes the
    mass budget to 1e-12 and arrests at the same porosity. Measured over the unperturbed pack and
    two jittered variants: steps 345-346 ("contact") and 213-218 ("power", ratio 0.62-0.63),
    budget error <= 1.7e-14, final porosity difference of the two controls 7e-7 to 2.6e-5 (the
    jitter spread of "contact" alone 1e-5); the tolerances are 0.75 and 1e-4."""
    dist = distribution_from_diameters("uniform", d=150e-6)
    pk = perturbation.pack(generate_pack(dist, 0.2, dim=2, n=36, seed=3))
    out = {}
    for ctl in ("contact", "power"):
        sim = Simulation((pk.centers, pk.radii), Walls.box(pk.lo, pk.hi), Material(friction=0.5),
                         contact_state=("chemistry",))
        s = CompactionSettings(temperature=T, stress=10e6, t_end=3e8, frac_overlap=0.1, frac_stress=0.05,
                               relax_tol=1e-3, step_control=ctl)
        out[ctl] = compact(sim, s)
    c, p = out["contact"], out["power"]
    assert perturbation.measure("steps_power_over_contact", p.n_chem_steps / c.n_chem_steps) < 0.75
    assert perturbation.measure("budget_rel_error_power", p.budget_rel_error) <= 1e-12
    assert perturbation.measure("dphi_power_contact", abs(p.porosity_final - c.porosity_final)) < 1e-4
    assert c.stop_reason == p.stop_reason == "arrested"
