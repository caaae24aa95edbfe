"""Pressure-solution contact law (Zheng & Elsworth 2012, section 2, Eq. 3-7, 10-11, 14).

Per contact at one instant: apparent stress σ_a = F/A_c (Eq. 3), critical stress σ_c (Eq. 4),
the kinetic approach rate U̇ (Eq. 6-7) and dissolution mass rate (Eq. 8-10), the film
conductance D1 (Eq. 11/14, a function of the contact geometry) and the stressed solubility; and
the adaptive chemical time step over those rates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from chemcompact_core.errors import require
from dem.chemistry.checks import as_f64
from dem.chemistry.geometry import contact_geometry
from dem.params import R_GAS, QuartzParams

__all__ = ["CONTACT_AREAS", "DEFAULT_EQ9_FORCE_LENGTH", "ContactLaw", "chemical_time_step", "contact_law"]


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
    F = as_f64(F_n, "F_n")
    require(np.all(F >= 0), f"a normal force is negative (min {F.min() if F.size else 0:g} N): "
            "give compressive forces >= 0")
    d_c, area, phi, dln = contact_geometry(r_i, r_j, d, dim, t)
    require(F.shape == area.shape, "F_n and d differ in shape: give one entry per contact")
    r_i, r_j, d = as_f64(r_i, "r_i"), as_f64(r_j, "r_j"), as_f64(d, "d")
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
