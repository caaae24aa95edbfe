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
"""

from __future__ import annotations

import itertools
import json
import math
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from chemcompact_core import geometry as _geo
from chemcompact_core.atomic import atomic_path
from chemcompact_core.errors import ConvergenceError, InputError, require
from dem import chemistry as ch
from dem import porefluid as _pf
from dem.params import QuartzParams, load_params

COL_CINT = 0          # per-contact state column: film concentration C_int (kg/m³)
COL_INIT = 1          # per-contact state column: 1.0 once the film is initialised
N_STATE = 2
COL_CEMENT = 2        # per-contact state column with cementation: cement volume in the neck (m³, dem.cementation)
DEFAULT_EXCHANGE_RATE = 1e-5   # 1/s, open-system flushing (residence ~1 day; as dem.twograin, assumed)
GROWTH_CAP = 1.5
GROWTH_REL_TOL = 1e-10   # growth_mode "union": seen solid gain = precipitated volume to this (2-D)
CKPT_FORMAT = "chemcompact-compaction-checkpoint"
CKPT_VERSION = 1
LEGACY_GROWTH_MODE = "sphere"   # growth of a checkpoint whose settings do not record growth_mode
LOAD_BY = ("servo", "top-particles")   # CompactionSettings.load_by


class _Interrupt(Exception):
    pass


# ============================================================================ settings / result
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
    growth_mode: str = "union"    # "union" | "sphere" | "eq17" (dem.compaction._grow; "sphere" was the default before issue 11)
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
    relax_check_every: int = 25   # mechanical steps between convergence checks of sim.relax
    predictor: bool = True        # affine pre-strain of grains and servoed walls before re-equilibration
    dt_resolve_fraction: float = 0.9  # Δt resolves the contacts carrying this fraction of Σ F·U̇ (others: limiter)
    transient_fraction: float = 0.0   # contacts whose creep time δ_e/U̇ < this × t are left to the limiter (0: none)
    pore_diffusivity: float = _pf.DEFAULT_PORE_DIFFUSIVITY   # m²/s, per-domain: Fick between domains
    pore_domain_rebuild_steps: int = _pf.DEFAULT_REBUILD_STEPS  # per-domain: chemical steps between rebuilds
    cementation: bool = False     # the deposit near each contact is its cement; bonds (Eq. 18) installed at the end
    cement_fraction: float = 1.0  # cementation: share of a contact's tributary deposit in its neck (dem.cementation)
    # mechanism switches (issue 11, docs/figures.md "Mechanism switches"); the defaults are the model's
    contact_area: str = "chord"   # 2-D σ_a area: "chord" (d_c·t) | "eq9" ((π/4) d_c², force (F/t)·eq9_force_length)
    eq9_force_length: float = ch.DEFAULT_EQ9_FORCE_LENGTH   # m, ℓ_F of contact_area "eq9"
    load_by: str = "servo"        # "servo" (top wall held at stress) | "top-particles" (fixed force σ·A on the top grains)
    fixed_dt: float = 0.0         # s, > 0: the paper's fixed explicit chemical step, no limiter (0: adaptive)

    def __post_init__(self):
        # SI entry point: a value meant in °C, MPa or years runs without error, so say so once
        from chemcompact_core.errors import warn_implausible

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
        from dem.step_defaults import STEP_DEFAULTS

        require(dim in STEP_DEFAULTS, f"dim {dim!r} is not 2 or 3: give dim=2 (disks) or dim=3 (spheres)")
        return cls.from_dict({**STEP_DEFAULTS[dim], "loading": "oedometric", **kw})

    @classmethod
    def from_dict(cls, d: dict) -> CompactionSettings:
        """Settings from a mapping (e.g. a config section); unknown keys raise a one-line InputError."""
        import dataclasses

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
        if self.transient_fraction:           # only then: checkpoints of older runs still resume
            keys += ("transient_fraction",)
        if self.pore_fluid == "per-domain":   # only then: well-mixed checkpoints of older runs still resume
            keys += ("pore_diffusivity", "pore_domain_rebuild_steps")
        if self.cementation:                  # only then: checkpoints of older runs still resume
            keys += ("cementation", "cement_fraction")
        if self.contact_area != "chord":    # mechanism switches: only when switched on (older checkpoints resume)
            keys += ("contact_area", "eq9_force_length")
        if self.load_by != "servo":
            keys += ("load_by",)
        if self.fixed_dt:
            keys += ("fixed_dt",)
        return {k: getattr(self, k) for k in keys}


@dataclass
class CompactionResult:
    stop_reason: str              # "t_end" | "arrested" | "saturated" | "max_steps"
    time: float                   # s
    n_chem_steps: int
    mech_steps_per_chem_step: float
    porosity_initial: float       # after mechanical loading
    porosity_final: float
    budget_rel_error: float
    strain_vol: float = 0.0       # chemical volumetric strain (reference: after loading)
    strain_axial: float = 0.0
    mass_dissolved: float = 0.0   # kg
    mass_precipitated: float = 0.0
    mass_exported: float = 0.0
    mass_solution: float = 0.0
    precipitated_solid_rel_error: float = 0.0   # |ρ·ΔV_seen − precipitated| / precipitated, ΔV_seen the growth of
    #                                             the solid the porosity sees (2-D union, 3-D pairwise) summed over steps
    growth_volume_rel_error: float = 0.0        # the same, worst single step
    n_bonds: int = 0                 # cementation: intact parallel bonds installed at the end (Eq. 18)
    cement_volume: float = 0.0       # m³, cementation: cement in the necks of the bonded contacts
    cement_deposit_volume: float = 0.0  # m³, cementation: what the apportioning gave to all contacts over the run
    sigma_c: float = 0.0
    sigma_a_max_ratio: float = 0.0   # max σ_a/σ_c at the end
    n_relax_failures: int = 0
    n_porosity_exact: int = 0        # exact 3-D union-volume measurements (2-D: every step)
    porosity_track_error: float = 0.0  # tracked − exact porosity at the end (3-D increments, see porosity_refresh)
    resumed_from_step: int = -1
    wall_time_s: float = 0.0
    sim: object = field(default=None, repr=False)


@dataclass
class ChemView:
    """What on_stage sees: per-contact chemistry at the current state (grain-grain contacts in
    the order of ``sim.contacts``; grain-wall contacts in the order of ``sim.wall_contacts``)."""

    time: float
    sigma_c: float
    pair_i: np.ndarray
    pair_j: np.ndarray
    sigma_a: np.ndarray       # Pa
    C_int: np.ndarray         # kg/m³
    C_eq_sigma: np.ndarray    # kg/m³
    wall_particle: np.ndarray
    wall_index: np.ndarray
    wall_sigma_a: np.ndarray
    wall_C_int: np.ndarray
    C_pore: np.ndarray        # kg/m³ per pore reservoir (one: well-mixed)
    C_eq_h: float
    porosity: float
    pore_volume: float        # m³
    mass_dissolved: float
    mass_precipitated: float
    mass_exported: float
    mass_solution: float


# ============================================================================ driver state
_SCALARS = ("time", "dt_prev", "dt_nat", "V_p", "porosity", "porosity_initial", "C_pore", "eps_vol_prev",
            "b_initial", "b_solution", "b_dissolved", "b_precipitated", "b_exported", "b_scale",
            "solid_added", "sample_volume0", "solid_exact", "solid_pair", "porosity_exact", "growth_err_max",
            "cement_added")
_INTS = ("step", "next_stage", "mech_total", "relax_failures", "finished", "arrested", "n_exact", "saturated")


@dataclass
class _State:
    step: int = 0
    next_stage: int = 0            # index into stage_times of the next stage to report
    mech_total: int = 0
    relax_failures: int = 0
    finished: int = 0
    arrested: int = 0
    time: float = 0.0
    dt_prev: float = math.nan      # last step as taken (predictor scaling)
    dt_nat: float = math.nan       # last step before clipping to a stage time / t_end (growth cap)
    V_p: float = 0.0
    porosity: float = 0.0
    porosity_initial: float = 0.0
    C_pore: float = 0.0
    eps_vol_prev: float = 0.0
    b_initial: float = 0.0
    b_solution: float = 0.0
    b_dissolved: float = 0.0
    b_precipitated: float = 0.0
    b_exported: float = 0.0
    b_scale: float = 0.0
    solid_added: float = 0.0       # kg, ρ × growth of the solid the porosity sees (sum over steps;
    #                                checkpoints before issue 11: ρ × whole-grain volume added)
    sample_volume0: float = 0.0
    solid_exact: float = 0.0       # m³, exact union volume at the last exact measurement (3-D)
    solid_pair: float = 0.0        # m³, pairwise solid volume at that measurement
    porosity_exact: float = 0.0    # porosity then
    growth_err_max: float = 0.0    # worst step |seen solid gain − precipitated/ρ| / |precipitated/ρ| (older files: 0)
    cement_added: float = 0.0      # m³, cementation: cement volume apportioned to grain-grain contacts so far
    n_exact: int = 0               # exact measurements so far
    saturated: int = 0             # compaction stopped by a saturated pore fluid (_saturated; older files: 0)
    de_prev: np.ndarray = field(default_factory=lambda: np.zeros(3))   # strain increment of the last step
    wall_keys: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    wall_C: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pore: _pf.PoreDomains | None = None   # per-domain pore fluid (None: well-mixed)

    def budget(self) -> ch.MassBudget:
        b = ch.MassBudget.__new__(ch.MassBudget)
        b.initial_solution, b.solution = self.b_initial, self.b_solution
        b.dissolved, b.precipitated, b.exported = self.b_dissolved, self.b_precipitated, self.b_exported
        b._scale = self.b_scale
        return b

    def store_budget(self, b: ch.MassBudget) -> None:
        self.b_initial, self.b_solution = b.initial_solution, b.solution
        self.b_dissolved, self.b_precipitated, self.b_exported = b.dissolved, b.precipitated, b.exported
        self.b_scale = b._scale

    def arrays(self) -> dict:
        d = {"cc_scalars": np.array([getattr(self, k) for k in _SCALARS], dtype=float),
             "cc_ints": np.array([getattr(self, k) for k in _INTS], dtype=np.int64),
             "cc_wall_keys": self.wall_keys, "cc_wall_C": self.wall_C, "cc_de_prev": self.de_prev}
        if self.pore is not None:
            d.update(self.pore.arrays())
        return d

    @classmethod
    def from_arrays(cls, d) -> _State:
        s = cls()
        for k, v in zip(_SCALARS, d["cc_scalars"]):   # fields a shorter (older) file lacks keep defaults
            setattr(s, k, float(v))
        for k, v in zip(_INTS, d["cc_ints"]):
            setattr(s, k, int(v))
        s.wall_keys = d["cc_wall_keys"].astype(np.int64).copy()
        s.wall_C = d["cc_wall_C"].astype(float).copy()
        s.de_prev = d["cc_de_prev"].astype(float).copy()
        if "cc_pd_meta" in d:
            s.pore = _pf.PoreDomains.from_arrays(d)
        return s


# ============================================================================ validation
def _check_settings(s: CompactionSettings, P: QuartzParams) -> None:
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
    require(isinstance(s.fixed_dt, (int, float)) and math.isfinite(s.fixed_dt) and s.fixed_dt >= 0,
            f"fixed_dt {s.fixed_dt!r} s is invalid: give a step > 0 s, or 0 for the adaptive step")


def check_settings(settings: CompactionSettings, params=None) -> None:
    """Validate ``settings`` (with ``params``, None: the defaults) before any work is done.

    Raises the same one-line :class:`InputError` that :func:`compact` would raise later.
    """
    _check_settings(settings, resolve_params(params, settings.params_overrides))


def _params_dict(p: QuartzParams) -> dict:
    d = {k: getattr(p, k) for k in ("E_m", "T_m", "V_m", "molar_mass", "rho_g", "omega", "a", "surface_roughness",
                                    "thickness_2d", "solubility_model", "water_density_model")}
    d["A_over_M"] = "geometric" if p.A_over_M is None else p.A_over_M
    for name, law in (("k_plus", p.k_plus_law), ("k_minus", p.k_minus_law)):
        d[name] = {"log10_A": law.log10_A, "B": law.B, "C": law.C}
    d["D_b"] = {"D0": p.D_b_law.D0, "E": p.D_b_law.E}
    return d


def resolve_params(params, overrides) -> QuartzParams:
    """params (QuartzParams or None = defaults) with ``overrides`` (dict as for load_params) applied."""
    from dem import params as _p

    if params is None:
        return load_params(overrides=overrides or None)
    require(isinstance(params, QuartzParams), f"params is a {type(params).__name__}: give dem.params.QuartzParams or None")
    if not overrides:
        return params
    for k in overrides:
        require(k in _p._KNOWN, f"unknown parameter key {k!r} in params_overrides: allowed keys are "
                f"{', '.join(sorted(_p._KNOWN))}")
    return _p._from_dict(_p._merge(_params_dict(params), overrides), "params + params_overrides")


# ============================================================================ geometry helpers
def _sample(sim):
    """('box', lo, hi, volume) or ('cylinder', center, R, zlo, zhi, volume); volume × t in 2-D."""
    wl = sim.walls
    lo, hi = sim.box()
    if wl.geometry == "cylinder":
        k = int(np.flatnonzero(wl.kind == 1)[0])
        R = float(wl.pos[k])
        return ("cylinder", wl.center[k].copy(), R, float(lo[2]), float(hi[2]),
                math.pi * R * R * float(hi[2] - lo[2]))
    vol = float(np.prod(hi - lo)) * (sim.mat.thickness if sim.dim == 2 else 1.0)
    return ("box", lo, hi, vol)


def sample_porosity(sim, rel_tol: float = 1e-3) -> tuple[float, float]:
    """(porosity, sample volume) of the region inside the walls: exact union area in 2-D,
    union volume to ``rel_tol`` in 3-D (chemcompact_core.geometry)."""
    s = _sample(sim)
    x, r = sim.positions, sim.radii
    if s[0] == "box":
        _, lo, hi, vol = s
        if sim.dim == 2:
            return float(_geo.porosity_2d(x, r, lo, hi)), vol
        return float(_geo.porosity_3d_box(x, r, lo, hi, rel_tol=rel_tol)), vol
    _, cxy, R, zlo, zhi, vol = s
    return float(_geo.porosity_3d_cylinder(x, r, cxy, R, zlo, zhi, rel_tol=rel_tol)), vol


def _pair_solid(sim, c, r, r0=None) -> float:
    """Solid volume inside the sample to second order in the overlaps (3-D): Σ sphere volumes −
    Σ grain-grain lenses − Σ wall caps (the plane cap of depth = wall overlap, also on the
    cylinder). It neglects triple overlaps and the curvature of the cylinder wall, so only its
    changes between exact measurements are used (:func:`_porosity`). With ``r0`` (the radii of
    the contact list ``c``) the grains have radii ``r`` at the same centres (growth)."""
    dr = np.zeros_like(r) if r0 is None else r - r0
    V = 4.0 / 3.0 * math.pi * float(np.sum(r ** 3))
    if len(c):
        d = (r[c.i] - dr[c.i]) + (r[c.j] - dr[c.j]) - c.overlap
        V -= float(np.sum(_geo.lens_volume(r[c.i], r[c.j], d)))
    wc = sim.wall_contacts
    p = wc["particle"]
    rp = r[p]
    h = np.clip(wc["overlap"] + dr[p], 0.0, 2.0 * rp)
    return V - math.pi / 3.0 * float(np.sum(h * h * (3.0 * rp - h)))


def _seen_solid(sim, c):
    """r -> the solid volume the porosity sees with radii r at the current centres: the exact union
    area × t inside the box (2-D, as :func:`sample_porosity`), the pairwise volume (3-D, what the
    tracked porosity follows between exact measurements, :func:`_porosity`)."""
    if sim.dim == 2:
        _, lo, hi, _ = _sample(sim)
        area, t = _geo.union_area_in_rect_at(sim.positions, lo, hi), sim.mat.thickness
        return lambda r: t * area(r)
    r0 = sim.radii.copy()
    return lambda r: _pair_solid(sim, c, r, r0)


def _porosity(sim, s: CompactionSettings, st: _State, c, force_exact: bool = False) -> tuple[float, float]:
    """(porosity, sample volume), updating the exact-measurement reference in ``st``.

    2-D: the exact union area every step. 3-D: the exact union volume (to porosity_rel_tol) costs
    more than the mechanics of a step, so between exact measurements the solid volume follows the
    increments of the pairwise volume (:func:`_pair_solid`), V = V_exact,ref + V_pair − V_pair,ref;
    it is measured exactly again once the tracked porosity moved porosity_refresh from the last
    exact value (and always with ``force_exact`` or porosity_refresh = 0)."""
    if sim.dim == 2 or s.porosity_refresh <= 0:
        st.n_exact += 1
        return sample_porosity(sim, s.porosity_rel_tol)
    vol = _sample(sim)[-1]
    r = sim.radii
    vp = _pair_solid(sim, c, r)
    if not force_exact and st.n_exact > 0:
        por = 1.0 - (st.solid_exact + vp - st.solid_pair) / vol
        if abs(por - st.porosity_exact) < s.porosity_refresh:
            return por, vol
    por, vol = sample_porosity(sim, s.porosity_rel_tol)
    st.solid_exact, st.solid_pair, st.porosity_exact = (1.0 - por) * vol, vp, por
    st.n_exact += 1
    return por, vol


def _ensure_state_columns(sim) -> None:
    """The driver keeps C_int in columns 0-1 of the engine's per-contact state matrix."""
    sim.add_contact_state_columns(max(sim.n_state, N_STATE))


