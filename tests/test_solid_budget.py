"""The solid volume the porosity sees follows the chemistry. In every chemical step of
dem.compaction the grains grow at fixed centres by what precipitated, and every contact closes by
the chemical overlap whose lens removes what dissolved. Checked step by step from outside the
driver: the engine calls are intercepted, and the union / lens volumes are recomputed with
chemcompact_core.geometry. Also: old checkpoints (growth_mode 'sphere', no growth diagnostics) load."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from chemcompact_core import geometry as geo
from chemcompact_core.errors import InputError
from chemcompact.results import RUNLOG_COLUMNS, Table
from dem.compaction import CompactionSettings, compact, resume_simulation
from dem.compaction.state import SCALAR_FIELDS
from dem.packing import generate_pack
from dem.psd import distribution_from_diameters
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls

RHO = 2650.0
FAST = {"frac_overlap": 0.1, "frac_stress": 0.05, "relax_tol": 1e-3}


def _sim(dim, n, seed, porosity):
    dist = distribution_from_diameters("linear", d_lo=150e-6, d_hi=300e-6)
    pk = generate_pack(dist, porosity, dim=dim, n=n, seed=seed)
    return Simulation((pk.centers, pk.radii), Walls.box(pk.lo, pk.hi), Material(friction=0.5), contact_state=("chemistry",))


class _Spy:
    """Records, per chemical step, the state at the creep call (centres, radii before growth,
    contacts, Δu_ch of pairs and walls) and the radii after growth."""

    def __init__(self, sim):
        self.sim, self.steps, self._wall = sim, [], None
        add_u, add_w, set_r = sim.add_u_ch, sim.add_wall_u_ch, sim.set_radii

        def add_wall_u_ch(du, index=None, **kw):
            wc = sim.wall_contacts
            rows = np.searchsorted(wc["index"], index)
            self._wall = (wc["particle"][rows], sim.radii[wc["particle"][rows]] - wc["overlap"][rows],
                          np.asarray(du, float).copy())
            add_w(du, index, **kw)

        def add_u_ch(du, index=None, **kw):
            c = sim.contacts
            lo, hi = sim.box()
            wall = self._wall if self._wall is not None else (np.zeros(0, int), np.zeros(0), np.zeros(0))
            self.steps.append({"x": sim.positions.copy(), "r0": sim.radii.copy(), "r1": sim.radii.copy(),
                               "i": c.i.copy(), "j": c.j.copy(), "d": sim.radii[c.i] + sim.radii[c.j] - c.overlap,
                               "du": np.asarray(du, float).copy(), "wall": wall, "lo": lo.copy(), "hi": hi.copy()})
            self._wall = None
            add_u(du, index, **kw)

        def set_radii(r, compensate=True):
            self.steps[-1]["r1"] = np.asarray(r, float).copy()
            set_r(r, compensate)

        sim.add_u_ch, sim.add_wall_u_ch, sim.set_radii = add_u_ch, add_wall_u_ch, set_radii


def _cap(r, h, dim):
    """Part of a disk (× 1 m) or sphere beyond a plane at depth h."""
    h = np.clip(h, 0.0, 2 * r)
    if dim == 3:
        return math.pi * h * h * (3 * r - h) / 3
    return r * r * np.arccos((r - h) / r) - (r - h) * np.sqrt(np.maximum(2 * r * h - h * h, 0.0))


def _lens(a, b, d, dim):
    return geo.lens_volume(a, b, d) if dim == 3 else geo.lens_area(a, b, d)


def _union(sim, x, r, lo, hi):
    if sim.dim == 2:
        return sim.mat.thickness * geo.disk_union_area_in_rect(x, r, lo, hi)
    return geo.sphere_union_volume_in_box(x, r, lo, hi, rel_tol=1e-12, breakpoints="events")[0]


def _budget(sim, spy, tb, last=None):
    """Per step: (union gain of the growth, ρ-free precipitated volume, lens volume of the creep,
    dissolved volume, solid volume)."""
    dim, t = sim.dim, sim.mat.thickness
    prec = np.diff([float(rw["mass_precipitated_kg"]) for rw in tb.rows]) / RHO
    diss = np.diff([float(rw["mass_dissolved_kg"]) for rw in tb.rows]) / RHO
    out = []
    for k, s in enumerate(spy.steps):
        if last is not None and k < len(spy.steps) - last:
            continue
        r0, r1 = s["r0"], s["r1"]
        u0 = _union(sim, s["x"], r0, s["lo"], s["hi"])
        grow = _union(sim, s["x"], r1, s["lo"], s["hi"]) - u0 if np.any(r1 != r0) else 0.0
        i, j, d = s["i"], s["j"], s["d"]
        creep = float(np.sum(_lens(r1[i], r1[j], d - s["du"], dim) - _lens(r1[i], r1[j], d, dim)))
        p, xw, duw = s["wall"]
        creep += float(np.sum(_cap(r1[p], r1[p] - xw + duw, dim) - _cap(r1[p], r1[p] - xw, dim)))
        if dim == 2:
            creep *= t
        out.append((grow, prec[k], creep, diss[k], u0))
    return np.array(out)


@pytest.fixture(scope="module")
def run2d(tmp_path_factory):
    sim = _sim(2, 36, 3, 0.2)
    spy = _Spy(sim)
    tb = Table(tmp_path_factory.mktemp("b2") / "log.csv", RUNLOG_COLUMNS)
    s = CompactionSettings(temperature=573.15, stress=10e6, t_end=3e8, max_chem_steps=120, **FAST)
    res = compact(sim, s, runlog=tb)
    return sim, spy, tb, res


def test_every_chemical_step_changes_the_exact_2d_union_by_the_mass_budget(run2d):
    """2-D, default growth ('union'), 120 steps at 300 °C (deposit per step 3e-6 to 2e-5 of the
    solid). Per step: the exact union area gains the precipitated volume, and the lenses of the
    chemical overlaps hold the dissolved volume, so the seen solid changes by −(dissolved −
    precipitated)/ρ (before the elastic re-equilibration). Tolerance 1e-6 of each step's volume
    plus the union round-off 1e-14 of the solid (measured: growth ≤ 1.6e-9, creep ≤ 7e-11 of the
    step volume); the run's precipitated_solid_rel_error, the same over the run, measured 6e-11."""
    sim, spy, tb, res = run2d
    b = _budget(sim, spy, tb)
    assert len(b) == res.n_chem_steps == 120
    grow, prec, creep, diss, solid = b.T
    assert np.all(prec > 0) and np.all(diss > 0)
    floor = 1e-14 * solid
    assert np.all(np.abs(grow - prec) <= 1e-6 * prec + floor)
    assert np.all(np.abs(creep - diss) <= 1e-6 * diss + floor)
    chem = grow - creep
    assert np.all(np.abs(chem + (diss - prec)) <= 1e-6 * np.maximum(diss, prec) + 2 * floor)
    assert res.precipitated_solid_rel_error <= 1e-8 and res.growth_volume_rel_error <= 1e-6


