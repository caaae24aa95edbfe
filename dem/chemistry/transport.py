"""Solute transport of the pressure-solution law (Zheng & Elsworth 2012, Eq. 11-14).

Films of the contacts and pore reservoirs exchange dissolved silica: film diffusion D1 (Eq. 11,
from :func:`dem.chemistry.law.contact_law`), precipitation onto pore walls D2 (Eq. 12), the
compartment balance (Eq. 13) solved implicitly and mass-conserving, drained volume changes and
the mass budget. Concentrations are mass concentrations (kg SiO2 per m³ of fluid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from chemcompact_core.errors import require
from chemcompact_core.sums import dot
from dem.chemistry.checks import as_f64
from dem.params import QuartzParams

__all__ = ["ConcentrationStep", "MassBudget", "drained_volume_change", "precipitation_conductance",
           "update_concentrations"]


def precipitation_conductance(params: QuartzParams, T: float, V_pore, A_free=None,
                              A_over_M: float | None = None):
    """D2 = V_p (A/M) k− (m³/s), Eq. 12/14, per pore reservoir.

    A/M is params.A_over_M if set (m²/kg), else geometric: A/M = roughness·A_free/(ρ_w V_p), so
    D2 = roughness · A_free · k− / ρ_w. V_pore: the pore volume V_p of Eq. 12 (m³).
    """
    T = params.check_T_water(T)
    V = np.atleast_1d(as_f64(V_pore, "V_pore"))
    require(np.all(V > 0), "a pore volume is not positive: give V_pore > 0")
    km = params.k_minus(T)
    aom = A_over_M if A_over_M is not None else params.A_over_M
    if aom is not None:
        return V * aom * km
    require(A_free is not None, "A/M is geometric but A_free is missing: give the free grain surface "
            "area per pore (m², m·t in 2-D)")
    A = np.broadcast_to(np.atleast_1d(as_f64(A_free, "A_free")), V.shape).copy()
    require(np.all(A >= 0), "a free surface area is negative: give A_free >= 0")
    return params.surface_roughness * A * km / params.water_density(T)



@njit(cache=True)
def _contact_conc(state, aS, a0, beta, cap, cp):
    if state == 0:
        return aS + beta * cp
    elif state == 1:
        return cap
    return a0 + beta * cp


@njit(cache=True)
def _state_at(aS, a0, beta, cap, smax, cp):
    """0: dissolving at the kinetic rate; 1: film held at C_eq^σ (diffusion-limited);
    2: not dissolving (σ_a <= σ_c, or film above C_eq^σ even without dissolution)."""
    if smax <= 0.0:
        return 2
    if aS + beta * cp <= cap:
        return 0
    if a0 + beta * cp >= cap:
        return 2
    return 1


@njit(cache=True)
def _pore_G(cp, idx, lo, hi, aS, a0, beta, cap, smax, D1, b, cp_old, D2, ceq, X, cin):
    g = b * (cp - cp_old) + D2 * (cp - ceq) + X * (cp - cin)
    for q in range(lo, hi):
        k = idx[q]
        st = _state_at(aS[k], a0[k], beta[k], cap[k], smax[k], cp)
        g -= D1[k] * (_contact_conc(st, aS[k], a0[k], beta[k], cap[k], cp) - cp)
    return g


@njit(cache=True)
def _piece_root(probe, idx, lo, hi, aS, a0, beta, cap, smax, D1, b, cp_old, D2, ceq, X, cin):
    """Root of the pore balance on the linear piece of G that contains ``probe`` (exact linear
    solve with every contact in its state at probe: Sherman-Morrison / arrowhead elimination)."""
    c1 = b + D2 + X
    c0 = b * cp_old + D2 * ceq + X * cin
    for q in range(lo, hi):
        k = idx[q]
        st = _state_at(aS[k], a0[k], beta[k], cap[k], smax[k], probe)
        if st == 0:
            c1 += D1[k] * (1.0 - beta[k])
            c0 += D1[k] * aS[k]
        elif st == 1:
            c1 += D1[k]
            c0 += D1[k] * cap[k]
        else:
            c1 += D1[k] * (1.0 - beta[k])
            c0 += D1[k] * a0[k]
    return c0 / c1


@njit(cache=True)
def _same_piece(x, y, idx, lo, hi, aS, a0, beta, cap, smax):
    """True when every contact of the pore is in the same state at x and at y: x and y lie on the
    same linear piece of G (each contact's state only rises with the pore concentration, so the
    pieces have distinct state patterns)."""
    for q in range(lo, hi):
        k = idx[q]
        if _state_at(aS[k], a0[k], beta[k], cap[k], smax[k], x) != _state_at(aS[k], a0[k], beta[k], cap[k], smax[k], y):
            return False
    return True


@njit(cache=True)
def _bisect_probe(idx, lo, hi, aS, a0, beta, cap, smax, D1, b, cp_old, D2, ceq, X, cin):
    """A point on the linear piece of the (increasing) pore balance G that holds its root: the
    breakpoints sorted, the piece found by bisection, its midpoint."""
    nb = 0
    bps = np.empty(2 * (hi - lo))
    for q in range(lo, hi):
        k = idx[q]
        if smax[k] > 0.0 and beta[k] > 0.0:
            bps[nb] = (cap[k] - aS[k]) / beta[k]
            bps[nb + 1] = (cap[k] - a0[k]) / beta[k]
            nb += 2
    bps = np.sort(bps[:nb])
    if nb == 0:
        return cp_old
    if _pore_G(bps[0], idx, lo, hi, aS, a0, beta, cap, smax, D1, b, cp_old, D2, ceq, X, cin) > 0.0:
        return bps[0] - (abs(bps[0]) + 1.0)
    if _pore_G(bps[nb - 1], idx, lo, hi, aS, a0, beta, cap, smax, D1, b, cp_old, D2, ceq, X, cin) <= 0.0:
        return bps[nb - 1] + (abs(bps[nb - 1]) + 1.0)
    i0 = 0
    i1 = nb - 1  # G(bps[i0]) <= 0 < G(bps[i1])
    while i1 - i0 > 1:
        im = (i0 + i1) // 2
        if _pore_G(bps[im], idx, lo, hi, aS, a0, beta, cap, smax, D1, b, cp_old, D2, ceq, X, cin) <= 0.0:
            i0 = im
        else:
            i1 = im
    return 0.5 * (bps[i0] + bps[i1])


@njit(cache=True)
def _solve_conc_kernel(dt, C_old, Cp_old, pore, V_int, V_pore, D1, smax, cap, D2, ceq, X, cin,
                       C_new, Cp_new, s_out):
    """Backward-Euler balance of Eq. 13 for contacts (film compartments) coupled to pore
    reservoirs (arrowhead system per pore), with the complementarity C_int <= C_eq^σ on
    dissolving contacts. Exact piecewise-linear solve. The piece of the root is first sought from
    the old pore concentration (solve on its piece, move to the root, until the root lies on the
    piece it was solved on: O(M) per try, the root of a small step's piece after one or two);
    after 4 tries, by bisection over the sorted breakpoints (O(M log M)). Either way the root
    is the linear solve on its piece, the same operations on the same states."""
    M = C_old.size
    P = Cp_old.size
    aS = np.empty(M)
    a0 = np.empty(M)
    beta = np.empty(M)
    for k in range(M):
        a = V_int[k] / dt
        den = a + D1[k]
        aS[k] = (a * C_old[k] + smax[k]) / den
        a0[k] = a * C_old[k] / den
        beta[k] = D1[k] / den
    # group contacts by pore
    start = np.zeros(P + 1, dtype=np.int64)
    for k in range(M):
        start[pore[k] + 1] += 1
    for p in range(P):
        start[p + 1] += start[p]
    fill = start[:P].copy()
    idx = np.empty(M, dtype=np.int64)
    for k in range(M):
        p = pore[k]
        idx[fill[p]] = k
        fill[p] += 1
    for p in range(P):
        lo = start[p]
        hi = start[p + 1]
        b = V_pore[p] / dt
        probe = Cp_old[p]
        found = False
        for _ in range(4):
            cp = _piece_root(probe, idx, lo, hi, aS, a0, beta, cap, smax, D1, b, Cp_old[p], D2[p], ceq[p], X[p], cin[p])
            if _same_piece(probe, cp, idx, lo, hi, aS, a0, beta, cap, smax):
                found = True
                break
            probe = cp
        if not found:
            probe = _bisect_probe(idx, lo, hi, aS, a0, beta, cap, smax, D1, b, Cp_old[p], D2[p], ceq[p], X[p], cin[p])
            cp = _piece_root(probe, idx, lo, hi, aS, a0, beta, cap, smax, D1, b, Cp_old[p], D2[p], ceq[p], X[p], cin[p])
        Cp_new[p] = cp
        for q in range(lo, hi):
            k = idx[q]
            st = _state_at(aS[k], a0[k], beta[k], cap[k], smax[k], probe)
            if st == 0:
                C_new[k] = aS[k] + beta[k] * cp
                s_out[k] = smax[k]
            elif st == 1:
                C_new[k] = cap[k]
                s_out[k] = (V_int[k] / dt) * (cap[k] - C_old[k]) + D1[k] * (cap[k] - cp)
            else:
                C_new[k] = a0[k] + beta[k] * cp
                s_out[k] = 0.0


@dataclass(frozen=True)
class ConcentrationStep:
    """Result of one implicit concentration step of length dt."""

    dt: float
    C_int: np.ndarray            # kg/m³ per contact, end of step
    C_pore: np.ndarray           # kg/m³ per pore, end of step
    dissolution_rate: np.ndarray  # kg/s per contact actually dissolved (<= S_max)
    dissolved: np.ndarray        # kg per contact during dt
    diffused: np.ndarray         # kg per contact film → pore during dt
    precipitated: np.ndarray     # kg per pore onto pore walls during dt (negative: wall dissolution)
    exported: np.ndarray         # kg per pore flushed out (open system) during dt
    mass_in_solution_before: float
    mass_in_solution_after: float

    @property
    def budget_residual(self) -> float:
        """(ΔM_solution) − (dissolved − precipitated − exported); zero up to round-off."""
        return (self.mass_in_solution_after - self.mass_in_solution_before) - (
            float(np.sum(self.dissolved)) - float(np.sum(self.precipitated)) - float(np.sum(self.exported)))


def update_concentrations(dt: float, C_int, C_pore, V_int, V_pore, D1, S_max, C_eq_sigma, D2,
                          C_eq_h, exchange_rate=0.0, C_inflow=None,
                          pore_of_contact=None) -> ConcentrationStep:
    """One backward-Euler step of Eq. 13 for M contacts and P pore reservoirs.

    Film of contact k (volume V_int[k], concentration C_int[k]) receives the dissolution source
    s_k and loses D1[k](C_int[k] - C_pore[p]) to its pore p = pore_of_contact[k] (default: all in
    pore 0, the sample-wide well-mixed reservoir). Pore p (volume V_pore[p]) loses
    D2[p](C_pore - C_eq_h) to precipitation (Eq. 12) and, in an open system,
    exchange_rate[p]·V_pore[p]·(C_pore - C_inflow[p]) to flushing (exported mass).
    s_k = S_max[k] while the film stays below C_eq^σ[k]; a film that would exceed it is held at
    C_eq^σ and dissolves only what it loses (0 <= s_k <= S_max[k]). Unconditionally stable;
    conserves mass to round-off for any dt > 0.
    """
    require(isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0,
            f"time step {dt!r} s is not positive and finite: give dt > 0")
    Ci = as_f64(C_int, "C_int").ravel()
    M = Ci.size
    Cp = np.atleast_1d(as_f64(C_pore, "C_pore")).ravel()
    P = Cp.size
    if pore_of_contact is None:
        require(P == 1, f"{P} pore reservoirs but no pore_of_contact mapping: give pore_of_contact")
        pore = np.zeros(M, dtype=np.int64)
    else:
        pore = np.ascontiguousarray(np.asarray(pore_of_contact, dtype=np.int64).ravel())
        require(pore.size == M, f"pore_of_contact has {pore.size} entries for {M} contacts: give one per contact")
        if M:
            require(pore.min() >= 0 and pore.max() < P,
                    f"pore_of_contact refers to pore {pore.max() if pore.max() >= P else pore.min()} "
                    f"outside 0..{P - 1}: give indices into C_pore")

    def per(x, n, name, positive=False):
        a = np.ascontiguousarray(np.broadcast_to(np.atleast_1d(as_f64(x, name)), (n,)), dtype=np.float64)
        if positive:
            require(np.all(a > 0), f"{name} has a value <= 0: give {name} > 0")
        else:
            require(np.all(a >= 0), f"{name} has a negative value: give {name} >= 0")
        return a.copy()

    Vi = per(V_int, M, "V_int", positive=True)
    Vp = per(V_pore, P, "V_pore", positive=True)
    d1 = per(D1, M, "D1")
    sm = per(S_max, M, "S_max")
    cap = per(C_eq_sigma, M, "C_eq_sigma")
    d2 = per(D2, P, "D2")
    ceq = per(C_eq_h, P, "C_eq_h")
    q = per(exchange_rate, P, "exchange_rate")
    cin = per(ceq if C_inflow is None else C_inflow, P, "C_inflow")
    require(np.all(Ci >= 0) and np.all(Cp >= 0), "a concentration is negative: give C >= 0 kg/m3")
    X = q * Vp
    Cn = np.empty(M)
    Cpn = np.empty(P)
    s = np.empty(M)
    _solve_conc_kernel(float(dt), np.ascontiguousarray(Ci), np.ascontiguousarray(Cp), pore, Vi, Vp, d1, sm,
                       cap, d2, ceq, X, cin, Cn, Cpn, s)
    diffused = d1 * (Cn - Cpn[pore]) * dt
    prec = d2 * (Cpn - ceq) * dt
    exp_ = X * (Cpn - cin) * dt
    m0 = float(dot(Vi, Ci) + dot(Vp, Cp))
    m1 = float(dot(Vi, Cn) + dot(Vp, Cpn))
    return ConcentrationStep(dt=float(dt), C_int=Cn, C_pore=Cpn, dissolution_rate=s, dissolved=s * dt,
                             diffused=diffused, precipitated=prec, exported=exp_,
                             mass_in_solution_before=m0, mass_in_solution_after=m1)


def drained_volume_change(C, V_old, V_new):
    """Fluid volume of a compartment changes from V_old to V_new at constant concentration
    (drained: expelled fluid carries its solute out). Returns the exported mass C·(V_old − V_new)
    (negative when fluid of the same concentration flows in); record it with MassBudget.export()."""
    C, V_old, V_new = (np.asarray(x, dtype=float) for x in (C, V_old, V_new))
    return float(np.sum(C * (V_old - V_new)))


class MassBudget:
    """Accumulates dissolved = Δ(in solution) + precipitated + exported over many steps.

    relative_error() is |imbalance| / (largest term), the largest term including the mass in
    solution (``scale``); it stays at round-off (< 1e-9) when every step comes from
    update_concentrations.
    """

    def __init__(self, V_int, C_int, V_pore, C_pore):
        self.initial_solution = float(dot(np.atleast_1d(V_int), np.atleast_1d(C_int))
                                      + dot(np.atleast_1d(V_pore), np.atleast_1d(C_pore)))
        self.solution = self.initial_solution
        self.dissolved = 0.0
        self.precipitated = 0.0
        self.exported = 0.0
        self.scale = abs(self.initial_solution)

    @classmethod
    def from_terms(cls, initial_solution: float, solution: float, dissolved: float, precipitated: float,
                   exported: float, scale: float) -> MassBudget:
        """A budget with the given running terms (e.g. read back from a checkpoint)."""
        b = cls.__new__(cls)
        b.initial_solution, b.solution = initial_solution, solution
        b.dissolved, b.precipitated, b.exported = dissolved, precipitated, exported
        b.scale = scale
        return b

    def record(self, step: ConcentrationStep) -> None:
        d, p, e = float(np.sum(step.dissolved)), float(np.sum(step.precipitated)), float(np.sum(step.exported))
        self.dissolved += d
        self.precipitated += p
        self.exported += e
        self.solution = step.mass_in_solution_after
        self.scale = max(self.scale, abs(self.solution), abs(self.dissolved), abs(self.precipitated),
                         abs(self.exported), abs(step.mass_in_solution_before))

    def set_solution(self, V_int, C_int, V_pore, C_pore) -> None:
        """Re-evaluate the mass in solution (after volumes changed; pair with export())."""
        self.solution = float(dot(np.atleast_1d(V_int), np.atleast_1d(C_int))
                              + dot(np.atleast_1d(V_pore), np.atleast_1d(C_pore)))
        self.scale = max(self.scale, abs(self.solution))

    def export(self, mass: float) -> None:
        self.exported += float(mass)
        self.scale = max(self.scale, abs(self.exported))

    def imbalance(self) -> float:
        return (self.solution - self.initial_solution) - (self.dissolved - self.precipitated - self.exported)

    def relative_error(self) -> float:
        return abs(self.imbalance()) / self.scale if self.scale > 0 else 0.0