def _strains(sim) -> tuple[float, float]:
    e = sim.strain()
    ev = 1.0 - float(np.prod(1.0 - e))
    return ev, float(e[-1])


# ============================================================================ evaluation
@dataclass
class _Snap:
    c: object                 # sim.contacts
    widx: np.ndarray          # sim.wall_contacts["index"] of the dissolving wall contacts
    wp: np.ndarray            # their particle
    ww: np.ndarray            # their wall
    wkeys: np.ndarray
    d: np.ndarray             # centre distance of each film (pairs; 2 x centre-to-wall for walls)
    M: int                    # grain-grain contacts
    weight: np.ndarray        # 1 (pair) or 0.5 (wall half-contact)
    law: ch.ContactLaw
    C_int: np.ndarray
    elastic: np.ndarray       # elastic overlap (mirror overlap for walls)
    F: np.ndarray             # normal force
    U_scale: np.ndarray       # 1 (pair) / 0.5 (wall): approach rate per mirror rate
    A_free: np.ndarray
    n_over: int
    sigma_ratio_max: float


def _lookup(keys, vals, q, default):
    """vals at q in the sorted ``keys`` (default where missing); returns (values, found)."""
    if keys.size == 0 or q.size == 0:
        return np.full(q.size, float(default)), np.zeros(q.size, bool)
    pos = np.minimum(np.searchsorted(keys, q), keys.size - 1)
    found = keys[pos] == q
    return np.where(found, vals[pos], float(default)), found


