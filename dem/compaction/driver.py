"""The compaction driver: loads the sample mechanically, then alternates chemical steps and
mechanical re-equilibration until t_end, arrest or a saturated pore fluid (docs/compaction.md).

Per chemical step: the contact law at the relaxed state (:mod:`dem.compaction.evaluate`), Δt
(:mod:`dem.compaction.timestep`), concentrations, growth and creep (:mod:`dem.compaction.step`),
re-equilibration by the engine with the servo holding the stress, and the pore fluid after it
(:mod:`dem.compaction.reservoir`). Stages, run-log rows, checkpoints and progress are reported here.
"""

from __future__ import annotations

import json
import math
import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from chemcompact_core.errors import ConvergenceError, InputError, require
from dem.compaction.evaluate import ContactSnapshot, evaluate
from dem.compaction.reservoir import initialise, reconcile
from dem.compaction.restart import (
    has_checkpoint,
    read_latest_checkpoint,
    save_checkpoint,
)
from dem.compaction.result import ChemView, CompactionResult
from dem.compaction.sample import sample_porosity, strains
from dem.compaction.settings import (
    COL_CEMENT,
    DEFAULT_EXCHANGE_RATE,
    GROWTH_CAP,
    N_STATE,
    CompactionSettings,
    predictor_mode,
    relax_scheme,
    resolve_params,
    validate_settings,
)
from dem.compaction.state import DriverState, WallClock
from dem.compaction.step import (
    chem_step,
    field_ready,
    install_cement_bonds,
    predict,
    predict_field,
    record_field,
)
from dem.compaction.timestep import time_step
from dem.simulation import Simulation
from dem.walls import area_tables, wall_area

__all__ = ["compact"]


@dataclass
class _Run:
    """What one call of :func:`compact` runs with (fixed for the run)."""

    sim: object
    P: object
    s: CompactionSettings
    stages: tuple
    q: float                 # 1/s, open-system exchange rate (0: closed)
    cin: float | None        # kg/m³, inflow concentration (None: C_eq^h)
    runlog: object
    on_stage: object
    ckpt: Path | None
    every: int
    progress: object


def compact(sim, settings: CompactionSettings, *, params=None, runlog=None, on_stage=None, checkpoint=None,
            checkpoint_every: int = 50, progress=None) -> CompactionResult:
    """Run chemical compaction of ``sim`` under ``settings`` until t_end or arrest.

    sim: a dem.simulation.Simulation (box or cylinder walls); with an existing ``checkpoint``
    file the run resumes from it instead (``sim`` is overwritten in place, or may be None).
    params: dem.params.QuartzParams or None (defaults); settings.params_overrides apply on top.
    runlog: a chemcompact.results.Table with RUNLOG_COLUMNS; one row at t = 0, then one per step.
    on_stage(stage_index, time, sim, chem): stage 0 at t = 0 (after mechanical loading), k at
    stage_times[k-1] (hit exactly; stages after an arrest are reported with the arrested state at
    their times), and len(stage_times) + 1 at the end. progress(dict) after every step.
    """
    wall0 = _time.perf_counter()
    s = settings
    P = resolve_params(params, s.params_overrides)
    validate_settings(s, P)
    require(isinstance(checkpoint_every, (int, np.integer)) and checkpoint_every >= 1,
            f"checkpoint_every {checkpoint_every!r} is invalid: give an integer >= 1")
    ckpt = Path(checkpoint) if checkpoint is not None else None
    q = 0.0 if s.system == "closed" else (DEFAULT_EXCHANGE_RATE if s.exchange_rate is None else float(s.exchange_rate))
    resumed = -1
    clock = WallClock()
    if ckpt is not None and has_checkpoint(ckpt):
        with clock.part("io"):
            sim, st = _resume(sim, s, ckpt, runlog)
        resumed = st.step
    else:
        with clock.part("mechanics"):
            st = _load(sim, P, s)
    st.clock = clock
    require(sim.n_state >= N_STATE, f"the simulation has {sim.n_state} contact-state columns: "
            f"build it with contact_state=(\"chemistry\",) (or n_contact_state >= {N_STATE})")
    run = _Run(sim=sim, P=P, s=s, stages=tuple(float(x) for x in s.stage_times), q=q, cin=s.C_inflow,
               runlog=runlog, on_stage=on_stage, ckpt=ckpt, every=checkpoint_every, progress=progress)
    with clock.part("chemistry"):
        snap = evaluate(sim, P, s, st)
    if resumed < 0:
        with clock.part("io"):
            _report_start(run, st, snap)
    snap = _chemical_steps(run, st, snap)
    with clock.part("io"):
        if not st.finished:
            _finish(run, st, snap)
        if runlog is not None:
            runlog.flush()
    return _result(run, st, snap, resumed, wall0)


