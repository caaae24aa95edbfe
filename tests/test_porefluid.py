"""Per-pore-domain pore fluid (dem.porefluid, pore_fluid="per-domain"): Delaunay domains and their
maps, the many-compartment backward-Euler step (mass to round-off for any Δt, reduces to the
well-mixed reservoir with fast exchange, heterogeneous concentrations next to dissolving contacts),
reprecipitation per domain, remapping after a rebuild, and the compaction driver (budget, restart
bit-identical, 2-D and 3-D)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_dem_util import Crash, crash_at

from chemcompact.config import validate
from chemcompact_core.errors import InputError
from chemcompact.results import RUNLOG_COLUMNS, Table
from dem import chemistry as ch
from dem import porefluid as pf
from dem.compaction import CompactionSettings, compact, resume_simulation
from dem.packing import generate_pack
from dem.psd import distribution_from_diameters
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls

FAST = {"frac_overlap": 0.1, "frac_stress": 0.05, "relax_tol": 1e-3}


def _pack(dim=2, n=36, seed=3, porosity=None):
    dist = distribution_from_diameters("linear", d_lo=150e-6, d_hi=300e-6)
    return generate_pack(dist, porosity or (0.2 if dim == 2 else 0.4), dim=dim, n=n, seed=seed)


def _sim(pk):
    return Simulation((pk.centers, pk.radii), Walls.box(pk.lo, pk.hi), Material(friction=0.5), contact_state=("chemistry",))


def _col(tb, name):
    return np.array([float(r[name]) for r in tb.rows])


def _contacts(pk):
    """Overlapping pairs of the pack (i < j) and their centre distance."""
    x, r = pk.centers, pk.radii
    i, j = np.triu_indices(len(r), 1)
    d = np.linalg.norm(x[i] - x[j], axis=1)
    m = d < r[i] + r[j]
    return i[m], j[m], d[m]


@pytest.fixture(scope="module", params=[2, 3])
def geom(request):
    dim = request.param
    pk = _pack(dim, n=40 if dim == 2 else 60)
    pd = pf.build(pk.centers, pk.radii, pk.lo, pk.hi)
    i, j, d = _contacts(pk)
    x, r = pk.centers, pk.radii
    xc = x[i] + (x[j] - x[i]) * ((d * d + r[i] ** 2 - r[j] ** 2) / (2 * d * d))[:, None]
    rows, doms, ws = pf.film_weights(pd, i, j, np.zeros(0, np.int64), np.zeros((0, dim)), xc)
    return pk, pd, i, j, d, rows, doms, ws


def test_domains_partition_the_pore_space_and_the_film_rims(geom):
    pk, pd, i, j, _d, rows, doms, ws = geom
    D = pd.n_domains
    assert D > len(pk.radii) and abs(pd.share.sum() - 1) < 1e-12 and np.all(pd.share > 0)
    # vertex angle fractions of every grain add up to its full star; film weights to one rim
    assert np.allclose(np.bincount(pd.vert_grain, pd.vert_frac, len(pk.radii)), 1.0, atol=1e-12)
    assert np.allclose(np.bincount(rows, ws, len(i)), 1.0, atol=1e-12)
    # each contact's film borders domains that contain both grains as vertices
    verts = [set() for _ in range(D)]
    for s, p in enumerate(pd.sdom):
        if p >= 0:
            verts[p].update(pd.simplices[s].tolist())
    assert all(i[k] in verts[p] and j[k] in verts[p] for k, p in zip(rows, doms))
    if pk.centers.shape[1] == 2:
        # 2-D: an interior Delaunay edge borders two triangles, half the rim each (unless they merged)
        two = np.bincount(rows, minlength=len(i)) == 2
        assert two.mean() > 0.8 and np.allclose(ws[two[rows]], 0.5)


def test_wall_areas_split_each_grains_free_area(geom):
    pk, pd, i, j, d, rows, doms, ws = geom
    dim = pk.centers.shape[1]
    r = pk.radii
    A = ch.free_surface_area(r, i, j, d, dim)
    ci, cj = ch.contact_cap_areas(r[i], r[j], d, dim, 1.0)
    g, p, a = pf.wall_areas(pd, r, A, [i, j], [ci, cj], rows, doms, ws, dim, 1.0)
    assert np.all(a >= 0)
    assert np.allclose(np.bincount(g, a, len(r)), A, rtol=1e-12)
    # reprecipitation (Eq. 15-17): mass precipitated in one domain goes only to the grains walling it
    target = int(np.argmax(np.bincount(p, a, pd.n_domains)))
    mass = np.zeros(pd.n_domains)
    mass[target] = 1e-12
    dr, mg = ch.precipitation_delta_r(mass, r, 2650.0, dim, 1.0, wall_grain=g, wall_pore=p, wall_area=a)
    walls = set(g[(p == target) & (a > 0)].tolist())
    assert set(np.flatnonzero(dr > 0).tolist()) == walls and abs(mg.sum() - 1e-12) < 1e-24
    assert len(walls) >= 2


def _random_problem(M, D, rng, rows=None, doms=None, ws=None):
    if rows is None:
        rows, doms, ws = np.repeat(np.arange(M), 2), rng.integers(0, D, 2 * M), np.full(2 * M, 0.5)
    return dict(C_int=rng.uniform(0.1, 0.3, M), C_dom=rng.uniform(0.1, 0.3, D), V_int=rng.uniform(1, 2, M) * 1e-12,
                V_dom=rng.uniform(1, 3, D) * 1e-11, D1=rng.uniform(0.5, 2, M) * 1e-15,
                S_max=rng.uniform(0, 1, M) * 1e-14 * (rng.uniform(size=M) > 0.3),
                C_eq_sigma=rng.uniform(0.25, 0.5, M), D2=rng.uniform(0.5, 1, D) * 1e-16, C_eq_h=0.2,
                rows=rows, doms=doms, ws=ws)


@pytest.mark.parametrize("dt", [1e-6, 1.0, 1e4, 1e8, 1e12, 1e15])
def test_domain_step_conserves_mass_to_round_off_for_any_dt(dt):
    rng = np.random.default_rng(7)
    M, D = 40, 15
    prob = _random_problem(M, D, rng)
    pair = np.array([[k, k + 1] for k in range(D - 1)])
    for G in (0.0, 1e-14, 1e-6):     # no, moderate and extreme inter-domain exchange
        st = pf.update_concentrations_domains(dt, **prob, pair=pair, G=np.full(D - 1, G), exchange_rate=1e-5)
        scale = max(st.mass_in_solution_before, st.mass_in_solution_after, st.dissolved.sum())
        assert abs(st.budget_residual) <= 1e-13 * scale
        s = st.dissolution_rate
        assert np.all(s >= 0) and np.all(s <= prob["S_max"] * (1 + 1e-12))
        dissolving = s > 1e-12 * prob["S_max"].max()
        assert np.all(st.C_int[dissolving] <= prob["C_eq_sigma"][dissolving] * (1 + 1e-12))
        hi = max(prob["C_eq_sigma"].max(), prob["C_int"].max(), prob["C_dom"].max())
        lo = min(0.2, prob["C_int"].min(), prob["C_dom"].min())
        assert st.C_pore.min() >= lo * (1 - 1e-12) and st.C_pore.max() <= hi * (1 + 1e-12)


@pytest.mark.parametrize("seed", range(8))
def test_domain_step_conserves_mass_when_films_cross_their_held_interval(seed):
    """The regime of a closed, saturating per-domain run (long steps: V_int/Δt ≪ D1, G Δt ≫ V):
    the mean correction moves many films from s = S_max across their held interval to s = 0. A
    Newton step that stopped when no film changed between held and free lost 0.77 .. 1.9e4 × the
    mass in solution here (7 of seeds 0-7) and 2-6 % of the dissolved mass in the closed compaction
    runs. The residual left is the round-off of the held films' dissolution D1 Δt (C_eq^σ − C̄):
    bound eps × (largest term + Δt Σ D1 C_int); measured at most 0.027 of that bound over 40 seeds
    (3e-14 .. 2.8e-12 of the mass in solution)."""
    rng = np.random.default_rng(seed)
    M, D, dt, C0 = 60, 30, 6.5e9, 0.6
    rows = np.repeat(np.arange(M), 2)
    doms = rng.integers(0, D, 2 * M)
    d1 = 10 ** rng.uniform(-14, -12.5, M)
    st = pf.update_concentrations_domains(
        dt, np.full(M, C0), np.full(D, C0), rng.uniform(4e-10, 9e-10, M), rng.uniform(0.5, 1.5, D) * 1e-9, d1,
        10 ** rng.uniform(-15, -12, M) * (rng.random(M) < 0.5), C0 + rng.uniform(0.0, 2.0, M), np.zeros(D), 0.265,
        rows, doms, np.full(2 * M, 0.5), np.array([[k, k + 1] for k in range(D - 1)]),
        rng.uniform(1e-11, 1e-9, D - 1))
    scale = max(st.mass_in_solution_before, st.mass_in_solution_after, st.dissolved.sum())
    assert abs(st.budget_residual) <= np.finfo(float).eps * (scale + dt * float(np.sum(d1 * st.C_int)))


def test_one_domain_is_the_well_mixed_reservoir_and_fast_exchange_reduces_to_it(geom):
    pk, pd, i, _j, _d, rows, doms, ws = geom
    rng = np.random.default_rng(1)
    M, D = len(i), pd.n_domains
    prob = _random_problem(M, D, rng, rows, doms, ws)
    Vp = prob["V_dom"].sum()
    D2 = prob["D2"].sum()
    for dt in (1e-3, 1e5, 1e10):
        ref = ch.update_concentrations(dt, prob["C_int"], [0.15], prob["V_int"], Vp, prob["D1"], prob["S_max"],
                                       prob["C_eq_sigma"], D2, 0.2, exchange_rate=1e-5)
        one = pf.update_concentrations_domains(dt, **(prob | dict(C_dom=[0.15], V_dom=[Vp], D2=D2, rows=np.arange(M),
                                                                  doms=np.zeros(M, int), ws=np.ones(M))),
                                               pair=np.zeros((0, 2), int), G=[], exchange_rate=1e-5)
        assert np.allclose(one.C_int, ref.C_int, rtol=1e-13) and np.allclose(one.C_pore, ref.C_pore, rtol=1e-13)
        # many domains, the same fluid split by volume, very fast diffusion between them
        fast = pf.update_concentrations_domains(dt, **(prob | dict(C_dom=np.full(D, 0.15), V_dom=Vp * pd.share,
                                                                   D2=D2 * pd.share)),
                                                pair=pd.pair, G=1e3 * pd.g_geom, exchange_rate=1e-5)
        assert np.max(np.abs(fast.C_pore - ref.C_pore[0])) <= 1e-6 * ref.C_pore[0]
        assert np.allclose(fast.C_int, ref.C_int, rtol=1e-6)
        assert np.allclose(fast.dissolution_rate, ref.dissolution_rate, rtol=1e-5, atol=1e-6 * prob["S_max"].max())


def test_domains_next_to_dissolving_contacts_get_higher_concentration(geom):
    """Only the contacts of one grain dissolve: the domains their films border become the most
    concentrated, the others only gain what inert films pass on, and the contrast falls as
    inter-domain diffusion grows."""
    pk, pd, i, j, _d, rows, doms, ws = geom
    M, D = len(i), pd.n_domains
    deg = np.bincount(np.concatenate([i, j]), minlength=len(pk.radii))
    g0 = int(np.argmax(deg))
    hot = (i == g0) | (j == g0)
    base = dict(C_int=np.full(M, 0.2), C_dom=np.full(D, 0.2), V_int=np.full(M, 2e-10 / M), V_dom=1e-9 * pd.share,
                D1=np.full(M, 1e-15), S_max=np.where(hot, 1e-14, 0.0), C_eq_sigma=np.full(M, 10.0),
                D2=1e-17 * pd.share, C_eq_h=0.2, rows=rows, doms=doms, ws=ws, pair=pd.pair)
    fed = np.zeros(D, bool)
    fed[doms[hot[rows]]] = True
    contrast = []
    for Dpf in (0.0, 1e-12, 1e-9):
        C = pf.update_concentrations_domains(1e4, **base, G=Dpf * pd.g_geom).C_pore
        assert fed[np.argmax(C)]
        assert C[fed].mean() > C[~fed].mean()
        if Dpf == 0.0:
            # fed domains rise; the others only gain what inert films carry over from fed neighbours
            assert C[fed].min() > 0.2 and C[~fed].min() >= 0.2 * (1 - 1e-12)
        contrast.append(C.max() / C.min())
    assert contrast[0] > contrast[1] > contrast[2] > 1.0


def test_remap_conserves_dissolved_mass_exactly():
    pk = _pack(2, n=40)
    a = pf.build(pk.centers, pk.radii, pk.lo, pk.hi)
    rng = np.random.default_rng(3)
    a.C = rng.uniform(0.1, 0.5, a.n_domains)
    moved = pk.centers + rng.normal(scale=5e-6, size=pk.centers.shape)
    b = pf.build(np.clip(moved, pk.lo, pk.hi), pk.radii, pk.lo, pk.hi)
    Va, Vb = 2e-9 * a.share, 1.9e-9 * b.share
    C = pf.remap(a, b, Va, Vb)
    assert abs(np.dot(Vb, C) - np.dot(Va, a.C)) <= 1e-14 * np.dot(Va, a.C)
    assert C.min() >= 0.09 and C.max() <= 0.56
    a.C[:] = 0.3                                 # a uniform field stays uniform (up to the volume change)
    C = pf.remap(a, b, Va, Vb)
    assert np.allclose(C, 0.3 * Va.sum() / Vb.sum(), rtol=1e-13)


# ============================================================================ driver
CAP = 100    # chemical steps of the per-domain and slow runs (the well-mixed and fast runs go to arrest)


@pytest.fixture(scope="module")
def runs2d(perturbation, tmp_path_factory):
    pk = perturbation.pack(_pack(2, n=36))
    out = {}
    d = tmp_path_factory.mktemp("pf")
    for name, kw in (("well-mixed", {}),
                     ("per-domain", {"pore_fluid": "per-domain", "pore_domain_rebuild_steps": 7, "max_chem_steps": CAP}),
                     ("fast", {"pore_fluid": "per-domain", "pore_diffusivity": 1e3}),
                     ("slow", {"pore_fluid": "per-domain", "pore_diffusivity": 1e-16, "max_chem_steps": CAP})):
        tb = Table(d / f"{name}.csv", RUNLOG_COLUMNS)
        s = CompactionSettings(temperature=573.15, stress=10e6, t_end=2e8, **FAST, **kw)
        out[name] = (compact(_sim(pk), s, runlog=tb), tb, s)
    return pk, out, perturbation


@pytest.mark.trajectory
def test_driver_per_domain_budget_and_run_log(runs2d):
    """Per-domain pore fluid: the mass budget closes to round-off at every step, the domain
    concentrations bracket their mean, and slow inter-domain diffusion leaves a real spread.

    Measured over 6 variants (p0-p5; per-domain and slow runs capped at CAP = 100 chemical steps, the
    fast run to arrest, 389-415 steps): porosity loss 0.0134-0.0145 (per-domain, slow), 0.0282-0.0286
    (fast), against the bound 0.005; largest run-log mass error 5e-16 .. 4.4e-15 and precipitated-solid
    error 8.9e-14 .. 1.9e-11 (bounds 1e-9: conservation); relative concentration spread slow
    0.306-0.312, per-domain 0.0111-0.0113, fast 1.4e-14 .. 1.8e-14 (bounds: slow > 1e-3 and each 10x
    the next)."""
    _, out, pt = runs2d
    for name in ("per-domain", "fast", "slow"):
        res, tb, _ = out[name]
        assert pt.measure(f"n_chem_steps_{name}", res.n_chem_steps) > 40
        assert pt.measure(f"porosity_loss_{name}", res.porosity_initial - res.porosity_final) > 0.005
        assert res.budget_rel_error <= 1e-9
        assert pt.measure(f"max_mass_error_rel_{name}", _col(tb, "mass_error_rel").max()) <= 1e-9
        assert res.mass_precipitated != 0
        assert pt.measure(f"precipitated_solid_rel_error_{name}", res.precipitated_solid_rel_error) <= 1e-9
        lo, mean, hi = (_col(tb, c) for c in ("c_pore_min_kg_m3", "c_pore_kg_m3", "c_pore_max_kg_m3"))
        assert np.all(lo <= mean * (1 + 1e-12)) and np.all(mean <= hi * (1 + 1e-12))
    # slow inter-domain diffusion leaves a real spread; realistic and fast exchange almost none
    sp = {k: np.max((_col(out[k][1], "c_pore_max_kg_m3") - _col(out[k][1], "c_pore_min_kg_m3"))
                    / _col(out[k][1], "c_pore_kg_m3")) for k in ("slow", "per-domain", "fast")}
    for k in sp:
        pt.measure(f"c_spread_{k}", sp[k])
    assert sp["slow"] > 1e-3 and sp["slow"] > 10 * sp["per-domain"] > 10 * sp["fast"]


@pytest.mark.trajectory
def test_driver_fast_exchange_reduces_to_the_well_mixed_reservoir(runs2d):
    """Per-domain pore fluid with very fast inter-domain diffusion (1e3 m²/s) is the well-mixed
    reservoir: from the same loaded pack both runs agree to round-off step by step until the
    chaotic DEM path amplifies the round-off, and end within the spread that leaves.

    Measured over 6 variants (1e-12 position jitter, p0-p5), growth_mode "sphere": step-by-step
    agreement to 1e-12 in porosity and pore concentration for the first 13-47 steps (a wrong
    concentration of the new films in _reconcile_domains puts them 7.5e-6 apart at step 3); at arrest (~400 steps)
    porosity 4.8e-7 .. 1.9e-4 relative apart, dissolved mass 1.2e-5 .. 1.6e-3, last pore
    concentration 1.8e-6 .. 8.1e-6. The path noise of the model itself is larger: the final porosity
    of the well-mixed run alone spreads 3.3e-3 relative over the same variants (its dissolved mass
    1.2e-2 between p0 and p1). With the mass-consistent growth (growth_mode "union", the default) the
    two paths part earlier: its λ iteration stops within 1e-10 of each step's deposit, so the growths
    differ at that level and the chaotic path amplifies it from step 6-11 on (measured p0 >= 14, p1 7,
    p2 11, p3 8, p4 6; first 5 steps <= 1.8e-13 for p0-p4). At arrest, union growth, p0-p5: porosity
    4.7e-6 .. 1.16e-3 relative apart, dissolved mass 6.7e-5 .. 8.2e-3, last pore concentration
    1.8e-6 .. 7.7e-6; the well-mixed run alone spreads 3.5e-3 (porosity) and 2.4e-2 (dissolved) over
    the same variants. With the creep closure as one Numba kernel (its per-contact Newton stops at
    the round-off of the lens increment), p0-p5: first 5 steps <= 1.9e-15;
    at arrest porosity 1.4e-5 .. 1.15e-4 relative apart, dissolved mass 1.6e-4 .. 9.1e-4, last pore
    concentration 2.8e-6 .. 8.5e-6; the well-mixed run alone spreads 1.8e-3 (porosity) and 1.2e-2
    (dissolved). On an AMD EPYC machine, p0-p5: the first 2 steps agree to <= 1.7e-15
    in every variant, but p3 and p4 part from step 3 (2.4e-12 and 9.4e-13 there; p3 jumps to 3.4e-3
    at step 5, a contact event; p4 grows 4.7e-11, 4.2e-9, 7.6e-8 ...), so 5 steps of round-off
    agreement is a property of one machine's paths, not of the model; at arrest porosity 3.6e-6 ..
    3.1e-4, dissolved 1.6e-5 .. 1.9e-3, pore concentration 1.1e-7 .. 1.1e-5 (p0-p5, within the
    tolerances). Tolerances: 1e-12 over the first 2 steps; at arrest, two paths of one model
    after the round-off has been amplified differ by at most the model's own path spread: porosity
    3.5e-3, dissolved mass 2.4e-2 (those spreads), pore concentration 4e-5 (5x its largest difference)."""
    _, out, pt = runs2d
    wm, fast = out["well-mixed"][0], out["fast"][0]
    assert wm.stop_reason == fast.stop_reason == "arrested"
    pt.measure("porosity_final_well-mixed", wm.porosity_final)
    pt.measure("dissolved_well-mixed", wm.mass_dissolved)
    tw, tf = out["well-mixed"][1], out["fast"][1]
    cw, cf = _col(tw, "c_pore_kg_m3"), _col(tf, "c_pore_kg_m3")
    pw, pf_ = _col(tw, "porosity"), _col(tf, "porosity")
    early = max(float(np.max(np.abs(cw[1:3] - cf[1:3]) / cw[1:3])),
                float(np.max(np.abs(pw[1:3] - pf_[1:3]) / pw[1:3])))
    assert pt.measure("first_2_steps_rel_diff", early) <= 1e-12
    pr = pt.measure("porosity_rel_diff", abs(fast.porosity_final - wm.porosity_final) / wm.porosity_final)
    dr = pt.measure("dissolved_rel_diff", abs(fast.mass_dissolved - wm.mass_dissolved) / wm.mass_dissolved)
    cr = pt.measure("c_pore_last_rel_diff", abs(cw[-1] - cf[-1]) / cw[-1])
    assert pr <= 3.5e-3 and dr <= 2.4e-2 and cr <= 4e-5


@pytest.mark.trajectory
def test_per_domain_restart_is_bit_identical(runs2d, tmp_path):
    pk, out, _ = runs2d
    ref, ref_tb, s = out["per-domain"]

    ck = tmp_path / "run.ckpt.npz"
    tb = Table(tmp_path / "cut.csv", RUNLOG_COLUMNS)
    with pytest.raises(Crash):
        compact(_sim(pk), s, runlog=tb, checkpoint=ck, checkpoint_every=10, progress=crash_at(37))
    _, state = resume_simulation(ck)
    assert state["step"] == 30       # between two rebuilds (every 7 steps): the domains come from the file
    tb2 = Table(tmp_path / "cut.csv", RUNLOG_COLUMNS)
    sim2 = _sim(pk)
    res = compact(sim2, s, runlog=tb2, checkpoint=ck, checkpoint_every=10)
    assert res.resumed_from_step == 30
    assert (tmp_path / "cut.csv").read_text() == ref_tb.path.read_text()
    for a, b in ((sim2.positions, ref.sim.positions), (sim2.radii, ref.sim.radii), (sim2.pairs.state, ref.sim.pairs.state)):
        assert np.array_equal(a, b)
    for f in ("time", "n_chem_steps", "porosity_final", "budget_rel_error", "mass_dissolved"):
        assert getattr(res, f) == getattr(ref, f)
    with pytest.raises(InputError, match="different settings"):
        compact(None, dataclasses.replace(s, pore_diffusivity=2e-9), checkpoint=ck)


@pytest.mark.trajectory
def test_driver_per_domain_3d(perturbation, tmp_path):
    pk = perturbation.pack(_pack(3, n=30, seed=2))
    tb = Table(tmp_path / "log3.csv", RUNLOG_COLUMNS)
    s = CompactionSettings(temperature=573.15, stress=10e6, t_end=3e7, max_chem_steps=30, pore_fluid="per-domain",
                           pore_domain_rebuild_steps=5, pore_diffusivity=1e-16, **FAST)
    res = compact(_sim(pk), s, runlog=tb)
    assert res.n_chem_steps == 30
    assert perturbation.measure("porosity_loss", res.porosity_initial - res.porosity_final) > 0
    assert res.budget_rel_error <= 1e-9
    assert perturbation.measure("max_mass_error_rel", _col(tb, "mass_error_rel").max()) <= 1e-9
    assert perturbation.measure("precipitated_solid_rel_error", res.precipitated_solid_rel_error) <= 1e-9
    assert perturbation.measure("c_spread", np.max(_col(tb, "c_pore_max_kg_m3") - _col(tb, "c_pore_min_kg_m3"))) > 0


def test_config_accepts_per_domain_and_rejects_bad_values():
    cfg = validate({"loading": {"pore_fluid": "per-domain", "pore_diffusivity_m2_per_s": 2e-9,
                                "pore_domain_rebuild_steps": 5}})
    ld = cfg["loading"]
    assert (ld["pore_fluid"], ld["pore_diffusivity"], ld["pore_domain_rebuild_steps"]) == ("per-domain", 2e-9, 5)
    from chemcompact.pipeline import compaction_settings

    s = compaction_settings(cfg, [1e6])
    assert (s.pore_fluid, s.pore_diffusivity, s.pore_domain_rebuild_steps) == ("per-domain", 2e-9, 5)
    for bad, match in (({"pore_diffusivity_m2_per_s": -1.0}, "pore_diffusivity_m2_per_s"),
                       ({"pore_domain_rebuild_steps": 0}, "pore_domain_rebuild_steps"),
                       ({"pore_fluid": "patchy"}, "pore_fluid")):
        with pytest.raises(InputError, match=match) as e:
            validate({"loading": bad})
        assert "\n" not in str(e.value)
    from dem.compaction import check_settings

    for kw in ({"pore_diffusivity": -1.0}, {"pore_domain_rebuild_steps": 0}, {"pore_diffusivity": float("nan")}):
        with pytest.raises(InputError) as e:
            check_settings(CompactionSettings(temperature=573.15, stress=1e7, pore_fluid="per-domain", **kw))
        assert "\n" not in str(e.value)


@pytest.mark.trajectory
def test_driver_per_domain_3d_cylinder(perturbation):
    """Cylinder sample: domains outside the mantle are dropped, wall contacts on the mantle map to
    a domain, the budget closes and on_stage sees one concentration per domain."""
    dist = distribution_from_diameters("gaussian", d_lo=180e-6, d_hi=250e-6)
    R, H = 0.5e-3, 1.0e-3
    pk = generate_pack(dist, 0.40, dim=3, shape="cylinder", cylinder_radius=R, cylinder_height=H, seed=1)
    pk = perturbation.pack(pk)
    sim = Simulation((pk.centers, pk.radii), Walls.cylinder(R, pk.lo[2], pk.hi[2], center=tuple(pk.center_xy)),
                     Material(friction=0.5), contact_state=("chemistry",))
    seen = []
    s = CompactionSettings(temperature=573.15, stress=10e6, max_chem_steps=6, pore_fluid="per-domain",
                           pore_domain_rebuild_steps=3, frac_overlap=0.3, frac_stress=0.05, relax_tol=1e-3)
    res = compact(sim, s, on_stage=lambda k, t, sm, chem: seen.append(chem.C_pore.size))
    assert res.n_chem_steps == 6 and perturbation.measure("budget_rel_error", res.budget_rel_error) <= 1e-9
    assert seen[0] > sim.n and len(seen) == 2
