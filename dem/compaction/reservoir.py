"""The pore fluid between chemical steps (docs/compaction.md step 7): after re-equilibration the
pore volume follows the porosity, films of new contacts start at the pore concentration, films of
lost contacts mix into the pore and the change of pore volume drains fluid at its concentration
(exported mass), so that dissolved = in solution + precipitated + exported. Well-mixed (one
reservoir) or per Delaunay pore domain (dem.porefluid)."""

from __future__ import annotations

import numpy as np

from chemcompact_core.errors import ConvergenceError, require
from chemcompact_core.sums import dot
from dem import chemistry as ch
from dem import porefluid as _pf
from dem.compaction.evaluate import ContactSnapshot, film_volumes, lookup, wall_rows
from dem.compaction.sample import sample_region, tracked_porosity
from dem.compaction.settings import COL_CINT, COL_INIT, CompactionSettings
from dem.compaction.state import DriverState

__all__ = ["domain_step", "initialise", "reconcile"]


def _films_after_relax(sim, s: CompactionSettings, st: DriverState):
    """The films after re-equilibration, for reconcile / _reconcile_domains: contacts, wall rows
    and their keys, porosity, new pore volume, film weights, which films survived, their C_int
    (lost wall films 0, to be filled by the caller) and all wall contacts (sim.wall_contacts)."""
    c = sim.contacts
    por, vol = tracked_porosity(sim, s, st, c)
    V_new = por * vol
    require(V_new > 0, f"the pore space closed (porosity {por:.2e}): lower the stress or the run time",
            ConvergenceError)
    wall_all = sim.wall_contacts
    wc = wall_rows(sim, s.wall_dissolution, wall_all)
    wkeys = (wc["particle"] * sim.walls.n + wc["wall"]).astype(np.int64)
    Cw, surv_w = lookup(st.wall_keys, st.wall_C, wkeys, 0.0)
    weight = np.concatenate([np.ones(len(c)), np.full(wkeys.size, 0.5)])
    surv = np.concatenate([c.state[:, COL_INIT] > 0.5, surv_w])
    C = np.concatenate([c.state[:, COL_CINT], Cw])
    return c, wc, wkeys, por, V_new, weight, surv, C, wall_all


def _store_films(sim, st: DriverState, c, wkeys, C) -> None:
    """Write the reconciled film concentrations back: pairs into the engine's contact state, wall
    films into ``st`` keyed by (particle, wall)."""
    M = len(c)
    if M:
        state = c.state.copy()
        state[:, COL_CINT] = C[:M]
        state[:, COL_INIT] = 1.0
        sim.set_contact_state(state, c.index)
        c.state = state          # c stays what sim.contacts now returns (reconcile hands it on)
    order = np.argsort(wkeys, kind="stable")
    st.wall_keys = wkeys[order]
    st.wall_C = C[M:][order].copy()


def reconcile(sim, P, s: CompactionSettings, st: DriverState) -> tuple:
    """After re-equilibration: new pore volume, films of new/lost contacts, drained volume change.
    Returns (sim.contacts, sim.wall_contacts) as they are now, for :func:`evaluate` (``now``)."""
    if st.pore is not None:
        return _reconcile_domains(sim, s, st)
    m_old, V_old = st.b_solution, st.V_p
    c, _wc, wkeys, por, V_new, weight, surv, C, wall_all = _films_after_relax(sim, s, st)
    ViA, VpA = film_volumes(V_old, weight)
    if weight.size == 0:
        ViA = np.zeros(0)
    # mixing at the old pore volume: lost films go to the pore, new films start at the pore value
    denom = float(ViA[~surv].sum()) + VpA
    cp = (m_old - float(dot(ViA[surv], C[surv]))) / denom
    if not (cp >= 0.0):   # pathological re-partitioning: mix everything uniformly
        cp = m_old / (float(ViA.sum()) + VpA)
        C[:] = cp
    C[~surv] = cp
    # drained volume change V_old -> V_new at constant concentrations
    ViB, VpB = film_volumes(V_new, weight)
    if weight.size == 0:
        ViB = np.zeros(0)
    exported = ch.drained_volume_change(np.concatenate([C, [cp]]), np.concatenate([ViA, [VpA]]),
                                        np.concatenate([ViB, [VpB]]))
    b = st.budget()
    b.export(exported)
    b.set_solution(ViB, C, VpB, cp)
    st.store_budget(b)
    st.C_pore = float(cp)
    st.V_p, st.porosity = V_new, por
    _store_films(sim, st, c, wkeys, C)
    return c, wall_all