def _resume(sim, s: CompactionSettings, ckpt: Path, runlog):
    """(sim, state) of the checkpoint ``ckpt``, refused unless it was written with the physics of
    ``s``; ``sim`` (if given) is restored in place (:meth:`Simulation.restore`); the run log is cut
    to the steps the checkpoint covers. A damaged newest file gives way to the previous one
    (:func:`read_latest_checkpoint`), and is removed so that the next save keeps that one."""
    state, st, key, used = read_latest_checkpoint(ckpt)
    if used != ckpt and ckpt.exists():
        ckpt.unlink()
    want = json.loads(json.dumps(s.physics_key(), sort_keys=True, default=str))
    bad = sorted(k for k in want if want[k] != key.get(k))
    if "growth_mode" in bad:
        raise InputError(f"checkpoint {ckpt} was written with growth_mode {key['growth_mode']!r} (the default "
                         f"is 'union'): pass growth_mode={key['growth_mode']!r} "
                         "to resume it, or delete the checkpoint")
    require(not bad, f"checkpoint {ckpt} was written with different settings ({', '.join(bad)}): "
            "pass the same settings or delete the checkpoint")
    if sim is None:
        sim = Simulation.from_state_dict(state)
    else:
        sim.restore(state)
    if runlog is not None:
        runlog.truncate(st.step + 1)
    return sim, st


def _load(sim, P, s: CompactionSettings) -> DriverState:
    """Mechanical loading to the applied stress (servo; then the top-particle force if asked), the
    strain reference, and the initial films and pore at C_eq^h."""
    require(isinstance(sim, Simulation), f"sim is a {type(sim).__name__}: give a dem.simulation.Simulation")
    _ensure_state_columns(sim)
    if s.cementation:
        sim.add_contact_state_columns(max(sim.n_state, COL_CEMENT + 1))
    mode = s.loading
    if mode == "auto":
        mode = "oedometric" if sim.walls.geometry == "cylinder" else "isotropic"
    sim.set_loading(mode, float(s.stress))
    res = sim.relax(tol=s.relax_tol, stress_tol=s.stress_tol, max_steps=max(int(s.max_relax_steps), 1000),
                    on_fail="return", scheme=s.relax_scheme)
    if not res.converged:
        raise ConvergenceError(f"mechanical loading to {s.stress:g} Pa did not equilibrate: {res.message}")
    if s.load_by == "top-particles":
        _load_top_particles(sim, s, mode)
    sim.set_strain_reference()
    st = DriverState()
    initialise(sim, P, s, st)
    st.mech_total = 0
    return st


def _report_start(run: _Run, st: DriverState, snap: ContactSnapshot) -> None:
    """Run-log row, stage 0 and the first checkpoint of a fresh run (t = 0, after loading)."""
    sim = run.sim
    if run.runlog is not None:
        run.runlog.rows = []
        _log(run.runlog, _row(sim, st, snap, 0.0, 0, 0.0), True)
    if run.on_stage is not None:
        run.on_stage(0, 0.0, sim, _view(sim, snap, st, 0.0))
    if run.ckpt is not None:
        save_checkpoint(run.ckpt, sim, st, run.s)


