"""Implicit re-equilibration (dem.implicit): the tangent stiffness is the derivative of the contact
law, the solves reach the criterion of relax in a few iterations and the equilibrium of FIRE, a
compaction with it keeps the mass budget and restarts bit-identically."""

import numpy as np
import pytest
from test_dem_util import Crash, crash_at, servo_sim

import dem.implicit as im
from dem.compaction import CompactionSettings, compact, resume_simulation
from dem.packing import generate_pack
from dem.psd import distribution_from_diameters
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls

TOL, STOL = 1e-3, 5e-3


def _loaded(dim, seed, n_side=None, mode="isotropic", friction=0.3, E_c=1e9):
    sim = servo_sim(dim, n_side or (10 if dim == 2 else 4), stress=1e7, mode=mode, seed=seed, friction=friction, E_c=E_c)
    assert sim.relax(tol=TOL, stress_tol=STOL, max_steps=200_000, check_every=25, scheme="fire").converged
    return sim


def _generalised(sim, wdof, nd, ndp):
    return im.residual(sim, wdof, nd, ndp)


@pytest.mark.parametrize("dim", [2, 3])
def test_tangent_stiffness_is_the_derivative_of_the_contact_forces(dim):
    """A tiny random move δq (1e-6 of the mean overlap) applied through the contact law changes
    the generalised forces by −K δq: the assembly has the signs, lever arms and wall dof of the
    kernels (a sign or lever error gives an O(1) error). Tangential springs start from zero so
    that every contact sticks (a contact at the Coulomb limit has another tangent). What is left is
    the neglected geometric stiffness f_n/d ~ δ/d of k_n: measured relative error 0.8 % (2-D) and
    2.2 % (3-D) at E_c 1e9, 10 times less at E_c 1e10 (0.09 %, 0.21 %), as δ/d scales."""
    sim = _loaded(dim, 0, mode="oedometric", E_c=1e10)
    sim.pairs.us[:] = 0.0
    sim.add_u_ch(np.zeros(len(sim.contacts.i)))          # forces of the zeroed springs
    wdof, nd, ndp = im.dof_layout(sim)
    assert (wdof >= 0).sum() == 1                       # the servoed top wall is the one wall dof
    K = im.tangent_stiffness(sim, wdof, nd, 1.0)
    assert abs(K - K.T).max() <= 1e-12 * abs(K).max()   # symmetric
    q0 = _generalised(sim, wdof, nd, ndp)
    rng = np.random.default_rng(1)
    scale = 1e-6 * float(np.mean(sim.contacts.overlap))
    dq = rng.normal(size=nd) * scale
    dq.reshape(-1)[: sim.n * ndp].reshape(sim.n, ndp)[:, dim:] /= sim.radii[:, None]
    im.apply_increment(sim, dq[: sim.n * ndp].reshape(sim.n, ndp).copy(), dq[sim.n * ndp:].copy(), wdof)
    dQ = _generalised(sim, wdof, nd, ndp) - q0
    pred = -(K @ dq)
    err = np.linalg.norm(dQ - pred) / np.linalg.norm(pred)
    assert err < 1e-2, err


def _creep(sim, frac=0.05):
    c = sim.contacts
    sim.add_u_ch(frac * np.maximum(c.overlap - c.u_ch, 0.0))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_implicit_reaches_the_fire_equilibrium_in_few_iterations(seed):
    """Three creep perturbations (5 % of every elastic overlap to u_ch) of a loaded 100-disk pack,
    relaxed by "fire" and by "implicit" on the same criterion. Measured over seeds 0-4: fire 71-84
    steps per relaxation, implicit 2-63 iterations (solves + FIRE steps; per seed 0.06-0.54 of
    fire's sum); the strains of the two equilibria differ by 2.3e-5 .. 6.8e-5 (seed-to-seed spread
    of the strains 0.04). "implicit-reuse" (factors kept between the relaxations): 0.04-0.48 of
    fire's sum, 4-12 factorisations for 9-15 solves, strains within 5.7e-5 .. 1.3e-4 of fire's."""
    state = _loaded(2, seed).state_dict()
    out = {}
    for scheme in ("fire", "implicit", "implicit-reuse"):
        sim = Simulation.from_state_dict(state)
        steps = []
        for _ in range(3):
            _creep(sim)
            res = sim.relax(tol=TOL, stress_tol=STOL, max_steps=50_000, check_every=1, scheme=scheme, rearrange=False)
            assert res.converged and sim.unbalanced_ratio() < TOL and sim.stress_error() < STOL
            steps.append(res.steps)
        out[scheme] = (sim, steps)
    (sf, nf), (si, ni), (sr, nr) = out["fire"], out["implicit"], out["implicit-reuse"]
    assert sum(ni) < 0.7 * sum(nf), (ni, nf)
    assert sum(nr) < 0.7 * sum(nf), (nr, nf)
    assert sr.implicit_factorizations < sr.implicit_solves
    np.testing.assert_allclose(si.strain(), sf.strain(), atol=5e-4)
    np.testing.assert_allclose(sr.strain(), sf.strain(), atol=5e-4)


