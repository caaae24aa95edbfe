"""Two-grain reference model (Yasuhara et al. 2003 style): arrest, trends, geometry, budget."""

import math

import numpy as np
import pytest

from chemcompact_core.errors import InputError
from dem import chemistry as ch
from dem.params import load_params
from dem.twograin import cell_geometry, packing_porosity, run_twograin

P = load_params()
T150 = 423.15


@pytest.mark.parametrize("dim", [2, 3])
def test_arrests_at_critical_stress_with_phi_equal_sigma_eff_over_sigma_c(dim):
    s_eff = 25e6
    r = run_twograin(1e-4, s_eff, T150, P, t_end=1e12, n_out=40, dim=dim, precipitation=False)
    assert r.sigma_a[-1] / r.sigma_c == pytest.approx(1.0, abs=1e-6)
    # Eq. 3 in the limit σ_a → σ_c. 2-D square: tributary d·t over the great-circle section d·t,
    # so φ → σ_eff/σ_c; 3-D cubic: tributary d² over π d²/4, so φ → (4/π) σ_eff/σ_c.
    factor = 1.0 if dim == 2 else 4.0 / math.pi
    assert r.phi[-1] == pytest.approx(factor * s_eff / r.sigma_c, rel=1e-6)
    assert np.isfinite(r.time_to_arrest) and 0 < r.time_to_arrest < 1e12
    # monotone compaction
    assert np.all(np.diff(r.porosity) <= 1e-15)
    assert np.all(np.diff(r.sigma_a) <= 0)
    assert r.mass_balance_error < 1e-8


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("open_system", [True, False])
def test_mass_budget_closes_with_precipitation_and_export(dim, open_system):
    r = run_twograin(1e-4, 30e6, T150, P, t_end=1e11, n_out=30, dim=dim, open_system=open_system)
    assert r.mass_balance_error < 1e-8
    assert r.dissolved[-1] > 0 and r.precipitated[-1] > 0
    if open_system:
        assert r.exported[-1] > 0
    else:
        assert r.exported[-1] == 0.0
    assert r.expelled[-1] > 0  # compaction expels pore fluid with its solute
    # concentrations stay between the hydrostatic and the stressed solubility
    ceq = P.solubility(T150)
    assert np.all(r.C_pore >= ceq * (1 - 1e-9)) and np.all(r.C_int >= r.C_pore * (1 - 1e-9))
    assert np.all(r.C_int <= P.stressed_solubility(r.sigma_a, T150) * (1 + 1e-9))


def test_higher_temperature_compacts_faster_and_further():
    rs = [run_twograin(1e-4, 30e6, T, P, t_end=1e12, n_out=60, dim=2) for T in (373.15, 423.15, 473.15)]
    final = [r.porosity[-1] for r in rs]
    assert final[0] > final[1] > final[2]  # lower σ_c → more compaction at arrest
    k = np.searchsorted(rs[0].t, 1e8)  # same output times in each run
    at = [r.porosity[k] for r in rs]
    assert at[0] > at[1] > at[2]
    assert rs[0].time_to_arrest > rs[1].time_to_arrest > rs[2].time_to_arrest


def test_finer_grains_compact_faster():
    rs = [run_twograin(d, 30e6, T150, P, t_end=1e12, n_out=60, dim=3) for d in (5e-5, 1e-4, 2e-4)]
    arrest = [r.time_to_arrest for r in rs]
    assert arrest[0] < arrest[1] < arrest[2]
    k = np.searchsorted(rs[0].t, 1e8)
    strain = [r.approach[k] / r.d for r in rs]
    assert strain[0] > strain[1] > strain[2]


def test_no_compaction_below_critical_stress():
    # σ_eff so low that the initial contact stress σ_eff/φ0 is already below σ_c
    r0 = run_twograin(1e-4, 1e6, T150, P, t_end=1e10, n_out=10, dim=2, precipitation=False, u0=2e-6)
    assert r0.sigma_a[0] < r0.sigma_c
    assert np.allclose(r0.approach, r0.approach[0], rtol=0, atol=1e-18)
    assert r0.time_to_arrest == 0.0


@pytest.mark.parametrize("dim", [2, 3])
def test_packing_porosity_closed_form(dim):
    r = 0.5
    assert packing_porosity(r, 1.0, dim) == pytest.approx(1 - (math.pi / 4 if dim == 2 else math.pi / 6), rel=1e-12)
    # Monte-Carlo check of the exact truncated-grain porosity at a finite overlap
    L = 0.85
    rng = np.random.default_rng(0)
    pts = rng.uniform(-L / 2, L / 2, size=(400_000, dim))
    inside = np.sum(pts**2, axis=1) <= r * r
    assert 1 - inside.mean() == pytest.approx(packing_porosity(r, L, dim), abs=3e-3)
    # free area is dV_solid/dr
    eps = 1e-7
    dV = (cell_geometry(r + eps, L, dim)[3] - cell_geometry(r - eps, L, dim)[3]) / (2 * eps)
    assert dV == pytest.approx(cell_geometry(r, L, dim)[2], rel=1e-6)
    with pytest.raises(InputError):
        packing_porosity(r, 0.7, dim)