def test_whole_grain_growth_hides_the_deposit_in_the_lenses(tmp_path):
    """growth_mode 'sphere' (the older whole-sphere growth, kept as an option): the union misses a share of every
    step's deposit (measured 4.7 % at the first step, 8.6 % at the 30th, as the overlaps grow); the
    run reports it."""
    sim = _sim(2, 36, 3, 0.2)
    spy = _Spy(sim)
    tb = Table(tmp_path / "log.csv", RUNLOG_COLUMNS)
    s = CompactionSettings(temperature=573.15, stress=10e6, t_end=3e8, max_chem_steps=30, growth_mode="sphere", **FAST)
    res = compact(sim, s, runlog=tb)
    grow, prec, *_ = _budget(sim, spy, tb).T
    missing = 1.0 - grow / prec
    assert np.all(missing > 0.03) and missing[-1] > missing[0]
    assert res.precipitated_solid_rel_error == pytest.approx(1.0 - grow.sum() / prec.sum(), rel=1e-6)


def test_3d_steps_change_the_union_to_the_pairwise_accuracy(tmp_path):
    """3-D box, 30 spheres, default growth: the driver books the growth on the pairwise volume
    (what the tracked porosity follows between exact measurements). Against the exact union
    (breakpoint quadrature, rel_tol 1e-12 of the box) over the last 3 of 60 steps, growth
    matches the precipitated volume to 1e-6 (measured ≤ 7e-10: this pack has no triple overlaps,
    the only difference between the two) and the creep lenses the dissolved volume (measured
    5e-14). The driver's own porosity is coarser: exact to porosity_rel_tol at refreshes."""
    sim = _sim(3, 30, 2, 0.4)
    spy = _Spy(sim)
    tb = Table(tmp_path / "log.csv", RUNLOG_COLUMNS)
    s = CompactionSettings(temperature=573.15, stress=10e6, t_end=3e8, max_chem_steps=60, **FAST)
    res = compact(sim, s, runlog=tb)
    grow, prec, creep, diss, _ = _budget(sim, spy, tb, last=3).T
    assert res.n_chem_steps == 60 and np.all(prec > 0)
    assert np.all(np.abs(grow - prec) <= 1e-6 * prec)
    assert np.all(np.abs(creep - diss) <= 1e-6 * diss)
    assert res.growth_volume_rel_error <= 1e-9      # on the pairwise volume itself (beyond 1e-15 of the solid)


