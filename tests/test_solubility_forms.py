"""The two forms of the stressed solubility C_eq^σ (dem.params.STRESSED_SOLUBILITY_FORMS) and what a
contact at the critical stress does with each (Eq. 4-6, 13)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from chemcompact.adapters import study_params
from chemcompact.config import validate
from chemcompact_core.errors import InputError
from dem import chemistry as ch
from dem.params import R_GAS, load_params

TAR = load_params()
EQ5 = load_params(overrides={"stressed_solubility_form": "eq5"})
T20, T300 = 293.15, 573.15


def test_default_form_is_taron_elsworth():
    assert TAR.stressed_solubility_form == "taron2010"


@pytest.mark.parametrize("T", [T20, 423.15, T300])
def test_eq5_form_is_the_hydrostatic_solubility_at_and_below_sigma_c(T):
    sc = EQ5.sigma_c(T)
    c = EQ5.stressed_solubility(np.array([0.0, 0.5 * sc, sc]), T)
    assert np.all(c == EQ5.solubility(T))                        # exactly: exp(0)
    excess = np.array([1e6, 1e7, 1e8])
    np.testing.assert_allclose(EQ5.stressed_solubility(sc + excess, T) / EQ5.solubility(T),
                               np.exp(excess * EQ5.V_m / (R_GAS * T)), rtol=1e-13)


def test_taron_form_raises_the_film_at_sigma_c_by_the_eq4_factor():
    """At σ_c, exp(σ_c V_m/RT) = exp(E_m (1 − T/T_m) / (4 R T)): 2.10 at 20 °C, 1.37 at 300 °C."""
    for T, factor in ((T20, 2.10), (T300, 1.37)):
        r = TAR.stressed_solubility(TAR.sigma_c(T), T) / TAR.solubility(T)
        assert r == pytest.approx(math.exp(TAR.E_m * (1 - T / TAR.T_m) / (4 * R_GAS * T)), rel=1e-12)
        assert r == pytest.approx(factor, abs=0.01)


def _steady_pore(params, T, excess_rel):
    """The fixed point of a closed film + pore with no precipitation (D2 = 0): the pore settles at the
    film's C_eq^σ (the film is held there once the pore has filled). 100 implicit steps of 1e12 s
    reach it even at the kinetic rate of a contact barely above σ_c; steps that long (D1 Δt / V_pore
    up to 3e8) move the settled pore by round-off, ~3e-9 of C_eq^h a step (measured), hence rel 1e-5.
    tests/test_porefluid.py checks the mass balance of this solve."""
    r = np.array([75e-6])
    d = 2 * r * (1 - 0.02)
    _, A, _, _ = ch.contact_geometry(r, r, d, 2)
    law = ch.contact_law(params, T, A * params.sigma_c(T) * (1 + excess_rel), r, r, d, 2)
    c, cp, ceq = np.array([law.C_eq_h]), np.array([law.C_eq_h]), law.C_eq_h
    v_int, v_pore = 1e-15, 1e-9
    dt = 1e12
    for _ in range(100):
        st = ch.update_concentrations(dt, c, cp, v_int, v_pore, law.D1, law.S_max, law.C_eq_sigma, [0.0], ceq)
        c, cp = st.C_int, st.C_pore
    return float(cp[0]) / ceq, float(law.C_eq_sigma[0]) / ceq, float(st.dissolution_rate[0]) / float(law.S_max[0])


@pytest.mark.parametrize("T", [T20, T300])
def test_a_contact_at_sigma_c_is_at_equilibrium_with_hydrostatic_fluid_in_the_eq5_form(T):
    """σ_a = σ_c (1 + 1e-6): with eq5 the closed pore fills to C_eq^σ = C_eq^h (1 + 1e-6 σ_c V_m/RT),
    i.e. to C_eq^h within 1e-5, and the film stops dissolving (held at C_eq^σ with the pore); with
    taron2010 the same contact, which barely creeps, fills the pore to 2.1 (20 °C) / 1.37 (300 °C) × C_eq^h."""
    cp5, cap5, s5 = _steady_pore(EQ5, T, 1e-6)
    assert cap5 - 1 == pytest.approx(1e-6 * EQ5.sigma_c(T) * EQ5.V_m / (R_GAS * T), rel=1e-6)
    assert abs(cp5 - 1) < 1e-5 and cp5 == pytest.approx(cap5, rel=1e-5)
    assert s5 < 1e-6                                             # of its kinetic rate: it has stopped
    cpt, capt, _ = _steady_pore(TAR, T, 1e-6)
    assert cpt == pytest.approx(capt, rel=1e-5) and cpt > 1.35


def test_config_key_selects_the_form_and_a_parameter_file_can_set_it(tmp_path):
    base = {"pack": {"dim": 2}}
    assert study_params(validate(base)).stressed_solubility_form == "taron2010"
    cfg = validate({**base, "chemistry": {"stressed_solubility": "eq5"}})
    assert study_params(cfg).stressed_solubility_form == "eq5"
    f = tmp_path / "p.toml"
    f.write_text('stressed_solubility_form = "eq5"\n')
    assert study_params(validate({**base, "chemistry": {"parameters": str(f)}})).stressed_solubility_form == "eq5"
    with pytest.raises(InputError, match="stressed_solubility"):
        validate({**base, "chemistry": {"stressed_solubility": "revil"}})
    with pytest.raises(InputError, match="stressed_solubility_form 'revil' is unknown"):
        load_params(overrides={"stressed_solubility_form": "revil"})


# ------------------------------------------------------------------ closed pack, both forms

def _closed(form, seed, roughness, max_steps=400):
    from dem.compaction import CompactionSettings, compact
    from dem.packing import generate_pack
    from dem.psd import distribution_from_diameters
    from dem.simulation import Simulation
    from dem.state import Material
    from dem.walls import Walls

    pk = generate_pack(distribution_from_diameters("uniform", d=150e-6), 0.2, dim=2, n=36, seed=seed)
    sim = Simulation((pk.centers, pk.radii), Walls.box(pk.lo, pk.hi), Material(friction=0.5),
                     contact_state=("chemistry",))
    views = []
    s = CompactionSettings(temperature=T20, stress=20e6, system="closed", pore_fluid="well-mixed", t_end=3.15e13,
                           params_overrides={"stressed_solubility_form": form, "surface_roughness": roughness},
                           max_chem_steps=max_steps, frac_overlap=0.1, frac_stress=0.05, relax_tol=1e-3)
    res = compact(sim, s, on_stage=lambda k, t, sim, chem: views.append(chem))
    return res, views[-1]


@pytest.mark.parametrize("seed", [3, 5])
def test_suppressed_precipitation_saturates_both_forms_the_eq5_one_at_lower_concentration(seed):
    """Closed 36-grain pack, 20 °C, 20 MPa, coated grains (surface_roughness 1e-6). Both forms stop
    "saturated" within 9-14 steps; the pore ends 1.45-1.65 × higher with taron2010 than with eq5, below
    exp(σ_c V_m/RT) = 2.10 because the eq5 run stops sooner, at a smaller strain. Measured over seeds
    1-6 with the field and the affine predictor: pore ratio 1.45-1.65, strain ratio eq5/taron2010
    0.64-0.93, stop-time ratio 0.65-1.04 (5 of 6 seeds below 1 with each predictor; seed 3 the
    outlier), so the time is bounded at 1.15 per seed."""
    out = {f: _closed(f, seed, 1e-6) for f in ("taron2010", "eq5")}
    for f, (res, chem) in out.items():
        assert res.stop_reason == "saturated", f
        over = chem.sigma_a > chem.sigma_c * 1.01
        full = chem.C_eq_sigma[over] - chem.C_eq_h
        assert np.all(chem.C_eq_sigma[over] - chem.C_pore[0] <= 0.01 * full), f   # pore at the films' caps
        assert res.budget_rel_error <= 1e-9
    r = out["taron2010"][1].C_pore[0] / out["eq5"][1].C_pore[0]
    assert 1.3 < r < 2.1
    assert out["eq5"][0].time < 1.15 * out["taron2010"][0].time
    assert out["eq5"][0].strain_vol < 0.97 * out["taron2010"][0].strain_vol
