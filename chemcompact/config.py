"""Study configuration: one TOML file describes a whole study.

Keys carry their unit in the name (``stress_MPa``, ``temperature_C``,
``d_lo_um``); :func:`load_config` converts everything to SI and returns plain
dataclasses. Unknown sections or keys, wrong types and out-of-range values are
rejected with a one-line :class:`~chemcompact.errors.InputError` that names the
key and the fix (with a "did you mean" suggestion for typos).

Example (``workflows/configs/demo.toml`` is a complete one)::

    [pack]
    dim = 2
    distribution = "gaussian"     # uniform | linear | gaussian | bimodal | list
    d_lo_um = 160.0               # grain diameters
    d_hi_um = 320.0
    n_grains = 300
    porosity = 0.20
    seed = 1

    [loading]
    stress_MPa = 20.0
    temperature_C = 300.0
    system = "open"               # open | closed

    [stages]
    t_end_years = 10.0
    n_stages = 4
"""

from __future__ import annotations

import difflib
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from chemcompact.errors import InputError, require

SECONDS_PER_YEAR = 365.25 * 24 * 3600.0


@dataclass(frozen=True)
class Key:
    """One config key: python type, SI conversion factor, allowed range or choices."""

    kind: type | tuple
    default: Any
    si: float = 1.0
    offset: float = 0.0
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple | None = None
    help: str = ""

    def convert(self, section: str, name: str, value):
        where = f"[{section}] {name}"
        if self.kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if self.kind is list:
            require(isinstance(value, list) and all(isinstance(v, (int, float)) for v in value),
                    f"{where} = {value!r} is not a list of numbers: write e.g. {name} = [100.0, 180.0]")
            return [float(v) * self.si + self.offset for v in value]
        if not isinstance(value, self.kind) or (self.kind is not bool and isinstance(value, bool)):
            tname = self.kind.__name__ if isinstance(self.kind, type) else "/".join(k.__name__ for k in self.kind)
            raise InputError(f"{where} = {value!r} has the wrong type: give a {tname}")
        if self.choices is not None:
            require(value in self.choices, f"{where} = {value!r} is not one of {', '.join(map(repr, self.choices))}: pick one")
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if self.lo is not None:
                bad = value <= self.lo if self.lo_open else value < self.lo
                require(not bad, f"{where} = {value!r} is below its minimum {'>' if self.lo_open else '>='} {self.lo}: raise it")
            if self.hi is not None:
                bad = value >= self.hi if self.hi_open else value > self.hi
                require(not bad, f"{where} = {value!r} is above its maximum {'<' if self.hi_open else '<='} {self.hi}: lower it")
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
SCHEMA: dict[str, dict[str, Key]] = {
    "pack": {
        "dim": _i(2, choices=(2, 3)),
        "distribution": _s("gaussian", ("uniform", "linear", "gaussian", "bimodal", "list")),
        "d_lo_um": _f(160.0, UM, lo=0, lo_open=True),
        "d_hi_um": _f(320.0, UM, lo=0, lo_open=True),
        "d_um": _f(180.0, UM, lo=0, lo_open=True, help="uniform size"),
        "bimodal_d_um": Key(list, [100.0, 180.0], si=UM),
        "bimodal_volume_fractions": Key(list, [0.3, 0.7]),
        "diameters_um": Key(list, [], si=UM),
        "n_grains": _i(300, lo=2),
        "porosity": _f(0.20, lo=0, hi=1, lo_open=True, hi_open=True),
        "seed": _i(1, lo=0),
        "shape": _s("box", ("box", "cylinder")),
        "aspect": _f(1.0, lo=0, lo_open=True, help="height / width of the box"),
        "cylinder_radius_mm": _f(2.0, 1e-3, lo=0, lo_open=True),
        "cylinder_height_mm": _f(4.0, 1e-3, lo=0, lo_open=True),
        "thickness_m": _f(1.0, lo=0, lo_open=True, help="2-D disk thickness"),
        "initial_overlap": _s("chemical", ("chemical", "elastic"),
                              help="overlap of packs denser than jamming: booked as pre-existing "
                                   "chemical interpenetration (stress-free, paper sec. 4.1) or elastic"),
    },
    "mechanics": {
        "stiffness": _s("deformability", ("deformability", "linear"),
                        help="contact stiffness: PFC deformability k_n = E_c A/L, or PFC's linear model "
                             "(constant k_n, size-independent; walls 2 k_n)"),
        "contact_modulus_GPa": _f(10.0, 1e9, lo=0, lo_open=True, help="E_c of the deformability method"),
        "normal_stiffness_N_per_m": _f(1.0e10, lo=0, lo_open=True,
                                       help="k_n of the linear model; default = E_c t of equal 2-D grains "
                                            "(E_c 10 GPa, t 1 m); the paper gives no value"),
        "stiffness_ratio": _f(2.0, lo=0, lo_open=True, help="k_n / k_s"),
        "friction": _f(0.5, lo=0),
        "local_damping": _f(0.7, lo=0, hi=1, hi_open=True),
        "relax_tol": _f(1e-4, lo=0, lo_open=True),
    },
    "loading": {
        "stress_MPa": _f(20.0, 1e6, lo=0, lo_open=True),
        "temperature_C": _f(300.0, 1.0, offset=273.15, lo=-273.15, lo_open=True),
        "mode": _s("oedometric", ("oedometric", "isotropic")),
        "system": _s("open", ("open", "closed")),
        "exchange_rate_per_s": _f(1e-5, lo=0, help="open system: pore-fluid flushing rate (assumed, docs/compaction.md)"),
        "pore_fluid": _s("well-mixed", ("well-mixed", "per-domain"),
                         help="one reservoir per sample, or one per Delaunay pore domain (docs/chemistry.md)"),
        "pore_diffusivity_m2_per_s": _f(1e-9, lo=0, help="per-domain: Fick diffusivity between domains (assumed)"),
        "pore_domain_rebuild_steps": _i(20, lo=1, help="per-domain: chemical steps between domain rebuilds"),
    },
    "numerics": {
        "chem_frac_overlap": _f(0.3, lo=0, hi=2.0, lo_open=True,
                                help="chemical step: max creep increment / elastic overlap (3-D default 1.0)"),
        "chem_frac_stress": _f(0.05, lo=0, hi=0.5, lo_open=True, help="chemical step: max change of sigma_a / driving stress"),
        "chem_relax_tol": _f(1e-3, lo=0, lo_open=True, help="unbalanced-force ratio of the re-equilibration (3-D default 3e-3)"),
        "chem_transient_fraction": _f(0.0, lo=0, hi=1, hi_open=True,
                                      help="chemical step: contacts whose creep time is below this x t do not set "
                                           "the step (fast transients; 3-D default 1e-4)"),
        "growth_mode": _s("union", ("union", "sphere", "eq17"),
                          help="reprecipitation: 'union' keeps the porosity mass-consistent (docs/chemistry.md 4); "
                               "'sphere' was the default before issue 11 (resume such checkpoints with it)"),
        "chem_resolve_fraction": _f(0.9, lo=0, hi=1, lo_open=True,
                                    help="chemical step: resolve the contacts carrying this fraction of the creep work "
                                         "(3-D default 0.3)"),
    },
    "chemistry": {
        "parameters": _s("quartz", help="\"quartz\" (dem/data/quartz.toml) or a TOML file overriding it"),
    },
    "stages": {
        "t_end_years": _f(10.0, SECONDS_PER_YEAR, lo=0, lo_open=True),
        "n_stages": _i(4, lo=1),
        "spacing": _s("log", ("log", "linear")),
        "t_first_s": _f(3600.0, lo=0, lo_open=True),
        "checkpoint_every": _i(50, lo=1, help="chemical steps between restart checkpoints"),
    },
    "permeability": {
        "network": Key(bool, True),
        "stokes": Key(bool, True),
        "stokes_resolution": _f(4.0, lo=0, lo_open=True),
        "hydraulic_factor": _f(0.9, lo=0, hi=1, lo_open=True),
        "viscosity_Pa_s": _f(1e-3, lo=0, lo_open=True),
        "converge": Key(bool, False),
    },
    "output": {
        "vtk": Key(bool, True),
        "plots": Key(bool, True),
    },
}


