"""[pack] prepare = "compact": a study's start made by the model's own creep (chemcompact.prepare,
dem.prepare). 40 grains (the smallest study pack of the tests), Gaussian 160-320 µm, 20 MPa, 300 °C."""

import math

import numpy as np
import pytest

from chemcompact_core.errors import InputError

TARGET = 0.20
# The driver is stopped after the first chemical step whose porosity is at or below the target, so the
# start lies below it by at most one step's porosity change: 4.8e-5 (seed 1, 0.22 -> 0.18, 186 steps),
# well inside this tolerance.
PHI_TOL = 1e-3


def _cfg(porosity=TARGET, stress=20.0, t_end_years=0.05, seed=1):
    from chemcompact.config import validate

    return validate({"pack": {"dim": 2, "distribution": "gaussian", "d_lo_um": 160.0, "d_hi_um": 320.0,
                              "n_grains": 40, "porosity": porosity, "seed": seed, "prepare": "compact"},
                     "mechanics": {"stiffness": "linear"},
                     "loading": {"stress_MPa": stress, "temperature_C": 300.0},
                     "stages": {"t_end_years": t_end_years, "n_stages": 1},
                     "permeability": {"stokes": False}, "output": {"vtk": False, "plots": False}})


def _prepare(cfg, folder):
    from chemcompact.folder import Paths
    from chemcompact.pipeline import claim_folder, load_mechanically, make_pack

    paths = Paths(folder)
    claim_folder(cfg, paths, log=lambda *a: None)
    lines = []
    pk = make_pack(cfg, paths, log=lines.append)
    sim = load_mechanically(cfg, pk, paths, log=lines.append)
    return paths, pk, sim, lines


def test_a_start_prepared_by_creep_is_at_the_target_with_nothing_booked(tmp_path):
    """The pack is generated at jamming (mean overlap 1e-3 of the smaller radius, within the generator's 5 %),
    its overlaps are elastic (nothing booked), the loaded pack creeps from its jamming porosity to the target,
    and the study's chemical run starts there: its first run-log row is at t = 0 and at the target porosity
    within PHI_TOL (below it, never above). The preparation's silica budget closes to round-off (step by step in
    the next test), and its porosity path is written next to the study."""
    from chemcompact.pack_stats import pack_stats
    from chemcompact.pipeline import run_compaction
    from chemcompact.prepare import JAMMING_OVERLAP, PREPARE_RUNLOG, read_preparation
    from chemcompact.results import read_csv
    from dem.compaction import sample_porosity
    from dem.packing import OVERLAP_RTOL

    cfg = _cfg()
    paths, pk, sim, lines = _prepare(cfg, tmp_path / "s")
    assert pk.mean_overlap == pytest.approx(JAMMING_OVERLAP, rel=OVERLAP_RTOL)
    info = read_preparation(paths.root)
    assert info["prepare"] == "compact" and info["stop_reason"] == "target"
    assert info["porosity_loaded"] > TARGET + 0.005                     # jamming is well above 0.20 at 40 grains
    assert TARGET - PHI_TOL < info["porosity"] <= TARGET
    assert info["time_s"] > 0 and info["n_chem_steps"] > 1
    assert any(line.startswith("preparation: crept from porosity") for line in lines)
    pack_line = next(line for line in lines if line.startswith("pack:"))
    assert "target" not in pack_line and f"creep prepares [pack] porosity {TARGET:.4f}" in pack_line
    assert sample_porosity(sim)[0] == pytest.approx(info["porosity"], abs=1e-12)   # the driver's state is the start
    assert np.all(sim.contacts.u_ch >= 0) and float(np.max(sim.contacts.u_ch)) > 0   # creep made the overlap
    path = read_csv(paths.root / PREPARE_RUNLOG)
    phi = np.array([float(r["porosity"]) for r in path])
    assert phi[0] == pytest.approx(info["porosity_loaded"], abs=1e-12) and phi[-1] == pytest.approx(info["porosity"])
    # silica through the preparation: dissolved = solution + precipitated + exported
    assert abs(info["budget_rel_error"]) < 1e-10
    st = pack_stats(paths.root)
    assert st["booked_overlap"] == 0.0 and st["prepare"] == 1.0
    assert st["prepare_time_s"] == info["time_s"] and st["chemical_overlap"] > 0
    # the study starts at the prepared state, at t = 0
    run_compaction(cfg, sim, paths, log=lambda *a: None)
    row0 = read_csv(paths.runlog)[0]
    assert float(row0["time_s"]) == 0.0
    assert TARGET - PHI_TOL < float(row0["porosity"]) <= TARGET + 1e-6


