"""Settings of a chemical compaction run: the dataclass, its validation and the material
parameters it runs with; the driver's constants (per-contact state columns, step limits)."""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from chemcompact_core.errors import require, warn_implausible
from dem import chemistry as ch
from dem import porefluid as _pf
from dem.contact.layout import CHEMISTRY_STATE_COLUMNS, state_offset
from dem.params import QuartzParams, load_params
from dem.relax import RELAX_SCHEMES
from dem.step_defaults import STEP_DEFAULTS

__all__ = [
    "COL_CEMENT",
    "COL_CINT",
    "COL_INIT",
    "DEFAULT_EXCHANGE_RATE",
    "GROWTH_CAP",
    "GROWTH_REL_TOL",
    "LOAD_BY",
    "N_STATE",
    "PREDICTORS",
    "STEP_CONTROLS",
    "CompactionSettings",
    "check_settings",
    "predictor_mode",
    "relax_scheme",
    "resolve_params",
    "validate_settings",
]

COL_CINT = state_offset("chemistry")   # per-contact state column: film concentration C_int (kg/m³)
COL_INIT = COL_CINT + 1                # per-contact state column: 1.0 once the film is initialised
N_STATE = CHEMISTRY_STATE_COLUMNS      # state columns the driver needs (dem.contact.layout)
COL_CEMENT = state_offset("cementation")   # with cementation: cement volume in the neck (m³, dem.cementation)
DEFAULT_EXCHANGE_RATE = 1e-5   # 1/s, open-system flushing (residence ~1 day; as dem.twograin, assumed)
GROWTH_CAP = 1.5      # Δt grows at most by this factor per chemical step
GROWTH_REL_TOL = 1e-10   # growth_mode "union": seen solid gain = precipitated volume to this (2-D)
LOAD_BY = ("servo", "top-particles")   # CompactionSettings.load_by
PREDICTORS = ("affine", "field", "none")   # CompactionSettings.predictor (True: "affine", False: "none")
STEP_CONTROLS = ("contact", "power", "power-overlap")   # CompactionSettings.step_control (dem.compaction.timestep)