def _wall_rows(sim, with_walls: bool) -> dict:
    """The active grain-wall contacts (``sim.wall_contacts``); none without wall dissolution."""
    wc = sim.wall_contacts
    if not with_walls:
        return {k: v[:0] for k, v in wc.items()}
    return wc


def _evaluate(sim, P, s: CompactionSettings, st: _State) -> _Snap:
    """Per-contact law at the current (relaxed) state; pure (does not change sim or st)."""
    T = s.temperature
    dim, t = sim.dim, sim.mat.thickness
    r = sim.radii
    c = sim.contacts
    M = len(c)
    nw = sim.walls.n
    wc = _wall_rows(sim, s.wall_dissolution)
    widx, wp, ww = wc["index"], wc["particle"], wc["wall"]
    wkeys = wp * nw + ww
    xw = r[wp] - wc["overlap"]                      # centre-to-wall distance
    ri = np.concatenate([r[c.i], r[wp]])
    rj = np.concatenate([r[c.j], r[wp]])
    d = np.concatenate([r[c.i] + r[c.j] - c.overlap, 2.0 * xw])
    F = np.maximum(np.concatenate([c.fn, wc["fn"]]), 0.0)
    law = ch.contact_law(P, T, F, ri, rj, d, dim, thickness=t, contact_area=s.contact_area,
                         force_length=s.eq9_force_length)
    weight = np.concatenate([np.ones(M), np.full(widx.size, 0.5)])
    elastic = np.concatenate([np.maximum(c.overlap - c.u_ch, 0.0),
                              2.0 * np.maximum(wc["overlap"] - wc["u_ch"], 0.0)])
    # films
    C = np.empty(M + widx.size)
    C[:M] = c.state[:, COL_CINT]
    C[M:], _ = _lookup(st.wall_keys, st.wall_C, wkeys, st.C_pore)
    # free surface (wall caps through mirror grains)
    N = sim.n
    rr = np.concatenate([r, r[wp]])
    fi = np.concatenate([c.i, wp])
    fj = np.concatenate([c.j, N + np.arange(widx.size)])
    A_free = ch.free_surface_area(rr, fi, fj, d, dim, t)[:N]
    over = law.sigma_a > law.sigma_c * (1.0 + s.arrest_tol)
    ratio = float(law.sigma_a.max() / law.sigma_c) if law.sigma_a.size else 0.0
    return _Snap(c=c, widx=widx, wp=wp, ww=ww, wkeys=wkeys, d=d, M=M, weight=weight, law=law, C_int=C, elastic=elastic, F=F,
                 U_scale=np.where(weight < 1.0, 0.5, 1.0), A_free=A_free, n_over=int(over.sum()),
                 sigma_ratio_max=ratio)


