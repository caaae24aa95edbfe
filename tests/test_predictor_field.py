"""The displacement-field predictor of the compaction driver (CompactionSettings.predictor "field",
dem.compaction.step.predict_field): the move it makes (grains and servoed walls by the last step's
field scaled by Δt/Δt_prev, the 1 % cap), that the move goes through the contact law (tangential
springs advance), the option values, and a checkpointed run that resumes bit-identically."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_dem_util import Crash, crash_at

from chemcompact.results import RUNLOG_COLUMNS, Table
from chemcompact_core.errors import InputError
from dem.compaction import CompactionSettings, check_settings, compact
from dem.compaction.restart import load_checkpoint
from dem.compaction.settings import predictor_mode
from dem.compaction.state import DriverState
from dem.compaction.step import FIELD_STRAIN_CAP, field_ready, predict_field
from dem.packing import generate_pack
from dem.psd import distribution_from_diameters
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls

FAST = {"frac_overlap": 0.1, "frac_stress": 0.05, "relax_tol": 1e-3}


@pytest.fixture(scope="module")
def pack36():
    return generate_pack(distribution_from_diameters("uniform", d=150e-6), 0.2, dim=2, n=36, seed=3)


def _sim(pk):
    return Simulation((pk.centers, pk.radii), Walls.box(pk.lo, pk.hi), Material(friction=0.5),
                      contact_state=("chemistry",))


@pytest.fixture()
def loaded(pack36):
    """36 disks loaded oedometrically to 10 MPa (top wall servoed, the others fixed) and relaxed."""
    sim = _sim(pack36)
    sim.set_loading("oedometric", 10e6)
    assert sim.relax(tol=1e-4, stress_tol=5e-3, max_steps=200_000, on_fail="return").converged
    return sim


def _state(sim, scale: float, seed: int = 0) -> DriverState:
    rng = np.random.default_rng(seed)
    st = DriverState()
    st.dt_prev = 1.0
    st.u_field = rng.uniform(-1.0, 1.0, (sim.n, sim.dim)) * scale
    st.u_field_walls = rng.uniform(-1.0, 1.0, sim.walls.n) * scale
    return st


def test_predictor_option_values():
    """The default is "field"; True is "affine" and False is "none" (so a checkpoint key of True or False
    keeps its meaning); an unknown name is a one-line InputError."""
    base = {"temperature": 573.15, "stress": 10e6}
    for value, mode in ((True, "affine"), ("affine", "affine"), ("field", "field"), (False, "none"), ("none", "none")):
        s = CompactionSettings(**base, predictor=value)
        check_settings(s)
        assert predictor_mode(s) == mode
    assert predictor_mode(CompactionSettings(**base)) == "field"
    assert CompactionSettings(**base, predictor="affine").physics_key()["predictor"] is True
    assert CompactionSettings(**base, predictor="none").physics_key()["predictor"] is False
    assert CompactionSettings(**base, predictor="field").physics_key()["predictor"] == "field"
    with pytest.raises(InputError, match="predictor 'linear' is unknown"):
        check_settings(CompactionSettings(**base, predictor="linear"))


def test_field_moves_grains_and_servoed_walls_by_the_scaled_field(loaded):
    """Each grain moves by exactly Δt/Δt_prev × its recorded move, the servoed top wall by its own,
    the fixed walls not at all; velocities are zero afterwards. The move is a contact pass, so a
    sticking contact's tangential spring grows by the tangential relative displacement of the
    move (to 1e-3: the spring is also turned into the new tangent plane)."""
    sim = loaded
    P = sim.pairs
    mech = P.delta - P.u_ch
    d_el = float(np.mean(mech[(P.delta > 0) & (mech > 0)]))
    st = _state(sim, 0.1 * d_el)
    x0, w0 = sim.positions.copy(), sim.walls.pos.copy()
    i, j, us0 = P.i.copy(), P.j.copy(), P.us.copy()
    assert predict_field(sim, st, 2.0)
    assert np.allclose(sim.positions - x0, 2.0 * st.u_field, rtol=0, atol=1e-12 * d_el)
    servo = np.isfinite(sim.walls.target)
    assert servo.sum() == 1
    assert np.allclose((sim.walls.pos - w0)[servo], 2.0 * st.u_field_walls[servo], rtol=0, atol=1e-12 * d_el)
    assert np.array_equal(sim.walls.pos[~servo], w0[~servo])
    assert not np.any(sim.velocities)
    # tangential springs: same pair rows (the move is far below the Verlet skin: no rebuild)
    P = sim.pairs
    assert np.array_equal(P.i, i) and np.array_equal(P.j, j)
    n = x0[j] - x0[i]
    n /= np.linalg.norm(n, axis=1)[:, None]
    rel = 2.0 * (st.u_field[j] - st.u_field[i])
    tang = np.linalg.norm(rel - np.sum(rel * n, axis=1)[:, None] * n, axis=1)
    grown = np.linalg.norm(P.us - us0, axis=1)
    kn = P.fn / np.maximum(P.delta - P.u_ch, 1e-300)
    stick = (P.delta > 0) & (P.fn > 0) & (np.linalg.norm(P.us, axis=1) * kn / sim.mat.kappa < 0.5 * sim.mat.friction * P.fn)
    assert stick.sum() >= 20
    assert np.allclose(grown[stick], tang[stick], rtol=1e-3, atol=1e-6 * d_el)
    assert float(np.min(tang[stick])) > 0


def test_field_move_is_capped_at_one_percent_of_the_sample(loaded):
    """A field that would move a grain or wall by more than FIELD_STRAIN_CAP of the smallest extent
    is scaled down as a whole, to that move exactly; a field of other grains is not used."""
    sim = loaded
    lo, hi = sim.walls.bounds()
    cap = FIELD_STRAIN_CAP * float(np.min(hi - lo))
    st = _state(sim, 1e-9, seed=1)
    st.u_field[7] = [0.5 * cap, 0.0]      # grain 7 would move by 50 × the cap at Δt/Δt_prev = 100
    x0 = sim.positions.copy()
    assert predict_field(sim, st, 100.0)
    move = np.linalg.norm(sim.positions - x0, axis=1)
    assert math.isclose(float(move.max()), cap, rel_tol=1e-9) and int(np.argmax(move)) == 7
    assert np.allclose(sim.positions - x0, st.u_field * (100.0 / 50.0), rtol=0, atol=1e-9 * cap)
    other = _state(sim, 1e-9)
    other.u_field = other.u_field[:-1]
    assert not field_ready(sim, other) and not predict_field(sim, other, 1.0)
    assert not field_ready(sim, DriverState())


def test_field_run_resumes_bit_identically(pack36, tmp_path):
    """A run with the field predictor, killed at step 37 and resumed from its step-30 checkpoint,
    repeats the uninterrupted run bit for bit (run log text, positions, radii, u_ch, walls); the
    checkpoint holds the field of every grain and wall; the mass budget closes (≤ 1e-12)."""
    s = CompactionSettings(temperature=573.15, stress=10e6, t_end=2e8, stage_times=(3e6,), predictor="field", **FAST)
    ref_sim = _sim(pack36)
    ref_tb = Table(tmp_path / "ref.csv", RUNLOG_COLUMNS)
    ref = compact(ref_sim, s, runlog=ref_tb)
    assert ref.n_chem_steps > 40
    assert ref.budget_rel_error <= 1e-12
    ck = tmp_path / "run.ckpt.npz"
    with pytest.raises(Crash):
        compact(_sim(pack36), s, runlog=Table(tmp_path / "cut.csv", RUNLOG_COLUMNS), checkpoint=ck,
                checkpoint_every=10, progress=crash_at(37))
    sim_ck, st_ck, _ = load_checkpoint(ck)
    assert st_ck.step == 30 and st_ck.u_field.shape == (36, 2) and st_ck.u_field_walls.shape == (4,)
    assert np.any(st_ck.u_field) and field_ready(sim_ck, st_ck)
    sim2 = _sim(pack36)
    res = compact(sim2, s, runlog=Table(tmp_path / "cut.csv", RUNLOG_COLUMNS), checkpoint=ck, checkpoint_every=10)
    assert res.resumed_from_step == 30
    assert (tmp_path / "cut.csv").read_text() == (tmp_path / "ref.csv").read_text()
    for a, b in ((sim2.positions, ref_sim.positions), (sim2.radii, ref_sim.radii),
                 (sim2.pairs.u_ch, ref_sim.pairs.u_ch), (sim2.walls.pos, ref_sim.walls.pos)):
        assert np.array_equal(a, b)
    assert res.time == ref.time and res.porosity_final == ref.porosity_final