def _build_domains(sim, C) -> _pf.PoreDomains:
    """Delaunay pore domains of the current pack (dem.porefluid), every domain at concentration C."""
    region, _ = sample_region(sim)
    lo, hi = sim.box()
    if region.shape == "cylinder":
        return _pf.build(sim.positions, sim.radii, lo, hi, sim.mat.thickness, "cylinder", region.center,
                         float(region.radius), C=C)
    return _pf.build(sim.positions, sim.radii, lo, hi, sim.mat.thickness, C=C)


def _film_map(sim, c, wp, ww, pd: _pf.PoreDomains):
    """(film, domain, weight) triplets of the films (pairs of ``c``, then the wall contacts of
    particles ``wp`` with walls ``ww``)."""
    x, r = sim.positions, sim.radii
    wl = sim.walls
    d = r[c.i] + r[c.j] - c.overlap
    n = x[c.j] - x[c.i]
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    xc = x[c.i] + n * ((d * d + r[c.i] ** 2 - r[c.j] ** 2) / (2.0 * np.maximum(d, 1e-300)))[:, None]
    xw = x[wp].copy()
    for k in range(wl.n):
        m = ww == k
        if not np.any(m):
            continue
        if wl.kind[k] == 0:
            xw[m, wl.axis[k]] = wl.pos[k]
        else:
            rad = xw[m, :2] - wl.center[k]
            rr = np.maximum(np.linalg.norm(rad, axis=1), 1e-300)[:, None]
            xw[m, :2] = wl.center[k] + rad / rr * wl.pos[k]
    return _pf.film_weights(pd, c.i, c.j, wp, xw, xc)


def domain_step(sim, P, s: CompactionSettings, st: DriverState, snap: ContactSnapshot, dt, q, cin, Vi, Vpc, S):
    """Per-domain concentrations over dt (dem.porefluid). Returns (ConcentrationStep, wall-area triplets
    for the reprecipitation). Stores the film mass released into each domain for _reconcile_domains."""
    pd = st.pore
    dim, t = sim.dim, sim.mat.thickness
    law, M, c = snap.law, snap.M, snap.c
    r = sim.radii
    wp, d = snap.wp, snap.d
    rows, doms, ws = _film_map(sim, c, wp, snap.ww, pd)
    gi, gj = np.concatenate([c.i, wp]), np.concatenate([c.j, wp])
    cap_i, cap_j = ch.contact_cap_areas(r[gi], r[gj], d, dim, t)
    cap_j[M:] = 0.0                                  # the mirror grain of a wall contact is not real
    walls = _pf.wall_areas(pd, r, snap.A_free, [gi, gj], [cap_i, cap_j], rows, doms, ws, dim, t)
    Dn = pd.n_domains
    A_dom = np.bincount(walls[1], walls[2], Dn)
    D2 = ch.precipitation_conductance(P, s.temperature, st.V_p * pd.share, A_free=A_dom)
    D2 = np.where(A_dom > 0, D2, 0.0)
    step = _pf.update_concentrations_domains(dt, snap.C_int, pd.C, Vi, Vpc * pd.share, law.D1 * snap.weight, S,
                                             law.C_eq_sigma, D2, law.C_eq_h, rows, doms, ws, pd.pair,
                                             s.pore_diffusivity * pd.g_geom, exchange_rate=q, C_inflow=cin)
    pd.C = step.C_pore.copy()
    st.C_pore = float(dot(pd.share, pd.C))
    return step, walls, np.bincount(rows, ws * pd.C[doms], S.size)