def _limited_rate(law: ch.ContactLaw, elastic: np.ndarray, dt: float, frac_overlap: float) -> np.ndarray:
    """Mean approach rate over dt (mirror rate for walls): U̇ (Eq. 6-7) integrated as the
    constant-force relaxation Δ = Δ_cap (1 − exp(−U̇ Δt / Δ_cap)), where Δ_cap = min(ln(σ_a/σ_c) /
    (d ln A/dδ), f · elastic) is the increment that takes σ_a to σ_c at constant force, at most
    f = max(frac_overlap, 1/2) of the elastic overlap. Δ → U̇Δt for U̇Δt ≪ Δ_cap (the contacts that
    set Δt) and → Δ_cap for the fast small contacts, which a forward step would overshoot (stiff
    relaxation). With frac_overlap <= 1/2 the cap is half the elastic overlap."""
    U = law.U_dot_kinetic.copy()
    m = U > 0
    if not np.any(m):
        return U
    dln = law.dlnA_ddelta[m]
    with np.errstate(divide="ignore", invalid="ignore"):
        eq = np.where(np.isfinite(dln) & (dln > 0), np.log(law.sigma_a[m] / law.sigma_c) / dln, np.inf)
    cap = np.minimum(max(float(frac_overlap), 0.5) * elastic[m], eq)
    x = U[m] * dt
    ok = cap > 0
    inc = np.zeros_like(x)
    inc[ok] = -cap[ok] * np.expm1(-x[ok] / cap[ok])
    U[m] = inc / dt
    return U


def _resolved(law: ch.ContactLaw, F: np.ndarray, frac: float, arrest_tol: float, fast=None) -> np.ndarray:
    """Mask of the contacts that carry the compaction: the fewest contacts above the arrest
    tolerance (σ_a > σ_c (1 + arrest_tol)) whose F·U̇ (work rate of the creep) adds up to >= frac
    of their total. Contacts within the tolerance count as arrested: the limiter takes them to σ_c
    without overshoot, and their (excess-independent) stress time constant does not set Δt.
    Contacts in ``fast`` (fast transients, see _time_step) are left to the limiter too."""
    w = F * law.U_dot_kinetic
    w = np.where(law.sigma_a > law.sigma_c * (1.0 + arrest_tol), w, 0.0)   # arrested within tolerance
    if fast is not None:
        w = np.where(fast, 0.0, w)
    tot = float(w.sum())
    out = np.zeros(w.size, bool)
    if not tot > 0:
        return out
    order = np.argsort(-w, kind="stable")
    cum = np.cumsum(w[order])
    n = int(np.searchsorted(cum, frac * tot * (1.0 - 1e-12))) + 1
    out[order[: min(n, w.size)]] = True
    return out & (w > 0)


def _time_step(law: ch.ContactLaw, elastic: np.ndarray, F: np.ndarray, s: CompactionSettings, t: float) -> float:
    """chemical_time_step (frac_overlap of the elastic overlap, frac_stress of σ_a − σ_c) over the
    contacts that carry the compaction (see _resolved); the others follow _limited_rate. With
    transient_fraction, contacts whose creep time δ_e/U̇ is below transient_fraction × t (freshly
    formed 3-D contacts after a rearrangement, which start at σ_a ≈ E_c/2) are fast transients:
    the limiter takes them to σ_c or unloads them within a step, and they do not set Δt."""
    U = law.U_dot_kinetic
    fast = None
    if s.transient_fraction > 0 and t > 0:
        with np.errstate(divide="ignore"):
            fast = elastic < s.transient_fraction * t * U
    res = _resolved(law, F, s.dt_resolve_fraction, s.arrest_tol, fast)
    return ch.chemical_time_step(law, elastic, U_dot=np.where(res, U, 0.0), frac_overlap=s.frac_overlap,
                                 frac_stress=s.frac_stress)


def _volumes(V_p: float, weight: np.ndarray):
    """Paper compartments (Eq. 13): films V_p/4 shared by weight, pore V_p/2."""
    tw = float(weight.sum())
    Vi = weight * (V_p / (4.0 * tw)) if tw > 0 else np.zeros(0)
    return Vi, 0.5 * V_p


# ============================================================================ one chemical step
def _chem_step(sim, P, s: CompactionSettings, st: _State, snap: _Snap, dt: float, q: float, cin):
    """Concentrations, creep and growth over dt (steps 3-5). Returns (ConcentrationStep, new radii
    or None); the caller applies the radii with compensation (one neighbour rebuild per step)."""
    dim, t = sim.dim, sim.mat.thickness
    law, M = snap.law, snap.M
    Vi, Vpc = _volumes(st.V_p, snap.weight)
    if snap.weight.size == 0:
        Vi = np.zeros(0)
    A_tot = float(snap.A_free.sum())
    # constant-force relaxation limiter (stiff small contacts); the dissolution source follows it,
    # so dissolved mass and overlap stay consistent
    # (fixed_dt: the paper's explicit step, U̇ Δt as it comes; a contact may overshoot σ_c or unload)
    U_lim = law.U_dot_kinetic if s.fixed_dt > 0 else _limited_rate(law, snap.elastic, dt, s.frac_overlap)
    S = P.rho_g * law.area * U_lim * snap.weight
    if st.pore is not None:
        step, walls_of_pore, cp_film = _domain_step(sim, P, s, st, snap, dt, q, cin, Vi, Vpc, S)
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
        r1 = _grow(sim, P, s, st, snap, prec, r0, onto)
        if s.cementation and M:
            _cement(sim, P, s, st, snap, prec, r0, onto, state)
    # creep (Eq. 9, 19): each contact closes by the Δu whose lens increment, at the grown radii and
    # the current centres, is the dissolved volume (pair: centre approach; wall: the mirror approach,
    # twice the grain-to-wall approach); u_ch carries it, the relaxation closes the contact
    rr = r0 if r1 is None else r1
    gi, gj = np.concatenate([snap.c.i, snap.wp]), np.concatenate([snap.c.j, snap.wp])
    du = ch.creep_closure(step.dissolution_rate * dt / P.rho_g, rr[gi], rr[gj], snap.d, dim, t, weight=snap.weight)
    if snap.widx.size:
        sim.add_wall_u_ch(0.5 * du[M:], snap.widx)
    sim.add_u_ch(du[:M], snap.c.index)            # Eq. 19; re-evaluates forces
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