@dataclass
class CompactionSettings:
    """Run settings (SI units). See docs/compaction.md."""

    temperature: float            # K
    stress: float                 # Pa, applied effective stress held by the servo
    system: str = "open"          # "open" | "closed"
    exchange_rate: float | None = None   # 1/s, open-system flushing toward C_inflow (None: 1e-5)
    pore_fluid: str = "well-mixed"       # "well-mixed" | "per-domain" (Delaunay pore domains, dem.porefluid)
    t_end: float = 3.15e9         # s
    stage_times: tuple = ()       # s, on_stage is called exactly at these times
    frac_overlap: float = 0.02
    frac_stress: float = 0.02
    relax_tol: float = 1e-4
    max_relax_steps: int = 200_000
    growth_mode: str = "union"    # "union" | "sphere" | "eq17" (reprecipitation, dem.compaction.step)
    params_overrides: dict | None = None
    # extensions (defaults keep the API above)
    loading: str = "auto"         # "auto" (isotropic in a box, oedometric in a cylinder) | "isotropic" | "oedometric"
    wall_dissolution: bool = True  # grain-wall contacts dissolve as mirror half-contacts
    arrest_tol: float = 0.01      # arrested when every contact has σ_a <= σ_c (1 + arrest_tol)
    stress_tol: float = 5e-3      # servo stress tolerance of sim.relax
    C_inflow: float | None = None  # kg/m³, open-system inflow (None: C_eq^h)
    max_chem_steps: int = 1_000_000
    porosity_rel_tol: float = 1e-3  # 3-D union-volume tolerance
    porosity_refresh: float = 5e-3  # 3-D: exact union volume again once the porosity moved this much (0: every step)
    relax_check_every: int = 25   # relax_scheme "damped": mechanical steps between convergence checks of sim.relax
    relax_scheme: str = "fire"    # re-equilibration: "fire" (dem.fire) | "damped" (local damping) | "implicit" (dem.implicit) | "implicit-reuse"; same criterion
    fire_check_every: int = 1     # relax_scheme "fire": steps between the in-kernel convergence checks
    predictor: bool | str = "field"  # before re-equilibration: "field" (last step's displacement field), "affine" (= True) pre-strain, "none" (= False)
    dt_resolve_fraction: float = 0.9  # Δt resolves the contacts carrying this fraction of Σ F·U̇ (others: limiter)
    transient_fraction: float = 0.0   # contacts whose creep time δ_e/U̇ < this × t are left to the limiter (0: none)
    step_control: str = "contact"     # Δt bounds: "contact" (worst resolved contact) | "power" (creep-power weighted mean) | "power-overlap" (overlap bound on the mean)
    pore_diffusivity: float = _pf.DEFAULT_PORE_DIFFUSIVITY   # m²/s, per-domain: Fick between domains
    pore_domain_rebuild_steps: int = _pf.DEFAULT_REBUILD_STEPS  # per-domain: chemical steps between rebuilds
    cementation: bool = False     # the deposit near each contact is its cement; bonds (Eq. 18) installed at the end
    cement_fraction: float = 1.0  # cementation: share of a contact's tributary deposit in its neck (dem.cementation)
    # mechanism switches (docs/figures.md "Mechanism switches"); the defaults are the model's
    contact_area: str = "chord"   # 2-D σ_a area: "chord" (d_c·t) | "eq9" ((π/4) d_c², force (F/t)·eq9_force_length)
    eq9_force_length: float = ch.DEFAULT_EQ9_FORCE_LENGTH   # m, ℓ_F of contact_area "eq9"
    load_by: str = "servo"        # "servo" (top wall held at stress) | "top-particles" (fixed force σ·A on the top grains)
    fixed_dt: float = 0.0         # s, > 0: the paper's fixed explicit chemical step, no limiter (0: adaptive)

    def __post_init__(self):
        # SI entry point: a value meant in °C, MPa or years runs without error, so say so once
        checks = ((self.temperature, 200.0, (f"temperature={self.temperature!r} K is below 200 K: CompactionSettings "
                                             "takes kelvin (300 °C is 573.15)")),
                  (self.stress, 1e3, (f"stress={self.stress!r} Pa is below 1 kPa: CompactionSettings takes pascal "
                                      "(20 MPa is 20e6)")),
                  (self.t_end, 86400.0, (f"t_end={self.t_end!r} s is below one day: CompactionSettings takes seconds "
                                         "(100 years is 3.156e9)")))
        for value, low, msg in checks:
            if isinstance(value, (int, float)) and 0 < value < low:   # <= 0: check_settings refuses it
                warn_implausible(msg, stacklevel=4)

    @classmethod
    def pipeline_defaults(cls, dim: int, **kw) -> CompactionSettings:
        """Settings as a study of dimension ``dim`` runs them: the step settings of ``[numerics]``
        (one table, :data:`dem.step_defaults.STEP_DEFAULTS`) and oedometric loading; ``kw``
        (``temperature``, ``stress`` in SI, anything else) on top."""
        require(dim in STEP_DEFAULTS, f"dim {dim!r} is not 2 or 3: give dim=2 (disks) or dim=3 (spheres)")
        return cls.from_dict({**STEP_DEFAULTS[dim], "loading": "oedometric", **kw})

    @classmethod
    def from_dict(cls, d: dict) -> CompactionSettings:
        """Settings from a mapping (e.g. a config section); unknown keys raise a one-line InputError."""
        require(isinstance(d, dict), f"compaction settings are a {type(d).__name__}: give a mapping")
        known = [f.name for f in dataclasses.fields(cls)]
        for k in d:
            require(k in known, f"unknown compaction option {k!r}: use one of {', '.join(known)}")
        for k in ("temperature", "stress"):
            require(k in d, f"compaction option {k!r} is missing: give it (SI units)")
        kw = dict(d)
        if "stage_times" in kw:
            kw["stage_times"] = tuple(kw["stage_times"])
        return cls(**kw)

    def physics_key(self) -> dict:
        """The settings a resumed run must share with the checkpoint."""
        keys = ("temperature", "stress", "system", "exchange_rate", "pore_fluid", "frac_overlap", "frac_stress",
                "relax_tol", "growth_mode", "params_overrides", "loading", "wall_dissolution", "arrest_tol",
                "stress_tol", "C_inflow", "porosity_rel_tol", "porosity_refresh", "max_relax_steps", "dt_resolve_fraction", "predictor")
        if self.transient_fraction:           # only then: checkpoints without the key still resume
            keys += ("transient_fraction",)
        if self.step_control != "contact":    # only then: checkpoints without the key still resume
            keys += ("step_control",)
        if self.pore_fluid == "per-domain":   # only then: checkpoints without the keys still resume
            keys += ("pore_diffusivity", "pore_domain_rebuild_steps")
        if self.cementation:                  # only then: checkpoints without the key still resume
            keys += ("cementation", "cement_fraction")
        if self.contact_area != "chord":    # mechanism switches: only when switched on
            keys += ("contact_area", "eq9_force_length")
        if self.load_by != "servo":
            keys += ("load_by",)
        if self.fixed_dt:
            keys += ("fixed_dt",)
        if self.relax_scheme != "damped":   # only then: checkpoints without the key still resume
            keys += ("relax_scheme",)
        out = {k: getattr(self, k) for k in keys}
        out["predictor"] = {"affine": True, "none": False}.get(predictor_mode(self), "field")   # True == "affine"
        return out


