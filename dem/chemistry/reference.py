"""Formulas of the paper that the compaction driver does not run, kept to check against it.

The compartment volumes of Eq. 13 as a closed form, the slab approach rate of Eq. 9 (the driver
uses its exact-lens form :func:`dem.chemistry.geometry.creep_closure`), the whole-grain volume
for budget checks of the growth, and the Maxwell dashpot of the contact creep (Eq. 20-25; the
driver carries the chemical overlap u_ch instead).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from chemcompact_core.errors import require
from dem.chemistry.checks import as_f64

__all__ = ["chemical_overlap_rate", "dashpot_force_update", "dashpot_viscosity", "grain_volume",
           "paper_compartment_volumes"]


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
    f = as_f64(f_t, "f_t")
    du_ = np.ascontiguousarray(np.broadcast_to(as_f64(du, "du"), f.shape), dtype=np.float64)
    K_ = np.ascontiguousarray(np.broadcast_to(as_f64(K, "K"), f.shape), dtype=np.float64)
    D_ = np.ascontiguousarray(np.broadcast_to(as_f64(D, "D", allow_inf=True), f.shape), dtype=np.float64)
    require(np.all(K_ > 0), "a contact stiffness is not positive: give K > 0")
    require(np.all(D_ > 0), "a dashpot viscosity is not positive: give D > 0 (inf for none)")
    out = np.empty_like(f)
    _dashpot_kernel(f, du_, K_, D_, float(dt), out)
    return out

