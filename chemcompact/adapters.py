"""From a validated study config to the library's objects.

A :class:`~chemcompact.config.Config` holds SI values under unit-free key names; these functions
build what :mod:`dem` and :mod:`porescale` take from it: the pack, the contact material, the
chemistry parameter set, the chemical run's settings and stage times, the stage snapshot handed
to porescale, and the permeability settings of a stage.
"""

from __future__ import annotations

import warnings

import numpy as np

from chemcompact.config import Config
from chemcompact_core.errors import ImplausibleValueWarning, InputError
from dem.cementation import cement_material
from dem.compaction import CompactionSettings
from dem.packing import pack_from_config
from dem.params import load_params
from dem.state import Material
from porescale.snapshot import Snapshot
from porescale.stage import StageSettings

__all__ = ["compaction_settings", "material_from_config", "stage_settings", "stage_snapshot", "stage_times",
           "study_pack", "study_params"]


def study_pack(cfg: Config):
    """The study's pack (:func:`dem.packing.pack_from_config` of ``[pack]``); a refusal of the
    generator names the config keys to change."""
    try:
        from chemcompact.prepare import generation_config

        return pack_from_config(generation_config(cfg), max_overlap=cfg["pack"]["max_overlap"])
    except InputError as exc:   # the generator's hint names its argument; name the config keys
        msg = str(exc).replace("raise the porosity or max_overlap", "raise [pack] porosity or [pack] max_overlap")
        raise InputError(msg.replace("max_overlap=", "[pack] max_overlap = ")) from None


def material_from_config(cfg: Config, pack):
    """The contact material of ``[mechanics]`` (with the cement's bond strengths when cementation is on)."""
    m = cfg["mechanics"]
    kn = m["normal_stiffness"] if m["stiffness"] == "linear" else 0.0
    mat = Material(E_c=m["contact_modulus"], kn=kn, kappa=m["stiffness_ratio"], friction=m["friction"],
                   local_damping=m["local_damping"], thickness=pack.thickness)
    if m["cementation"]:
        mat = cement_material(mat, pack.radii, cfg["pack"]["dim"], m["cement_tensile_strength"],
                              m["cement_shear_strength"])
    return mat


def study_params(cfg: Config):
    """The chemistry parameter set of the study (``quartz`` or a TOML file overriding it), with the
    stressed-solubility form of ``[chemistry] stressed_solubility``."""
    name = cfg["chemistry"]["parameters"]
    params = load_params(None if name == "quartz" else name)
    form = cfg["chemistry"]["stressed_solubility"]
    if form == "taron2010":   # the default: the parameter file's stressed_solubility_form stands
        return params
    return params.with_(stressed_solubility_form=form)


def stage_times(cfg: Config) -> np.ndarray:
    """Export times [s] of the chemical stages 1..n (stage 0 is t = 0, after mechanical loading)."""
    st = cfg["stages"]
    n, t_end = st["n_stages"], st["t_end"]
    if st["spacing"] == "log":
        t_first = min(st["t_first"], t_end)
        return np.geomspace(t_first, t_end, n) if n > 1 else np.array([t_end])
    return np.linspace(t_end / n, t_end, n)


def compaction_settings(cfg: Config, times):
    """The chemical run's settings of a study (SI). The config's keys carry their units, so the
    library's "meant in other units?" warning (e.g. t_end below a day) is not raised here."""
    ld = cfg["loading"]
    nu = cfg["numerics"]
    ch = cfg["chemistry"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ImplausibleValueWarning)
        return CompactionSettings(temperature=ld["temperature"], stress=ld["stress"], system=ld["system"],
                                  exchange_rate=ld["exchange_rate"], pore_fluid=ld["pore_fluid"], loading=ld["mode"],
                                  t_end=cfg["stages"]["t_end"], stage_times=tuple(float(t) for t in times),
                                  frac_overlap=nu["chem_frac_overlap"], frac_stress=nu["chem_frac_stress"],
                                  relax_tol=nu["chem_relax_tol"], dt_resolve_fraction=nu["chem_resolve_fraction"],
                                  transient_fraction=nu["chem_transient_fraction"], growth_mode=nu["growth_mode"],
                                  pore_diffusivity=ld["pore_diffusivity"],
                                  pore_domain_rebuild_steps=ld["pore_domain_rebuild_steps"],
                                  cementation=cfg["mechanics"]["cementation"],
                                  cement_fraction=cfg["mechanics"]["cement_fraction"],
                                  load_by=ld["load_by"], fixed_dt=nu["chem_fixed_dt"],
                                  relax_scheme=nu["chem_relax_scheme"], predictor=nu["chem_predictor"],
                                  step_control=nu["chem_step_control"],
                                  contact_area=ch["contact_area"], eq9_force_length=ch["eq9_force_length"])


def stage_snapshot(sim, cfg: Config, stage: int, t: float, porosity: float, metadata: dict | None = None) -> Snapshot:
    """The stage snapshot of the current DEM state (the only thing porescale sees): the study's 2-D
    hydraulic factor, its stress and temperature in the metadata."""
    return Snapshot.from_simulation(sim, stage=stage, time=t, porosity=porosity,
                                    hydraulic_factor=cfg["permeability"]["hydraulic_factor"] if sim.dim == 2 else 1.0,
                                    metadata={"stress_Pa": cfg["loading"]["stress"],
                                              "temperature_K": cfg["loading"]["temperature"], **(metadata or {})})



def stage_settings(cfg: Config) -> StageSettings:
    """The permeability settings of every stage (``[permeability]``)."""
    pc = cfg["permeability"]
    settings = StageSettings(network=pc["network"], stokes=pc["stokes"], stokes_resolution=pc["stokes_resolution"],
                             converge=pc["converge"], mu=pc["viscosity"], side_bc=pc["side_bc"],
                             stokes_solver=pc.get("stokes_solver", "builtin"), stokes_ranks=pc.get("stokes_ranks", 1))
    if settings.stokes:
        settings.stokes_window_grains = pc["stokes_window_grains"]
        settings.stokes_window_box = pc["stokes_window_box"]
        settings.stokes_levels = pc["stokes_levels"]
        settings.stokes_grading = pc.get("stokes_grading", "uniform")
    return settings
