"""One chemical step of the driver (docs/compaction.md steps 3-5): concentrations of films and
pores (Eq. 13), reprecipitation as grain growth (Eq. 15-17), creep of the contacts by the
chemical overlap (Eq. 9, 19); the predictors of the re-equilibration (affine, or the last step's
displacement field) and, for cemented runs, the cement and its bonds."""

from __future__ import annotations

import math

import numpy as np

from dem import cementation as _cem
from dem import chemistry as ch
from dem import implicit as _imp
from dem.compaction.evaluate import ContactSnapshot, film_volumes
from dem.compaction.reservoir import domain_step
from dem.compaction.sample import seen_solid, seen_solid_now
from dem.compaction.settings import (
    COL_CEMENT,
    COL_CINT,
    COL_INIT,
    GROWTH_REL_TOL,
    CompactionSettings,
)
from dem.compaction.state import DriverState
from dem.compaction.timestep import limited_rate

__all__ = ["FIELD_STRAIN_CAP", "GROWTH_ACCEPT", "chem_step", "field_ready", "install_cement_bonds", "predict",
           "predict_field", "record_field"]

#: per dimension, the ``accept`` of :func:`dem.chemistry.scale_growth_to_volume` in the driver: a miss
#: within this × the measure's round-off ends the growth iteration (2-D: the exact union, costly, at
#: once; 3-D: the pairwise volume, cheap, a tenth of it, so that many steps' misses do not add up)
GROWTH_ACCEPT = {2: 1.0, 3: 0.1}
#: field predictor: the largest predicted grain or wall move, as a fraction of the sample's smallest
#: extent (the affine predictor's cap of 1 % strain per step, at the walls)
FIELD_STRAIN_CAP = 0.01


def chem_step(sim, P, s: CompactionSettings, st: DriverState, snap: ContactSnapshot, dt: float, q: float, cin):
    """Concentrations, creep and growth over dt (steps 3-5). Returns (ConcentrationStep, new radii
    or None); the caller applies the radii with compensation (one neighbour rebuild per step)."""
    dim, t = sim.dim, sim.mat.thickness
    law, M = snap.law, snap.M
    Vi, Vpc = film_volumes(st.V_p, snap.weight)
    if snap.weight.size == 0:
        Vi = np.zeros(0)
    A_tot = float(snap.A_free.sum())
    # constant-force relaxation limiter (stiff small contacts); the dissolution source follows it,
    # so dissolved mass and overlap stay consistent
    # (fixed_dt: the paper's explicit step, U̇ Δt as it comes; a contact may overshoot σ_c or unload)
    U_lim = law.U_dot_kinetic if s.fixed_dt > 0 else limited_rate(law, snap.elastic, dt, s.frac_overlap)
    S = P.rho_g * law.area * U_lim * snap.weight
    if st.pore is not None:
        step, walls_of_pore, cp_film = domain_step(sim, P, s, st, snap, dt, q, cin, Vi, Vpc, S)
    else:
        D2 = ch.precipitation_conductance(P, s.temperature, st.V_p, A_free=A_tot)
        step = ch.update_concentrations(dt, snap.C_int, [st.C_pore], Vi if Vi.size else np.zeros(0), Vpc,
                                        law.D1 * snap.weight, S, law.C_eq_sigma, D2,
                                        law.C_eq_h, exchange_rate=q, C_inflow=cin)
        cp_film = np.full(S.size, float(step.C_pore[0]))
    st.saturated = int(_saturated(law, S, step.dissolution_rate, cp_film, s.arrest_tol))
    # films back into the engine state (before any rebuild) and the wall map
    if M:
        state = snap.c.state.copy()
        state[:, COL_CINT] = step.C_int[:M]
        state[:, COL_INIT] = 1.0
        sim.set_contact_state(state, snap.c.index)
    order = np.argsort(snap.wkeys, kind="stable")
    st.wall_keys = snap.wkeys[order].astype(np.int64)
    st.wall_C = step.C_int[M:][order].copy()
    b = st.budget()
    b.record(step)
    st.store_budget(b)
    # reprecipitation (Eq. 15-17): per domain onto the grains walling it, or onto all free surface
    if st.pore is not None:
        prec = step.precipitated
        wg, wd, wa = walls_of_pore
        onto = {"wall_grain": wg, "wall_pore": wd, "wall_area": wa}
        grows = bool(np.any(prec != 0.0))
    else:
        st.C_pore = float(step.C_pore[0])
        prec = float(step.precipitated[0])
        onto = {"free_area": snap.A_free}
        grows = prec != 0.0 and A_tot > 0
    r0 = sim.radii.copy()
    r1 = None
    if grows:
        with st.clock.part("geometry"):     # the seen-solid measure of the growth is geometry
            r1 = _grow(sim, P, s, st, snap, prec, r0, onto)
        if s.cementation and M:
            _cement(sim, P, s, st, snap, prec, r0, onto, state)
    # creep (Eq. 9, 19): each contact closes by the Δu whose lens increment, at the grown radii and
    # the current centres, is the dissolved volume (pair: centre approach; wall: the mirror approach,
    # twice the grain-to-wall approach); u_ch carries it, the relaxation closes the contact
    rr = r0 if r1 is None else r1
    gi, gj = np.concatenate([snap.c.i, snap.wp]), np.concatenate([snap.c.j, snap.wp])
    du = ch.creep_closure(step.dissolution_rate * dt / P.rho_g, rr[gi], rr[gj], snap.d, dim, t, weight=snap.weight)
    # one force evaluation for both: here without growth, else set_radii's at the grown radii (the
    # caller applies them next; the overlaps its compensation uses do not depend on the forces)
    if snap.widx.size:
        sim.add_wall_u_ch(0.5 * du[M:], snap.widx, evaluate=False)
    sim.add_u_ch(du[:M], snap.c.index, evaluate=r1 is None)      # Eq. 19
    return step, r1