def test_the_preparation_conserves_silica_in_every_step():
    """The library route (dem.prepare.compact_to_porosity on an engine built by hand): in every chemical step of
    the preparation the silica in solution, precipitated and exported, less what dissolved, stays the pore
    fluid's silica at t = 0 (to 1e-10), dissolution and precipitation only grow, the porosity path is the run log's, and the
    prepared state is the one the porosity measure sees."""
    from chemcompact.adapters import (
        compaction_settings,
        material_from_config,
        study_params,
    )
    from chemcompact.prepare import generation_config
    from chemcompact.results import RUNLOG_COLUMNS
    from dem.compaction import sample_porosity
    from dem.packing import pack_from_config
    from dem.prepare import MemoryLog, compact_to_porosity

    cfg = _cfg()
    pk = pack_from_config(generation_config(cfg))
    sim = pk.to_simulation(material_from_config(cfg, pk), overlaps="elastic", contact_state=("chemistry",))
    sim.set_loading("oedometric", cfg["loading"]["stress"])
    sim.relax(tol=cfg["mechanics"]["relax_tol"], on_fail="raise")
    phi0 = sample_porosity(sim)[0]
    log = MemoryLog(RUNLOG_COLUMNS)
    p = compact_to_porosity(sim, compaction_settings(cfg, ()), TARGET, params=study_params(cfg), runlog=log)
    assert p.reached and p.porosity == pytest.approx(sample_porosity(sim)[0], abs=1e-12)
    assert TARGET - PHI_TOL < p.porosity <= TARGET
    assert p.porosity_loaded == pytest.approx(phi0, abs=1e-5)        # the driver's own loading moves it little
    assert len(log.rows) == p.n_chem_steps + 1 and [t for t, _ in p.path] == [float(r["time_s"]) for r in log.rows]
    m = {k: np.array([float(r[k]) for r in log.rows]) for k in ("mass_dissolved_kg", "mass_solution_kg",
                                                                  "mass_precipitated_kg", "mass_exported_kg")}
    assert p.mass_dissolved > 0 and np.all(np.diff(m["mass_dissolved_kg"]) >= 0)
    assert np.all(np.diff(m["mass_precipitated_kg"]) >= 0)
    # silica in the fluid, precipitated and exported, less what dissolved: the pore fluid's silica at t = 0, constant
    held = m["mass_solution_kg"] + m["mass_precipitated_kg"] + m["mass_exported_kg"] - m["mass_dissolved_kg"]
    assert held[0] == pytest.approx(m["mass_solution_kg"][0], rel=1e-12) and held[0] > 0
    assert np.max(np.abs(held - held[0])) <= 1e-10 * (held[0] + p.mass_dissolved)
    assert abs(p.budget_rel_error) < 1e-10


def test_a_target_creep_cannot_reach_is_refused_in_one_line(tmp_path):
    """Above the loaded porosity (0.24 > jamming at 40 grains: nothing to creep), below what creep reaches in
    the time allowed (100 x t_end = 3.7 days, where it takes months), and below where creep arrests at a low
    stress -- each one line naming [pack] porosity and the fix."""
    with pytest.raises(InputError) as e:
        _prepare(_cfg(porosity=0.24), tmp_path / "above")
    msg = str(e.value)
    assert "\n" not in msg and "[pack] porosity = 0.24 is above" in msg and 'prepare = "generate"' in msg
    with pytest.raises(InputError) as e:
        _prepare(_cfg(t_end_years=1e-4), tmp_path / "below")
    msg = str(e.value)
    assert "\n" not in msg and "[pack] porosity = 0.2 is below what the pack reaches by creep" in msg
    assert "give [pack] porosity above" in msg and not math.isnan(float(msg.split("above ")[-1].split(",")[0]))
    # at 1 MPa the loaded pack's contacts barely creep: it arrests 6e-4 below its loaded porosity (0.2142 -> 0.2136
    # in 124 chemical steps, seed 1; 0.2148 -> 0.2146 at 0.2 MPa, 0.2134 -> 0.2111 at 3 MPa), far above 0.20
    with pytest.raises(InputError) as e:
        _prepare(_cfg(stress=1.0), tmp_path / "arrests")
    msg = str(e.value)
    assert "\n" not in msg and "at 1 MPa, 300 °C: creep arrests" in msg and "give [pack] porosity above 0.2" in msg