def test_old_checkpoint_without_growth_mode_resumes_as_sphere(tmp_path):
    """A checkpoint whose settings do not record growth_mode (and whose scalars lack the growth
    diagnostics) loads, reports growth_mode 'sphere', resumes with growth_mode='sphere', and
    with the new default is refused by a one-line error that names the fix."""
    ck = tmp_path / "old.ckpt.npz"
    s_old = CompactionSettings(temperature=573.15, stress=10e6, t_end=3e8, max_chem_steps=6, growth_mode="sphere", **FAST)
    compact(_sim(2, 25, 4, 0.2), s_old, checkpoint=ck, checkpoint_every=3)
    with np.load(ck, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    key = json.loads(str(d["cc_settings"]))
    del key["growth_mode"]
    d["cc_settings"] = np.array(json.dumps(key, sort_keys=True))
    d["cc_scalars"] = d["cc_scalars"][:SCALAR_FIELDS.index("growth_err_max")]   # no growth diagnostics: an older file
    d["cc_ints"][4] = 0                              # not finished: resume it
    np.savez(ck, **d)
    _, state = resume_simulation(ck)
    assert state["settings"]["growth_mode"] == "sphere" and state["growth_err_max"] == 0.0
    with pytest.raises(InputError, match="growth_mode='sphere'") as e:
        compact(None, CompactionSettings(temperature=573.15, stress=10e6, t_end=3e8, max_chem_steps=9, **FAST),
                checkpoint=ck)
    assert "\n" not in str(e.value)
    res = compact(None, CompactionSettings(**{**s_old.__dict__, "max_chem_steps": 9}), checkpoint=ck)
    assert res.resumed_from_step == 6 and res.n_chem_steps == 9


@pytest.mark.parametrize("dim", [2, 3])
def test_growth_start_value_is_the_porosity_measure_to_the_bit(dim):
    """The growth of a chemical step starts from the solid the porosity measure of the same state
    saw (the driver measures it once): seen_solid_now gives exactly seen_solid(sim, c)(radii)
    (2-D: the exact union area × t, the porosity 1 − area/box of sample_porosity; 3-D: the
    pairwise volume), and nothing once a centre has moved."""
    from dem.compaction.sample import sample_porosity, seen_solid, seen_solid_now, tracked_porosity
    from dem.compaction.state import DriverState

    sim = _sim(dim, 30 if dim == 2 else 40, 3, 0.3 if dim == 2 else 0.45)
    s = CompactionSettings(temperature=573.15, stress=10e6, **FAST)
    st = DriverState()
    c = sim.contacts
    por, _ = tracked_porosity(sim, s, st, c, force_exact=True)
    assert seen_solid_now(sim, st) == seen_solid(sim, c)(sim.radii)
    if dim == 2:
        assert por == pytest.approx(sample_porosity(sim)[0], abs=1e-15)
    x = sim.positions.copy()
    x[0, 0] += 1e-9
    sim.set_positions(x)
    assert seen_solid_now(sim, st) is None