def _saturated(law: ch.ContactLaw, S: np.ndarray, s: np.ndarray, cp_film: np.ndarray, tol: float) -> bool:
    """True when the pore fluid, not the stress, holds the compaction (paper sec. 2, Fig. 2): every
    contact above σ_c (1 + tol) borders pore fluid within tol of its C_eq^σ, measured on the
    driving difference C_eq^σ − C_eq^h, and together they dissolve at most tol of their (limited)
    kinetic rate S. What remains is the creep that precipitation elsewhere allows."""
    over = (law.sigma_a > law.sigma_c * (1.0 + tol)) & (S > 0)
    if not np.any(over):
        return False
    ceq = np.asarray(law.C_eq_sigma)[over]
    full = ceq - float(law.C_eq_h)
    wet = np.all(ceq - cp_film[over] <= tol * full)
    return bool(wet and float(s[over].sum()) <= tol * float(S[over].sum()))


def _grow(sim, P, s: CompactionSettings, st: DriverState, snap: ContactSnapshot, prec, r0, onto) -> np.ndarray:
    """Radii after reprecipitation (Eq. 15-17), at the current centres. growth_mode "union": the
    Eq. 17 deposit thickness scaled (:func:`dem.chemistry.scale_growth_to_volume`) so the solid the
    porosity sees (:func:`seen_solid`) gains exactly the precipitated volume; "sphere" / "eq17" as
    :func:`dem.chemistry.precipitation_delta_r`. Books ρ × the seen gain in st.solid_added and the
    worst step's miss in st.growth_err_max (relative to the step's volume, beyond the round-off of
    the measure: in 2-D n × 2.2e-16 of the solid, at least 1e-14, for the exact union of n disks, whose
    value moves by 3-5e-14 of the solid under a 1e-10 change of λ on 300 disks; 1e-15 for the 3-D
    pairwise volume). The measure of the start state is the porosity measure's
    (:func:`seen_solid_now`); the scale λ starts from the last step's (st.growth_lambda, which moves
    by ~5e-6 per step) and a miss within the round-off ends the iteration: 2.2 measures per step
    on the 2,000-disk benchmark (4.8 from λ = 1 with accept = 1/10). In 3-D the iteration goes on
    to a tenth of the round-off (:data:`GROWTH_ACCEPT`): there the misses of many steps would add
    up to ~2e-9 of the precipitated solid, and the pairwise measure is cheap."""
    dim, t = sim.dim, sim.mat.thickness
    dr, _ = ch.precipitation_delta_r(prec, r0, P.rho_g, dim, t, mode=s.growth_mode, **onto)
    seen = seen_solid(sim, snap.c)
    v0 = seen_solid_now(sim, st)          # the porosity measure of this state, if it is this state
    if v0 is None:
        v0 = seen(r0)
    target = float(np.sum(prec)) / P.rho_g
    # round-off of the measure per unit solid: the union sums O(n) arcs; the pairwise volume (3-D)
    floor = max(1e-14, r0.size * np.finfo(float).eps) if dim == 2 else 1e-15
    if s.growth_mode == "union":
        g = dr
        dr, err, dv = ch.scale_growth_to_volume(r0, g, target, seen, rel_tol=GROWTH_REL_TOL, floor_rel=floor,
                                                start=min(max(st.growth_lambda, 0.5), 2.0), solid_volume0=v0,
                                                accept=GROWTH_ACCEPT[dim])
        k = int(np.argmax(np.abs(g)))
        if g[k] != 0.0 and dr[k] != 0.0:
            st.growth_lambda = float(dr[k] / g[k])   # the next step starts here
    else:
        dv = seen(r0 + dr) - v0
        err = max(abs(dv - target) - floor * v0, 0.0) / abs(target) if target else 0.0
    st.solid_added += P.rho_g * dv
    st.growth_err_max = max(st.growth_err_max, err)
    return r0 + dr