def validate_settings(s: CompactionSettings, P: QuartzParams) -> None:
    """Refuse settings the driver cannot run with ``P``, by a one-line InputError naming the fix."""
    require(isinstance(s, CompactionSettings), f"settings is a {type(s).__name__}: give a CompactionSettings")
    P.check_T_water(s.temperature)
    require(isinstance(s.stress, (int, float)) and math.isfinite(s.stress) and s.stress > 0,
            f"stress {s.stress!r} Pa is not positive: give the applied effective stress > 0 Pa")
    require(s.system in ("open", "closed"), f"system {s.system!r} is unknown: use 'open' or 'closed'")
    require(s.pore_fluid in ("well-mixed", "per-domain"),
            f"pore_fluid {s.pore_fluid!r} is unknown: use 'well-mixed' or 'per-domain'")
    require(isinstance(s.pore_diffusivity, (int, float)) and math.isfinite(s.pore_diffusivity)
            and s.pore_diffusivity >= 0,
            f"pore_diffusivity {s.pore_diffusivity!r} m2/s is invalid: give a diffusivity >= 0 (e.g. 1e-9)")
    require(isinstance(s.pore_domain_rebuild_steps, (int, np.integer)) and s.pore_domain_rebuild_steps >= 1,
            f"pore_domain_rebuild_steps {s.pore_domain_rebuild_steps!r} is invalid: give an integer >= 1")
    if s.exchange_rate is not None:
        require(isinstance(s.exchange_rate, (int, float)) and math.isfinite(s.exchange_rate) and s.exchange_rate >= 0,
                f"exchange_rate {s.exchange_rate!r} 1/s is invalid: give a rate >= 0 or None")
    require(isinstance(s.t_end, (int, float)) and math.isfinite(s.t_end) and s.t_end > 0,
            f"t_end {s.t_end!r} s is not positive: give t_end > 0")
    st = tuple(float(x) for x in s.stage_times)
    require(all(math.isfinite(x) and 0 < x <= s.t_end for x in st),
            f"stage_times {list(st)} must lie in (0, t_end = {s.t_end:g}] s: drop or fix the others")
    require(all(b > a for a, b in itertools.pairwise(st)), f"stage_times {list(st)} are not increasing: sort them")
    for name, hi in (("frac_overlap", 2.0), ("frac_stress", 0.5)):
        v = getattr(s, name)
        require(isinstance(v, (int, float)) and 0 < v <= hi, f"{name} {v!r} is outside (0, {hi:g}]: use e.g. 0.02")
    for name in ("relax_tol", "stress_tol", "arrest_tol", "porosity_rel_tol"):
        v = getattr(s, name)
        require(isinstance(v, (int, float)) and math.isfinite(v) and v > 0, f"{name} {v!r} is not positive: give > 0")
    require(isinstance(s.porosity_refresh, (int, float)) and 0 <= s.porosity_refresh < 0.1,
            f"porosity_refresh {s.porosity_refresh!r} is outside [0, 0.1): use e.g. 5e-3 (0: exact every step)")
    require(isinstance(s.max_relax_steps, (int, np.integer)) and s.max_relax_steps >= 100,
            f"max_relax_steps {s.max_relax_steps!r} is invalid: give an integer >= 100")
    require(isinstance(s.max_chem_steps, (int, np.integer)) and s.max_chem_steps >= 1,
            f"max_chem_steps {s.max_chem_steps!r} is invalid: give an integer >= 1")
    require(isinstance(s.transient_fraction, (int, float)) and 0 <= s.transient_fraction < 1,
            f"transient_fraction {s.transient_fraction!r} is outside [0, 1): use e.g. 1e-4 (0: off)")
    require(s.step_control in STEP_CONTROLS,
            f"step_control {s.step_control!r} is unknown: use one of {', '.join(map(repr, STEP_CONTROLS))}")
    require(isinstance(s.dt_resolve_fraction, (int, float)) and 0 < s.dt_resolve_fraction <= 1,
            f"dt_resolve_fraction {s.dt_resolve_fraction!r} is outside (0, 1]: use e.g. 0.9 (1 = all contacts)")
    require(s.growth_mode in ch.GROWTH_MODES,
            f"growth_mode {s.growth_mode!r} is unknown: use one of {', '.join(map(repr, ch.GROWTH_MODES))}")
    require(s.loading in ("auto", "isotropic", "oedometric"),
            f"loading {s.loading!r} is unknown: use 'auto', 'isotropic' or 'oedometric'")
    if s.C_inflow is not None:
        require(math.isfinite(s.C_inflow) and s.C_inflow >= 0, f"C_inflow {s.C_inflow!r} kg/m3 is invalid: give >= 0")
    require(isinstance(s.cementation, (bool, np.bool_)), f"cementation {s.cementation!r} is not a bool: give True or False")
    require(isinstance(s.cement_fraction, (int, float)) and 0 <= s.cement_fraction <= 1,
            f"cement_fraction {s.cement_fraction!r} is outside [0, 1]: give the share of the deposit (e.g. 1.0)")
    require(s.contact_area in ch.CONTACT_AREAS,
            f"contact_area {s.contact_area!r} is unknown: use one of {', '.join(map(repr, ch.CONTACT_AREAS))}")
    require(isinstance(s.eq9_force_length, (int, float)) and math.isfinite(s.eq9_force_length)
            and s.eq9_force_length > 0,
            f"eq9_force_length {s.eq9_force_length!r} m is not positive: give a length > 0 (e.g. 180e-6)")
    require(s.load_by in LOAD_BY, f"load_by {s.load_by!r} is unknown: use one of {', '.join(map(repr, LOAD_BY))}")
    require(s.load_by == "servo" or s.loading != "isotropic",
            "load_by 'top-particles' replaces the top wall's servo and needs fixed lateral walls: "
            "use loading 'oedometric' (or 'auto' in a cylinder)")
    require(s.relax_scheme in RELAX_SCHEMES,
            f"relax_scheme {s.relax_scheme!r} is unknown: use one of {', '.join(map(repr, RELAX_SCHEMES))}")
    for name in ("relax_check_every", "fire_check_every"):
        v = getattr(s, name)
        require(isinstance(v, (int, np.integer)) and v >= 1, f"{name} {v!r} is invalid: give an integer >= 1")
    require(isinstance(s.predictor, (bool, np.bool_)) or s.predictor in PREDICTORS,
            f"predictor {s.predictor!r} is unknown: use one of {', '.join(map(repr, PREDICTORS))} (True: 'affine', "
            "False: 'none')")
    require(isinstance(s.fixed_dt, (int, float)) and math.isfinite(s.fixed_dt) and s.fixed_dt >= 0,
            f"fixed_dt {s.fixed_dt!r} s is invalid: give a step > 0 s, or 0 for the adaptive step")