def _chemical_steps(run: _Run, st: DriverState, snap: ContactSnapshot) -> ContactSnapshot:
    """Chemical steps until arrest, a saturated pore fluid, t_end or max_chem_steps; returns the
    contacts at the last state."""
    sim, P, s = run.sim, run.P, run.s
    part = st.clock.part
    n_fail_run = 0
    while not st.finished:
        if snap.n_over == 0:
            st.arrested = 1
            break
        if st.saturated:
            break
        if st.time >= s.t_end or st.step >= s.max_chem_steps:
            break
        with part("chemistry"):
            dt, dt_nat, target, hit = _step_size(run, st, snap)
            _, r_new = chem_step(sim, P, s, st, snap, dt, run.q, run.cin)
        with part("mechanics"):
            res, n_fail_run = _re_equilibrate(run, st, dt, r_new, n_fail_run)
        st.time = target if hit else st.time + dt
        st.dt_prev = dt
        st.dt_nat = dt_nat
        st.step += 1
        with part("geometry"):
            now = reconcile(sim, P, s, st)
        with part("chemistry"):
            snap = evaluate(sim, P, s, st, now)
        with part("io"):
            _report_step(run, st, snap, dt, res.steps)
    return snap


def _step_size(run: _Run, st: DriverState, snap: ContactSnapshot):
    """(Δt, Δt before clipping, target time, hit) of the next step (Fig. 2): overlap and stress
    fractions, the growth cap, and the next stage time or t_end, hit exactly without a sliver."""
    s, stages = run.s, run.stages
    if s.fixed_dt > 0:
        dt = float(s.fixed_dt)    # the paper's fixed explicit step (still clipped to stage times and t_end)
    else:
        dt = time_step(snap.law, snap.elastic, snap.F, s, st.time)
        if math.isfinite(st.dt_nat):
            dt = min(dt, GROWTH_CAP * st.dt_nat)
    dt_nat = dt
    target = s.t_end
    if st.next_stage < len(stages):
        target = min(target, stages[st.next_stage])
    left = target - st.time
    hit = dt >= left * (1.0 - 1e-12)
    if hit:
        dt = left
    elif dt < left < 2.0 * dt:
        dt = 0.5 * left      # no sliver step before the target
    require(dt > 0 and math.isfinite(dt), f"chemical time step {dt!r} s is not positive at t = {st.time:g} s",
            ConvergenceError)
    return dt, dt_nat, target, hit


def _re_equilibrate(run: _Run, st: DriverState, dt: float, r_new, n_fail_run: int):
    """Predictor, new radii (with overlap compensation) and the mechanical relaxation under the
    servo after a chemical step; 20 failures in a row stop the run. Returns (relax result, failures
    in a row)."""
    sim, s = run.sim, run.s
    e_before = sim.strain()
    mode = predictor_mode(s)
    field = mode == "field" and field_ready(sim, st)     # else affine: first step, another particle set
    x0, w0 = sim.positions.copy(), sim.walls.pos.copy()
    moved = predict(sim, st, dt) if mode == "affine" or (mode == "field" and not field) else False
    if r_new is not None:
        sim.set_radii(r_new, compensate=True)   # compensation uses the stored (pre-move) overlaps
    elif moved:
        sim.set_positions(sim.positions.copy())
    if field:
        predict_field(sim, st, dt)              # through the contact law, after the radii
    res = sim.relax(tol=s.relax_tol, stress_tol=s.stress_tol, max_steps=int(s.max_relax_steps), on_fail="return",
                    rearrange=False, **relax_scheme(s, fresh=st.step % run.every == 0))   # no overload mid-run
    if not res.converged:
        st.relax_failures += 1
        n_fail_run += 1
        if n_fail_run >= 20:
            raise ConvergenceError(f"mechanical re-equilibration failed 20 chemical steps in a row at "
                                   f"t = {st.time:g} s: {res.message}")
    else:
        n_fail_run = 0
    st.mech_total += res.steps
    if mode == "field":
        record_field(sim, st, x0, w0)
    de = np.zeros(3)
    de[: sim.dim] = sim.strain() - e_before
    st.de_prev = de
    return res, n_fail_run


