"""The study config schema: every key, its unit, default, allowed range, meaning and when it is read.

Keys carry their unit in the name (``stress_MPa``, ``temperature_C``, ``d_lo_um``); :class:`Key`
converts a value to SI and checks its type and its physically plausible range. :data:`SCHEMA` is
the one table of keys: :mod:`chemcompact.config` validates a config against it and fills in the
defaults, ``chemcompact keys`` lists it (:func:`keys_text`, :func:`keys_markdown` for
docs/config.md), and :data:`STEP_INPUTS` says which keys each study step reads (hashed into the
folder's provenance, :mod:`chemcompact.provenance`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from chemcompact_core.errors import InputError, require
from dem.step_defaults import STEP_DEFAULTS

__all__ = [
    "DEFAULTS_3D",
    "NUMERICS_3D",
    "NUMERICS_FIELDS",
    "QUANTITIES",
    "SCHEMA",
    "SECONDS_PER_YEAR",
    "STEPS",
    "STEP_INPUTS",
    "UNIT_LABELS",
    "Key",
    "key_rows",
    "keys_markdown",
    "keys_text",
    "si_name",
    "toml_value",
    "unit_of",
]

SECONDS_PER_YEAR = 365.25 * 24 * 3600.0

UNIT_LABELS = {"_N_per_m": "N/m", "_m2_per_s": "m²/s", "_per_s": "1/s", "_Pa_s": "Pa s", "_MPa": "MPa",
               "_GPa": "GPa", "_years": "years", "_um": "µm", "_mm": "mm", "_C": "°C", "_s": "s", "_m": "m"}
UNIT_SUFFIXES = tuple(UNIT_LABELS)


def si_name(key: str) -> str:
    """Config key without its unit suffix: ``stress_MPa`` -> ``stress`` (value then in Pa)."""
    for suffix in UNIT_SUFFIXES:
        if key.endswith(suffix):
            return key[: -len(suffix)]
    return key


def unit_of(key: str) -> str:
    """Unit as written in the key name (``stress_MPa`` -> ``MPa``; ``""`` when dimensionless)."""
    for suffix, label in UNIT_LABELS.items():
        if key.endswith(suffix):
            return label
    return ""


def _num(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


#: what a value of each unit is, for messages ("give a temperature in °C")
QUANTITIES = {"°C": "a temperature", "MPa": "a stress", "GPa": "a modulus", "µm": "a length", "mm": "a length",
              "m": "a length", "years": "a time", "s": "a time", "1/s": "a rate", "m²/s": "a diffusivity",
              "Pa s": "a viscosity", "N/m": "a stiffness"}


@dataclass(frozen=True)
class Key:
    """One config key: type, default, SI conversion, allowed range or choices, meaning, and when it is used.

    ``lo``/``hi`` are the allowed (physically plausible) range in the units of the key name; either
    may be a ``{dim: value}`` dict when the bound depends on ``[pack] dim``. ``hint_lo``/``hint_hi``
    are appended to the error when a value falls below/above it (e.g. "did you mean Pa?").
    ``used_if = (key, values)`` (same section) or ``((section, key), values)``: the key is only read
    when that key has one of ``values``; given otherwise it is rejected (never silently ignored).
    ``later``: see the field.
    """

    kind: type | tuple
    default: Any
    si: float = 1.0
    offset: float = 0.0
    lo: float | dict | None = None
    hi: float | dict | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple | None = None
    help: str = ""
    used_if: tuple | None = None
    hint_lo: str = ""
    hint_hi: str = ""
    item: type = float            # element type of a list key
    #: a key whose default is what a study that does not name it did: at its default the key is left out
    #: of the step hashes, so a study folder whose provenance does not name it still resumes
    later: bool = False

    def is_used(self, section: str, values: dict[str, dict]) -> bool:
        """Whether the key is read, given the (raw, defaults-filled) ``values`` of every section."""
        if self.used_if is None:
            return True
        ref, allowed = self.used_if
        sec, name = ref if isinstance(ref, tuple) else (section, ref)
        return values[sec][name] in allowed

    def condition(self, section: str) -> tuple[str, str]:
        """``used_if`` as text: the controlling key (``[sec] key`` when in another section) and its values."""
        ref, allowed = self.used_if
        sec, name = ref if isinstance(ref, tuple) else (section, ref)
        where = name if sec == section else f"[{sec}] {name}"
        return where, " or ".join(toml_value(a) for a in allowed)

    def bounds(self, dim: int):
        pick = lambda b: b.get(dim) if isinstance(b, dict) else b
        return pick(self.lo), pick(self.hi)

    def range_text(self, name: str, dim: int | None = None) -> str:
        """The allowed range as text, e.g. ``0 < stress_MPa <= 1000 MPa`` or ``one of 'open', 'closed'``."""
        if self.choices is not None:
            return "one of " + ", ".join(map(repr, self.choices))
        if self.kind is bool:
            return "true | false"
        unit = unit_of(name)
        parts = []
        for d in ((dim,) if dim is not None else (2, 3)):
            lo, hi = self.bounds(d)
            if lo is None and hi is None:
                continue
            if hi is None:
                s = f"x {'>' if self.lo_open else '>='} {_num(lo)}"
            else:
                s = (f"{_num(lo)} {'<' if self.lo_open else '<='} " if lo is not None else "") + "x"
                s += f" {'<' if self.hi_open else '<='} {_num(hi)}"
            if dim is None and (isinstance(self.lo, dict) or isinstance(self.hi, dict)):
                s += f" ({d}-D)"
            if s not in parts:
                parts.append(s)
        if not parts:
            return "any"
        return ", ".join(parts) + (f" {unit}" if unit else "")

    def _check_range(self, where: str, name: str, value, dim: int) -> None:
        lo, hi = self.bounds(dim)
        unit = f" {unit_of(name)}" if unit_of(name) else ""
        if not math.isfinite(value):
            example = self.default[0] if isinstance(self.default, list) and self.default else self.default
            example = example if isinstance(example, (int, float)) and not isinstance(example, bool) else lo
            what = f"{QUANTITIES.get(unit_of(name), 'a number')}{' in ' + unit_of(name) if unit else ''}"
            raise InputError(f"{where} = {value!r}{unit} is not a finite number: give {what}"
                             f"{f', e.g. {_num(example)}' if example is not None else ''}")
        allowed = self.range_text(name, dim)
        if lo is not None and (value <= lo if self.lo_open else value < lo):
            raise InputError(f"{where} = {_num(value)}{unit} is below the allowed range {allowed}"
                             f"{': ' + self.hint_lo if self.hint_lo else ''}: raise it")
        if hi is not None and (value >= hi if self.hi_open else value > hi):
            raise InputError(f"{where} = {_num(value)}{unit} is above the allowed range {allowed}"
                             f"{': ' + self.hint_hi if self.hint_hi else ''}: lower it")

    def convert(self, section: str, name: str, value, dim: int = 2, where: str | None = None):
        """``value`` in SI, checked (type, finite, range); errors name ``where`` (default ``[section] name``)."""
        where = where or f"[{section}] {name}"
        if self.kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if self.kind is list:
            ok = isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                 for v in value)
            if self.item is int:
                ok = ok and all(isinstance(v, int) for v in value)
            require(ok, f"{where} = {value!r} is not a list of {'integers' if self.item is int else 'numbers'}: "
                        f"write e.g. {name} = {[0, 3] if self.item is int else [100.0, 180.0]}")
            for v in value:
                self._check_range(where, name, v, dim)
            return [self.item(v) * self.si + self.offset if self.item is float else int(v) for v in value]
        if not isinstance(value, self.kind) or (self.kind is not bool and isinstance(value, bool)):
            tname = self.kind.__name__ if isinstance(self.kind, type) else "/".join(k.__name__ for k in self.kind)
            raise InputError(f"{where} = {value!r} has the wrong type: give a {tname}")
        if self.choices is not None:
            require(value in self.choices, f"{where} = {value!r} is not one of {', '.join(map(repr, self.choices))}: pick one")
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            self._check_range(where, name, value, dim)
            if self.kind is float:
                return value * self.si + self.offset
        return value


def _f(default, si=1.0, **kw):
    return Key(float, default, si=si, **kw)


def _i(default, **kw):
    return Key(int, default, **kw)


def _s(default, choices=None, **kw):
    return Key(str, default, choices=choices, **kw)


UM = 1e-6
_D = dict(lo=1.0, hi=10_000.0, hint_lo="did you mean metres? the key is in µm (160.0 for 160 µm)",
          hint_hi="grains above 1 cm are outside this model; the key is in µm")
SCHEMA: dict[str, dict[str, Key]] = {
    "pack": {
        "dim": _i(2, choices=(2, 3), help="2: disks (of thickness_m), 3: spheres"),
        "distribution": _s("gaussian", ("uniform", "linear", "gaussian", "bimodal", "list"),
                           help="grain-size distribution: gaussian is Eq. 29, bimodal is by solid volume"),
        "d_lo_um": _f(160.0, UM, used_if=("distribution", ("linear", "gaussian")), help="smallest grain diameter", **_D),
        "d_hi_um": _f(320.0, UM, used_if=("distribution", ("linear", "gaussian")), help="largest grain diameter", **_D),
        "d_um": _f(180.0, UM, used_if=("distribution", ("uniform",)), help="diameter of every grain", **_D),
        "size_dispersion": _f(0.0, lo=0.0, hi=0.5, hi_open=True, used_if=("distribution", ("uniform",)), later=True,
                              help="uniform: radii flat on d/2 (1 +- this); 0.15 (about the 150-212 µm sieve "
                                   "fraction of 180 µm) keeps a 2-D pack from crystallising, a few per cent does "
                                   "not (dem.psd.Uniform, docs/figures.md)"),
        "bimodal_d_um": Key(list, [100.0, 180.0], si=UM, used_if=("distribution", ("bimodal",)),
                            help="the two diameters of a bimodal pack", **_D),
        "bimodal_volume_fractions": Key(list, [0.3, 0.7], lo=0.0, hi=1.0, used_if=("distribution", ("bimodal",)),
                                        help="solid-volume fraction of each bimodal size (sum 1)"),
        "diameters_um": Key(list, [], si=UM, used_if=("distribution", ("list",)),
                            help="grain diameters the pack draws its grains from (with replacement)", **_D),
        "n_grains": _i(300, lo=10, hi=10_000_000, used_if=("shape", ("box",)), help="number of grains in the box",
                       hint_lo="too few grains for a granular pack"),
        "porosity": _f(0.20, lo=0, hi={2: 0.25, 3: 0.45}, lo_open=True,
                       hint_hi="looser than random loose packing (~0.25 for disks, ~0.45 for spheres): "
                               "the pack would be a loose gas that loading collapses",
                       help="target porosity of the generated pack (denser than jamming: grains overlap); with "
                            "prepare = 'compact' the porosity the creep of the preparation brings the pack to"),
        "max_overlap": _f(0.1, lo=0, hi=0.5, help="largest mean grain overlap (fraction of the smaller radius) a "
                                                   "pack denser than jamming may need"),
        "target_overlap": _f(0.0, lo=0, hi=0.5, later=True, help="> 0: generate the pack to this mean grain overlap (fraction "
                                                     "of the smaller radius) instead of the porosity, which then "
                                                     "follows: equal booked overlap across the packs of a comparison"),
        "prepare": _s("generate", ("generate", "compact"), later=True,
                      help="the study's start: 'generate' the pack at porosity (overlap booked per "
                           "initial_overlap); 'compact': generated at jamming (nothing booked), loaded, then "
                           "crept by the model's own chemistry to porosity (chemcompact.prepare)"),
        "seed": _i(1, lo=0, help="random seed of the pack (same seed, same pack)"),
        "shape": _s("box", ("box", "cylinder"), help="sample shape; cylinder needs dim = 3"),
        "aspect": _f(1.0, lo=0.1, hi=10.0, used_if=("shape", ("box",)), help="height / width of the box"),
        "cylinder_radius_mm": _f(2.0, 1e-3, lo=0, hi=100.0, lo_open=True, used_if=("shape", ("cylinder",)),
                                 help="radius of the cylinder sample"),
        "cylinder_height_mm": _f(4.0, 1e-3, lo=0, hi=200.0, lo_open=True, used_if=("shape", ("cylinder",)),
                                 help="height of the cylinder sample"),
        "thickness_m": _f(1.0, lo=0, lo_open=True, used_if=(("pack", "dim"), (2,)),
                          help="2-D disk thickness (stresses and porosity do not depend on it)"),
        "initial_overlap": _s("chemical", ("chemical", "elastic"),
                              help="overlap of packs denser than jamming: booked as pre-existing "
                                   "chemical interpenetration (stress-free, paper sec. 4.1) or elastic"),
    },
    "mechanics": {
        "stiffness": _s("deformability", ("deformability", "linear"),
                        help="contact stiffness: PFC deformability k_n = E_c A/L, or PFC's linear model "
                             "(constant k_n, size-independent; walls 2 k_n)"),
        "contact_modulus_GPa": _f(10.0, 1e9, lo=0, hi=1000.0, lo_open=True, used_if=("stiffness", ("deformability",)),
                                  help="E_c of the deformability method"),
        "normal_stiffness_N_per_m": _f(1.0e10, lo=0, lo_open=True, used_if=("stiffness", ("linear",)),
                                       help="k_n of the linear model; default = E_c t of equal 2-D grains "
                                            "(E_c 10 GPa, t 1 m); the paper gives no value"),
        "stiffness_ratio": _f(2.0, lo=0, hi=100.0, lo_open=True, help="k_n / k_s"),
        "friction": _f(0.5, lo=0, hi=2.0, help="grain friction coefficient"),
        "local_damping": _f(0.7, lo=0, hi=1, hi_open=True, help="PFC local damping of the DEM"),
        "relax_tol": _f(1e-4, lo=0, hi=0.1, lo_open=True, help="unbalanced-force ratio of the mechanical loading"),
        "cementation": Key(bool, False, later=True, help="the reprecipitated solid near each contact becomes its cement: a "
                                             "parallel bond (Eq. 18) installed stress-free when the chemical run "
                                             "ends (dem/cementation.py)"),
        "cement_fraction": _f(1.0, lo=0, hi=1, used_if=("cementation", (True,)),
                              help="share of a contact's tributary deposit (Eq. 15) that lies in its neck"),
        "cement_tensile_strength_MPa": _f(48.0, 1e6, lo=0, hi=10_000.0, lo_open=True, used_if=("cementation", (True,)),
                                          help="bond tensile strength; default: fused-quartz design value (assumed)"),
        "cement_shear_strength_MPa": _f(48.0, 1e6, lo=0, hi=10_000.0, lo_open=True, used_if=("cementation", (True,)),
                                        help="bond shear strength (assumed equal to the tensile strength)"),
    },
    "loading": {
        "stress_MPa": _f(20.0, 1e6, lo=0, hi=1000.0, lo_open=True,
                         hint_hi="did you mean Pa? the key is in MPa (the paper uses 10-70 MPa)",
                         help="applied effective stress held by the servo (paper Table 3)"),
        "temperature_C": _f(300.0, 1.0, offset=273.15, lo=0.0, hint_lo="the pore water would freeze; the key is in °C",
                            help="temperature (liquid pore water; the chemistry checks the upper limit)"),
        "mode": _s("oedometric", ("oedometric", "isotropic"),
                   help="oedometric: lateral walls fixed, top servoed; isotropic: every wall servoed"),
        "system": _s("open", ("open", "closed"), help="open: pore fluid flushed toward C_eq; closed: no exchange"),
        "exchange_rate_per_s": _f(1e-5, lo=0, hi=1.0, used_if=("system", ("open",)),
                                  help="open system: pore-fluid flushing rate (assumed, docs/compaction.md)"),
        "pore_fluid": _s("well-mixed", ("well-mixed", "per-domain"),
                         help="one reservoir per sample, or one per Delaunay pore domain (docs/chemistry.md)"),
        "pore_diffusivity_m2_per_s": _f(1e-9, lo=0, hi=1e-6, used_if=("pore_fluid", ("per-domain",)),
                                        help="per-domain: Fick diffusivity between domains (assumed)"),
        "pore_domain_rebuild_steps": _i(20, lo=1, used_if=("pore_fluid", ("per-domain",)),
                                        help="per-domain: chemical steps between domain rebuilds"),
        "load_by": _s("servo", ("servo", "top-particles"), later=True,
                      help="mechanism switch: 'servo' holds the top wall at the stress; 'top-particles' applies "
                           "Table 3's fixed force (stress x top area) shared equally by the top grains "
                           "(oedometric only; docs/figures.md, Mechanism switches)"),
    },
    "numerics": {
        "chem_frac_overlap": _f(STEP_DEFAULTS[2]["frac_overlap"], lo=0, hi=2.0, lo_open=True,
                                help="chemical step: max creep increment / elastic overlap"),
        "chem_frac_stress": _f(STEP_DEFAULTS[2]["frac_stress"], lo=0, hi=0.5, lo_open=True,
                               help="chemical step: max change of sigma_a / driving stress"),
        "chem_relax_tol": _f(STEP_DEFAULTS[2]["relax_tol"], lo=0, hi=0.1, lo_open=True,
                             help="unbalanced-force ratio of the re-equilibration after each chemical step"),
        "chem_transient_fraction": _f(STEP_DEFAULTS[2]["transient_fraction"], lo=0, hi=1, hi_open=True,
                                      help="chemical step: contacts whose creep time is below this x t do not set "
                                           "the step (fast transients)"),
        "growth_mode": _s("union", ("union", "sphere", "eq17"),
                          help="reprecipitation: 'union' keeps the porosity mass-consistent (docs/chemistry.md 4); "
                               "'sphere' adds the deposit to each whole grain (a checkpoint made with it resumes "
                               "only with it)"),
        "chem_resolve_fraction": _f(STEP_DEFAULTS[2]["dt_resolve_fraction"], lo=0, hi=1, lo_open=True,
                                    help="chemical step: resolve the contacts carrying this fraction of the creep work"),
        "chem_relax_scheme": _s("fire", ("fire", "damped", "implicit", "implicit-reuse"),
                                help="re-equilibration after each chemical step: 'fire' (FIRE mixing and adaptive step, "
                                     "checked every step), 'damped' (local damping, checks every 25 steps) or 'implicit' "
                                     "(sparse solves of the contact stiffness, then FIRE) or 'implicit-reuse' (its LU factors "
                                     "kept between chemical steps, made anew after each checkpoint step); same equilibrium criterion, "
                                     "fire needs 2.4-2.7x fewer iterations than damped"),
        "chem_predictor": _s("field", ("field", "affine", "none"),
                             help="start of the re-equilibration after each chemical step: 'field' (each grain and servoed "
                                  "wall moved by its last step's move scaled to this step, through the contact law), "
                                  "'affine' (the last step's wall strain, grains moved without the contact law: it drops "
                                  "the tangential increments of an oedometric 3-D pack) or 'none'"),
        "chem_step_control": _s("contact", ("contact", "power", "power-overlap"), later=True,
                                help="chemical step bounds: 'contact' (on the worst resolved contact), 'power' (on the "
                                     "creep-power weighted mean of the resolved contacts), 'power-overlap' (the overlap "
                                     "bound on the mean, the stress bound per contact)"),
        "chem_fixed_dt_s": _f(0.0, lo=0, hi=1e10, later=True, help="mechanism switch: > 0 is the paper's fixed explicit chemical "
                              "step (no step control, no creep limiter); 0: the adaptive step"),
    },
    "chemistry": {
        "parameters": _s("quartz", help="\"quartz\" (dem/data/quartz.toml) or a TOML file overriding it"),
        "stressed_solubility": _s("taron2010", ("taron2010", "eq5"), later=True,
                                  help="C_eq^sigma of the contact films: 'taron2010' C_eq^h exp(sigma_a V_m/RT), or 'eq5' "
                                       "C_eq^h exp(max(sigma_a - sigma_c, 0) V_m/RT), at equilibrium with C_eq^h at sigma_c "
                                       "(docs/model.md); at the default a parameter file's stressed_solubility_form stands"),
        "contact_area": _s("chord", ("chord", "eq9"), later=True, used_if=(("pack", "dim"), (2,)),
                           help="mechanism switch, 2-D contact area of sigma_a: 'chord' d_c t, or 'eq9' the literal "
                                "(pi/4) d_c^2 with the force (F/t) x eq9_force_length_um (docs/chemistry.md 2)"),
        # default = dem.chemistry.DEFAULT_EQ9_FORCE_LENGTH (tests/test_mechanisms.py)
        "eq9_force_length_um": _f(180.0, UM, lo=0, hi=1e6, lo_open=True, used_if=("contact_area", ("eq9",)),
                                  help="length over which the eq9 area takes a 2-D contact's line force F/t "
                                       "(fixed for every pack; default the paper's 180 um grain)"),
    },
    "stages": {
        "t_end_years": _f(10.0, SECONDS_PER_YEAR, lo=0, hi=1e8, lo_open=True,
                          hint_hi="did you mean seconds? the key is in years",
                          help="end of the chemical run (it stops earlier when every contact has arrested)"),
        "n_stages": _i(4, lo=1, hi=1000, help="number of stage exports after t = 0 (each gets a results row)"),
        "spacing": _s("log", ("log", "linear"), help="stage times log-spaced from t_first_s, or evenly spaced"),
        "t_first_s": _f(3600.0, lo=0, lo_open=True, used_if=("spacing", ("log",)), help="first log-spaced stage time"),
        "checkpoint_every": _i(50, lo=1, help="chemical steps between restart checkpoints"),
    },
    "permeability": {
        "network": Key(bool, True, help="network permeability: Stokes-calibrated (default model) beside the paper's "
                                         "Eq. 28 and the hydraulic-radius network"),
        "stokes": Key(bool, True, help="Stokes permeability on the meshed pore space (gmsh + scikit-fem)"),
        "stokes_resolution": _f(4.0, lo=0, hi=20.0, lo_open=True, used_if=("stokes", (True,)),
                                help="Stokes mesh: elements per median grain radius (cost grows as its dim-th power)"),
        "stokes_stages": Key(list, [], item=int, lo=0, used_if=("stokes", (True,)),
                             help="stages that get a Stokes solve, e.g. [0, 4] ([]: every stage)"),
        "stokes_window_grains": _i(500, lo=0, used_if=("stokes", (True,)), later=True,
                                   help="3-D cylinder: Stokes on a cube window on the axis holding this many grain "
                                        "centres (every axis; the row reports it); 0: the whole sample (a "
                                        "cylinder along its axis, side_bc = \"no-slip\")"),
        "stokes_window_box": Key(bool, False, used_if=("stokes", (True,)), later=True,
                                 help="a box too gets a Stokes window of stokes_window_grains at its centre "
                                      "(false: the whole box)"),
        "stokes_levels": _i(2, lo=1, hi=5, used_if=("stokes", (True,)), later=True,
                            help="levels of each Stokes k: the solve at stokes_resolution and coarser ones "
                                 "(resolution / 1.25^i in 3-D, / 1.5^i in 2-D) for its error estimate "
                                 "k_stokes_err_<axis> (1: none; cost x1.51 in 3-D, x1.52 in 2-D at 2)"),
        "stokes_grading": _s("uniform", ("uniform", "film", "throat"), used_if=("stokes", (True,)), later=True,
                             help="3-D Stokes mesh size rule: uniform, film (near-contact films not refined below "
                                  "FILM_SIZE h0: ~40 % fewer unknowns at equal error) or throat (graded to the "
                                  "pore throats; not the whole cylinder); 2-D is always graded by channel width"),
        "converge": Key(bool, False, used_if=("stokes", (True,)),
                        help="refine the Stokes mesh until k changes < 1 %"),
        "stokes_solver": _s("builtin", ("builtin", "petsc"), used_if=("stokes", (True,)), later=True,
                            help="3-D iterative Stokes solves: built-in GMRES + AMG, or the same method through PETSc "
                                 "(fieldsplit + GAMG; optional extra, `make petsc`); 2-D is always the direct solve"),
        "stokes_ranks": _i(1, lo=1, hi=4096, used_if=("stokes_solver", ("petsc",)), later=True,
                           help="MPI ranks of each 3-D Stokes solve: 1 in the study's process (rank 0 assembles; the "
                                "flow field is kept for VTK), >= 2 the distributed path under mpiexec (each rank "
                                "assembles and holds only its part; no flow field)"),
        "hydraulic_factor": _f(0.9, lo=0, hi=1, lo_open=True, used_if=(("pack", "dim"), (2,)),
                               help="2-D: grains shrunk by this factor for flow (touching disks seal the pores); 3-D uses 1"),
        "viscosity_Pa_s": _f(1e-3, lo=0, lo_open=True, help="pore-fluid viscosity"),
        "side_bc": _s("free-slip", ("free-slip", "no-slip"), later=True,
                      help="side walls of the flow experiments (Stokes and calibrated network): symmetry planes or walls"),
    },
    "output": {
        "vtk": Key(bool, True, help="ParaView files of particles, contacts, flow and networks"),
        "plots": Key(bool, True, help="PNG figures at the end of the run"),
    },
}

# [numerics] keys -> dem.compaction.CompactionSettings fields (the pipeline's step settings)
NUMERICS_FIELDS = {"chem_frac_overlap": "frac_overlap", "chem_frac_stress": "frac_stress",
                   "chem_relax_tol": "relax_tol", "chem_transient_fraction": "transient_fraction",
                   "chem_resolve_fraction": "dt_resolve_fraction"}

# [numerics] defaults of a 3-D study (pack dim = 3), from dem.step_defaults (docs/compaction.md,
# "Step settings in 3-D" and "Larger creep increments in 3-D")
NUMERICS_3D = {k: STEP_DEFAULTS[3][f] for k, f in NUMERICS_FIELDS.items()
               if STEP_DEFAULTS[3][f] != STEP_DEFAULTS[2][f]}
# every default that differs in a 3-D study: the step settings above, and a porosity a sphere pack
# reaches (random close packing of spheres is ~0.36; the 2-D default 0.20 would need large overlaps),
# and a Stokes mesh whose unknowns (~700 per grain x resolution^3) fit a workstation: resolution 2 on the
# default 300-sphere box is ~1.7 M unknowns, ~7 GB (4 would be ~13 M unknowns, ~56 GB)
DEFAULTS_3D = ({("numerics", k): v for k, v in NUMERICS_3D.items()}
               | {("pack", "porosity"): 0.38, ("permeability", "stokes_resolution"): 2.0})

# what each step of a study reads: (section, keys or None for the whole section)
STEP_INPUTS = {
    "pack": (("pack", None),),
    "load": (("pack", None), ("mechanics", None), ("loading", ("stress_MPa", "mode"))),
    "compact": (("pack", None), ("mechanics", None), ("loading", None), ("numerics", None), ("chemistry", None),
                ("stages", None)),
}
STEP_INPUTS["permeability"] = STEP_INPUTS["compact"] + (("permeability", None),)
STEPS = tuple(STEP_INPUTS)


def toml_value(v) -> str:
    """``v`` as a TOML value (``1e+10`` rather than ``10000000000.0`` where that is exact)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        short = f"{v:g}"    # 1e+10 rather than 10000000000.0, where that is exact and still a TOML float
        if float(short) == v and any(c in short for c in ".e") and short not in ("inf", "-inf", "nan"):
            return short
    return repr(v)


