"""Study configuration: one TOML file describes a whole study.

Keys carry their unit in the name (``stress_MPa``, ``temperature_C``,
``d_lo_um``); :func:`load_config` converts everything to SI and returns plain
dataclasses. Unknown sections or keys, wrong types, values outside the physically
plausible range (named with the key, its unit and the range, plus a hint such as
"did you mean Pa?") and keys the chosen options ignore (``d_lo_um`` with
``distribution = "bimodal"``) are rejected with a one-line
:class:`~chemcompact_core.errors.InputError` that names the key and the fix.

The keys themselves (:data:`~chemcompact.schema.SCHEMA`: unit, default, range, meaning, and
which study step reads them) live in :mod:`chemcompact.schema`; this module validates a config
against them, fills in the defaults (:attr:`Config.resolved`, written to a study's
``resolved_config.toml``), applies command-line overrides and writes TOML text.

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
import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from chemcompact_core.errors import InputError, require
from chemcompact.schema import (
    DEFAULTS_3D,
    NUMERICS_3D,
    SCHEMA,
    SECONDS_PER_YEAR,
    STEP_INPUTS,
    STEPS,
    Key,
    key_rows,
    keys_markdown,
    keys_text,
    si_name,
    toml_value,
    unit_of,
)

__all__ = ["Config", "drop_unused", "dump_toml", "load_config", "unused_keys", "validate", "with_overrides",
           # the schema's names, read from here by existing callers
           "DEFAULTS_3D", "Key", "NUMERICS_3D", "SCHEMA", "SECONDS_PER_YEAR", "STEPS", "STEP_INPUTS",
           "key_rows", "keys_markdown", "keys_text", "si_name", "toml_value", "unit_of"]


@dataclass
class Config:
    """A validated study config: ``sections[name][si_key]`` in SI units.

    Keys lose their unit suffix on the way in: ``[loading] stress_MPa = 20``
    becomes ``config["loading"]["stress"] == 2e7`` (Pa), ``temperature_C``
    becomes ``temperature`` in K. ``resolved`` is the same config in the units of
    the key names with every default filled in and only the keys the chosen options
    use (what ``resolved_config.toml`` holds).
    """

    sections: dict[str, dict[str, Any]]
    source: str = "<dict>"
    given: dict[str, set] = field(default_factory=dict)
    text: str = ""
    resolved: dict[str, dict[str, Any]] = field(default_factory=dict)

    def __getitem__(self, section: str) -> dict[str, Any]:
        return self.sections[section]

    def was_given(self, section: str, key: str) -> bool:
        return key in self.given.get(section, set())

    def step_inputs(self, step: str) -> dict[str, dict[str, Any]]:
        """The resolved keys (units of the key names) the study step ``step`` depends on."""
        out = {}
        inputs = STEP_INPUTS[step]
        if step == "load" and self.sections["pack"].get("prepare") == "compact":   # the creep of the preparation
            inputs = inputs + (("loading", None), ("numerics", None), ("chemistry", None))
        for sec, keys in inputs:
            vals = self.resolved.get(sec, {})
            out[sec] = {k: v for k, v in vals.items() if (keys is None or k in keys)
                        and not (SCHEMA[sec][k].later and v == SCHEMA[sec][k].default)}
        params = self.sections["chemistry"]["parameters"]
        if step in ("compact", "permeability") and params != "quartz" and Path(params).exists():
            out["chemistry"] = dict(out["chemistry"], parameters_sha256=hashlib.sha256(Path(params).read_bytes()).hexdigest())
        return out

    def step_hash(self, step: str) -> str:
        """sha256 (16 hex digits) of :meth:`step_inputs`: equal hashes, same inputs."""
        blob = json.dumps(self.step_inputs(step), sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _suggest(name: str, options) -> str:
    close = difflib.get_close_matches(name, list(options), n=1)
    return f"did you mean {close[0]!r}?" if close else f"valid keys: {', '.join(options)}"


def unused_keys(raw: dict) -> list[tuple[str, str, str]]:
    """Given keys of ``raw`` that its chosen options ignore: ``(section, key, why)`` each."""
    vals = {sec: {n: (raw.get(sec, {}) or {}).get(n, k.default) for n, k in keys.items()} for sec, keys in SCHEMA.items()}
    out = []
    for sec, keys in SCHEMA.items():
        for name in raw.get(sec, {}) or {}:
            key = keys.get(name)
            if key is not None and not key.is_used(sec, vals):
                where, allowed = key.condition(sec)
                ref = key.used_if[0]
                now = vals[ref[0]][ref[1]] if isinstance(ref, tuple) else vals[sec][ref]
                out.append((sec, name, (f"[{sec}] {name} is unused with {where} = {toml_value(now)} "
                                        f"(it needs {where} = {allowed})")))
    return out


def drop_unused(raw: dict) -> tuple[dict, list[str]]:
    """``raw`` without the keys its chosen options ignore, and one line per dropped key.

    For configs assembled from a template (the figure workflows merge variants into a base):
    the caller reports the dropped keys. A config file the user wrote is never pruned:
    :func:`validate` rejects such keys instead.
    """
    drop = unused_keys(raw)
    out = {sec: dict(keys) if isinstance(keys, dict) else keys for sec, keys in raw.items()}
    for sec, name, _ in drop:
        del out[sec][name]
    return out, [why for _, _, why in drop]


def validate(raw: dict, source: str = "<dict>") -> Config:
    """Check ``raw`` (parsed TOML) against :data:`SCHEMA`; return SI values with defaults filled in.

    Rejected with one line each: unknown sections/keys (with a "did you mean"), wrong types,
    values outside the allowed range (naming the key, its unit and the range), and keys the
    chosen options ignore (e.g. ``d_lo_um`` with ``distribution = "bimodal"``).
    """
    require(isinstance(raw, dict), f"{source}: the config must be a TOML table")
    for section in raw:
        require(section in SCHEMA, f"{source}: unknown section [{section}]: {_suggest(section, SCHEMA)}")
        require(isinstance(raw[section], dict), f"{source}: [{section}] must be a table of keys")
    for section, keys in SCHEMA.items():
        for name in raw.get(section, {}):
            require(name in keys, f"{source}: unknown key [{section}] {name}: {_suggest(name, keys)}")
    try:
        dim = SCHEMA["pack"]["dim"].convert("pack", "dim", raw.get("pack", {}).get("dim", 2))
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None
    defaults = DEFAULTS_3D if dim == 3 else {}
    out: dict[str, dict[str, Any]] = {}
    given: dict[str, set] = {}
    values: dict[str, dict[str, Any]] = {}   # units as written, defaults filled in
    for section, keys in SCHEMA.items():
        given_sec = raw.get(section, {})
        values[section] = {name: given_sec.get(name, defaults.get((section, name), key.default))
                           for name, key in keys.items()}
        try:
            out[section] = {si_name(name): key.convert(section, name, values[section][name], dim)
                            for name, key in keys.items()}
        except InputError as exc:
            raise InputError(f"{source}: {exc}") from None
        given[section] = {si_name(name) for name in given_sec}
    for _, _, why in unused_keys(raw):
        raise InputError(f"{source}: {why}: drop the key or change that option")
    pack = out["pack"]
    if pack["distribution"] in ("linear", "gaussian"):
        require(pack["d_lo"] <= pack["d_hi"], f"{source}: [pack] d_lo_um > d_hi_um: give d_lo_um <= d_hi_um")
    if pack["distribution"] == "bimodal":
        fr = pack["bimodal_volume_fractions"]
        require(len(fr) == len(pack["bimodal_d"]) == 2,
                f"{source}: [pack] bimodal needs two sizes and two volume fractions: e.g. bimodal_d_um = [100.0, 180.0]")
        require(abs(sum(fr) - 1) < 1e-9 and min(fr) >= 0,
                f"{source}: [pack] bimodal_volume_fractions {fr} do not sum to 1: give fractions that sum to 1")
    if pack["distribution"] == "list":
        require(len(pack["diameters"]) > 0, f"{source}: [pack] distribution 'list' needs diameters_um = [...]")
    require(pack["shape"] == "box" or dim == 3,
            f"{source}: [pack] shape = \"cylinder\" needs dim = 3: use shape = \"box\" in 2-D")
    st = out["stages"]
    if st["spacing"] == "log" and st["n_stages"] > 1:
        require(st["t_first"] < st["t_end"], f"{source}: [stages] t_first_s = {st['t_first']:g} s is not before "
                f"t_end_years ({st['t_end'] / SECONDS_PER_YEAR:g} years): lower t_first_s")
    bad = [k for k in out["permeability"]["stokes_stages"] if k > st["n_stages"]]
    if bad:
        raise InputError(f"{source}: [permeability] stokes_stages names stage {bad[0]}, but the study has stages "
                         f"0..{st['n_stages']} ([stages] n_stages = {st['n_stages']}): give stages from 0 to "
                         f"{st['n_stages']}")
    if out["permeability"]["stokes"] and out["permeability"].get("stokes_solver") == "petsc":
        from porescale.stokes import check_solver
        check_solver("petsc", f"{source}: [permeability] stokes_solver = \"petsc\"")
    cfg = Config(out, source, given, text=dump_toml(raw))
    cfg.resolved = {sec: {n: values[sec][n] for n, k in keys.items() if k.is_used(sec, values)}
                    for sec, keys in SCHEMA.items()}
    return cfg


def with_overrides(cfg: Config, overrides: dict[str, dict]) -> tuple[Config, list[str]]:
    """``cfg`` with some keys replaced (command-line flags), revalidated; and one line per change."""
    raw = tomllib.loads(cfg.text) if cfg.text else {}
    lines = []
    for sec, keys in overrides.items():
        for k, v in keys.items():
            old = cfg.resolved.get(sec, {}).get(k, "(unused)")
            raw.setdefault(sec, {})[k] = v
            if old != v:
                lines.append(f"[{sec}] {k} = {toml_value(v)} (command line; config: "
                             f"{toml_value(old) if old != '(unused)' else old})")
    raw, dropped = drop_unused(raw) if overrides else (raw, [])
    new = validate(raw, cfg.source)
    new.text = dump_toml(raw)
    return new, lines + [f"dropped: {d}" for d in dropped]


def dump_toml(raw: dict) -> str:
    """TOML text of a config dict (tables of scalars and lists, as the schema allows)."""
    return "".join(f"[{sec}]\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in keys.items()) + "\n"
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
