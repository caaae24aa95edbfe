"""Chemical compaction driver (dem.compaction): mass budget, arrest, trends of the paper
(Fig. 12 grain size, Fig. 13 temperature, open vs closed), two-grain agreement on a regular
packing, bit-identical restart. Small packs; the qualitative runs use coarser step fractions
(frac_overlap 0.1, frac_stress 0.05, relax_tol 1e-3) for speed, the two-grain comparison the documented 0.02."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_dem_util import Crash, crash_at

from chemcompact_core.errors import InputError
from chemcompact.results import RUNLOG_COLUMNS, Table
from dem.compaction import CompactionSettings, compact, resume_simulation
from dem.packing import generate_pack
from dem.params import load_params
from dem.psd import distribution_from_diameters
from dem.simulation import Simulation
from dem.state import Material
from dem.twograin import run_twograin
from dem.walls import Walls

P = load_params()
FAST = {"frac_overlap": 0.1, "frac_stress": 0.05, "relax_tol": 1e-3}


def _pack(d=150e-6, n=36, seed=3, kind="uniform", porosity=0.2):
    dist = (distribution_from_diameters("uniform", d=d) if kind == "uniform"
            else distribution_from_diameters(kind, d_lo=d, d_hi=2 * d))
    return generate_pack(dist, porosity, dim=2, n=n, seed=seed)


def _sim(pk, friction=0.5):
    return Simulation((pk.centers, pk.radii), Walls.box(pk.lo, pk.hi), Material(friction=friction),
                      contact_state=("chemistry",))


def _log(tmp_path, name):
    return Table(tmp_path / f"{name}.csv", RUNLOG_COLUMNS)


def _col(tb, name):
    return np.array([float(r[name]) for r in tb.rows])


@pytest.fixture(scope="module")
def pack36(perturbation):
    return perturbation.pack(_pack())


@pytest.fixture(scope="module")
def open_run(pack36, perturbation, tmp_path_factory):
    tb = _log(tmp_path_factory.mktemp("open"), "open")
    stages = []
    sim = _sim(pack36)
    s = CompactionSettings(temperature=573.15, stress=10e6, stage_times=(1e6, 1e8), **FAST)
    res = compact(sim, s, runlog=tb, on_stage=lambda k, t, sm, chem: stages.append((k, t, chem)))
    return sim, res, tb, stages, perturbation


def test_input_errors():
    sim = _sim(_pack())
    bad = [{"temperature": 2000.0, "stress": 1e7}, {"temperature": 573.15, "stress": 0.0},
           {"temperature": 573.15, "stress": -1e6}, {"temperature": 573.15, "stress": 1e7, "system": "leaky"},
           {"temperature": 573.15, "stress": 1e7, "growth_mode": "cubes"},
           {"temperature": 573.15, "stress": 1e7, "stage_times": (2e9, 1e9)}]
    for kw in bad:
        with pytest.raises(InputError) as e:
            compact(sim, CompactionSettings(**kw))
        assert "\n" not in str(e.value)
    with pytest.raises(InputError, match="unknown compaction option 'temprature'"):
        CompactionSettings.from_dict({"temprature": 300.0, "stress": 1e7})
    assert CompactionSettings.from_dict({"temperature": 500.0, "stress": 1e7, "stage_times": [1.0]}).stage_times == (1.0,)
    with pytest.raises(InputError, match="pore_fluid 'patchy' is unknown"):
        compact(sim, CompactionSettings(temperature=573.15, stress=1e7, pore_fluid="patchy"))
    with pytest.raises(InputError, match="unknown parameter key"):
        compact(sim, CompactionSettings(temperature=573.15, stress=1e7, params_overrides={"k_plsu": 1}))
    with pytest.raises(InputError, match=r"frac_overlap 2.5 is outside \(0, 2\]"):
        compact(sim, CompactionSettings(temperature=573.15, stress=1e7, frac_overlap=2.5))


@pytest.mark.trajectory
def test_mass_budget_closes_over_a_run(open_run):
    """Over p0-p3 (1e-12 jitter of the 36-disk pack): 349 .. 372 chemical steps (> 50), budget error
    1.5e-15 .. 1.0e-14 (conservation: 1e-9)."""
    _, res, tb, _, pt = open_run
    assert pt.measure("n_chem_steps", res.n_chem_steps) > 50
    assert pt.measure("budget_rel_error", res.budget_rel_error) <= 1e-9
    assert np.all(_col(tb, "mass_error_rel") <= 1e-9)
    # precipitated mass = rho x the growth of the solid the porosity sees (exact 2-D union, growth_mode "union")
    assert res.mass_precipitated > 0 and res.precipitated_solid_rel_error <= 1e-9
    dis, sol, pre, exp_ = (_col(tb, c) for c in ("mass_dissolved_kg", "mass_solution_kg", "mass_precipitated_kg",
                                                    "mass_exported_kg"))
    scale = max(dis.max(), sol.max())
    assert np.max(np.abs((sol - sol[0]) - (dis - pre - exp_))) <= 1e-9 * scale
    assert len(tb.rows) == res.n_chem_steps + 1


@pytest.mark.trajectory
def test_compaction_arrests_at_critical_stress(open_run):
    """Measured over 5 variants (1e-12 jitter of the 36-disk pack, p0-p4): porosity loss
    0.03485 .. 0.03508 (> 0.02); largest sigma_a / sigma_c 1.0039 .. 1.0058 (<= 1.03, 5x the excess);
    contacts above sigma_c / 2: 0.917 .. 0.95 of all (>= 0.75, 5x the spread below); median of the
    heaviest quarter 1.0004 .. 1.0017 sigma_c (>= 0.99); largest porosity change per step
    -8.9e-6 .. -6.4e-6, every step loses porosity (< 1e-5)."""
    sim, res, tb, stages, pt = open_run
    assert res.stop_reason == "arrested"
    assert pt.measure("porosity_loss", res.porosity_initial - res.porosity_final) > 0.02
    _k, t, chem = stages[-1]
    sig = chem.sigma_a
    # every contact at or below sigma_c; the load-bearing ones at sigma_c within a few %
    assert pt.measure("sigma_max/sigma_c", sig.max() / chem.sigma_c) <= 1.03
    strong = sig[sig > 0.5 * chem.sigma_c]
    f = sim.contacts.fn
    heavy = sig[f >= np.quantile(f, 0.75)]
    assert pt.measure("strong_fraction", strong.size / sig.size) >= 0.75
    assert pt.measure("median_heavy/sigma_c", np.median(heavy) / chem.sigma_c) >= 0.99
    # time and porosity: log-spaced steps, porosity non-increasing on the whole
    t = _col(tb, "time_s")
    assert np.all(np.diff(t) > 0) and t[-1] > 1e3 * t[1]
    por = _col(tb, "porosity")
    assert por[-1] < por[0] and pt.measure("max_porosity_rise", np.diff(por).max()) < 1e-5


@pytest.mark.trajectory
def test_stages_are_hit_exactly(open_run):
    _, res, tb, stages, _ = open_run
    ks = [s[0] for s in stages]
    assert ks == [0, 1, 2, 3]
    assert stages[0][1] == 0.0 and stages[1][1] == 1e6
    t = _col(tb, "time_s")
    assert 1e6 in t  # landed on the stage time
    assert stages[-1][1] == res.time
    assert stages[1][2].C_int.shape == stages[1][2].sigma_a.shape and stages[1][2].C_pore.shape == (1,)


@pytest.mark.trajectory
def test_nothing_happens_below_critical_stress(pack36, perturbation, tmp_path):
    """Below sigma_c (50 kPa) nothing happens. Relax must bring the pack to 50 kPa: a relax that
    cannot (unbalanced ratio 6.4e-3 .. 2.2e-2 after 200,000 steps) fails this for p0-p4 alike, a
    defect of relax, not of one path."""
    sim = _sim(pack36)
    tb = _log(tmp_path, "low")
    res = compact(sim, CompactionSettings(temperature=573.15, stress=5e4, **FAST), runlog=tb)
    assert res.stop_reason == "arrested" and res.n_chem_steps == 0
    assert res.porosity_final == res.porosity_initial
    assert res.mass_dissolved == 0.0 and len(tb.rows) == 1
    assert perturbation.measure("sigma_a_max_ratio", res.sigma_a_max_ratio) < 1.0


def _strain_rate_at(tb, ev_target):
    """Secant volumetric strain rate over strains 0.75-1.25 x ``ev_target`` (time interpolated at
    both ends): steadier than the logged instantaneous rate, which jumps with each chemical step."""
    ev = np.maximum.accumulate(_col(tb, "strain_vol"))
    t = _col(tb, "time_s")
    assert ev[-1] >= 1.25 * ev_target
    keep = np.concatenate([[True], np.diff(ev) > 0])
    t0, t1 = np.interp([0.75 * ev_target, 1.25 * ev_target], ev[keep], t[keep])
    return 0.5 * ev_target / (t1 - t0)


@pytest.mark.trajectory
def test_finer_grains_compact_faster_at_same_strain(perturbation, tmp_path):
    """Fig. 12: at equal volumetric strain the finer uniform pack creeps faster.

    The rate is the secant over strains 0.75-1.25 x the target (:func:`_strain_rate_at`). Ratio
    measured over 5 variants (1e-12 jitter, p0-p4) at both strains on an AMD EPYC machine:
    1.401 .. 1.579, mean 1.48 (expected 1.5). The median of 5 logged instantaneous rates is not
    used: its ratio depends on the machine (1.476 .. 1.522 on one, 1.348 .. 1.568 on the AMD EPYC,
    p0 below 1.35 there). Bounds (1.25, 1.75): 2.5x the largest deviation
    from 1.5 (0.10) each side; no size effect would give 1.0."""
    rates = {}
    for d in (120e-6, 180e-6):
        tb = _log(tmp_path, f"d{d}")
        s = CompactionSettings(temperature=573.15, stress=10e6, t_end=3e8, **FAST)
        compact(_sim(perturbation.pack(_pack(d=d))), s, runlog=tb)
        rates[d] = [_strain_rate_at(tb, e) for e in (0.005, 0.01)]
    for a, b in zip(rates[120e-6], rates[180e-6]):
        # Eq. 6-7: U_ch = eps_dot d does not depend on size at similar geometry, so the sample
        # strain rate U_ch/d goes as 1/d: expected ratio 1.5 (film diffusion, growth not scale-free)
        assert 1.25 < perturbation.measure("rate_ratio", a / b) < 1.75


@pytest.mark.trajectory
def test_a_2d_pack_scaled_x2_arrests_at_the_same_porosity_more_slowly(pack36, perturbation, tmp_path):
    """Fig. 9's model property (workflows/fig09 prints it as a NOTE): in 2-D the force per contact grows
    with the grain size as fast as the contact width, so the contact stresses, and hence the arrest
    porosity, do not depend on the scale of the pack; the creep rates go as 1/d, so the x2 pack is slower.

    Measured over 5 variants (1e-12 jitter, p0-p4): arrest porosity of the x2 pack minus the x1 pack
    -0.00118 .. -0.00019 (bound 2 % of the x1 arrest porosity, ~0.003: 2.7x the largest); the x2 pack takes
    3.11 .. 3.36 times as long to lose half its loss (bound > 1.2; 1/d creep rates alone would give 2)."""
    runs = {}
    for f in (1.0, 2.0):
        pk = dataclasses.replace(pack36, centers=pack36.centers * f, radii=pack36.radii * f, lo=pack36.lo * f,
                                 hi=pack36.hi * f)
        tb = _log(tmp_path, f"x{f}")
        res = compact(_sim(pk), CompactionSettings(temperature=573.15, stress=10e6, t_end=3e10, **FAST),
                      runlog=tb)
        assert res.stop_reason == "arrested"
        t, phi = _col(tb, "time_s"), _col(tb, "porosity")
        half = phi[0] - 0.5 * (phi[0] - phi[-1])
        runs[f] = (res.porosity_final, float(t[np.argmax(phi <= half)]))
    d_phi = perturbation.measure("phi_x2-phi_x1", runs[2.0][0] - runs[1.0][0])
    assert abs(d_phi) < 0.02 * runs[1.0][0]
    assert perturbation.measure("t_half_x2/x1", runs[2.0][1] / runs[1.0][1]) > 1.2


@pytest.mark.trajectory
def test_higher_temperature_compacts_faster_and_further(pack36, perturbation, tmp_path):
    """Fig. 13: higher T compacts faster and further (open system).

    Measured over 5 variants (1e-12 jitter, p0-p4): final porosity 0.0035 .. 0.0044 lower at 300 C
    (spread 8.7e-4), volumetric strain ratio 1.100 .. 1.131 (spread 0.03, margin 3.3x), at the
    300 C arrest time the 200 C run is 0.0149 .. 0.0155 higher (spread 4.3e-4)."""
    out = {}
    for T in (473.15, 573.15):
        tb = _log(tmp_path, f"T{T}")
        res = compact(_sim(pack36), CompactionSettings(temperature=T, stress=10e6, t_end=3e10, **FAST),
                      runlog=tb)
        assert res.stop_reason == "arrested"
        out[T] = (res, tb)
    lo, hi = out[473.15][0], out[573.15][0]
    assert perturbation.measure("porosity_lo-hi", lo.porosity_final - hi.porosity_final) > 0
    assert perturbation.measure("strain_hi/lo", hi.strain_vol / lo.strain_vol) > 1
    # faster: porosity at the high-T arrest time is lower at high T
    t_hi = hi.time
    tl, pl = _col(out[473.15][1], "time_s"), _col(out[473.15][1], "porosity")
    assert perturbation.measure("porosity_lo_at_t_hi-hi", np.interp(t_hi, tl, pl) - hi.porosity_final) > 0


@pytest.mark.trajectory
def test_closed_system_compacts_less_than_open(pack36, perturbation, tmp_path):
    """Measured over 5 variants (1e-12 jitter, p0-p4): strain closed / open 0.922 .. 0.936 (spread
    0.014, margin to 1 4.7x); exported mass closed / open 1.61e-3 .. 1.64e-3 (< 1 %); mass budget
    error <= 9.3e-14 (conservation: 1e-9)."""
    strains = {}
    for system in ("open", "closed"):
        s = CompactionSettings(temperature=573.15, stress=10e6, system=system, exchange_rate=1e-2, **FAST)
        res = compact(_sim(pack36), s)
        assert perturbation.measure(f"budget_rel_error_{system}", res.budget_rel_error) <= 1e-9
        strains[system] = res
    assert perturbation.measure("strain_closed/open", strains["closed"].strain_vol / strains["open"].strain_vol) < 1
    # closed: no flushing, only the fluid the shrinking pore space expels (drained) leaves
    assert perturbation.measure("export_closed/open", strains["closed"].mass_exported
                                / strains["open"].mass_exported) < 0.01


@pytest.mark.trajectory
def test_regular_packing_reproduces_two_grain_model(perturbation, tmp_path):
    """2-D square lattice of equal disks, frictionless, isotropic servo (tributary = current
    spacing, walls as mirror planes) against run_twograin: porosity vs time within 2 %.

    A regular lattice is no chaotic path: over 5 variants (1e-12 jitter, p0-p4) the largest
    deviation from the two-grain model is 1.8934e-3 .. 1.8935e-3 and the final porosity ratio
    0.711045 .. 0.711046. 2 % is the model-agreement claim (docs/compaction.md)."""
    n, r, E, T, sig = 4, 50e-6, 1e10, 423.15, 25e6
    L = 2 * r
    xs = (np.arange(n) + 0.5) * L
    X, Y = np.meshgrid(xs, xs)
    sim = Simulation((perturbation.jitter(np.c_[X.ravel(), Y.ravel()]), np.full(n * n, r)),
                     Walls.box([0, 0], [n * L, n * L]),
                     Material(friction=0.0, E_c=E), contact_state=("chemistry",))
    s = CompactionSettings(temperature=T, stress=sig, growth_mode="eq17", frac_overlap=0.02, frac_stress=0.02,
                           stress_tol=1e-3, t_end=3.15e10)
    tb = _log(tmp_path, "lattice")
    res = compact(sim, s, params=P, runlog=tb)
    assert res.stop_reason == "arrested"
    u0 = 2 * r * sig / (E + sig)     # elastic overlap of the loaded lattice, F = sigma L t = k_n u0
    tg = run_twograin(2 * r, sig, T, P, t_end=res.time * 1.5, n_out=300, open_system=True, dim=2, u0=u0,
                      tributary="current")
    t, ph = _col(tb, "time_s"), _col(tb, "porosity")
    assert perturbation.measure("initial_porosity_diff", abs(ph[0] - tg.porosity[0])) < 1e-6
    m = t > 0
    ref = np.interp(np.log(t[m]), np.log(tg.t[1:]), tg.porosity[1:])
    assert perturbation.measure("max_rel_dev", np.max(np.abs(ph[m] - ref) / ref)) < 0.02
    assert perturbation.measure("final/initial", ph[-1] / ph[0]) < 0.8       # it really compacted


@pytest.mark.trajectory
def test_restart_from_checkpoint_is_bit_identical(pack36, tmp_path):
    s = CompactionSettings(temperature=573.15, stress=10e6, t_end=2e8, stage_times=(3e6,), **FAST)
    ref_sim = _sim(pack36)
    ref_tb = _log(tmp_path, "ref")
    ref = compact(ref_sim, s, runlog=ref_tb)
    assert ref.n_chem_steps > 40

    ck = tmp_path / "run.ckpt.npz"
    tb = _log(tmp_path, "cut")
    with pytest.raises(Crash):
        compact(_sim(pack36), s, runlog=tb, checkpoint=ck, checkpoint_every=10, progress=crash_at(37))
    _sim_ck, state = resume_simulation(ck)
    assert state["step"] == 30
    tb2 = Table(tmp_path / "cut.csv", RUNLOG_COLUMNS)
    sim2 = _sim(pack36)     # overwritten in place by the checkpoint
    res = compact(sim2, s, runlog=tb2, checkpoint=ck, checkpoint_every=10)
    assert res.resumed_from_step == 30
    assert (tmp_path / "cut.csv").read_text() == (tmp_path / "ref.csv").read_text()
    for a, b in ((sim2.positions, ref_sim.positions), (sim2.radii, ref_sim.radii),
                 (sim2.pairs.u_ch, ref_sim.pairs.u_ch), (sim2.pairs.state, ref_sim.pairs.state),
                 (sim2.walls.pos, ref_sim.walls.pos)):
        assert np.array_equal(a, b)
    for f in ("time", "n_chem_steps", "porosity_final", "budget_rel_error", "mass_dissolved"):
        assert getattr(res, f) == getattr(ref, f)
    # different physics cannot resume from this checkpoint
    with pytest.raises(InputError, match="different settings"):
        compact(None, dataclasses.replace(s, temperature=500.0), checkpoint=ck)


def test_regular_packing_3d_reproduces_two_grain_model(tmp_path):
    """3-D: 2 x 2 x 2 simple cubic spheres in a box (walls as mirror planes), isotropic servo,
    against run_twograin(dim=3): porosity vs time within 2 %.

    Over 5 variants (1e-12 jitter, p0-p4) at step fractions 0.02: largest deviation 1.1708e-3 ..
    1.1710e-3, final porosity ratio 0.790729 .. 0.790737. The symmetric lattice stays symmetric under
    a jitter, so its variants carry no information (spread 2e-7): it is not rerun by --perturb. At the
    step fractions 0.05 used now (5 s instead of 16 s) the largest deviation is 2.81e-3 (bound 2e-2)."""
    n, r, E, T, sig = 2, 50e-6, 1e10, 423.15, 8e6
    L = 2 * r
    xs = (np.arange(n) + 0.5) * L
    X, Y, Z = np.meshgrid(xs, xs, xs)
    sim = Simulation((np.c_[X.ravel(), Y.ravel(), Z.ravel()], np.full(n ** 3, r)),
                     Walls.box([0, 0, 0], [n * L] * 3), Material(friction=0.0, E_c=E), contact_state=("chemistry",))
    s = CompactionSettings(temperature=T, stress=sig, growth_mode="eq17", frac_overlap=0.05, frac_stress=0.05,
                           stress_tol=1e-3, t_end=3.15e11)
    tb = _log(tmp_path, "lattice3")
    res = compact(sim, s, params=P, runlog=tb)
    assert res.stop_reason == "arrested" and res.budget_rel_error <= 1e-9
    u0 = 0.0   # elastic overlap: sigma L^2 = k_n u0, k_n = E pi r / 2, L = 2r - u0
    for _ in range(50):
        u0 = sig * (2 * r - u0) ** 2 / (E * np.pi * r / 2)
    tg = run_twograin(2 * r, sig, T, P, t_end=res.time * 1.5, n_out=300, open_system=True, dim=3, u0=u0,
                      tributary="current")
    t, ph = _col(tb, "time_s"), _col(tb, "porosity")
    m = t > 0
    ref = np.interp(np.log(t[m]), np.log(tg.t[1:]), tg.porosity[1:])
    assert np.max(np.abs(ph[m] - ref) / ref) < 0.02
    assert ph[-1] / ph[0] < 0.85


def test_creep_limiter_caps_each_increment():
    """The constant-force limiter (Fig. 2 step 3): over a long step a contact creeps at most
    min(the increment that takes σ_a to σ_c at constant force, max(frac_overlap, 1/2) × its elastic
    overlap); over a short step it creeps U̇Δt."""
    from dem import chemistry as ch
    from dem.compaction.timestep import limited_rate

    P, T = load_params(), 573.15
    r = np.full(3, 1e-4)
    d = 2 * r - np.array([1e-7, 1e-6, 4e-6])                 # total overlaps
    law = ch.contact_law(P, T, np.array([0.1, 0.041, 0.123]), r, r, d, 3)   # ~48, 2, 1.5 sigma_c
    assert np.all(law.sigma_a > law.sigma_c)
    elastic = np.array([1e-7, 4e-8, 2e-8])                   # fresh, mature, mature
    to_sc = np.log(law.sigma_a / law.sigma_c) / law.dlnA_ddelta
    for fo in (0.3, 1.0, 2.0):
        cap = np.minimum(max(fo, 0.5) * elastic, to_sc)
        long_ = limited_rate(law, elastic, 1e12, fo) * 1e12
        np.testing.assert_allclose(long_, cap, rtol=1e-9)
        short = limited_rate(law, elastic, 1e-3, fo) * 1e-3
        np.testing.assert_allclose(short, law.U_dot_kinetic * 1e-3, rtol=1e-6)
    assert limited_rate(law, elastic, 1e12, 1.0)[0] * 1e12 > 1.9 * limited_rate(law, elastic, 1e12, 0.3)[0] * 1e12


def test_fast_transients_do_not_set_the_time_step():
    """transient_fraction: a contact whose creep time δ_e/U̇ is below transient_fraction × t (a fresh
    3-D contact at σ_a ≈ E_c/2 with a tiny elastic overlap) is left to the limiter; Δt then comes
    from the slow, mature contact. Without it the fresh contact sets a far smaller Δt."""
    from dem import chemistry as ch
    from dem.compaction.timestep import time_step

    P, T = load_params(), 573.15
    r = np.full(2, 1e-4)
    d = 2 * r - np.array([1e-9, 2e-6])                      # fresh (elastic = total), mature
    law = ch.contact_law(P, T, np.array([2e-3, 0.08]), r, r, d, 3)
    assert law.sigma_a[0] > 40 * law.sigma_c > law.sigma_a[1] > law.sigma_c
    elastic = np.array([1e-9, 4e-8])
    F = np.array([2e-3, 0.08])
    tau = elastic / law.U_dot_kinetic                      # creep times: fresh << mature
    assert tau[0] < 1e-3 * tau[1]
    base = {"temperature": T, "stress": 1e7, "frac_overlap": 1.0, "frac_stress": 0.05, "dt_resolve_fraction": 1.0}
    t = 1e4 * np.sqrt(tau[0] * tau[1])                       # fresh is fast (tau < 1e-4 t), mature is not
    plain = time_step(law, elastic, F, CompactionSettings(**base), t)
    lumped = time_step(law, elastic, F, CompactionSettings(**base, transient_fraction=1e-4), t)
    assert plain <= tau[0] * 1.0001
    assert lumped > 100 * plain
    only_mature = ch.chemical_time_step(law, elastic, U_dot=np.array([0.0, law.U_dot_kinetic[1]]),
                                        frac_overlap=1.0, frac_stress=0.05)
    assert lumped == pytest.approx(only_mature)
    with pytest.raises(InputError, match=r"transient_fraction 1.5 is outside \[0, 1\)"):
        compact(None, CompactionSettings(**base, transient_fraction=1.5))