def _reconcile_domains(sim, s: CompactionSettings, st: DriverState) -> None:
    """reconcile for the per-domain pore fluid. The paper's films share V_p/4 evenly, so a change
    of the contact set re-sizes every film; the mass this shuffles (lost films, re-sized films) is
    given to or taken from the domains and the new films by one common factor, which keeps the
    domains' concentration pattern; a new film starts at its domains' mean concentration after that
    mixing (with one uniform domain field: the pore value, as reconcile does for the well-mixed
    reservoir). Then the drained volume change; every ``pore_domain_rebuild_steps`` the domains are
    rebuilt and the concentrations remapped (dissolved mass conserved exactly)."""
    pd = st.pore
    m_old, V_old = st.b_solution, st.V_p
    c, wc, wkeys, por, V_new, weight, surv, C, wall_all = _films_after_relax(sim, s, st)
    nf = C.size
    ViA, VpA = film_volumes(V_old, weight)
    if nf == 0:
        ViA = np.zeros(0)
    VdA = VpA * pd.share
    rows, doms, ws = _film_map(sim, c, wc["particle"], wc["wall"], pd)
    Cb = np.bincount(rows, ws * pd.C[doms], nf)
    C[~surv] = Cb[~surv]
    # what the surviving films do not hold (lost films' mass included) goes to the domains and the
    # new films, one factor for all of them
    left = m_old - float(dot(ViA[surv], C[surv]))
    scaled = float(dot(VdA, pd.C)) + float(dot(ViA[~surv], C[~surv]))
    if scaled > 0 and left >= 0.0:
        Cd = pd.C * (left / scaled)
        C[~surv] *= left / scaled
    else:    # pathological re-partitioning: mix everything uniformly
        Cd = np.full(pd.n_domains, m_old / (float(ViA.sum()) + float(VdA.sum())))
        C[:] = Cd[0]
    ViB, VpB = film_volumes(V_new, weight)
    if nf == 0:
        ViB = np.zeros(0)
    VdB = VpB * pd.share
    exported = ch.drained_volume_change(np.concatenate([C, Cd]), np.concatenate([ViA, VdA]),
                                        np.concatenate([ViB, VdB]))
    pd.C = Cd
    if st.step % int(s.pore_domain_rebuild_steps) == 0:
        new = _build_domains(sim, 0.0)
        new.C = _pf.remap(pd, new, VdB, VpB * new.share)
        st.pore = pd = new
        VdB = VpB * pd.share
    b = st.budget()
    b.export(exported)
    b.set_solution(ViB, C, VdB, pd.C)
    st.store_budget(b)
    st.C_pore = float(dot(pd.share, pd.C))
    st.V_p, st.porosity = V_new, por
    _store_films(sim, st, c, wkeys, C)
    return c, wall_all


def initialise(sim, P, s: CompactionSettings, st: DriverState) -> None:
    """Films and pore at C_eq^h (paper sec. 2: interface and pore start identical)."""
    ceq = P.solubility(s.temperature)
    c = sim.contacts
    por, vol = tracked_porosity(sim, s, st, c, force_exact=True)
    st.V_p, st.porosity, st.porosity_initial, st.sample_volume0 = por * vol, por, por, vol
    st.C_pore = ceq
    M = len(c)
    if M:
        state = c.state.copy()
        state[:, COL_CINT] = ceq
        state[:, COL_INIT] = 1.0
        sim.set_contact_state(state, c.index)
    wc = wall_rows(sim, s.wall_dissolution)
    widx = wc["index"]
    wkeys = np.sort((wc["particle"] * sim.walls.n + wc["wall"]).astype(np.int64))
    st.wall_keys, st.wall_C = wkeys, np.full(wkeys.size, ceq)
    weight = np.concatenate([np.ones(M), np.full(widx.size, 0.5)])
    Vi, Vpc = film_volumes(st.V_p, weight)
    if weight.size == 0:
        Vi = np.zeros(0)
    b = ch.MassBudget(Vi if Vi.size else [0.0], np.full(max(Vi.size, 1), ceq), Vpc, ceq)
    st.store_budget(b)
    if s.pore_fluid == "per-domain":
        st.pore = _build_domains(sim, ceq)
