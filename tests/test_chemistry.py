"""Pressure-solution contact law (Zheng & Elsworth 2012, Eq. 2-17, 20-25): physical and numerical facts."""

import math

import numpy as np
import pytest

from chemcompact_core.errors import InputError
from dem import chemistry as ch
from dem.params import R_GAS, load_params

P = load_params()
T150 = 423.15


def _pair(n=5, r=5e-5, dim=2, rel_overlap=0.01):
    ri = np.full(n, r)
    d = np.full(n, 2 * r * (1 - rel_overlap))
    return ri, ri.copy(), d


# ------------------------------------------------------------------ parameters

@pytest.mark.parametrize("T_C,expected_MPa", [(25, 79.4), (150, 73.2), (400, 60.6)])
def test_sigma_c_matches_parameter_notes(T_C, expected_MPa):
    assert P.sigma_c(T_C + 273.15) / 1e6 == pytest.approx(expected_MPa, abs=0.06)


def test_solubility_and_water_density_match_published_values():
    # Fournier & Potter 1982 values quoted in quartz-parameters.md (mg/kg), IAPWS rho_w
    assert P.water_density(298.15) == pytest.approx(997.05, abs=0.3)
    assert P.water_density(373.15) == pytest.approx(958.35, abs=0.5)
    for T_C, mgkg in [(25, 7.0), (150, 125.0), (200, 263.0)]:
        T = T_C + 273.15
        assert P.solubility(T) / P.water_density(T) * 1e6 == pytest.approx(mgkg, rel=0.03)
    rb = P.with_(solubility_model="rimstidt_barnes")
    for T_C, mgkg in [(25, 6.7), (150, 130.0), (200, 253.0)]:
        T = T_C + 273.15
        assert rb.solubility(T) / rb.water_density(T) * 1e6 == pytest.approx(mgkg, rel=0.03)


def test_stressed_solubility_exceeds_hydrostatic_by_taron_elsworth_factor():
    s = np.array([0.0, 1e8])
    c = P.stressed_solubility(s, T150)
    assert c[0] == pytest.approx(P.solubility(T150), rel=1e-14)
    assert c[1] / c[0] == pytest.approx(math.exp(1e8 * P.V_m / (R_GAS * T150)), rel=1e-12)


@pytest.mark.parametrize("T", [1883.0, 2500.0, 0.0, -5.0])
def test_temperature_outside_solid_range_is_one_line_input_error(T):
    with pytest.raises(InputError) as e:
        P.sigma_c(T)
    assert "\n" not in str(e.value)


def test_temperature_above_water_critical_point_rejected_for_solubility():
    with pytest.raises(InputError) as e:
        P.solubility(700.0)
    assert "\n" not in str(e.value) and "700" in str(e.value)