def _grow(sim, P, s: CompactionSettings, st: _State, snap: _Snap, prec, r0, onto) -> np.ndarray:
    """Radii after reprecipitation (Eq. 15-17), at the current centres. growth_mode "union": the
    Eq. 17 deposit thickness scaled (:func:`dem.chemistry.scale_growth_to_volume`) so the solid the
    porosity sees (:func:`_seen_solid`) gains exactly the precipitated volume; "sphere" / "eq17" as
    :func:`dem.chemistry.precipitation_delta_r`. Books ρ × the seen gain in st.solid_added and the
    worst step's miss in st.growth_err_max (relative to the step's volume, beyond the round-off of
    the measure: in 2-D n × 2.2e-16 of the solid, at least 1e-14, for the exact union of n disks, whose
    value moves by 3-5e-14 of the solid under a 1e-10 change of λ on 300 disks; 1e-15 for the 3-D
    pairwise volume)."""
    dim, t = sim.dim, sim.mat.thickness
    dr, _ = ch.precipitation_delta_r(prec, r0, P.rho_g, dim, t, mode=s.growth_mode, **onto)
    seen = _seen_solid(sim, snap.c)
    target = float(np.sum(prec)) / P.rho_g
    # round-off of the measure per unit solid: the union sums O(n) arcs; the pairwise volume (3-D)
    floor = max(1e-14, r0.size * np.finfo(float).eps) if dim == 2 else 1e-15
    if s.growth_mode == "union":
        dr, err, dv = ch.scale_growth_to_volume(r0, dr, target, seen, rel_tol=GROWTH_REL_TOL, floor_rel=floor)
    else:
        v0 = seen(r0)
        dv = seen(r0 + dr) - v0
        err = max(abs(dv - target) - floor * v0, 0.0) / abs(target) if target else 0.0
    st.solid_added += P.rho_g * dv
    st.growth_err_max = max(st.growth_err_max, err)
    return r0 + dr


def _cement(sim, P, s: CompactionSettings, st: _State, snap: _Snap, prec, r0, onto, state) -> None:
    """Cementation (dem.cementation): the step's deposit per grain (Eq. 15-16, the masses the growth
    books) apportioned to the grain's contacts; each grain-grain contact's share is added to its
    cement volume (state column COL_CEMENT, clipped at 0 where pore walls dissolve)."""
    from dem import cementation as _cem

    _, mg = ch.precipitation_delta_r(prec, r0, P.rho_g, sim.dim, sim.mat.thickness, mode=s.growth_mode, **onto)
    dv, _ = _cem.apportion(mg, snap.c.i, snap.c.j, sim.wall_contacts["particle"], P.rho_g, s.cement_fraction)
    st.cement_added += float(dv.sum())
    state[:, COL_CEMENT] = np.maximum(state[:, COL_CEMENT] + dv, 0.0)
    sim.set_contact_state(state, snap.c.index)


def _install_cement_bonds(sim) -> dict:
    """At the end of a cemented run: a stress-free parallel bond on every contact with cement."""
    from dem import cementation as _cem

    c = sim.contacts
    return _cem.install_bonds(sim, c.state[:, COL_CEMENT] if len(c) else np.zeros(0), c)


def _predict(sim, st: _State, dt: float) -> bool:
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


def _films_after_relax(sim, s: CompactionSettings, st: _State):
    """The films after re-equilibration, for _reconcile / _reconcile_domains: contacts, wall rows
    and their keys, porosity, new pore volume, film weights, which films survived, and their C_int
    (lost wall films 0, to be filled by the caller)."""
    c = sim.contacts
    por, vol = _porosity(sim, s, st, c)
    V_new = por * vol
    require(V_new > 0, f"the pore space closed (porosity {por:.2e}): lower the stress or the run time",
            ConvergenceError)
    wc = _wall_rows(sim, s.wall_dissolution)
    wkeys = (wc["particle"] * sim.walls.n + wc["wall"]).astype(np.int64)
    Cw, surv_w = _lookup(st.wall_keys, st.wall_C, wkeys, 0.0)
    weight = np.concatenate([np.ones(len(c)), np.full(wkeys.size, 0.5)])
    surv = np.concatenate([c.state[:, COL_INIT] > 0.5, surv_w])
    C = np.concatenate([c.state[:, COL_CINT], Cw])
    return c, wc, wkeys, por, V_new, weight, surv, C


def _store_films(sim, st: _State, c, wkeys, C) -> None:
    """Write the reconciled film concentrations back: pairs into the engine's contact state, wall
    films into ``st`` keyed by (particle, wall)."""
    M = len(c)
    if M:
        state = c.state.copy()
        state[:, COL_CINT] = C[:M]
        state[:, COL_INIT] = 1.0
        sim.set_contact_state(state, c.index)
    order = np.argsort(wkeys, kind="stable")
    st.wall_keys = wkeys[order]
    st.wall_C = C[M:][order].copy()


def _reconcile(sim, P, s: CompactionSettings, st: _State) -> None:
    """After re-equilibration: new pore volume, films of new/lost contacts, drained volume change."""
    if st.pore is not None:
        _reconcile_domains(sim, s, st)
        return
    m_old, V_old = st.b_solution, st.V_p
    c, wc, wkeys, por, V_new, weight, surv, C = _films_after_relax(sim, s, st)
    ViA, VpA = _volumes(V_old, weight)
    if weight.size == 0:
        ViA = np.zeros(0)
    # mixing at the old pore volume: lost films go to the pore, new films start at the pore value
    denom = float(ViA[~surv].sum()) + VpA
    cp = (m_old - float(np.dot(ViA[surv], C[surv]))) / denom
    if not (cp >= 0.0):   # pathological re-partitioning: mix everything uniformly
        cp = m_old / (float(ViA.sum()) + VpA)
        C[:] = cp
    C[~surv] = cp
    # drained volume change V_old -> V_new at constant concentrations
    ViB, VpB = _volumes(V_new, weight)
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


