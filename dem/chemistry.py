"""Pressure-solution contact law (Zheng & Elsworth 2012, section 2, Eq. 2-17; section 3.2, Eq. 19-25).

Numba kernels work on plain per-contact arrays (struct of arrays); thin Python wrappers
validate input and evaluate temperature-dependent parameters (dem.params). Units: SI;
concentrations are mass concentrations (kg SiO2 per m³ of fluid).

A chemical step of the compaction driver, in order (see docs/chemistry.md):

1. ``law = contact_law(params, T, F_n, r_i, r_j, d, dim)``  geometry, σ_a, σ_c, kinetic
   dissolution rate, D1, stressed solubility (Eq. 3-7, 10-11, 14).
2. ``dt = chemical_time_step(law, elastic_overlap)``       adaptive Δt.
3. ``D2 = precipitation_conductance(...)`` per pore         (Eq. 12, 14).
4. ``st = update_concentrations(dt, C_int, C_pore, ...)``   implicit, mass-conserving Eq. 13.
5. ``U_dot = chemical_overlap_rate(st.dissolution_rate, law.area, rho_g)``; u_ch += U_dot·dt
   (or the dashpot form, Eq. 24-25); ``creep_closure`` is the exact-lens form of U_dot·dt.
6. ``dr, m = precipitation_delta_r(st.precipitated, ...)``  grain growth (Eq. 15-17);
   ``scale_growth_to_volume`` makes the union (porosity) gain exactly the deposited volume.
7. ``budget.record(st)``                                    mass budget check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from chemcompact_core.errors import InputError, require
from dem.params import R_GAS, QuartzParams

# ----------------------------------------------------------------------------- geometry


@njit(cache=True)
def _half_width2(a, b, dd):
    """(h², d(h²)/d(overlap)) of two circles/spheres of radii a, b at centre distance dd: h = d_c/2."""
    if dd >= a + b:
        return 0.0, 0.0
    if dd <= abs(a - b):
        rmin = min(a, b)
        return rmin * rmin, 0.0  # one grain inside the other: full great circle (clamped)
    x = (dd * dd + a * a - b * b) / (2.0 * dd)  # centre of i to the contact plane
    return max(a * a - x * x, 0.0), x * (1.0 - (a * a - b * b) / (dd * dd))


@njit(cache=True)
def _area_dln(h2, g, dim, t):
    """Contact area (π h² in 3-D, 2 h t in 2-D) and d ln A / d(overlap) from (h², d(h²)/dδ)."""
    if dim == 3:
        return math.pi * h2, (g / h2 if h2 > 0.0 else np.inf)
    return 2.0 * math.sqrt(h2) * t, (0.5 * g / h2 if h2 > 0.0 else np.inf)


@njit(cache=True)
def _geometry_kernel(ri, rj, d, dim, t, h_out, area_out, phi_out, dlnA_out):
    """Half contact width h = d_c/2 of two overlapping circles/spheres, contact area, φ (Eq. 3)
    and d(ln A)/d(overlap) at fixed radii (for the time-step control)."""
    for k in range(ri.size):
        rmin = min(ri[k], rj[k])
        h2, g = _half_width2(ri[k], rj[k], d[k])
        h_out[k] = math.sqrt(h2)
        area_out[k], dlnA_out[k] = _area_dln(h2, g, dim, t)
        phi_out[k] = h2 / (rmin * rmin) if dim == 3 else math.sqrt(h2) / rmin


@njit(cache=True)
def _lens(a, b, s, dim, t):
    """Overlap lens of radii a, b at centre distance s: volume (3-D) or area × t (2-D), as
    chemcompact_core.geometry.lens_volume / lens_area."""
    if s <= abs(a - b):
        m = min(a, b)
        return 4.0 / 3.0 * math.pi * m ** 3 if dim == 3 else t * math.pi * m * m
    if s >= a + b:
        return 0.0
    if dim == 3:
        return math.pi * (a + b - s) ** 2 * (s * s + 2 * s * b - 3 * b * b + 2 * s * a + 6 * a * b - 3 * a * a) / (12 * s)
    ca = min(max((s * s + a * a - b * b) / (2 * s * a), -1.0), 1.0)
    cb = min(max((s * s + b * b - a * a) / (2 * s * b), -1.0), 1.0)
    k = max((-s + a + b) * (s + a - b) * (s - a + b) * (s + a + b), 0.0)
    return t * (a * a * math.acos(ca) + b * b * math.acos(cb) - 0.5 * math.sqrt(k))


@njit(cache=True)
def _closure_kernel(V, ri, rj, d, w, dim, t, out):
    """Per contact the approach Δu with lens(d − Δu) − lens(d) = V / w (see creep_closure).
    Returns the index of a dissolving contact without contact area, or -1."""
    for k in range(V.size):
        out[k] = 0.0
        if not V[k] > 0.0:
            continue
        a, b, s0, Vw = ri[k], rj[k], d[k], V[k] / w[k]
        h2, g = _half_width2(a, b, s0)
        A, dln = _area_dln(h2, g, dim, t)
        if not A > 0.0:
            return k
        dln = dln if math.isfinite(dln) else 0.0
        u = Vw / A
        if u * dln < 1e-4:      # quadratic series: A Δu + ½ A' Δu² = V
            out[k] = 2.0 * Vw / (A + math.sqrt(A * A + 2.0 * A * dln * Vw))
            continue
        L0 = _lens(a, b, s0, dim, t)
        prev = np.inf
        for _ in range(30):   # Δlens convex in Δu: from the slab value Newton decreases monotonically
            q = max(s0 - u, 1e-300)
            hq, gq = _half_width2(a, b, q)
            Aq, _ = _area_dln(hq, gq, dim, t)
            step = ((_lens(a, b, q, dim, t) - L0) - Vw) / Aq
            u -= step
            if abs(step) <= 1e-13 * u or abs(step) >= prev:   # converged, or at the round-off of Δlens
                break
            prev = abs(step)
        out[k] = u
    return -1


def contact_geometry(r_i, r_j, d, dim: int, thickness: float = 1.0):
    """Contact chord/diameter d_c, area A_c (π d_c²/4 in 3-D, d_c·t in 2-D), φ (Eq. 3) and
    d ln A_c / dδ from radii and centre distance. Returns (d_c, area, phi, dlnA_ddelta)."""
    r_i, r_j, d = _as_f64(r_i, "r_i"), _as_f64(r_j, "r_j"), _as_f64(d, "d")
    _check_dim(dim)
    require(r_i.shape == r_j.shape == d.shape, "r_i, r_j and d differ in shape: give one entry per contact")
    require(np.all(r_i > 0) and np.all(r_j > 0), "a contact radius is not positive: give radii > 0")
    require(np.all(d > 0), "a centre distance is not positive: give distances > 0")
    require(thickness > 0, f"thickness {thickness:g} m is not positive: give t > 0")
    h = np.empty_like(d)
    area = np.empty_like(d)
    phi = np.empty_like(d)
    dln = np.empty_like(d)
    _geometry_kernel(r_i, r_j, d, int(dim), float(thickness), h, area, phi, dln)
    return 2.0 * h, area, phi, dln


# ----------------------------------------------------------------------------- rates


@njit(cache=True)
def _rate_kernel(F, area, ri, rj, d, sigma_c, pref, rho_g, sig_out, udot_out, smax_out):
    """σ_a = F/A_c; ε̇ = 3 V_m² k+ (σ_a - σ_c)/(R T d_g) (Eq. 6) with d_g = r_i + r_j;
    U̇ = ε̇ d (Eq. 7); dM_diss/dt = ρ_g A_c U̇ (Eq. 8-10, consistent form). pref = 3 V_m² k+/(R T)."""
    for k in range(F.size):
        if area[k] > 0.0 and F[k] > 0.0:
            s = F[k] / area[k]
        else:
            s = 0.0
        sig_out[k] = s
        if s > sigma_c:
            eps = pref * (s - sigma_c) / (ri[k] + rj[k])
            u = eps * d[k]
            udot_out[k] = u
            smax_out[k] = rho_g * area[k] * u
        else:
            udot_out[k] = 0.0
            smax_out[k] = 0.0


@njit(cache=True)
def _d1_kernel(h, dim, t, omega, Db, a, out):
    """Film diffusion conductance D1 (m³/s), Eq. 11/14.
    3-D: 2π ω D_b / ln(d_c/2a), ln floored at 1 (d_c/2 >= e·a).
    2-D strip of width d_c, thickness t: two 1-D film paths of length (d_c/2 - a) and section ω t:
    D1 = 2 ω t D_b / (d_c/2 - a), with d_c/2 floored at e·a as in 3-D."""
    e = math.e
    for k in range(h.size):
        R = h[k]
        R = max(R, e * a)
        if dim == 3:
            out[k] = 2.0 * math.pi * omega * Db / math.log(R / a)
        else:
            out[k] = 2.0 * omega * t * Db / (R - a)


@dataclass(frozen=True)
class ContactLaw:
    """Per-contact state of the pressure-solution law at one instant (arrays of length M)."""

    d_c: np.ndarray          # m, contact chord (2-D) / diameter (3-D)
    area: np.ndarray         # m², contact area (Eq. 9)
    phi: np.ndarray          # -, contact area / great-circle area of the smaller grain (Eq. 3)
    sigma_a: np.ndarray      # Pa, F_n / A_c (Eq. 3)
    sigma_c: float           # Pa, Eq. 4
    U_dot_kinetic: np.ndarray  # m/s, Eq. 6-7 (0 where σ_a <= σ_c)
    S_max: np.ndarray        # kg/s, kinetic dissolution mass rate ρ_g A_c U̇ (Eq. 10)
    D1: np.ndarray           # m³/s, Eq. 11/14
    C_eq_sigma: np.ndarray   # kg/m³, stressed solubility (cap on C_int)
    C_eq_h: float            # kg/m³, hydrostatic solubility
    dlnA_ddelta: np.ndarray  # 1/m, d ln A_c / d overlap
    dim: int
    thickness: float


CONTACT_AREAS = ("chord", "eq9")
"""Contact area of σ_a in 2-D: "chord" (default) the strip d_c·t of two disks of thickness t;
"eq9" the paper's literal (π/4) d_c² (Eq. 9) with the force normalisation of :func:`contact_law`.
In 3-D both are π d_c²/4."""
DEFAULT_EQ9_FORCE_LENGTH = 180e-6
"""m, ℓ_F of the "eq9" area: the out-of-plane length over which a 2-D contact's line force F/t is
taken as a point force, fixed for every pack (the paper's reference grain, 180 µm, Figs. 10-11)."""


def contact_law(params: QuartzParams, T: float, F_n, r_i, r_j, d, dim: int,
                thickness: float | None = None, contact_area: str = "chord",
                force_length: float = DEFAULT_EQ9_FORCE_LENGTH) -> ContactLaw:
    """Evaluate geometry, stresses and rates of every contact (Eq. 3-7, 10, 11, 14).

    F_n: normal contact force (N, compression positive; per thickness t in 2-D the force is the
    force on a disk of thickness t). r_i, r_j: radii; d: centre distance.

    ``contact_area="eq9"`` (2-D only; 3-D is unchanged): σ_a = F_eq / ((π/4) d_c²), the literal
    Eq. 9 area, with the stated force normalisation F_eq = (F/t) · ℓ_F: the contact's line force
    F/t (N/m) acts over the fixed length ``force_length`` ℓ_F (m), the same for every grain size.
    φ = (d_c/2r_min)² (Eq. 3, area over the great circle) and d ln A/dδ follow that area. The
    dissolved mass stays that of the 2-D approach, S = ρ_g (d_c t) U̇ (``area``), so the mass
    budget and the creep closure are those of the disks; D1 keeps its 2-D strip form. Against the
    default this multiplies σ_a by (4/π) ℓ_F/d_c: a contact narrower than ℓ_F is stressed more,
    so under the same stress a finer pack must grow relatively wider contacts to arrest.
    """
    T = params.check_T_water(T)
    t = params.thickness_2d if thickness is None else float(thickness)
    require(contact_area in CONTACT_AREAS,
            f"contact_area {contact_area!r} is unknown: use one of {', '.join(map(repr, CONTACT_AREAS))}")
    F = _as_f64(F_n, "F_n")
    require(np.all(F >= 0), f"a normal force is negative (min {F.min() if F.size else 0:g} N): "
            "give compressive forces >= 0")
    d_c, area, phi, dln = contact_geometry(r_i, r_j, d, dim, t)
    require(F.shape == area.shape, "F_n and d differ in shape: give one entry per contact")
    r_i, r_j, d = _as_f64(r_i, "r_i"), _as_f64(r_j, "r_j"), _as_f64(d, "d")
    sc = params.sigma_c(T)
    pref = 3.0 * params.V_m ** 2 * params.k_plus(T) / (R_GAS * T)
    sig = np.empty_like(F)
    udot = np.empty_like(F)
    smax = np.empty_like(F)
    if contact_area == "eq9" and dim == 2:
        require(isinstance(force_length, (int, float)) and math.isfinite(force_length) and force_length > 0,
                f"force_length {force_length!r} m is not positive: give the eq9 force length > 0 (e.g. 180e-6)")
        _, a9, phi, dln = contact_geometry(r_i, r_j, d, 3, t)   # (π/4) d_c², (d_c/2 r_min)², its d ln A/dδ
        _rate_kernel(F * (float(force_length) / t), a9, r_i, r_j, d, sc, pref, params.rho_g, sig, udot, smax)
        smax = params.rho_g * area * udot                       # mass of the 2-D approach (strip d_c·t)
    else:
        _rate_kernel(F, area, r_i, r_j, d, sc, pref, params.rho_g, sig, udot, smax)
    D1 = np.empty_like(F)
    _d1_kernel(0.5 * d_c, int(dim), t, params.omega, params.D_b(T), params.a, D1)
    ceq = params.solubility(T)
    return ContactLaw(d_c=d_c, area=area, phi=phi, sigma_a=sig, sigma_c=sc, U_dot_kinetic=udot,
                      S_max=smax, D1=D1, C_eq_sigma=params.stressed_solubility(sig, T), C_eq_h=ceq,
                      dlnA_ddelta=dln, dim=int(dim), thickness=t)


def precipitation_conductance(params: QuartzParams, T: float, V_pore, A_free=None,
                              A_over_M: float | None = None):
    """D2 = V_p (A/M) k− (m³/s), Eq. 12/14, per pore reservoir.

    A/M is params.A_over_M if set (m²/kg), else geometric: A/M = roughness·A_free/(ρ_w V_p), so
    D2 = roughness · A_free · k− / ρ_w. V_pore: the pore volume V_p of Eq. 12 (m³).
    """
    T = params.check_T_water(T)
    V = np.atleast_1d(_as_f64(V_pore, "V_pore"))
    require(np.all(V > 0), "a pore volume is not positive: give V_pore > 0")
    km = params.k_minus(T)
    aom = A_over_M if A_over_M is not None else params.A_over_M
    if aom is not None:
        return V * aom * km
    require(A_free is not None, "A/M is geometric but A_free is missing: give the free grain surface "
            "area per pore (m², m·t in 2-D)")
    A = np.broadcast_to(np.atleast_1d(_as_f64(A_free, "A_free")), V.shape).copy()
    require(np.all(A >= 0), "a free surface area is negative: give A_free >= 0")
    return params.surface_roughness * A * km / params.water_density(T)


def paper_compartment_volumes(V_p, n_contacts):
    """Eq. 13 read as a two-compartment balance: film V_int = V_p/4, pore V_pore = V_p/2.

    For a reservoir of pore volume V_p shared by n contacts, the film volume V_p/4 is split
    evenly: V_int per contact = V_p/(4 n). Returns (V_int_per_contact, V_pore_compartment).
    """
    V_p = np.asarray(V_p, dtype=float)
    n = np.asarray(n_contacts, dtype=float)
    require(np.all(V_p > 0), "a pore volume is not positive: give V_p > 0")
    require(np.all(n >= 1), "a pore has no contact: give n_contacts >= 1")
    return V_p / (4.0 * n), V_p / 2.0


def chemical_overlap_rate(dissolution_rate, area, rho_g: float):
    """U̇ch = (dM_diss/dt) / (ρ_g A_c) (Eq. 9 inverted): the approach rate that removes exactly
    the dissolved mass. Equals law.U_dot_kinetic where the film is not saturated."""
    s = np.asarray(dissolution_rate, dtype=float)
    A = np.asarray(area, dtype=float)
    out = np.zeros_like(s)
    m = A > 0
    out[m] = s[m] / (rho_g * A[m])
    return out


def creep_closure(dissolved_volume, r_i, r_j, d, dim: int, thickness: float = 1.0, weight=None):
    """Approach Δu of each contact that removes exactly ``dissolved_volume`` (m³) of solid from the
    union of the grains (Eq. 8-9, 19 to all orders): lens(d − Δu) − lens(d) = V / w, with the lens
    area × t (2-D) or volume (3-D) at the given radii and centre distance d. ``weight`` w = 1 for
    a pair, 1/2 for a wall half-contact (d = 2 × centre-to-wall distance, the mirror pair: the
    wall cap is half the mirror lens). To first order Δu = V/(w A_c), the slab of Eq. 9; the exact
    increment is smaller by about ½ Δu d ln A_c/dδ (lens widens as it deepens). Small increments
    (Δu d ln A/dδ < 1e-4) use the quadratic series, larger ones Newton on the closed-form lens."""
    V = np.asarray(dissolved_volume, dtype=float)
    ri, rj, dd = _as_f64(r_i, "r_i"), _as_f64(r_j, "r_j"), _as_f64(d, "d")
    w = np.ones_like(dd) if weight is None else np.asarray(weight, dtype=float)
    require(V.shape == ri.shape == rj.shape == dd.shape == w.shape,
            "dissolved_volume, r_i, r_j, d and weight differ in shape: give one entry per contact")
    _check_dim(dim)
    require(thickness > 0, f"thickness {thickness:g} m is not positive: give t > 0")
    require(bool(np.all(ri > 0) and np.all(rj > 0)), "a contact radius is not positive: give radii > 0")
    require(bool(np.all(dd > 0)), "a centre distance is not positive: give distances > 0")
    out = np.zeros_like(dd)
    bad = _closure_kernel(np.ascontiguousarray(V), ri, rj, dd, np.ascontiguousarray(w), int(dim), float(thickness), out)
    require(bad < 0, "a contact dissolves without contact area: give overlapping grains")
    return out


# ----------------------------------------------------------------------------- concentrations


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
def _solve_conc_kernel(dt, C_old, Cp_old, pore, V_int, V_pore, D1, smax, cap, D2, ceq, X, cin,
                       C_new, Cp_new, s_out):
    """Backward-Euler balance of Eq. 13 for contacts (film compartments) coupled to pore
    reservoirs (arrowhead system per pore), with the complementarity C_int <= C_eq^σ on
    dissolving contacts. Exact piecewise-linear solve: O(M log M)."""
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
        # breakpoints of the piecewise-linear pore balance
        nb = 0
        bps = np.empty(2 * (hi - lo))
        for q in range(lo, hi):
            k = idx[q]
            if smax[k] > 0.0 and beta[k] > 0.0:
                bps[nb] = (cap[k] - aS[k]) / beta[k]
                bps[nb + 1] = (cap[k] - a0[k]) / beta[k]
                nb += 2
        bps = np.sort(bps[:nb])
        # locate the linear piece containing the root (G increasing)
        if nb == 0:
            probe = Cp_old[p]
        else:
            if _pore_G(bps[0], idx, lo, hi, aS, a0, beta, cap, smax, D1, b, Cp_old[p], D2[p], ceq[p],
                       X[p], cin[p]) > 0.0:
                probe = bps[0] - (abs(bps[0]) + 1.0)
            elif _pore_G(bps[nb - 1], idx, lo, hi, aS, a0, beta, cap, smax, D1, b, Cp_old[p], D2[p],
                         ceq[p], X[p], cin[p]) <= 0.0:
                probe = bps[nb - 1] + (abs(bps[nb - 1]) + 1.0)
            else:
                i0 = 0
                i1 = nb - 1  # G(bps[i0]) <= 0 < G(bps[i1])
                while i1 - i0 > 1:
                    im = (i0 + i1) // 2
                    if _pore_G(bps[im], idx, lo, hi, aS, a0, beta, cap, smax, D1, b, Cp_old[p], D2[p],
                               ceq[p], X[p], cin[p]) <= 0.0:
                        i0 = im
                    else:
                        i1 = im
                probe = 0.5 * (bps[i0] + bps[i1])
        # exact linear solve on that piece (Sherman-Morrison / arrowhead elimination)
        c1 = b + D2[p] + X[p]
        c0 = b * Cp_old[p] + D2[p] * ceq[p] + X[p] * cin[p]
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
        cp = c0 / c1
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
    Ci = _as_f64(C_int, "C_int").ravel()
    M = Ci.size
    Cp = np.atleast_1d(_as_f64(C_pore, "C_pore")).ravel()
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
        a = np.ascontiguousarray(np.broadcast_to(np.atleast_1d(_as_f64(x, name)), (n,)), dtype=np.float64)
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
    m0 = float(np.dot(Vi, Ci) + np.dot(Vp, Cp))
    m1 = float(np.dot(Vi, Cn) + np.dot(Vp, Cpn))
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
    solution; it stays at round-off (< 1e-9) when every step comes from update_concentrations.
    """

    def __init__(self, V_int, C_int, V_pore, C_pore):
        self.initial_solution = float(np.dot(np.atleast_1d(V_int), np.atleast_1d(C_int))
                                      + np.dot(np.atleast_1d(V_pore), np.atleast_1d(C_pore)))
        self.solution = self.initial_solution
        self.dissolved = 0.0
        self.precipitated = 0.0
        self.exported = 0.0
        self._scale = abs(self.initial_solution)

    def record(self, step: ConcentrationStep) -> None:
        d, p, e = float(np.sum(step.dissolved)), float(np.sum(step.precipitated)), float(np.sum(step.exported))
        self.dissolved += d
        self.precipitated += p
        self.exported += e
        self.solution = step.mass_in_solution_after
        self._scale = max(self._scale, abs(self.solution), abs(self.dissolved), abs(self.precipitated),
                          abs(self.exported), abs(step.mass_in_solution_before))

    def set_solution(self, V_int, C_int, V_pore, C_pore) -> None:
        """Re-evaluate the mass in solution (after volumes changed; pair with export())."""
        self.solution = float(np.dot(np.atleast_1d(V_int), np.atleast_1d(C_int))
                              + np.dot(np.atleast_1d(V_pore), np.atleast_1d(C_pore)))
        self._scale = max(self._scale, abs(self.solution))

    def export(self, mass: float) -> None:
        self.exported += float(mass)
        self._scale = max(self._scale, abs(self.exported))

    def imbalance(self) -> float:
        return (self.solution - self.initial_solution) - (self.dissolved - self.precipitated - self.exported)

    def relative_error(self) -> float:
        return abs(self.imbalance()) / self._scale if self._scale > 0 else 0.0


# ----------------------------------------------------------------------------- reprecipitation
GROWTH_MODES = ("union", "sphere", "eq17")   # precipitation_delta_r / CompactionSettings.growth_mode


@njit(cache=True, inline="always")
def _cap(a, b, dd, dim, t):
    """Surface of grain a (radius a) inside its contact with grain b at centre distance dd: the
    spherical cap (3-D) or the arc inside the lens × t (2-D); 0 when apart."""
    if dd >= a + b:
        return 0.0
    x = (dd * dd + a * a - b * b) / (2.0 * dd)  # centre of grain a to the contact plane
    if x > a:
        return 0.0
    x = max(x, -a)
    if dim == 3:
        return 2.0 * math.pi * a * (a - x)
    h = math.sqrt(max(a * a - x * x, 0.0))
    return 2.0 * a * math.atan2(h, x) * t


@njit(cache=True)
def _free_area_kernel(radii, ci, cj, d, dim, t, out):
    n = radii.size
    for g in range(n):
        r = radii[g]
        out[g] = 4.0 * math.pi * r * r if dim == 3 else 2.0 * math.pi * r * t
    for k in range(ci.size):
        out[ci[k]] -= _cap(radii[ci[k]], radii[cj[k]], d[k], dim, t)
        out[cj[k]] -= _cap(radii[cj[k]], radii[ci[k]], d[k], dim, t)
    for g in range(n):
        out[g] = max(out[g], 0.0)


@njit(cache=True)
def _cap_kernel(ri, rj, d, dim, t, out_i, out_j):
    for k in range(d.size):
        out_i[k] = _cap(ri[k], rj[k], d[k], dim, t)
        out_j[k] = _cap(rj[k], ri[k], d[k], dim, t)


def contact_cap_areas(r_i, r_j, d, dim: int, thickness: float = 1.0):
    """(cap on grain i, cap on grain j) of each contact: the surface free_surface_area subtracts."""
    ri, rj, dd = _as_f64(r_i, "r_i"), _as_f64(r_j, "r_j"), _as_f64(d, "d")
    _check_dim(dim)
    require(ri.shape == rj.shape == dd.shape, "r_i, r_j and d differ in shape: give one entry per contact")
    out_i, out_j = np.empty_like(dd), np.empty_like(dd)
    _cap_kernel(ri, rj, dd, int(dim), float(thickness), out_i, out_j)
    return out_i, out_j


def free_surface_area(radii, i, j, d, dim: int, thickness: float = 1.0):
    """Approximate free (pore-wall) surface of each grain: sphere area minus the caps cut off by
    its contacts (3-D), or perimeter·t minus the arcs inside the contact lenses (2-D; the arc is
    the exact derivative dA/dr of the truncated disk, slightly longer than the chord). Overlapping
    caps are not corrected (clipped at >= 0)."""
    rad = _as_f64(radii, "radii")
    ci = np.ascontiguousarray(np.asarray(i, dtype=np.int64))
    cj = np.ascontiguousarray(np.asarray(j, dtype=np.int64))
    dd = _as_f64(d, "d")
    _check_dim(dim)
    require(ci.shape == cj.shape == dd.shape, "i, j and d differ in shape: give one entry per contact")
    if ci.size:
        require(min(ci.min(), cj.min()) >= 0 and max(ci.max(), cj.max()) < rad.size,
                "a contact index is outside the grain list: give i, j in 0..N-1")
    out = np.empty_like(rad)
    _free_area_kernel(rad, ci, cj, dd, int(dim), float(thickness), out)
    return out


def precipitation_delta_r(mass_per_pore, radii, rho: float, dim: int, thickness: float = 1.0,
                          wall_grain=None, wall_pore=None, wall_area=None, free_area=None,
                          mode: str = "sphere"):  # dem.compaction defaults to "union"
    """Isotropic grain growth from the mass precipitated in each pore during Δt (Eq. 15-17).

    Pore p's mass is shared among the grains walling it in proportion to their free wall area
    in that pore (Eq. 15-16): entries (wall_grain[e], wall_pore[e], wall_area[e]). For the single
    shared reservoir give free_area (per grain) instead. Δr solves the exact volume change
    ρ·4/3π((r+Δr)³ − r³) = M (3-D) or ρ·π t((r+Δr)² − r²) = M (2-D), so ρ·ΔV = M to round-off.
    Negative mass (pore-wall dissolution) shrinks grains. Returns (dr, mass_per_grain).

    mode="eq17": Δr = M_i^T / (ρ ΣA_i) (Eq. 17), the deposit thickness on the free surface: it
    conserves the volume of the contact-truncated grains (∂V/∂r = free area) to first order in
    Δr — use it when porosity is computed from the truncated solid, as in dem.twograin.

    mode="union": the Eq. 17 thickness as above (first order); a caller that can measure the solid
    volume the porosity sees then scales it with :func:`scale_growth_to_volume` so that volume
    gains exactly ΣM/ρ (dem.compaction does). "sphere" adds M/ρ to whole-grain volumes, so the
    part of the deposit inside contact lenses is lost to the union (the porosity).
    """
    require(mode in GROWTH_MODES, f"mode {mode!r} is unknown: use one of {', '.join(map(repr, GROWTH_MODES))}")
    rad = _as_f64(radii, "radii")
    _check_dim(dim)
    Mp = np.atleast_1d(_as_f64(mass_per_pore, "mass_per_pore"))
    if free_area is not None:
        require(Mp.size == 1, "free_area implies one shared pore but mass_per_pore has several entries: "
                "give wall_grain/wall_pore/wall_area")
        A = _as_f64(free_area, "free_area")
        require(A.shape == rad.shape, "free_area and radii differ in shape")
        wall_grain = np.arange(rad.size)
        wall_pore = np.zeros(rad.size, dtype=np.int64)
        wall_area = A
    require(wall_grain is not None and wall_pore is not None and wall_area is not None,
            "give free_area, or wall_grain, wall_pore and wall_area")
    wg = np.asarray(wall_grain, dtype=np.int64)
    wp = np.asarray(wall_pore, dtype=np.int64)
    wa = _as_f64(wall_area, "wall_area")
    require(np.all(wa >= 0), "a wall area is negative: give areas >= 0")
    tot = np.bincount(wp, weights=wa, minlength=Mp.size)
    share = np.zeros_like(wa)
    ok = tot[wp] > 0
    share[ok] = wa[ok] / tot[wp][ok]
    # pores with mass but no wall area cannot deposit
    require(np.all((tot > 0) | (Mp == 0)), "a pore has precipitated mass but no free wall area: "
            "check wall_area")
    mg = np.bincount(wg, weights=Mp[wp] * share, minlength=rad.size)
    if mode in ("eq17", "union"):
        Ag = np.bincount(wg, weights=wa, minlength=rad.size)
        dr = np.zeros_like(rad)
        ok = Ag > 0
        dr[ok] = mg[ok] / (rho * Ag[ok])
        return dr, mg
    if dim == 3:
        V0 = rad ** 3
        V1 = V0 + 3.0 * mg / (4.0 * math.pi * rho)
        require(np.all(V1 > 0), "precipitation would dissolve a grain entirely: reduce the time step")
        r1 = np.cbrt(V1)
        x = 3.0 * mg / (4.0 * math.pi * rho)  # r1³ - r³, stable form of r1 - r
        return x / (r1 * r1 + r1 * rad + rad * rad), mg
    else:
        V0 = rad ** 2
        V1 = V0 + mg / (math.pi * thickness * rho)
        require(np.all(V1 > 0), "precipitation would dissolve a grain entirely: reduce the time step")
        r1 = np.sqrt(V1)
        return (mg / (math.pi * thickness * rho)) / (r1 + rad), mg


def scale_growth_to_volume(radii, dr, volume: float, solid_volume, rel_tol: float = 1e-10,
                           max_iter: int = 12, floor_rel: float = 1e-14):
    """Scale the growth shape ``dr`` (e.g. the Eq. 17 thickness, Σ A_free,i dr_i = volume to first
    order) by λ so that the solid volume the porosity sees gains exactly ``volume`` (m³):
    solid_volume(radii + λ dr) − solid_volume(radii) = volume to ``rel_tol`` of |volume|.

    ``solid_volume(r)`` is the caller's measure at fixed centres (exact union area × t in 2-D;
    the pairwise volume in 3-D). The deposit that falls inside contact lenses (Eq. 17 to second
    order: the curvature of the free surface and the growth of the lenses) is so made up by a
    common factor λ = 1 + O(Δr/r), found by a secant iteration on λ that starts from the first-order
    slope ``volume`` (λ kept in [0.5, 2]; 4.1 evaluations of the measure per call, the start
    included, in the 300-disk compaction benchmark, where the fixed slope took 8).
    The miss is counted beyond floor_rel × solid_volume(radii), the round-off of the measure (for
    the exact 2-D union about 3e-15 of the solid on 36 disks, 3-5e-14 on 300; 1e-16 for the 3-D
    pairwise volume), which a tiny
    step cannot resolve: iteration stops at |miss| <= rel_tol |volume| + floor/10, or within
    rel_tol |volume| + floor once an iteration no longer halves the miss (f is then round-off), or
    after max_iter, keeping the best λ; the returned error is max(|miss| − floor, 0)/|volume|.
    (Without the second rule, as before 2026-12-24, 30 % of the steps of the 300-disk compaction
    benchmark chased the round-off through all max_iter iterations, ~8 evaluations per step.)
    Returns (λ dr, that error, solid_volume(radii + λ dr) − solid_volume(radii))."""
    r0 = np.asarray(radii, dtype=float)
    g = np.asarray(dr, dtype=float)
    require(g.shape == r0.shape, "dr and radii differ in shape")
    require(math.isfinite(volume), f"growth volume {volume!r} m3 is not finite")
    if volume == 0.0 or not np.any(g != 0.0):
        return np.zeros_like(g), 0.0, 0.0
    V0 = float(solid_volume(r0))
    floor = floor_rel * abs(V0)

    def f(lam):
        r1 = r0 + lam * g
        require(np.all(r1 > 0), "growth would dissolve a grain entirely: reduce the time step")
        dv = float(solid_volume(r1)) - V0
        return dv - volume, dv

    lam, (f0, dv) = 1.0, f(1.0)
    best = (abs(f0), lam, dv)
    slope = volume
    for _ in range(max_iter):
        if best[0] <= rel_tol * abs(volume) + 0.1 * floor:   # a little below the floor: best of a few tries
            break
        # first step with the first-order slope d(solid)/dλ = volume (off by O(Δr/r)); then the secant
        # slope, taken only where the change of f stands well above the measure's round-off and the
        # slope stays within [0.5, 2] × volume, so that round-off in f cannot throw it off
        lam1 = min(max(lam - f0 / slope, 0.5), 2.0)
        f1, dv = f(lam1)
        if lam1 != lam and abs(f1 - f0) > 100.0 * floor:
            s = (f1 - f0) / (lam1 - lam)
            if 0.5 <= s / volume <= 2.0:
                slope = s
        lam, f0 = lam1, f1
        stalled = abs(f0) > 0.5 * best[0]
        if abs(f0) < best[0]:
            best = (abs(f0), lam, dv)
        if stalled and best[0] <= rel_tol * abs(volume) + floor:   # at the round-off: f is noise
            break
    err, lam, dv = best
    return lam * g, max(err - floor, 0.0) / abs(volume), dv


def grain_volume(radii, dim: int, thickness: float = 1.0):
    """Full sphere/disk volume (overlaps ignored), for budget checks of precipitation_delta_r."""
    r = np.asarray(radii, dtype=float)
    return 4.0 / 3.0 * math.pi * r ** 3 if dim == 3 else math.pi * thickness * r ** 2


# ----------------------------------------------------------------------------- dashpot (Eq. 20-25)


def dashpot_viscosity(force, U_dot):
    """D = f / U̇ch (Eq. 25); inf where the contact does not creep."""
    f = np.asarray(force, dtype=float)
    u = np.asarray(U_dot, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(u > 0, f / np.where(u > 0, u, 1.0), np.inf)


@njit(cache=True)
def _dashpot_kernel(f, du, K, D, dt, out):
    for k in range(f.size):
        c = 0.0 if not math.isfinite(D[k]) else dt / (2.0 * D[k])
        out[k] = (du[k] + (1.0 / K[k] - c) * f[k]) / (1.0 / K[k] + c)


def dashpot_force_update(f_t, du, K, D, dt: float):
    """Eq. 24 (compression positive): f^{t+1} = [Δu + (1/K − Δt/2D) f^t] / (1/K + Δt/2D).

    Central-difference (trapezoidal) Maxwell element: spring K in series with dashpot D.
    du = u^{t+1} − u^t is the total normal approach increment over dt.
    """
    f = _as_f64(f_t, "f_t")
    du_ = np.ascontiguousarray(np.broadcast_to(_as_f64(du, "du"), f.shape), dtype=np.float64)
    K_ = np.ascontiguousarray(np.broadcast_to(_as_f64(K, "K"), f.shape), dtype=np.float64)
    D_ = np.ascontiguousarray(np.broadcast_to(_as_f64(D, "D", allow_inf=True), f.shape), dtype=np.float64)
    require(np.all(K_ > 0), "a contact stiffness is not positive: give K > 0")
    require(np.all(D_ > 0), "a dashpot viscosity is not positive: give D > 0 (inf for none)")
    out = np.empty_like(f)
    _dashpot_kernel(f, du_, K_, D_, float(dt), out)
    return out


# ----------------------------------------------------------------------------- time step


def chemical_time_step(law: ContactLaw, elastic_overlap, U_dot=None, frac_overlap: float = 0.05,
                       frac_stress: float = 0.05, dt_max: float = np.inf) -> float:
    """Δt such that U̇ch Δt <= frac_overlap · (elastic overlap) at every creeping contact and the
    contact-area growth changes σ_a by at most frac_stress · (σ_a − σ_c) (at constant force:
    Δσ_a ≈ σ_a · (d ln A/dδ) · U̇ Δt). U_dot defaults to law.U_dot_kinetic."""
    u = law.U_dot_kinetic if U_dot is None else np.asarray(U_dot, dtype=float)
    de = np.asarray(elastic_overlap, dtype=float)
    require(de.shape == u.shape, "elastic_overlap and U_dot differ in shape: give one entry per contact")
    m = u > 0
    dt = float(dt_max)
    if not np.any(m):
        return dt
    require(np.all(de[m] > 0), "a creeping contact has no elastic overlap: give elastic overlaps > 0")
    dt = min(dt, float(np.min(frac_overlap * de[m] / u[m])))
    drive = law.sigma_a[m] - law.sigma_c
    rate = law.sigma_a[m] * law.dlnA_ddelta[m] * u[m]
    ok = rate > 0
    if np.any(ok):
        dt = min(dt, float(np.min(frac_stress * drive[ok] / rate[ok])))
    return dt


# ----------------------------------------------------------------------------- helpers


def _as_f64(x, name, allow_inf=False):
    try:
        a = np.ascontiguousarray(np.asarray(x, dtype=np.float64))
    except (TypeError, ValueError):
        raise InputError(f"{name} is not numeric: give an array of floats") from None
    ok = ~np.isnan(a) if allow_inf else np.isfinite(a)
    require(np.all(ok), f"{name} has a non-finite value: give finite numbers")
    return a


def _check_dim(dim):
    require(dim in (2, 3), f"dim {dim!r} is not 2 or 3: give dim=2 (disks) or dim=3 (spheres)")