def test_bad_inputs_are_one_line_input_errors():
    for kw in ({"sigma_eff": -1e6}, {"T": 1900.0}, {"T": 0.0}, {"d": -1e-4}, {"dim": 4}):
        args = {"d": 1e-4, "sigma_eff": 30e6, "T": T150, **kw}
        with pytest.raises(InputError) as e:
            run_twograin(args.pop("d"), args.pop("sigma_eff"), args.pop("T"), P, t_end=1e9, n_out=5, **args)
        assert "\n" not in str(e.value)
    with pytest.raises(InputError):  # contacts would intersect before arrest
        run_twograin(1e-4, 60e6, T150, P, t_end=1e13, n_out=5, dim=2, precipitation=False, exchange_rate=1e-2)


def test_saturated_pore_fluid_halts_compaction_above_critical_stress():
    """No precipitation, closed system: silica accumulates in the pore until the pore fluid
    reaches the stressed solubility of the contact; dissolution stops with σ_a > σ_c."""
    r = run_twograin(1e-4, 30e6, T150, P, t_end=1e12, n_out=40, dim=2, precipitation=False,
                     open_system=False)
    assert r.sigma_a[-1] > 1.05 * r.sigma_c
    cap = P.stressed_solubility(r.sigma_a[-1], T150)
    assert r.C_pore[-1] >= cap * (1 - 1e-6)
    assert np.isfinite(r.time_to_arrest)
    ref = run_twograin(1e-4, 30e6, T150, P, t_end=1e12, n_out=40, dim=2)
    assert r.porosity[-1] > ref.porosity[-1] + 0.01  # less compaction than with precipitation


def _unit_cell_with_kernels(d, sigma_eff, T, P, t_end, dim, q=1e-5, frac=0.02):
    """Unit cell of the regular packing advanced with the dem.chemistry kernels: a template of
    the chemical step of the compaction driver (law → Δt → D2 → concentrations → U̇ch → growth)."""
    t2 = 1.0
    r, L = d / 2, d * (1 - 1e-3)
    ceq = P.solubility(T)
    Ci = np.full(dim, ceq); Cp = np.array([ceq])
    nb = 2 * dim
    t, ts, por = 0.0, [0.0], [1 - cell_geometry(r, L, dim)[3] / cell_geometry(r, L, dim)[4]]
    dt_prev = 1.0
    while t < t_end:
        F = np.full(dim, sigma_eff * (d * d if dim == 3 else d * t2))
        law = ch.contact_law(P, T, F, np.full(dim, r), np.full(dim, r), np.full(dim, L), dim)
        if not np.any(law.S_max > 0):
            break
        dt = ch.chemical_time_step(law, np.full(dim, 2 * r - L), frac_overlap=frac, frac_stress=frac)
        dt = min(dt, 1.5 * dt_prev, t_end - t)
        _, _, _, V_s, V_c = cell_geometry(r, L, dim, t2)
        V_p = V_c - V_s
        Vi, Vpc = ch.paper_compartment_volumes(V_p, dim)
        A_free = ch.free_surface_area(np.full(nb + 1, r), np.zeros(nb, int), np.arange(1, nb + 1),
                                      np.full(nb, L), dim, t2)[0]
        D2 = ch.precipitation_conductance(P, T, V_p, A_free=A_free)
        st = ch.update_concentrations(dt, Ci, Cp, np.full(dim, Vi), Vpc, law.D1, law.S_max, law.C_eq_sigma, D2,
                                      ceq, exchange_rate=q, C_inflow=ceq)
        U = ch.chemical_overlap_rate(st.dissolution_rate, law.area, P.rho_g)
        L -= U[0] * dt
        dr, _ = ch.precipitation_delta_r(st.precipitated, np.array([r]), P.rho_g, dim, t2,
                                         free_area=np.array([A_free]), mode="eq17")
        r += dr[0]
        Ci, Cp = st.C_int, st.C_pore
        t += dt; dt_prev = dt
        _, _, _, V_s, V_c = cell_geometry(r, L, dim, t2)
        ts.append(t); por.append(1 - V_s / V_c)
    return np.array(ts), np.array(por)



@pytest.mark.parametrize("dim", [2, 3])
def test_dem_chemistry_kernels_reproduce_two_grain_porosity_within_2_percent(dim):
    ts, por = _unit_cell_with_kernels(1e-4, 30e6, T150, P, 1e11, dim)
    ref = run_twograin(1e-4, 30e6, T150, P, t_end=1e11, n_out=80, dim=dim)
    assert np.max(np.abs(np.interp(ref.t, ts, por) / ref.porosity - 1)) < 0.02