@dataclass
class Config:
    """A validated study config: ``sections[name][si_key]`` in SI units.

    Keys lose their unit suffix on the way in: ``[loading] stress_MPa = 20``
    becomes ``config["loading"]["stress"] == 2e7`` (Pa), ``temperature_C``
    becomes ``temperature`` in K.
    """

    sections: dict[str, dict[str, Any]]
    source: str = "<dict>"
    given: dict[str, set] = field(default_factory=dict)
    text: str = ""

    def __getitem__(self, section: str) -> dict[str, Any]:
        return self.sections[section]

    def was_given(self, section: str, key: str) -> bool:
        return key in self.given.get(section, set())


UNIT_SUFFIXES = ("_N_per_m", "_m2_per_s", "_per_s", "_Pa_s", "_MPa", "_GPa", "_years", "_um", "_mm", "_C", "_s", "_m")


def si_name(key: str) -> str:
    """Config key without its unit suffix: ``stress_MPa`` -> ``stress`` (value then in Pa)."""
    for suffix in UNIT_SUFFIXES:
        if key.endswith(suffix):
            return key[: -len(suffix)]
    return key


def _suggest(name: str, options) -> str:
    close = difflib.get_close_matches(name, list(options), n=1)
    return f"did you mean {close[0]!r}?" if close else f"valid keys: {', '.join(options)}"