# ============================================================================ per-domain pore fluid
def _build_domains(sim, C) -> _pf.PoreDomains:
    """Delaunay pore domains of the current pack (dem.porefluid), every domain at concentration C."""
    smp = _sample(sim)
    lo, hi = sim.box()
    if smp[0] == "cylinder":
        return _pf.build(sim.positions, sim.radii, lo, hi, sim.mat.thickness, "cylinder", smp[1], smp[2], C=C)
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


def _domain_step(sim, P, s: CompactionSettings, st: _State, snap: _Snap, dt, q, cin, Vi, Vpc, S):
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
    st.C_pore = float(np.dot(pd.share, pd.C))
    return step, walls, np.bincount(rows, ws * pd.C[doms], S.size)


def _reconcile_domains(sim, s: CompactionSettings, st: _State) -> None:
    """_reconcile for the per-domain pore fluid. The paper's films share V_p/4 evenly, so a change
    of the contact set re-sizes every film; the mass this shuffles (lost films, re-sized films) is
    given to or taken from the domains and the new films by one common factor, which keeps the
    domains' concentration pattern; a new film starts at its domains' mean concentration after that
    mixing (with one uniform domain field: the pore value, as _reconcile does for the well-mixed
    reservoir). Then the drained volume change; every ``pore_domain_rebuild_steps`` the domains are
    rebuilt and the concentrations remapped (dissolved mass conserved exactly)."""
    pd = st.pore
    m_old, V_old = st.b_solution, st.V_p
    c, wc, wkeys, por, V_new, weight, surv, C = _films_after_relax(sim, s, st)
    nf = C.size
    ViA, VpA = _volumes(V_old, weight)
    if nf == 0:
        ViA = np.zeros(0)
    VdA = VpA * pd.share
    rows, doms, ws = _film_map(sim, c, wc["particle"], wc["wall"], pd)
    Cb = np.bincount(rows, ws * pd.C[doms], nf)
    C[~surv] = Cb[~surv]
    # what the surviving films do not hold (lost films' mass included) goes to the domains and the
    # new films, one factor for all of them
    left = m_old - float(np.dot(ViA[surv], C[surv]))
    scaled = float(np.dot(VdA, pd.C)) + float(np.dot(ViA[~surv], C[~surv]))
    if scaled > 0 and left >= 0.0:
        Cd = pd.C * (left / scaled)
        C[~surv] *= left / scaled
    else:    # pathological re-partitioning: mix everything uniformly
        Cd = np.full(pd.n_domains, m_old / (float(ViA.sum()) + float(VdA.sum())))
        C[:] = Cd[0]
    ViB, VpB = _volumes(V_new, weight)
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
    st.C_pore = float(np.dot(pd.share, pd.C))
    st.V_p, st.porosity = V_new, por
    _store_films(sim, st, c, wkeys, C)


def _initialise(sim, P, s: CompactionSettings, st: _State) -> None:
    """Films and pore at C_eq^h (paper sec. 2: interface and pore start identical)."""
    ceq = P.solubility(s.temperature)
    c = sim.contacts
    por, vol = _porosity(sim, s, st, c, force_exact=True)
    st.V_p, st.porosity, st.porosity_initial, st.sample_volume0 = por * vol, por, por, vol
    st.C_pore = ceq
    M = len(c)
    if M:
        state = c.state.copy()
        state[:, COL_CINT] = ceq
        state[:, COL_INIT] = 1.0
        sim.set_contact_state(state, c.index)
    wc = _wall_rows(sim, s.wall_dissolution)
    widx = wc["index"]
    wkeys = np.sort((wc["particle"] * sim.walls.n + wc["wall"]).astype(np.int64))
    st.wall_keys, st.wall_C = wkeys, np.full(wkeys.size, ceq)
    weight = np.concatenate([np.ones(M), np.full(widx.size, 0.5)])
    Vi, Vpc = _volumes(st.V_p, weight)
    if weight.size == 0:
        Vi = np.zeros(0)
    b = ch.MassBudget(Vi if Vi.size else [0.0], np.full(max(Vi.size, 1), ceq), Vpc, ceq)
    st.store_budget(b)
    if s.pore_fluid == "per-domain":
        st.pore = _build_domains(sim, ceq)


# ============================================================================ checkpoint
def _save_checkpoint(path: Path, sim, st: _State, s: CompactionSettings) -> None:
    tmp_engine = path.with_name(f".{path.name}.engine.npz")
    sim.save(tmp_engine)
    with np.load(tmp_engine, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    tmp_engine.unlink(missing_ok=True)
    d.update(st.arrays())
    d["cc_format"] = np.array(CKPT_FORMAT)
    d["cc_version"] = np.array(CKPT_VERSION)
    d["cc_settings"] = np.array(json.dumps(s.physics_key(), sort_keys=True, default=str))
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, **d)


def resume_simulation(checkpoint):
    """Read a compaction checkpoint: returns (sim, state) where state is a dict of the driver
    state (step, time, C_pore, budget terms, ...) and ``state['settings']`` the physics settings."""
    sim, st, key = _load_checkpoint(Path(checkpoint))
    out = {k: getattr(st, k) for k in _SCALARS + _INTS}
    out.update(wall_keys=st.wall_keys, wall_C=st.wall_C, settings=key)
    return sim, out


def _load_checkpoint(path: Path):
    from dem.simulation import Simulation

    require(path.exists(), f"checkpoint {path} does not exist: give a file written by compact(checkpoint=...)")
    try:
        with np.load(path, allow_pickle=False) as z:
            ok = "cc_format" in z.files and str(z["cc_format"]) == CKPT_FORMAT
            d = {k: z[k] for k in z.files if k.startswith("cc_")}
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"{path} is not a compaction checkpoint ({exc.__class__.__name__}): "
                         "give a file written by compact(checkpoint=...)") from None
    require(ok, f"{path} is not a compaction checkpoint: give a file written by compact(checkpoint=...)")
    v = int(d["cc_version"])
    require(v == CKPT_VERSION, f"{path} has compaction checkpoint version {v}, this code reads {CKPT_VERSION}")
    sim = Simulation.load(path)
    key = json.loads(str(d["cc_settings"]))
    key.setdefault("growth_mode", LEGACY_GROWTH_MODE)   # a file that does not record it grew as "sphere"
    return sim, _State.from_arrays(d), key


# ============================================================================ main entry
def _view(sim, snap: _Snap, st: _State, t: float) -> ChemView:
    law, M = snap.law, snap.M
    return ChemView(time=t, sigma_c=law.sigma_c, pair_i=snap.c.i.copy(), pair_j=snap.c.j.copy(),
                    sigma_a=law.sigma_a[:M].copy(), C_int=snap.C_int[:M].copy(),
                    C_eq_sigma=np.asarray(law.C_eq_sigma)[:M].copy(),
                    wall_particle=snap.wp.copy(), wall_index=snap.ww.copy(),
                    wall_sigma_a=law.sigma_a[M:].copy(), wall_C_int=snap.C_int[M:].copy(),
                    C_pore=np.array([st.C_pore]) if st.pore is None else st.pore.C.copy(), C_eq_h=float(law.C_eq_h), porosity=st.porosity,
                    pore_volume=st.V_p, mass_dissolved=st.b_dissolved, mass_precipitated=st.b_precipitated,
                    mass_exported=st.b_exported, mass_solution=st.b_solution)


