"""Pressure-solution contact law (Zheng & Elsworth 2012, section 2, Eq. 2-17; section 3.2, Eq. 19-25).

Numba kernels work on plain per-contact arrays (struct of arrays); thin Python wrappers
validate input and evaluate temperature-dependent parameters (dem.params). Units: SI;
concentrations are mass concentrations (kg SiO2 per m³ of fluid).

Submodules: :mod:`~dem.chemistry.geometry` (lens and cap of a contact, Eq. 3, 8-9),
:mod:`~dem.chemistry.law` (stresses and rates, Eq. 3-7, 10-11, 14), :mod:`~dem.chemistry.transport`
(films and pores, Eq. 11-14), :mod:`~dem.chemistry.growth` (reprecipitation, Eq. 15-17) and
:mod:`~dem.chemistry.reference` (paper formulas the driver does not run: Eq. 9 slab rate, Eq. 13
compartments, Eq. 20-25 dashpot).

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

from dem.chemistry.geometry import (
    contact_cap_areas,
    contact_geometry,
    creep_closure,
    free_surface_area,
)
from dem.chemistry.growth import (
    GROWTH_MODES,
    precipitation_delta_r,
    scale_growth_to_volume,
)
from dem.chemistry.law import (
    CONTACT_AREAS,
    DEFAULT_EQ9_FORCE_LENGTH,
    ContactLaw,
    chemical_time_step,
    contact_law,
)
from dem.chemistry.reference import (
    chemical_overlap_rate,
    dashpot_force_update,
    dashpot_viscosity,
    grain_volume,
    paper_compartment_volumes,
)
from dem.chemistry.transport import (
    ConcentrationStep,
    MassBudget,
    drained_volume_change,
    precipitation_conductance,
    update_concentrations,
)

__all__ = [
    "CONTACT_AREAS",
    "DEFAULT_EQ9_FORCE_LENGTH",
    "GROWTH_MODES",
    "ConcentrationStep",
    "ContactLaw",
    "MassBudget",
    "chemical_overlap_rate",
    "chemical_time_step",
    "contact_cap_areas",
    "contact_geometry",
    "contact_law",
    "creep_closure",
    "dashpot_force_update",
    "dashpot_viscosity",
    "drained_volume_change",
    "free_surface_area",
    "grain_volume",
    "paper_compartment_volumes",
    "precipitation_conductance",
    "precipitation_delta_r",
    "scale_growth_to_volume",
    "update_concentrations",
]