def _report_step(run: _Run, st: DriverState, snap: ContactSnapshot, dt: float, mech: int) -> None:
    """Run-log row, the stages reached, the checkpoint and progress after a chemical step."""
    sim, stages, ckpt = run.sim, run.stages, run.ckpt
    ev, _ = strains(sim)
    rate = (ev - st.eps_vol_prev) / dt
    st.eps_vol_prev = ev
    flush = (ckpt is not None and st.step % run.every == 0) or st.step % 200 == 0 or \
        (st.next_stage < len(stages) and st.time >= stages[st.next_stage])
    _log(run.runlog, _row(sim, st, snap, dt, mech, rate), flush)
    while st.next_stage < len(stages) and st.time >= stages[st.next_stage]:
        st.next_stage += 1
        if run.on_stage is not None:
            run.on_stage(st.next_stage, st.time, sim, _view(sim, snap, st, st.time))
    if ckpt is not None and st.step % run.every == 0:
        save_checkpoint(ckpt, sim, st, run.s)
    if run.progress is not None:
        run.progress({"step": st.step, "time": st.time, "dt": dt, "porosity": st.porosity, "mech_steps": mech,
                      "n_over": snap.n_over, "sigma_ratio_max": snap.sigma_ratio_max,
                      "wall_split_s": st.clock.split()})


def _finish(run: _Run, st: DriverState, snap: ContactSnapshot) -> None:
    """The stages left after an arrest (the state no longer changes), the final stage, cement
    bonds of a cemented run, the last checkpoint."""
    sim, stages, on_stage = run.sim, run.stages, run.on_stage
    while st.next_stage < len(stages) and (st.arrested or st.saturated):
        st.next_stage += 1
        if on_stage is not None:
            on_stage(st.next_stage, stages[st.next_stage - 1], sim, _view(sim, snap, st, stages[st.next_stage - 1]))
    if on_stage is not None:
        on_stage(len(stages) + 1, st.time, sim, _view(sim, snap, st, st.time))
    st.finished = 1
    if run.s.cementation:
        install_cement_bonds(sim)
    if run.ckpt is not None:
        save_checkpoint(run.ckpt, sim, st, run.s)


def _result(run: _Run, st: DriverState, snap: ContactSnapshot, resumed: int, wall0: float) -> CompactionResult:
    sim, s = run.sim, run.s
    b = st.budget()
    ev, ea = strains(sim)
    prec = st.b_precipitated
    perr = abs(st.solid_added - prec) / abs(prec) if prec != 0 else 0.0
    # the tracked 3-D porosity against an exact measurement of the final state (report only)
    with st.clock.part("geometry"):
        por_final = st.porosity if sim.dim == 2 or s.porosity_refresh <= 0 else \
            sample_porosity(sim, s.porosity_rel_tol)[0]
    return CompactionResult(
        stop_reason=_stop_reason(st, s), time=st.time, n_chem_steps=st.step,
        mech_steps_per_chem_step=st.mech_total / st.step if st.step else 0.0,
        porosity_initial=st.porosity_initial, porosity_final=por_final, budget_rel_error=b.relative_error(),
        strain_vol=ev, strain_axial=ea, mass_dissolved=st.b_dissolved, mass_precipitated=prec,
        mass_exported=st.b_exported, mass_solution=st.b_solution, precipitated_solid_rel_error=perr,
        growth_volume_rel_error=st.growth_err_max,
        sigma_c=snap.law.sigma_c, sigma_a_max_ratio=snap.sigma_ratio_max, n_relax_failures=st.relax_failures,
        n_porosity_exact=st.n_exact, porosity_track_error=st.porosity - por_final,
        n_bonds=int(sim.n_bonds) if s.cementation else 0,
        cement_volume=float(np.sum(sim.contacts.state[:, COL_CEMENT][sim.contacts.bond == 1])) if s.cementation else 0.0,
        cement_deposit_volume=st.cement_added,
        resumed_from_step=resumed, wall_time_s=_time.perf_counter() - wall0, wall_split_s=st.clock.split(),
        sim=sim)


def _ensure_state_columns(sim) -> None:
    """The driver keeps C_int in columns 0-1 of the engine's per-contact state matrix."""
    sim.add_contact_state_columns(max(sim.n_state, N_STATE))