def predictor_mode(s: CompactionSettings) -> str:
    """The predictor of the re-equilibration (one of :data:`PREDICTORS`): ``True`` is "affine",
    ``False`` "none"."""
    p = s.predictor
    if isinstance(p, (bool, np.bool_)):
        return "affine" if p else "none"
    return str(p)


def relax_scheme(s: CompactionSettings, fresh: bool = False) -> dict:
    """The re-equilibration options of ``sim.relax`` after a chemical step: the scheme and its check
    interval (``relax_check_every`` for "damped", ``fire_check_every`` for "fire" and for the FIRE
    steps that finish "implicit" and "implicit-reuse"); for "implicit-reuse", ``fresh``: factorise
    anew (the driver's checkpoint steps, so that a resumed run repeats the uninterrupted one)."""
    every = s.relax_check_every if s.relax_scheme == "damped" else s.fire_check_every
    out = {"scheme": s.relax_scheme, "check_every": int(every)}
    if s.relax_scheme == "implicit-reuse":
        out["fresh_factors"] = bool(fresh)
    return out


def check_settings(settings: CompactionSettings, params=None) -> None:
    """Validate ``settings`` (with ``params``, None: the defaults) before any work is done.

    Raises the same one-line :class:`InputError` that :func:`compact` would raise later.
    """
    validate_settings(settings, resolve_params(params, settings.params_overrides))


def resolve_params(params, overrides) -> QuartzParams:
    """params (QuartzParams or None = defaults) with ``overrides`` (dict as for load_params) applied."""
    if params is None:
        return load_params(overrides=overrides or None)
    require(isinstance(params, QuartzParams), f"params is a {type(params).__name__}: give dem.params.QuartzParams or None")
    if not overrides:
        return params
    return params.with_overrides(overrides, "params_overrides")