# [numerics] defaults of a 3-D study (pack dim = 3): a fresh 3-D linear-spring contact starts at
# sigma_a ~ E_c/2 whatever its overlap, so larger creep increments and leaving fast transients to the
# limiter pay (docs/compaction.md, "Step settings in 3-D" and "Larger creep increments in 3-D")
NUMERICS_3D = {"chem_frac_overlap": 1.0, "chem_relax_tol": 3e-3, "chem_resolve_fraction": 0.3,
               "chem_transient_fraction": 1e-4}


def validate(raw: dict, source: str = "<dict>") -> Config:
    """Check ``raw`` (parsed TOML) against :data:`SCHEMA`; return SI values with defaults filled in."""
    require(isinstance(raw, dict), f"{source}: the config must be a TOML table")
    out: dict[str, dict[str, Any]] = {}
    given: dict[str, set] = {}
    for section in raw:
        require(section in SCHEMA, f"{source}: unknown section [{section}]: {_suggest(section, SCHEMA)}")
        require(isinstance(raw[section], dict), f"{source}: [{section}] must be a table of keys")
    for section, keys in SCHEMA.items():
        given_sec = raw.get(section, {})
        for name in given_sec:
            require(name in keys, f"{source}: unknown key [{section}] {name}: {_suggest(name, keys)}")
        out[section] = {si_name(name): key.convert(section, name, given_sec.get(name, key.default))
                        for name, key in keys.items()}
        given[section] = {si_name(name) for name in given_sec}
    pack = out["pack"]
    require(pack["d_lo"] <= pack["d_hi"],
            f"{source}: [pack] d_lo_um > d_hi_um: give d_lo_um <= d_hi_um")
    if pack["distribution"] == "bimodal":
        fr = pack["bimodal_volume_fractions"]
        require(len(fr) == len(pack["bimodal_d"]) == 2,
                f"{source}: [pack] bimodal needs two sizes and two volume fractions: e.g. bimodal_d_um = [100.0, 180.0]")
        require(abs(sum(fr) - 1) < 1e-9 and min(fr) >= 0,
                f"{source}: [pack] bimodal_volume_fractions {fr} do not sum to 1: give fractions that sum to 1")
    if pack["distribution"] == "list":
        require(len(pack["diameters"]) > 0, f"{source}: [pack] distribution 'list' needs diameters_um = [...]")
    if pack["dim"] == 3:   # validated 3-D step settings (docs/compaction.md) unless the study sets its own
        for name, v in NUMERICS_3D.items():
            if name not in given["numerics"]:
                out["numerics"][name] = v
    mech, mgiven = out["mechanics"], given["mechanics"]
    if mech["stiffness"] == "linear":
        require("contact_modulus" not in mgiven, f"{source}: [mechanics] contact_modulus_GPa is unused with "
                'stiffness = "linear": give normal_stiffness_N_per_m instead')
    else:
        require("normal_stiffness" not in mgiven, f"{source}: [mechanics] normal_stiffness_N_per_m needs "
                'stiffness = "linear": add it or drop the key')
    return Config(out, source, given, text=dump_toml(raw))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def dump_toml(raw: dict) -> str:
    """TOML text of a config dict (tables of scalars and lists, as the schema allows)."""
    return "".join(f"[{sec}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in keys.items()) + "\n"
                   for sec, keys in raw.items())


def load_config(path: str | Path) -> Config:
    """Read and validate a study TOML file."""
    path = Path(path)
    require(path.exists(), f"config file {path} does not exist: give the path of a .toml study file")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: invalid TOML ({exc}): fix the syntax") from None
    cfg = validate(raw, str(path))
    cfg.text = path.read_text()
    return cfg