def test_a_floating_particle_stays_put_and_the_solve_is_finite():
    """A grain with no contact (a rattler: its row of K is empty) is held by the regularisation:
    it does not move, and every other dof is finite."""
    sim = _loaded(2, 0)
    x = sim.positions.copy()
    c = sim.contacts
    count = np.bincount(np.concatenate([c.i, c.j]), minlength=sim.n).astype(float)
    count[sim.wall_contacts["particle"]] = np.inf           # no wall contact
    lone = int(np.argmin(count))
    touching = np.flatnonzero((c.i == lone) | (c.j == lone))
    if touching.size:       # make it a rattler: its contacts carry no force
        du = np.zeros(len(c.i))
        du[touching] = c.overlap[touching] - c.u_ch[touching] + 1e-9
        sim.add_u_ch(du)
    _creep(sim)
    dp, dw, wdof = im.solve_increment(sim, im.factorize(sim, 1.0))
    assert np.all(np.isfinite(dp)) and np.all(np.isfinite(dw))
    assert np.abs(dp[lone, :2]).max() < 1e-12 * sim.radii[lone]
    im.apply_increment(sim, dp, dw, wdof)
    assert np.abs(sim.positions[lone] - x[lone]).max() < 1e-12 * sim.radii[lone]


def test_bonds_enter_the_stiffness():
    """An intact parallel bond (Eq. 18) adds its normal, shear and bending springs: a bonded pack's
    K is stiffer than the same pack's without bonds, on the translational and rotational dofs."""
    sim = _loaded(2, 0)
    wdof, nd, ndp = im.dof_layout(sim)
    k0 = im.tangent_stiffness(sim, wdof, nd, 1.0).diagonal()
    assert sim.bond(max_gap=0.0) > 0
    k1 = im.tangent_stiffness(sim, wdof, nd, 1.0).diagonal()
    p0 = k0[: sim.n * ndp].reshape(sim.n, ndp)
    p1 = k1[: sim.n * ndp].reshape(sim.n, ndp)
    assert np.all(p1 >= p0) and (p1[:, 2] > p0[:, 2]).any() and (p1[:, 0] > p0[:, 0]).any()


def _pack():
    dist = distribution_from_diameters("uniform", d=150e-6)
    return generate_pack(dist, 0.2, dim=2, n=36, seed=3)


def _sim(pk):
    return Simulation((pk.centers, pk.radii), Walls.box(pk.lo, pk.hi), Material(friction=0.5),
                      contact_state=("chemistry",))


@pytest.mark.parametrize("scheme", ["implicit", "implicit-reuse"])
def test_compaction_keeps_the_mass_budget_and_restarts_bit_identically(tmp_path, scheme):
    """A 36-grain compaction re-equilibrated by "implicit" or "implicit-reuse": mass budget error
    <= 1e-12, and a run killed at step 37 and resumed from its step-30 checkpoint ends
    bit-identically to the uninterrupted one ("implicit" keeps no state between relaxations;
    "implicit-reuse" keeps LU factors, not checkpointed, and factorises anew after every
    checkpoint step, the uninterrupted run at the same checkpoint interval included). With kept
    factors fewer factorisations than solves are made."""
    pk = _pack()
    s = CompactionSettings(temperature=573.15, stress=10e6, t_end=2e8, frac_overlap=0.1, frac_stress=0.05,
                           relax_tol=1e-3, relax_scheme=scheme)
    ref_sim = _sim(pk)
    ref = compact(ref_sim, s, checkpoint_every=10)
    assert ref.n_chem_steps > 40 and ref.budget_rel_error <= 1e-12
    if scheme == "implicit-reuse":
        assert ref_sim.implicit_factorizations < ref_sim.implicit_solves
    ck = tmp_path / "run.ckpt.npz"
    with pytest.raises(Crash):
        compact(_sim(pk), s, checkpoint=ck, checkpoint_every=10, progress=crash_at(37))
    _, state = resume_simulation(ck)
    assert state["step"] == 30
    sim2 = _sim(pk)
    res = compact(sim2, s, checkpoint=ck, checkpoint_every=10)
    assert res.resumed_from_step == 30
    for a, b in ((sim2.positions, ref_sim.positions), (sim2.radii, ref_sim.radii),
                 (sim2.pairs.u_ch, ref_sim.pairs.u_ch), (sim2.walls.pos, ref_sim.walls.pos)):
        assert np.array_equal(a, b)
    for f in ("time", "n_chem_steps", "porosity_final", "budget_rel_error"):
        assert getattr(res, f) == getattr(ref, f)
