"""Chemical (pressure-solution) compaction driver: couples dem.chemistry to the DEM engine.

Two time scales (Zheng & Elsworth 2012, Fig. 2): a chemical step Δt, adaptive
(:func:`dem.chemistry.chemical_time_step`: the largest chemical overlap increment is at most
``frac_overlap`` of that contact's elastic overlap, and σ_a of a creeping contact changes by at
most ``frac_stress`` of its driving stress σ_a − σ_c; Δt grows at most ×1.5 per step), followed
by quasi-static mechanical re-equilibration (:meth:`Simulation.relax`) with the wall servo
holding the applied effective stress. Each contact is a spring in series with a dashpot whose
creep rate is the chemical rate (Eq. 19-25): the chemical overlap u_ch carries no force.
Reprecipitation grows the grains (Eq. 15-17) with u_ch compensation so forces do not jump.

One chemical step (docs/compaction.md, docs/chemistry.md §7):

1. per contact: geometry, σ_a, rates, D1, C_eq^σ (``contact_law``, Eq. 3-7, 10, 11, 14);
2. Δt (``chemical_time_step``), clipped to the growth cap, the next stage time and t_end;
3. implicit mass-conserving concentrations of films and pore (``update_concentrations``, Eq. 13);
4. grain growth from the precipitated mass (``precipitation_delta_r``, Eq. 15-17) at fixed
   centres; growth_mode "union" scales it so the solid the porosity sees gains exactly the
   precipitated volume (``scale_growth_to_volume``); ``sim.set_radii(..., compensate=True)``;
5. u_ch += Δu, the closure whose lens increment is the dissolved volume s Δt/ρ_g (``creep_closure``;
   to first order U̇ch Δt with U̇ch = s/(ρ_g A_c), Eq. 9, 19);
6. ``sim.relax`` (servo holds the stress);
7. reconcile: porosity → pore volume V_p; contacts that appeared get the pore concentration,
   films of lost contacts mix into the pore; the change of V_p drains fluid at its own
   concentration (exported mass). Mass budget dissolved = solution + precipitated + exported.

Walls (``wall_dissolution=True``, default) are treated as mirror planes: a grain-wall contact is
half of the contact between the grain and its mirror image (same σ_a, half the dissolution
rate, film volume and D1), so a regular packing in a box behaves as the infinite packing.

C_int of grain-grain contacts lives in the engine's per-contact state matrix (column 0; column 1
flags an initialised film) so it survives neighbour rebuilds; wall-contact films are kept by
(particle, wall) key in the driver state.

Checkpoint/restart: ``compact(..., checkpoint=path)`` writes engine + chemistry state into one
``.npz`` (atomically) every ``checkpoint_every`` steps and at the end; calling ``compact`` again
with the same path resumes from it (the ``sim`` passed in is overwritten in place; ``None`` is
allowed) and reproduces the uninterrupted run bit for bit. :func:`resume_simulation` reads it.
The previous checkpoint is kept next to it (:func:`previous_checkpoint`): a resume whose newest
file is damaged goes on from that one (:func:`read_latest_checkpoint`), to the same results.

Modules: ``settings`` (CompactionSettings, validation, constants), ``state`` (the driver state),
``result`` (CompactionResult, ChemView), ``sample`` (region, porosity, seen solid), ``evaluate``
(contact law at the current state), ``timestep`` (Δt and the rate limiter), ``step`` (one chemical
step), ``reservoir`` (pore fluid after re-equilibration), ``restart`` (checkpoint file), ``driver``
(:func:`compact`).
"""

from __future__ import annotations

from dem.compaction.driver import compact
from dem.compaction.restart import (
    CKPT_FORMAT,
    CKPT_VERSION,
    LEGACY_GROWTH_MODE,
    has_checkpoint,
    previous_checkpoint,
    read_latest_checkpoint,
    resume_simulation,
)
from dem.compaction.result import ChemView, CompactionResult
from dem.compaction.sample import sample_porosity
from dem.compaction.settings import (
    COL_CEMENT,
    COL_CINT,
    COL_INIT,
    DEFAULT_EXCHANGE_RATE,
    GROWTH_CAP,
    GROWTH_REL_TOL,
    LOAD_BY,
    N_STATE,
    CompactionSettings,
    check_settings,
    resolve_params,
)

__all__ = [
    "CKPT_FORMAT",
    "CKPT_VERSION",
    "COL_CEMENT",
    "COL_CINT",
    "COL_INIT",
    "DEFAULT_EXCHANGE_RATE",
    "GROWTH_CAP",
    "GROWTH_REL_TOL",
    "LEGACY_GROWTH_MODE",
    "LOAD_BY",
    "N_STATE",
    "ChemView",
    "CompactionResult",
    "CompactionSettings",
    "check_settings",
    "compact",
    "has_checkpoint",
    "previous_checkpoint",
    "read_latest_checkpoint",
    "resolve_params",
    "resume_simulation",
    "sample_porosity",
]