def _cement(sim, P, s: CompactionSettings, st: DriverState, snap: ContactSnapshot, prec, r0, onto, state) -> None:
    """Cementation (dem.cementation): the step's deposit per grain (Eq. 15-16, the masses the growth
    books) apportioned to the grain's contacts; each grain-grain contact's share is added to its
    cement volume (state column COL_CEMENT, clipped at 0 where pore walls dissolve)."""
    _, mg = ch.precipitation_delta_r(prec, r0, P.rho_g, sim.dim, sim.mat.thickness, mode=s.growth_mode, **onto)
    dv, _ = _cem.apportion(mg, snap.c.i, snap.c.j, sim.wall_contacts["particle"], P.rho_g, s.cement_fraction)
    st.cement_added += float(dv.sum())
    state[:, COL_CEMENT] = np.maximum(state[:, COL_CEMENT] + dv, 0.0)
    sim.set_contact_state(state, snap.c.index)


def install_cement_bonds(sim) -> dict:
    """At the end of a cemented run: a stress-free parallel bond on every contact with cement."""
    c = sim.contacts
    return _cem.install_bonds(sim, c.state[:, COL_CEMENT] if len(c) else np.zeros(0), c)


def predict(sim, st: DriverState, dt: float) -> bool:
    """Affine predictor: strain the grains and the servoed walls by the last step's strain
    increment scaled to this Δt (compaction only), so that re-equilibration only has to correct
    local rearrangements instead of propagating the wall motion through the pack. Axes with both
    walls servoed scale about the centre, with one servoed wall about the fixed one."""
    if not math.isfinite(st.dt_prev) or st.dt_prev <= 0:
        return False
    wl = sim.walls
    de = np.maximum(st.de_prev[: sim.dim], 0.0) * (dt / st.dt_prev)
    if not np.any(de > 0):
        return False
    x = sim.positions.copy()
    pos = wl.pos.copy()   # plane coordinates (cylinder radius unchanged)
    moved = False
    for a in range(sim.dim):
        ks = [k for k in range(wl.n) if wl.kind[k] == 0 and wl.axis[k] == a]
        if len(ks) != 2 or de[a] <= 0:
            continue
        lo_k = ks[0] if wl.side[ks[0]] < 0 else ks[1]
        hi_k = ks[1] if lo_k == ks[0] else ks[0]
        servo_lo, servo_hi = np.isfinite(wl.target[lo_k]), np.isfinite(wl.target[hi_k])
        if not (servo_lo or servo_hi):
            continue
        lo, hi = pos[lo_k], pos[hi_k]
        c = 0.5 * (lo + hi) if (servo_lo and servo_hi) else (lo if servo_hi else hi)
        f = 1.0 - min(float(de[a]), 0.01)
        x[:, a] = c + (x[:, a] - c) * f
        pos[lo_k] = c + (lo - c) * f
        pos[hi_k] = c + (hi - c) * f
        moved = True
    if moved:   # no rebuild here: the caller rebuilds once (set_radii or set_positions)
        sim.set_positions(x, wall_positions=pos, rebuild=False)
    return moved


