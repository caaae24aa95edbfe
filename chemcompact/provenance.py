"""Provenance of a study folder: which config keys made each step's files, and with which software.

Each step (``pack``, ``load``, ``compact``, ``permeability``) records the hash of the resolved
config keys it reads (:data:`chemcompact.schema.STEP_INPUTS`) in ``provenance.json`` before it
writes anything; a folder whose recorded steps disagree with the config is refused with one line,
so a folder never mixes two studies, and a folder that finished no step never blocks.
``resolved_config.toml`` holds every key the study uses with the software versions and the
dependency lock.
"""

from __future__ import annotations

import json
import time
from importlib import metadata
from pathlib import Path

from chemcompact import __version__
from chemcompact_core.atomic import write_text
from chemcompact_core.errors import InputError, require
from chemcompact.config import STEPS, Config, dump_toml, load_config, toml_value
from chemcompact.folder import Paths, check_out_dir, step_artefacts
from chemcompact.lock import folder_lock

__all__ = ["begin_step", "check_step", "claim_folder", "lock_name", "read_provenance", "record_step",
           "resolved_config_text", "software_versions"]


def lock_name(root: Path | None = None) -> str:
    """Header line of the dependency lock file at the repository root, or ``'unlocked'``."""
    root = Path(__file__).resolve().parents[1] if root is None else Path(root)
    preferred = ["pylock.toml", "requirements.lock", "requirements-lock.txt", "uv.lock", "poetry.lock"]
    found = [root / n for n in preferred if (root / n).is_file()]
    found += sorted(f for f in root.glob("*lock*") if f.is_file() and f not in found and not f.name.startswith("."))
    for f in found:
        with open(f, errors="replace") as fh:
            head = fh.readline().strip().lstrip("#").strip()
        return f"{f.name}: {head}" if head else f.name
    return "unlocked"


def software_versions() -> dict:
    """chemcompact and the versions of the packages its results depend on."""
    out = {"chemcompact": __version__}
    for pkg in ("numpy", "numba", "scipy", "gmsh", "scikit-fem", "meshio"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "absent"
    return out


def read_provenance(paths: Paths) -> dict:
    """The folder's ``provenance.json`` (``{"steps": {}}`` when there is none)."""
    if not paths.provenance.exists():
        return {"steps": {}}
    try:
        d = json.loads(paths.provenance.read_text())
    except ValueError:
        raise InputError(f"{paths.provenance} is not valid JSON: delete the folder or give another --out") from None
    d.setdefault("steps", {})
    return d


def _records_from_config(paths: Paths) -> dict:
    """Step records of a folder that has a config.toml but no provenance.json, from that config."""
    if not paths.config.exists():
        return {}
    try:
        old = load_config(paths.config)
    except InputError:
        return {}
    return {step: {"hash": old.step_hash(step), "inputs": old.step_inputs(step)} for step in STEPS}


def _difference(old: dict, new: dict) -> str:
    """The first resolved key that differs between two ``step_inputs``, as text."""
    for sec in list(new) + [x for x in old if x not in new]:        # schema order: options before their keys
        a, b = old.get(sec, {}), new.get(sec, {})
        for k in list(b) + [x for x in a if x not in b]:
            if a.get(k, "(unset)") != b.get(k, "(unset)"):
                fmt = lambda v: v if v == "(unset)" else toml_value(v)
                return f"[{sec}] {k} = {fmt(a.get(k, '(unset)'))} there, {fmt(b.get(k, '(unset)'))} here"
    return "same keys, other version of the code"


def check_step(cfg: Config, paths: Paths, step: str, prov: dict | None = None) -> None:
    """Refuse (one line) when ``step``'s files in the folder were made from other config keys."""
    files = step_artefacts(paths, step)
    if not files:
        return
    prov = read_provenance(paths) if prov is None else prov
    rec = prov["steps"].get(step) or _records_from_config(paths).get(step)
    require(rec is not None, f"{paths.root} holds results ({', '.join(files)}) without a provenance record: "
            "give another --out or delete the folder")
    if rec["hash"] != cfg.step_hash(step):
        raise InputError(f"{paths.root} holds results of a different config ({step}: {', '.join(files)}; "
                         f"{_difference(rec.get('inputs', {}), cfg.step_inputs(step))}): "
                         "give another --out or delete the folder")


def claim_folder(cfg: Config, paths: Paths, log=print) -> None:
    """Under the folder's lock (:func:`chemcompact.lock.folder_lock`, re-entrant: a command holds it
    throughout), check the folder's steps against ``cfg`` and store its config files."""
    check_out_dir(paths.root)
    with folder_lock(paths.root, log=log):
        _claim(cfg, paths, log)


def _claim(cfg: Config, paths: Paths, log=print) -> None:
    """Check every step the folder holds against ``cfg``; then store config.toml, resolved_config.toml
    (only where the resolved keys changed: a rerun of a finished study writes nothing)."""
    check_out_dir(paths.root)
    paths.root.mkdir(parents=True, exist_ok=True)
    prov = read_provenance(paths)
    for step in STEPS:
        check_step(cfg, paths, step, prov)
    text = resolved_config_text(cfg)
    stored = paths.resolved_config.read_text() if paths.resolved_config.exists() else None
    same = stored is not None and _keys_of(stored) == _keys_of(text)
    if cfg.text and (not paths.config.exists() or not same and paths.config.read_text() != cfg.text):
        write_text(paths.config, cfg.text)
    if not same:
        write_text(paths.resolved_config, text)


def _keys_of(resolved_text: str) -> str:
    """The keys of a ``resolved_config.toml`` without its comment header (config path, versions):
    a rerun with the same keys from another path or software version rewrites nothing."""
    return "\n".join(x for x in resolved_text.splitlines() if not x.startswith("#"))


def resolved_config_text(cfg: Config) -> str:
    """``resolved_config.toml``: what the study used, runnable as a config of its own."""
    v = software_versions()
    head = [f"# Resolved config of {cfg.source}: every key the study uses, defaults filled in,",
            "# units as in the key names (keys the chosen options ignore are left out).",
            f"# chemcompact {v.pop('chemcompact')}, lock: {lock_name()}",
            "# " + ", ".join(f"{k} {x}" for k, x in v.items()),
            "# step hashes: " + ", ".join(f"{s} {cfg.step_hash(s)}" for s in STEPS), ""]
    return "\n".join(head) + "\n" + dump_toml(cfg.resolved)


def record_step(cfg: Config, paths: Paths, step: str, state: str) -> None:
    """Store in provenance.json that ``step`` was ``state`` ("started" / "done") with ``cfg``'s keys,
    under the folder's lock."""
    with folder_lock(paths.root):
        _record(cfg, paths, step, state)


def _record(cfg: Config, paths: Paths, step: str, state: str) -> None:
    prov = read_provenance(paths)
    rec = prov["steps"].get(step, {})
    h = cfg.step_hash(step)
    if rec.get("hash") == h and rec.get("state") == "done" and state == "started":
        return
    prov["steps"][step] = {"hash": h, "state": state, "inputs": cfg.step_inputs(step),
                           "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    prov["software"] = software_versions()
    prov["lock"] = lock_name()
    write_text(paths.provenance, json.dumps(prov, indent=1, default=str))


def begin_step(cfg: Config, paths: Paths, step: str) -> None:
    """Check that the folder's files of ``step`` are ``cfg``'s, then record the step as started
    (both under the folder's lock, so no other command records between the check and the record)."""
    with folder_lock(paths.root):
        check_step(cfg, paths, step)
        record_step(cfg, paths, step, "started")