def _row(sim, st: _State, snap: _Snap, dt: float, mech: int, rate: float) -> dict:
    ev, ea = _strains(sim)
    sig = snap.law.sigma_a
    b = st.budget()
    return {"step": st.step, "time_s": st.time, "dt_s": dt, "porosity": st.porosity, "strain_vol": ev,
            "strain_axial": ea, "strain_rate_vol_per_s": rate, "n_contacts": int(sig.size),
            "n_active": int(np.sum(snap.law.U_dot_kinetic > 0)),
            "sigma_a_mean_Pa": float(sig.mean()) if sig.size else 0.0,
            "sigma_a_max_Pa": float(sig.max()) if sig.size else 0.0, "c_pore_kg_m3": st.C_pore,
            "c_pore_min_kg_m3": st.C_pore if st.pore is None else float(st.pore.C.min()),
            "c_pore_max_kg_m3": st.C_pore if st.pore is None else float(st.pore.C.max()),
            "mass_dissolved_kg": st.b_dissolved, "mass_solution_kg": st.b_solution,
            "mass_precipitated_kg": st.b_precipitated, "mass_exported_kg": st.b_exported,
            "mass_error_rel": b.relative_error(), "mech_steps": mech}


def _log(runlog, row: dict, flush: bool) -> None:
    """Append a run-log row. Table.append rewrites the whole file each time (quadratic in the
    number of steps), so rows are buffered in runlog.rows and the file is flushed at checkpoints,
    stages and the end (every row a checkpoint covers is on disk)."""
    if runlog is None:
        return
    unknown = set(row) - set(runlog.columns)
    require(not unknown, f"run-log row has columns {sorted(unknown)} the table lacks: give a Table with RUNLOG_COLUMNS")
    runlog.rows.append({c: row.get(c, math.nan) for c in runlog.columns})
    if flush:
        runlog.flush()


def _load_top_particles(sim, s: CompactionSettings, mode: str) -> None:
    """Table 3 loading: after the servo has loaded the sample to σ, the top wall's force is
    replaced by the fixed total force F = σ·A (A: the top wall's area now, W·t in 2-D), shared
    equally by the grains pressing on that wall (:meth:`Simulation.set_top_force`), and the pack
    re-equilibrates under it (no rearrangement detour: that would overload it)."""
    from dem.walls import area_tables, wall_area

    require(mode == "oedometric", "load_by 'top-particles' needs fixed lateral walls: use loading 'oedometric'")
    wl = sim.walls
    k = wl.index(f"{'xyz'[sim.dim - 1]}+")
    lo_idx, hi_idx, cyl = area_tables(wl)
    area = wall_area(k, wl.kind, wl.axis, wl.pos, lo_idx, hi_idx, cyl, sim.dim, sim.mat.thickness)
    sim.set_top_force(float(s.stress) * area)
    res = sim.relax(tol=s.relax_tol, stress_tol=s.stress_tol, max_steps=max(int(s.max_relax_steps), 1000),
                    on_fail="return", rearrange=False)
    if not res.converged:
        raise ConvergenceError(f"re-equilibration under the top-particle force {sim.top_force:g} N did not "
                               f"converge: {res.message}")


def _stop_reason(st: _State, s: CompactionSettings) -> str:
    if st.arrested:
        return "arrested"
    if st.saturated and st.time < s.t_end:
        return "saturated"
    return "t_end" if st.time >= s.t_end else "max_steps"