def _view(sim, snap: ContactSnapshot, st: DriverState, t: float) -> ChemView:
    """What on_stage sees of the contacts and the pore fluid now."""
    law, M = snap.law, snap.M
    return ChemView(time=t, sigma_c=law.sigma_c, pair_i=snap.c.i.copy(), pair_j=snap.c.j.copy(),
                    sigma_a=law.sigma_a[:M].copy(), C_int=snap.C_int[:M].copy(),
                    C_eq_sigma=np.asarray(law.C_eq_sigma)[:M].copy(),
                    wall_particle=snap.wp.copy(), wall_index=snap.ww.copy(),
                    wall_sigma_a=law.sigma_a[M:].copy(), wall_C_int=snap.C_int[M:].copy(),
                    C_pore=np.array([st.C_pore]) if st.pore is None else st.pore.C.copy(),
                    C_eq_h=float(law.C_eq_h), porosity=st.porosity,
                    pore_volume=st.V_p, mass_dissolved=st.b_dissolved, mass_precipitated=st.b_precipitated,
                    mass_exported=st.b_exported, mass_solution=st.b_solution)


def _row(sim, st: DriverState, snap: ContactSnapshot, dt: float, mech: int, rate: float) -> dict:
    """One run-log row (chemcompact.results.RUNLOG_COLUMNS)."""
    ev, ea = strains(sim)
    sig = snap.law.sigma_a
    b = st.budget()
    return {"step": st.step, "time_s": st.time, "dt_s": dt, "porosity": st.porosity, "strain_vol": ev,
            "strain_axial": ea, "strain_rate_vol_per_s": rate, "n_contacts": int(sig.size),
            "n_active": int(np.sum(snap.law.U_dot_kinetic > 0)),
            "sigma_a_mean_Pa": float(sig.mean()) if sig.size else 0.0,
            "sigma_a_max_Pa": float(sig.max()) if sig.size else 0.0, "c_pore_kg_m3": st.C_pore,
            "c_pore_min_kg_m3": st.C_pore if st.pore is None else float(st.pore.C.min()),
            "c_pore_max_kg_m3": st.C_pore if st.pore is None else float(st.pore.C.max()),
            "mass_dissolved_kg": st.b_dissolved, "mass_solution_kg": st.b_solution,
            "mass_precipitated_kg": st.b_precipitated, "mass_exported_kg": st.b_exported,
            "mass_error_rel": b.relative_error(), "mech_steps": mech}


def _log(runlog, row: dict, flush: bool) -> None:
    """Append a run-log row. Table.append rewrites the whole file each time (quadratic in the
    number of steps), so rows are buffered in runlog.rows and the file is flushed at checkpoints,
    stages and the end (every row a checkpoint covers is on disk)."""
    if runlog is None:
        return
    unknown = set(row) - set(runlog.columns)
    require(not unknown, f"run-log row has columns {sorted(unknown)} the table lacks: give a Table with RUNLOG_COLUMNS")
    runlog.rows.append({c: row.get(c, math.nan) for c in runlog.columns})
    if flush:
        runlog.flush()


def _load_top_particles(sim, s: CompactionSettings, mode: str) -> None:
    """Table 3 loading: after the servo has loaded the sample to σ, the top wall's force is
    replaced by the fixed total force F = σ·A (A: the top wall's area now, W·t in 2-D), shared
    equally by the grains pressing on that wall (:meth:`Simulation.set_top_force`), and the pack
    re-equilibrates under it (no rearrangement detour: that would overload it)."""
    require(mode == "oedometric", "load_by 'top-particles' needs fixed lateral walls: use loading 'oedometric'")
    wl = sim.walls
    k = wl.index(f"{'xyz'[sim.dim - 1]}+")
    lo_idx, hi_idx, cyl = area_tables(wl)
    area = wall_area(k, wl.kind, wl.axis, wl.pos, lo_idx, hi_idx, cyl, sim.dim, sim.mat.thickness)
    sim.set_top_force(float(s.stress) * area)
    res = sim.relax(tol=s.relax_tol, stress_tol=s.stress_tol, max_steps=max(int(s.max_relax_steps), 1000),
                    on_fail="return", rearrange=False, scheme=s.relax_scheme)
    if not res.converged:
        raise ConvergenceError(f"re-equilibration under the top-particle force {sim.top_force:g} N did not "
                               f"converge: {res.message}")


def _stop_reason(st: DriverState, s: CompactionSettings) -> str:
    if st.arrested:
        return "arrested"
    if st.saturated and st.time < s.t_end:
        return "saturated"
    return "t_end" if st.time >= s.t_end else "max_steps"