# ----------------------------------------------------------------------------- the key listing
def key_rows(dim: int | None = None) -> list[dict]:
    """One row per config key (section, key, unit, default, range, meaning), from :data:`SCHEMA`."""
    rows = []
    for sec, keys in SCHEMA.items():
        for name, key in keys.items():
            default = toml_value(key.default)
            if (sec, name) in DEFAULTS_3D and dim != 2:
                d3 = toml_value(DEFAULTS_3D[(sec, name)])
                default = d3 if dim == 3 else f"{default} (3-D: {d3})"
            meaning = key.help
            if key.used_if is not None:
                where, allowed = key.condition(sec)
                meaning += f" (only with {where} = {allowed})"
            rows.append(dict(section=sec, key=name, unit=unit_of(name) or "-", default=default,
                             range=key.range_text(name, dim), meaning=meaning))
    return rows


def keys_text(dim: int | None = None) -> str:
    """The key listing of ``chemcompact keys``: one line per key, grouped by section."""
    rows = key_rows(dim)
    w = max(len(r["key"]) for r in rows)
    wu = max(len(r["unit"]) for r in rows)
    wd = max(len(r["default"]) for r in rows)
    out, sec = [], None
    for r in rows:
        if r["section"] != sec:
            sec = r["section"]
            out.append(f"[{sec}]")
        out.append(f"  {r['key']:<{w}}  {r['unit']:<{wu}}  {r['default']:<{wd}}  {r['range']}  -- {r['meaning']}")
    return "\n".join(out)


def keys_markdown() -> str:
    """The same listing as a Markdown table (the README's key table is this text)."""
    lines = ["| key | unit | default | allowed | meaning |", "|---|---|---|---|---|"]
    for r in key_rows():
        cells = [f"`[{r['section']}] {r['key']}`", r["unit"], f"`{r['default']}`", r["range"], r["meaning"]]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines)