def field_ready(sim, st: DriverState) -> bool:
    """Whether the displacement field of the last step (:func:`record_field`) can predict this one:
    recorded for these grains and walls over a step of positive length."""
    return (math.isfinite(st.dt_prev) and st.dt_prev > 0 and st.u_field.shape == (sim.n, sim.dim)
            and st.u_field_walls.shape == (sim.walls.n,))


def record_field(sim, st: DriverState, x0: np.ndarray, w0: np.ndarray) -> None:
    """Keep the whole move of the step just taken, the grain centres and the wall positions after the
    re-equilibration minus those before the predictor (``x0``, ``w0``), for :func:`predict_field`."""
    st.u_field = sim.positions - x0
    st.u_field_walls = sim.walls.pos - w0


def predict_field(sim, st: DriverState, dt: float) -> bool:
    """Displacement-field predictor: every grain and servoed wall moves by its whole move of the last
    chemical step (:func:`record_field`) scaled by Δt/Δt_prev. The creep increment of a step is
    U̇ Δt per contact (Eq. 19) and the pack's response to it at a fixed contact network is linear,
    so the last step's non-affine field, scaled, is the first-order prediction of this one;
    re-equilibration then corrects contact changes and the curvature of the path.

    The move goes through the contact law as one explicit contact pass
    (:func:`dem.implicit.apply_increment`): tangential springs advance by the predicted relative
    displacement and slip is capped at the Coulomb limit, as if the relaxation had made it; grain
    rotations are left to the relaxation. The whole field is scaled down so that no grain or
    wall moves by more than :data:`FIELD_STRAIN_CAP` of the sample's smallest extent (the affine
    predictor's 1 % strain cap). Call it after the step's radii are applied (their compensation
    uses the overlaps before the move). Returns False (nothing moved) when no field is recorded
    (:func:`field_ready`) or it is zero."""
    if not field_ready(sim, st):
        return False
    f = dt / st.dt_prev
    u = st.u_field * f
    wdof, _, ndp = _imp.dof_layout(sim)
    servo = wdof >= 0
    uw = np.where(servo, st.u_field_walls * f, 0.0)
    big = max(float(np.sqrt(np.max(np.sum(u * u, axis=1)))) if sim.n else 0.0,
              float(np.max(np.abs(uw))) if uw.size else 0.0)
    if not big > 0:
        return False
    lo, hi = sim.walls.bounds()
    cap = FIELD_STRAIN_CAP * float(np.min(hi - lo))
    if big > cap:
        u *= cap / big
        uw *= cap / big
    dp = np.zeros((sim.n, ndp))
    dp[:, : sim.dim] = u
    dw = uw[servo]       # in wall order, as dof_layout numbers the servoed walls
    _imp.apply_increment(sim, dp, dw, wdof)
    return True