def compact(sim, params, settings: CompactionSettings, runlog=None, on_stage=None, checkpoint=None,
            checkpoint_every: int = 50, progress=None) -> CompactionResult:
    """Run chemical compaction of ``sim`` under ``settings`` until t_end or arrest.

    sim: a dem.simulation.Simulation (box or cylinder walls); with an existing ``checkpoint``
    file the run resumes from it instead (``sim`` is overwritten in place, or may be None).
    params: dem.params.QuartzParams or None (defaults); settings.params_overrides apply on top.
    runlog: a chemcompact.results.Table with RUNLOG_COLUMNS; one row at t = 0, then one per step.
    on_stage(stage_index, time, sim, chem): stage 0 at t = 0 (after mechanical loading), k at
    stage_times[k-1] (hit exactly; stages after an arrest are reported with the arrested state at
    their times), and len(stage_times) + 1 at the end. progress(dict) after every step.
    """
    wall0 = _time.perf_counter()
    s = settings
    P = resolve_params(params, s.params_overrides)
    _check_settings(s, P)
    require(isinstance(checkpoint_every, (int, np.integer)) and checkpoint_every >= 1,
            f"checkpoint_every {checkpoint_every!r} is invalid: give an integer >= 1")
    stages = tuple(float(x) for x in s.stage_times)
    ckpt = Path(checkpoint) if checkpoint is not None else None
    q = 0.0 if s.system == "closed" else (DEFAULT_EXCHANGE_RATE if s.exchange_rate is None else float(s.exchange_rate))
    cin = s.C_inflow
    resumed = -1

    if ckpt is not None and ckpt.exists():
        loaded, st, key = _load_checkpoint(ckpt)
        want = json.loads(json.dumps(s.physics_key(), sort_keys=True, default=str))
        bad = sorted(k for k in want if want[k] != key.get(k))
        if "growth_mode" in bad:
            raise InputError(f"checkpoint {ckpt} was written with growth_mode {key['growth_mode']!r} (the default "
                             f"before issue 11 was 'sphere', now 'union'): pass growth_mode={key['growth_mode']!r} "
                             "to resume it, or delete the checkpoint")
        require(not bad, f"checkpoint {ckpt} was written with different settings ({', '.join(bad)}): "
                "pass the same settings or delete the checkpoint")
        if sim is None:
            sim = loaded
        else:
            sim.__dict__.clear()
            sim.__dict__.update(loaded.__dict__)
        resumed = st.step
        if runlog is not None:
            runlog.truncate(st.step + 1)
    else:
        from dem.simulation import Simulation

        require(isinstance(sim, Simulation), f"sim is a {type(sim).__name__}: give a dem.simulation.Simulation")
        _ensure_state_columns(sim)
        if s.cementation:
            sim.add_contact_state_columns(max(sim.n_state, COL_CEMENT + 1))
        mode = s.loading
        if mode == "auto":
            mode = "oedometric" if sim.walls.geometry == "cylinder" else "isotropic"
        sim.set_loading(mode, float(s.stress))
        res = sim.relax(tol=s.relax_tol, stress_tol=s.stress_tol, max_steps=max(int(s.max_relax_steps), 1000),
                        on_fail="return")
        if not res.converged:
            raise ConvergenceError(f"mechanical loading to {s.stress:g} Pa did not equilibrate: {res.message}")
        if s.load_by == "top-particles":
            _load_top_particles(sim, s, mode)
        sim.set_strain_reference()
        st = _State()
        _initialise(sim, P, s, st)
        st.mech_total = 0
    require(sim.n_state >= N_STATE, f"the simulation has {sim.n_state} contact-state columns: "
            f"build it with n_contact_state >= {N_STATE}")
    snap = _evaluate(sim, P, s, st)
    if resumed < 0:
        if runlog is not None:
            runlog.rows = []
            _log(runlog, _row(sim, st, snap, 0.0, 0, 0.0), True)
        if on_stage is not None:
            on_stage(0, 0.0, sim, _view(sim, snap, st, 0.0))
        if ckpt is not None:
            _save_checkpoint(ckpt, sim, st, s)
    n_fail_run = 0

    while not st.finished:
        if snap.n_over == 0:
            st.arrested = 1
            break
        if st.saturated:
            break
        if st.time >= s.t_end or st.step >= s.max_chem_steps:
            break
        # ---- time step (Fig. 2): overlap and stress fractions, growth cap, stage and end times
        if s.fixed_dt > 0:
            dt = float(s.fixed_dt)    # the paper's fixed explicit step (still clipped to stage times and t_end)
        else:
            dt = _time_step(snap.law, snap.elastic, snap.F, s, st.time)
            if math.isfinite(st.dt_nat):
                dt = min(dt, GROWTH_CAP * st.dt_nat)
        dt_nat = dt
        target = s.t_end
        if st.next_stage < len(stages):
            target = min(target, stages[st.next_stage])
        left = target - st.time
        hit = dt >= left * (1.0 - 1e-12)
        if hit:
            dt = left
        elif dt < left < 2.0 * dt:
            dt = 0.5 * left      # no sliver step before the target
        require(dt > 0 and math.isfinite(dt), f"chemical time step {dt!r} s is not positive at t = {st.time:g} s",
                ConvergenceError)
        _, r_new = _chem_step(sim, P, s, st, snap, dt, q, cin)
        e_before = sim.strain()
        moved = _predict(sim, st, dt) if s.predictor else False
        if r_new is not None:
            sim.set_radii(r_new, compensate=True)   # compensation uses the stored (pre-move) overlaps
        elif moved:
            sim.set_positions(sim.positions.copy())
        res = sim.relax(tol=s.relax_tol, stress_tol=s.stress_tol, max_steps=int(s.max_relax_steps), on_fail="return",
                        check_every=int(s.relax_check_every), rearrange=False)   # no overload mid-run
        if not res.converged:
            st.relax_failures += 1
            n_fail_run += 1
            if n_fail_run >= 20:
                raise ConvergenceError(f"mechanical re-equilibration failed 20 chemical steps in a row at "
                                       f"t = {st.time:g} s: {res.message}")
        else:
            n_fail_run = 0
        st.mech_total += res.steps
        de = np.zeros(3)
        de[: sim.dim] = sim.strain() - e_before
        st.de_prev = de
        st.time = target if hit else st.time + dt
        st.dt_prev = dt
        st.dt_nat = dt_nat
        st.step += 1
        _reconcile(sim, P, s, st)
        snap = _evaluate(sim, P, s, st)
        ev, _ = _strains(sim)
        rate = (ev - st.eps_vol_prev) / dt
        st.eps_vol_prev = ev
        flush = (ckpt is not None and st.step % checkpoint_every == 0) or st.step % 200 == 0 or \
            (st.next_stage < len(stages) and st.time >= stages[st.next_stage])
        _log(runlog, _row(sim, st, snap, dt, res.steps, rate), flush)
        while st.next_stage < len(stages) and st.time >= stages[st.next_stage]:
            st.next_stage += 1
            if on_stage is not None:
                on_stage(st.next_stage, st.time, sim, _view(sim, snap, st, st.time))
        if ckpt is not None and st.step % checkpoint_every == 0:
            _save_checkpoint(ckpt, sim, st, s)
        if progress is not None:
            progress({"step": st.step, "time": st.time, "dt": dt, "porosity": st.porosity, "mech_steps": res.steps,
                      "n_over": snap.n_over, "sigma_ratio_max": snap.sigma_ratio_max})

    if not st.finished:
        # stages after an arrest: the state no longer changes
        while st.next_stage < len(stages) and (st.arrested or st.saturated):
            st.next_stage += 1
            if on_stage is not None:
                on_stage(st.next_stage, stages[st.next_stage - 1], sim, _view(sim, snap, st, stages[st.next_stage - 1]))
        if on_stage is not None:
            on_stage(len(stages) + 1, st.time, sim, _view(sim, snap, st, st.time))
        st.finished = 1
        if s.cementation:
            _install_cement_bonds(sim)
        if ckpt is not None:
            _save_checkpoint(ckpt, sim, st, s)
    if runlog is not None:
        runlog.flush()
    b = st.budget()
    ev, ea = _strains(sim)
    prec = st.b_precipitated
    perr = abs(st.solid_added - prec) / abs(prec) if prec != 0 else 0.0
    # the tracked 3-D porosity against an exact measurement of the final state (report only)
    por_final = st.porosity if sim.dim == 2 or s.porosity_refresh <= 0 else sample_porosity(sim, s.porosity_rel_tol)[0]
    return CompactionResult(
        stop_reason=_stop_reason(st, s), time=st.time, n_chem_steps=st.step,
        mech_steps_per_chem_step=st.mech_total / st.step if st.step else 0.0,
        porosity_initial=st.porosity_initial, porosity_final=por_final, budget_rel_error=b.relative_error(),
        strain_vol=ev, strain_axial=ea, mass_dissolved=st.b_dissolved, mass_precipitated=prec,
        mass_exported=st.b_exported, mass_solution=st.b_solution, precipitated_solid_rel_error=perr,
        growth_volume_rel_error=st.growth_err_max,
        sigma_c=snap.law.sigma_c, sigma_a_max_ratio=snap.sigma_ratio_max, n_relax_failures=st.relax_failures,
        n_porosity_exact=st.n_exact, porosity_track_error=st.porosity - por_final,
        n_bonds=int(sim.n_bonds) if s.cementation else 0,
        cement_volume=float(np.sum(sim.contacts.state[:, COL_CEMENT][sim.contacts.bond == 1])) if s.cementation else 0.0,
        cement_deposit_volume=st.cement_added,
        resumed_from_step=resumed, wall_time_s=_time.perf_counter() - wall0, sim=sim)


__all__ = [
    "ChemView",
    "CompactionResult",
    "CompactionSettings",
    "compact",
    "resolve_params",
    "resume_simulation",
    "sample_porosity",
]