def test_unknown_toml_key_is_rejected_naming_it(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("rho_g = 2560.0\nbogus_key = 1.0\n")
    with pytest.raises(InputError) as e:
        load_params(f)
    assert "bogus_key" in str(e.value) and "\n" not in str(e.value)
    f.write_text("[D_b]\nD0 = 1e-8\nEa = 3.0\n")
    with pytest.raises(InputError) as e:
        load_params(f)
    assert "Ea" in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(InputError):
        load_params(overrides={"k_plus_typo": 1.0})


def test_user_file_overrides_defaults(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("rho_g = 2560.0\n[D_b]\nE = 20000.0\n")
    p = load_params(f)
    assert p.rho_g == 2560.0 and p.D_b_law.E == 20000.0 and p.D_b_law.D0 == P.D_b_law.D0
    with pytest.raises(InputError):
        load_params(overrides={"rho_g": -1.0})
    with pytest.raises(InputError):
        load_params(overrides={"A_over_M": "maybe"})


# ------------------------------------------------------------------ geometry

@pytest.mark.parametrize("dim", [2, 3])
def test_contact_geometry_equal_and_unequal_grains(dim):
    ri = np.array([1.0, 1.0, 2.0])
    rj = np.array([1.0, 0.5, 1.0])
    d = np.array([1.9, 1.4, 2.5])
    d_c, A, phi, _ = ch.contact_geometry(ri, rj, d, dim, thickness=0.3)
    # the rim of the contact lies on both surfaces
    h = d_c / 2
    x = np.sqrt(ri**2 - h**2)
    assert np.allclose((d - x) ** 2 + h**2, rj**2, rtol=1e-12)
    assert d_c[0] == pytest.approx(2 * math.sqrt(1 - 0.95**2), rel=1e-13)
    rmin = np.minimum(ri, rj)
    if dim == 3:
        assert np.allclose(A, math.pi * d_c**2 / 4)
        assert np.allclose(phi, A / (math.pi * rmin**2))
    else:
        assert np.allclose(A, d_c * 0.3)
        assert np.allclose(phi, d_c * 0.3 / (2 * rmin * 0.3))


@pytest.mark.parametrize("dim", [2, 3])
def test_dlnA_ddelta_matches_finite_difference(dim):
    ri = np.array([1.0, 2.0])
    rj = np.array([1.0, 1.0])
    d = np.array([1.9, 2.7])
    _, A0, _, dln = ch.contact_geometry(ri, rj, d, dim)
    eps = 1e-7
    _, A1, _, _ = ch.contact_geometry(ri, rj, d - eps, dim)
    assert np.allclose((np.log(A1) - np.log(A0)) / eps, dln, rtol=1e-5)


# ------------------------------------------------------------------ rates

def test_nothing_creeps_at_or_below_critical_stress():
    ri, rj, d = _pair()
    _, A, _, _ = ch.contact_geometry(ri, rj, d, 2)
    sc = P.sigma_c(T150)
    F = A * sc * np.array([0.0, 0.5, 0.99, 1.0, 1.0 - 1e-12])
    law = ch.contact_law(P, T150, F, ri, rj, d, 2)
    assert np.all(law.U_dot_kinetic == 0) and np.all(law.S_max == 0)
    st = ch.update_concentrations(1e6, np.full(5, law.C_eq_h), [law.C_eq_h], 1e-12, 1e-9, law.D1,
                                  law.S_max, law.C_eq_sigma, [1e-12], law.C_eq_h)
    assert np.all(st.dissolution_rate == 0)
    assert np.allclose(st.C_int, law.C_eq_h, rtol=1e-14)


@pytest.mark.parametrize("dim", [2, 3])
def test_creep_rate_linear_in_excess_stress_and_matches_eq6_eq7_eq10(dim):
    ri, rj, d = _pair(dim=dim)
    _, A, _, _ = ch.contact_geometry(ri, rj, d, dim)
    sc = P.sigma_c(T150)
    excess = np.array([1e6, 5e6, 2e7, 1e8, 3e8])
    law = ch.contact_law(P, T150, A * (sc + excess), ri, rj, d, dim)
    slope = law.U_dot_kinetic / excess
    assert np.allclose(slope, slope[0], rtol=1e-10)
    eps = 3 * P.V_m**2 * P.k_plus(T150) * excess / (R_GAS * T150 * (ri + rj))  # Eq. 6
    assert np.allclose(law.U_dot_kinetic, eps * d, rtol=1e-12)  # Eq. 7
    assert np.allclose(law.S_max, P.rho_g * A * law.U_dot_kinetic, rtol=1e-12)  # Eq. 8-10
    if dim == 3:  # Eq. 10 with V_m² (dimensionally consistent), d_g = d for the element
        dc = 2 * np.sqrt(ri**2 - (d / 2) ** 2)
        eq10 = 3 * math.pi * P.V_m**2 * excess * P.k_plus(T150) * P.rho_g * dc**2 / (4 * R_GAS * T150)
        assert np.allclose(law.S_max, eq10 * d / (ri + rj), rtol=1e-12)


def test_arrhenius_scaling_of_creep_rate_and_critical_stress():
    E = 71000.0
    p = load_params(overrides={"k_plus": {"log10_A": math.log10(44.0), "B": 0.0, "C": -E / (R_GAS * math.log(10))}})
    ri, rj, d = _pair()
    _, A, _, _ = ch.contact_geometry(ri, rj, d, 2)
    T1, T2 = 373.15, 473.15
    F = A * 2e8
    l1 = ch.contact_law(p, T1, F, ri, rj, d, 2)
    l2 = ch.contact_law(p, T2, F, ri, rj, d, 2)
    assert l1.sigma_c > l2.sigma_c  # Eq. 4: hotter, lower critical stress
    assert l1.sigma_c - l2.sigma_c == pytest.approx(P.E_m * (T2 - T1) / (P.T_m * 4 * P.V_m), rel=1e-12)
    k1 = l1.U_dot_kinetic[0] * T1 / (2e8 - l1.sigma_c)
    k2 = l2.U_dot_kinetic[0] * T2 / (2e8 - l2.sigma_c)
    assert k1 / k2 == pytest.approx(math.exp(-E / R_GAS * (1 / T1 - 1 / T2)), rel=1e-10)
    assert P.D_b(T1) / P.D_b(T2) == pytest.approx(math.exp(-P.D_b_law.E / R_GAS * (1 / T1 - 1 / T2)), rel=1e-12)


def test_d1_forms():
    ri, rj, d = _pair(n=1)
    l3 = ch.contact_law(P, T150, [1.0], ri, rj, d, 3)
    l2 = ch.contact_law(P, T150, [1.0], ri, rj, d, 2, thickness=2.0)
    Db = P.D_b(T150)
    assert l3.D1[0] == pytest.approx(2 * math.pi * P.omega * Db / math.log(l3.d_c[0] / (2 * P.a)), rel=1e-12)
    assert l2.D1[0] == pytest.approx(2 * P.omega * 2.0 * Db / (l2.d_c[0] / 2 - P.a), rel=1e-12)
    # floor for vanishing contacts: finite and positive
    tiny = ch.contact_law(P, T150, [1.0], ri, rj, 2 * ri * (1 - 1e-12), 3)
    assert np.isfinite(tiny.D1[0]) and tiny.D1[0] > 0


def test_negative_force_rejected():
    ri, rj, d = _pair(n=2)
    with pytest.raises(InputError) as e:
        ch.contact_law(P, T150, [1.0, -1.0], ri, rj, d, 2)
    assert "\n" not in str(e.value)


# ------------------------------------------------------------------ concentrations

def _random_system(M, npores, seed, saturating=False):
    rng = np.random.default_rng(seed)
    ceq = 0.12
    C = ceq * (1 + rng.random(M))
    Cp = ceq * (1 + 0.5 * rng.random(npores))
    Vi = 10 ** rng.uniform(-14, -10, M)
    Vp = 10 ** rng.uniform(-10, -8, npores)
    D1 = 10 ** rng.uniform(-19, -13, M)
    S = 10 ** rng.uniform(-22, -15, M) * (rng.random(M) > 0.2)
    cap = ceq * (1.1 + (0.3 if saturating else 5.0) * rng.random(M))
    D2 = 10 ** rng.uniform(-16, -12, npores)
    pore = rng.integers(0, npores, M)
    return C, Cp, Vi, Vp, D1, S, cap, D2, ceq, pore


@pytest.mark.parametrize("npores", [1, 7])
@pytest.mark.parametrize("exchange", [0.0, 1e-5])
@pytest.mark.parametrize("saturating", [False, True])
def test_concentration_step_conserves_mass_for_any_dt(npores, exchange, saturating):
    C, Cp, Vi, Vp, D1, S, cap, D2, ceq, pore = _random_system(60, npores, 3, saturating)
    for dt in np.logspace(-6, 12, 19):
        st = ch.update_concentrations(dt, C, Cp, Vi, Vp, D1, S, cap, D2, ceq, exchange_rate=exchange,
                                      C_inflow=0.5 * ceq, pore_of_contact=pore if npores > 1 else None)
        scale = max(st.mass_in_solution_before, st.mass_in_solution_after, np.abs(st.dissolved).sum(),
                    np.abs(st.precipitated).sum(), np.abs(st.exported).sum())
        assert abs(st.budget_residual) <= 1e-12 * scale, dt
        # each film obeys its own balance (storage = dissolved - diffused)
        assert np.allclose(Vi * (st.C_int - C), st.dissolved - st.diffused,
                           rtol=1e-9, atol=1e-12 * scale)
        assert np.all(st.dissolution_rate >= 0) and np.all(st.dissolution_rate <= S * (1 + 1e-12))
        if exchange == 0:
            assert np.all(st.exported == 0)


def test_matches_paper_eq13_matrix_for_one_contact():
    Vp, D1, D2, S, ceq, dt = 1e-9, 3e-13, 5e-14, 2e-15, 0.12, 3e4
    C0 = np.array([0.15, 0.13])
    Amat = np.array([[D1 + Vp / (4 * dt), -D1], [-D1, D1 + D2 + Vp / (2 * dt)]])
    rhs = np.array([S, D2 * ceq]) + np.array([[Vp, 0], [0, 2 * Vp]]) @ C0 / (4 * dt)
    ref = np.linalg.solve(Amat, rhs)
    Vi, Vpc = ch.paper_compartment_volumes(Vp, 1)
    st = ch.update_concentrations(dt, C0[:1], C0[1:], Vi, Vpc, D1, S, 10.0, D2, ceq)
    assert st.C_int[0] == pytest.approx(ref[0], rel=1e-13)
    assert st.C_pore[0] == pytest.approx(ref[1], rel=1e-13)


@pytest.mark.parametrize("npores", [1, 4])
def test_huge_dt_is_stable_and_bounded(npores):
    C, Cp, Vi, Vp, D1, S, cap, D2, ceq, pore = _random_system(40, npores, 11, saturating=True)
    S = S * 1e8  # strongly driven: films would overshoot their stressed solubility
    cin = 0.5 * ceq
    st = ch.update_concentrations(1e15, C, Cp, Vi, Vp, D1, S, cap, D2, ceq, exchange_rate=1e-3, C_inflow=cin,
                                  pore_of_contact=pore if npores > 1 else None)
    lo = min(cin, ceq, C.min(), Cp.min())
    assert np.all(st.C_int <= cap * (1 + 1e-12))
    assert np.all(st.C_int >= lo * (1 - 1e-12)) and np.all(st.C_pore >= lo * (1 - 1e-12))
    assert np.all(st.C_pore <= cap.max())
    assert np.any(st.C_int == cap)  # some films saturated
    # repeated huge steps stay put (steady state) and bounded
    st2 = ch.update_concentrations(1e15, st.C_int, st.C_pore, Vi, Vp, D1, S, cap, D2, ceq, exchange_rate=1e-3,
                                   C_inflow=cin, pore_of_contact=pore if npores > 1 else None)
    assert np.allclose(st2.C_int, st.C_int, rtol=1e-6) and np.allclose(st2.C_pore, st.C_pore, rtol=1e-6)


def test_saturated_film_arrests_dissolution_when_pore_is_saturated_too():
    cap = 0.2
    st = ch.update_concentrations(1e3, [cap], [cap], 1e-12, 1e-9, 1e-14, 1e-15, cap, 0.0, 0.1)
    assert st.dissolution_rate[0] == 0.0 and st.C_int[0] == pytest.approx(cap, rel=1e-14)
    # with a sink in the pore the saturated film dissolves exactly what diffuses out
    st = ch.update_concentrations(1e12, [cap], [0.1], 1e-12, 1e-9, 1e-14, 1e-15, cap, 1e-13, 0.1)
    assert st.C_int[0] == cap
    assert 0 < st.dissolution_rate[0] < 1e-15
    assert st.dissolution_rate[0] * 1e12 == pytest.approx(st.diffused[0] + 1e-12 * (cap - cap), rel=1e-9)


def test_mass_budget_accumulator_over_many_steps_with_volume_changes():
    C, Cp, Vi, Vp, D1, S, cap, D2, ceq, pore = _random_system(30, 3, 5, saturating=True)
    b = ch.MassBudget(Vi, C, Vp, Cp)
    rng = np.random.default_rng(1)
    for dt in 10 ** rng.uniform(-6, 12, 200):
        st = ch.update_concentrations(dt, C, Cp, Vi, Vp, D1, S, cap, D2, ceq, exchange_rate=1e-7,
                                      pore_of_contact=pore)
        b.record(st)
        C, Cp = st.C_int, st.C_pore
        Vp_new = Vp * (1 - 1e-3 * rng.random(Vp.size))  # compaction drains pore fluid
        b.export(ch.drained_volume_change(Cp, Vp, Vp_new))
        Vp = Vp_new
        b.set_solution(Vi, C, Vp, Cp)
    assert b.relative_error() <= 1e-9
    assert b.dissolved > 0


# ------------------------------------------------------------------ reprecipitation

@pytest.mark.parametrize("dim", [2, 3])
def test_reprecipitation_adds_exactly_the_precipitated_mass(dim):
    rng = np.random.default_rng(0)
    r = 1e-4 * (0.5 + rng.random(20))
    wall_grain = np.concatenate([np.arange(20), np.arange(20)])
    wall_pore = rng.integers(0, 4, 40)
    wall_area = rng.random(40) * 1e-8
    Mp = np.array([1e-9, 3e-10, -2e-11, 0.0])
    wall_area[wall_pore == 3] = 0.0
    dr, mg = ch.precipitation_delta_r(Mp, r, 2650.0, dim, thickness=0.7, wall_grain=wall_grain,
                                      wall_pore=wall_pore, wall_area=wall_area)
    added = 2650.0 * (ch.grain_volume(r + dr, dim, 0.7) - ch.grain_volume(r, dim, 0.7))
    # exact up to the round-off of storing r (|error| ~ 1e-16 of the grain mass)
    grain_mass = 2650.0 * ch.grain_volume(r, dim, 0.7)
    assert np.all(np.abs(added - mg) <= 1e-14 * grain_mass)
    assert added.sum() == pytest.approx(Mp.sum(), rel=1e-12)
    # the pore's mass is split in proportion to the free wall area (Eq. 15)
    e = np.flatnonzero(wall_pore == 0)
    share = np.zeros(20)
    np.add.at(share, wall_grain[e], wall_area[e] / wall_area[e].sum() * Mp[0])
    e1 = np.flatnonzero(wall_pore != 0)
    other = np.zeros(20)
    np.add.at(other, wall_grain[e1], Mp[wall_pore[e1]] * wall_area[e1] /
              np.bincount(wall_pore, wall_area, 4)[wall_pore[e1]].clip(1e-300))
    assert np.allclose(mg, share + other, rtol=1e-12, atol=1e-25)


def test_free_surface_area_of_touching_pair():
    r = np.array([1.0, 1.0])
    d = np.array([1.8])
    A3 = ch.free_surface_area(r, [0], [1], d, 3)
    assert np.allclose(A3, 4 * math.pi - 2 * math.pi * (1 - 0.9))
    A2 = ch.free_surface_area(r, [0], [1], d, 2, thickness=0.5)
    assert np.allclose(A2, (2 * math.pi - 2 * math.acos(0.9)) * 0.5)
    # dA2/dr check: d(area of truncated disk)/dr equals the free arc (mass-consistent growth)
    def disk_area(rr):
        x = 0.9
        return math.pi * rr**2 - (rr**2 * math.acos(x / rr) - x * math.sqrt(rr**2 - x**2))
    eps = 1e-7
    assert (disk_area(1 + eps) - disk_area(1 - eps)) / (2 * eps) == pytest.approx(A2[0] / 0.5, rel=1e-6)


# ------------------------------------------------------------------ dashpot

def test_dashpot_incremental_eq24_agrees_with_accumulated_chemical_overlap():
    """Contact held at fixed total overlap δ; chemical creep U̇ = c·(f/A - σ_c) style law.
    Accumulated form: f = K(δ - u_ch), u_ch += U̇ Δt. Incremental Eq. 24 with D = f/U̇ (Eq. 25)."""
    K, delta, fc = 1e7, 1e-6, 2.0
    c = 1e-4  # U̇ = c (f - fc)/K  (units m/s)

    def udot(f):
        return max(c * (f - fc) / K, 0.0)

    t_end = 5e4
    for n in (2000, 20000):
        dt = t_end / n
        u_ch, f_inc = 0.0, K * delta
        for _ in range(n):
            u_ch += udot(K * (delta - u_ch)) * dt
            D = ch.dashpot_viscosity([f_inc], [udot(f_inc)])
            f_inc = ch.dashpot_force_update([f_inc], [0.0], [K], D, dt)[0]
        f_acc = K * (delta - u_ch)
        exact = fc + (K * delta - fc) * math.exp(-c * t_end)
        err_acc, err_inc = abs(f_acc - exact), abs(f_inc - exact)
        assert abs(f_acc - f_inc) <= 2e-3 * (K * delta - fc) * (2000 / n)
        assert err_acc <= 2e-3 * K * delta and err_inc <= 2e-3 * K * delta
    # Eq. 24 is exact for a pure spring (D = inf)
    assert ch.dashpot_force_update([1.0], [1e-7], [1e7], [np.inf], 1.0)[0] == pytest.approx(2.0)


# ------------------------------------------------------------------ time step

def test_chemical_time_step_bounds_overlap_and_stress_change():
    ri, rj, d = _pair(n=4, rel_overlap=0.005)
    _, A, _, _ = ch.contact_geometry(ri, rj, d, 3)
    sc = P.sigma_c(T150)
    law = ch.contact_law(P, T150, A * np.array([0.5, 1.2, 2.0, 5.0]) * sc, ri, rj, d, 3)
    de = np.full(4, 2e-7)
    dt = ch.chemical_time_step(law, de, frac_overlap=0.05, frac_stress=0.05)
    assert dt > 0 and np.isfinite(dt)
    assert np.all(law.U_dot_kinetic * dt <= 0.05 * de * (1 + 1e-12))
    # advance overlap by U̇ dt at constant force: σ_a drops by at most ~5 % of the driving stress
    _, A1, _, _ = ch.contact_geometry(ri, rj, d - law.U_dot_kinetic * dt, 3)
    sig1 = law.sigma_a * A / A1
    m = law.U_dot_kinetic > 0
    assert np.all((law.sigma_a - sig1)[m] <= 0.0505 * (law.sigma_a - sc)[m])


def test_eq17_growth_mode_deposits_mass_as_free_surface_layer():
    r = np.array([1e-4, 2e-4])
    A = np.array([1e-7, 3e-7])
    dr, mg = ch.precipitation_delta_r([4e-9], r, 2650.0, 3, free_area=A, mode="eq17")
    assert np.allclose(2650.0 * A * dr, mg, rtol=1e-14)
    assert mg.sum() == pytest.approx(4e-9, rel=1e-14)
    assert mg[1] / mg[0] == pytest.approx(3.0, rel=1e-14)  # shared in proportion to free area (Eq. 15)


def test_pore_without_contacts_and_large_system():
    # no contacts: pore relaxes implicitly toward the solubility / inflow
    st = ch.update_concentrations(1e9, np.zeros(0), [0.3], np.zeros(0), 1e-9, np.zeros(0), np.zeros(0),
                                  np.zeros(0), 1e-12, 0.1)
    assert 0.1 < st.C_pore[0] < 0.3 and abs(st.budget_residual) < 1e-10 * 0.3e-9
    # many contacts in one shared pore: linear-cost solve, exact budget
    C, Cp, Vi, Vp, D1, S, cap, D2, ceq, _ = _random_system(200_000, 1, 2, saturating=True)
    st = ch.update_concentrations(1e7, C, Cp, Vi, Vp, D1, S, cap, D2, ceq)
    scale = max(st.mass_in_solution_before, st.dissolved.sum())
    assert abs(st.budget_residual) <= 1e-11 * scale


# ------------------------------------------------------------------ solid the porosity sees
def _overlapping_pack(dim, n, seed, porosity=0.2):
    """Random grains with contact overlaps of a few 1e-3 of the radius inside a box (pairs, centre
    distances), as the compaction driver sees them."""
    from dem.packing import generate_pack
    from dem.psd import distribution_from_diameters

    pk = generate_pack(distribution_from_diameters("uniform", d=2e-4), porosity, dim=dim, n=n, seed=seed)
    x, r = pk.centers, pk.radii
    i, j = np.triu_indices(r.size, 1)
    d = np.linalg.norm(x[i] - x[j], axis=1)
    m = d < r[i] + r[j]
    return pk, x, r, i[m], j[m], d[m]


def _union(dim, x, r, lo, hi, t=1.0):
    from chemcompact_core import geometry as geo

    if dim == 2:
        return t * geo.disk_union_area_in_rect(x, r, lo, hi)
    return geo.sphere_union_volume_in_box(x, r, lo, hi, rel_tol=1e-11, breakpoints="events")[0]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_union_growth_adds_the_deposited_volume_to_the_exact_union_2d(seed):
    """Eq. 17 thickness scaled by scale_growth_to_volume: the exact union area (what porosity_2d
    measures) gains the deposited volume to 1e-10 of the deposit plus the round-off of the union
    area, about 3e-15 of the solid (measured over seeds 1-3 and deposits 1e-6 to 1e-3 of the
    solid: 5e-14 to 2e-10 of the deposit). Whole-grain ('sphere') growth loses the lens share:
    measured 16-20 % of the deposit on these 36-grain packs (mean overlap 2.6-3.5 % of r). Plain
    Eq. 17 undershoots at second order, by 3.0-3.3 × the deposit fraction (λ − 1 the same)."""
    pk, x, r, i, j, d = _overlapping_pack(2, 36, seed)
    t = 0.7
    A = ch.free_surface_area(r, i, j, d, 2, t)
    lo, hi = np.array(pk.lo) - 1.0, np.array(pk.hi) + 1.0      # no wall clipping (the driver: mirror caps)
    seen = lambda rr: _union(2, x, rr, lo, hi, t)
    solid = seen(r)
    for frac in (1e-6, 1e-4, 1e-3):
        M = frac * solid * 2650.0
        V = M / 2650.0
        dr, _ = ch.precipitation_delta_r([M], r, 2650.0, 2, t, free_area=A, mode="union")
        assert np.sum(A * dr) == pytest.approx(V, rel=1e-13)            # Eq. 17: first order
        dr2, err, dv = ch.scale_growth_to_volume(r, dr, V, seen)
        tol = 1e-10 * V + 1e-14 * solid
        assert abs((seen(r + dr2) - solid) - V) <= tol and abs(dv - V) <= tol
        assert abs(np.max(dr2 / dr) - 1.0) < 10 * np.max(dr / r)      # λ = 1 + O(Δr/r)
        drs, _ = ch.precipitation_delta_r([M], r, 2650.0, 2, t, free_area=A, mode="sphere")
        missing = 1.0 - (seen(r + drs) - solid) / V
        assert missing > 0.1                                         # the lens share is lost (16-20 %)
    # shrinking (negative deposit, undersaturated pore) is symmetric
    V = -1e-4 * solid
    dr, _ = ch.precipitation_delta_r([V * 2650.0], r, 2650.0, 2, t, free_area=A, mode="union")
    dr2, _, _ = ch.scale_growth_to_volume(r, dr, V, seen)
    assert abs((seen(r + dr2) - solid) - V) <= 1e-10 * abs(V) + 1e-14 * solid


def test_union_growth_from_a_given_scale_and_start_value():
    """The compaction driver starts the growth's secant from the previous step's λ, gives the
    start value it already measured (the porosity measure) and stops once the miss is within the
    measure's round-off (accept = 1). From the converged λ one measure confirms the gain (the
    deposit to 1e-10 of it plus the floor, 1e-14 of the solid); from λ = 1 it takes three or more
    (36 disks, deposit 1e-4 of the solid: λ − 1 ≈ 3e-4)."""
    pk, x, r, i, j, d = _overlapping_pack(2, 36, 1)
    t = 0.7
    A = ch.free_surface_area(r, i, j, d, 2, t)
    lo, hi = np.array(pk.lo) - 1.0, np.array(pk.hi) + 1.0
    calls = []

    def seen(rr):
        calls.append(1)
        return _union(2, x, rr, lo, hi, t)

    solid = seen(r)
    V = 1e-4 * solid
    dr, _ = ch.precipitation_delta_r([V * 2650.0], r, 2650.0, 2, t, free_area=A, mode="union")
    calls.clear()
    dr1, _, _ = ch.scale_growth_to_volume(r, dr, V, seen, solid_volume0=solid)
    n_cold = len(calls)
    k = int(np.argmax(dr))
    calls.clear()
    dr2, err, dv = ch.scale_growth_to_volume(r, dr, V, seen, start=float(dr1[k] / dr[k]), solid_volume0=solid,
                                             accept=1.0)
    n_warm = len(calls)
    floor = 1e-14 * solid
    assert abs((seen(r + dr2) - solid) - V) <= 1e-10 * V + floor and abs(dv - V) <= 1e-10 * V + floor
    assert err == 0.0 and n_warm == 1 and n_cold >= 3
    with pytest.raises(InputError, match="start"):
        ch.scale_growth_to_volume(r, dr, V, seen, start=3.0)


def test_union_growth_3d_pairwise_against_exact_union():
    """3-D: the driver scales the growth on the pairwise volume (spheres − lenses), which the
    tracked porosity follows between exact union measurements. Against the exact union
    (breakpoint quadrature, rel_tol 1e-11) the gain matches the deposit to the pairwise volume's
    neglect of triple overlaps; this 40-sphere pack (mean overlap 5 % of r) has none: measured
    1e-13. Whole-sphere growth misses 6.8 % of the deposit here."""
    pk, x, r, i, j, d = _overlapping_pack(3, 40, 5, porosity=0.4)
    from chemcompact_core import geometry as geo

    A = ch.free_surface_area(r, i, j, d, 3)

    def pair(rr):
        return 4.0 / 3.0 * math.pi * np.sum(rr ** 3) - np.sum(geo.lens_volume(rr[i], rr[j], d))

    M = 1e-3 * pair(r) * 2650.0
    dr, _ = ch.precipitation_delta_r([M], r, 2650.0, 3, free_area=A, mode="union")
    dr2, err, _ = ch.scale_growth_to_volume(r, dr, M / 2650.0, pair)
    assert err <= 1e-10
    big = np.array(pk.lo) - 3 * r.max(), np.array(pk.hi) + 3 * r.max()   # no wall clipping: all grains
    gain = _union(3, x, r + dr2, *big) - _union(3, x, r, *big)
    assert gain == pytest.approx(M / 2650.0, rel=1e-9)
    drs, _ = ch.precipitation_delta_r([M], r, 2650.0, 3, free_area=A, mode="sphere")
    assert 1.0 - (_union(3, x, r + drs, *big) - _union(3, x, r, *big)) / (M / 2650.0) > 0.03


@pytest.mark.parametrize("dim", [2, 3])
def test_creep_closure_removes_exactly_the_dissolved_volume_from_the_union(dim):
    """Two grains approaching by creep_closure's Δu lose exactly V from their union (lens
    increment, to 1e-10 of V plus the round-off of the closed-form lens), for increments from 1e-9 to 0.5 of the overlap; the first-order slab
    V/A_c (Eq. 9) overestimates the approach by ½ Δu d ln A/dδ. A wall half-contact (weight ½,
    mirror distance) removes V from the grain's cap."""
    from chemcompact_core import geometry as geo

    r = np.array([1e-4, 1.3e-4])
    d0 = 0.99 * r.sum()
    lens = (lambda dd: geo.lens_volume(r[0], r[1], dd)) if dim == 3 else (lambda dd: geo.lens_area(r[0], r[1], dd))
    for frac in (1e-9, 1e-4, 1e-2, 0.5):
        V = frac * (lens(d0) if frac < 0.5 else lens(d0) * 0.5)
        du = ch.creep_closure(np.array([V]), r[:1], r[1:], np.array([d0]), dim)[0]
        # abs: the round-off of the closed-form lens (arccos terms of size r², 2-D)
        assert lens(d0 - du) - lens(d0) == pytest.approx(V, rel=1e-10, abs=1e-14 * r.sum() ** dim)
        _, A, _, dln = ch.contact_geometry(r[:1], r[1:], np.array([d0]), dim)
        slab = V / A[0]
        assert slab >= du and (slab - du) / du == pytest.approx(0.5 * du * dln[0], rel=0.05, abs=1e-9)
    # wall: grain of radius r0 at centre-to-wall distance xw; the cap of depth h = r0 - xw
    xw = 0.98 * r[0]
    cap = (lambda h: math.pi * h * h * (3 * r[0] - h) / 3) if dim == 3 else \
        (lambda h: r[0] ** 2 * math.acos((r[0] - h) / r[0]) - (r[0] - h) * math.sqrt(2 * r[0] * h - h * h))
    V = 0.05 * cap(r[0] - xw)
    du = ch.creep_closure(np.array([V]), r[:1], r[:1], np.array([2 * xw]), dim, weight=np.array([0.5]))[0]
    assert cap(r[0] - xw + 0.5 * du) - cap(r[0] - xw) == pytest.approx(V, rel=1e-10)
    assert np.all(ch.creep_closure(np.zeros(3), np.ones(3), np.ones(3), np.full(3, 3.0), dim) == 0.0)
