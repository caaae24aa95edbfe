"""A study's start by the model's own compaction (``[pack] prepare = "compact"``).

``prepare = "generate"`` (the default) starts a study from the generated pack: a pack denser than
jamming books its generation overlap as stress-free chemical interpenetration (``[pack]
initial_overlap``), and that booked overlap depends on the gradation. ``prepare = "compact"`` gives
every pack of a comparison the same kind of start, the one the paper's reading of the overlap
implies (sec. 4.1: some interpenetration by pressure solution has already happened):

1. the pack is generated at jamming (mean grain overlap :data:`JAMMING_OVERLAP` of the smaller
   radius, ``[pack] target_overlap``, unless a larger one is given), its overlaps elastic: nothing is
   booked;
2. it is loaded mechanically to the study's stress (the pipeline's load step);
3. it creeps under the study's own chemistry (:func:`dem.prepare.compact_to_porosity`, the
   compaction driver unchanged) until its porosity first reaches ``[pack] porosity``.

That state -- positions, radii, the contacts with the chemical overlap creep made -- is the study's
``loaded.npz``: the chemical run starts there at t = 0 with its strain reference, films and pore at
C_eq^h as every study starts (paper sec. 2). The preparation's duration, steps, mass budget and
porosity path go to the log, ``prepare.json`` and ``prepare_runlog.csv`` (the run log's columns), and
into the figure CSVs as ``pack_prepare*`` columns (:mod:`chemcompact.pack_stats`).
"""

from __future__ import annotations

import json
from pathlib import Path

from chemcompact.config import SECONDS_PER_YEAR, Config
from chemcompact_core.atomic import write_text
from chemcompact_core.errors import InputError

__all__ = ["JAMMING_OVERLAP", "PREPARE_FILE", "PREPARE_RUNLOG", "PREPARE_T_FACTOR", "SIZING_POROSITY", "generation_config",
           "initial_overlap", "prepare_start", "read_preparation"]

JAMMING_OVERLAP = 1e-3    # mean grain overlap / smaller radius of a pack generated "at jamming"
SIZING_POROSITY = {2: 0.15, 3: 0.33}   # generation porosity of a prepared pack at most (below jamming)
PREPARE_T_FACTOR = 100.0  # the preparation may creep for at most this x [stages] t_end_years
PREPARE_FILE = "prepare.json"
PREPARE_RUNLOG = "prepare_runlog.csv"


def _compacts(cfg: Config) -> bool:
    return cfg["pack"].get("prepare", "generate") == "compact"


def generation_config(cfg: Config) -> dict:
    """The SI ``[pack]`` section the generator gets: as given, or (prepare = "compact") generated to the
    jamming overlap (a larger ``target_overlap`` stands)."""
    pc = dict(cfg["pack"])
    if _compacts(cfg):
        pc["target_overlap"] = max(float(pc.get("target_overlap", 0.0)), JAMMING_OVERLAP)
        # the porosity only sizes the region and the first expansion: below jamming, so that the overlap is
        # tuned down onto the target from an overlapping pack
        pc["porosity"] = min(float(pc["porosity"]), SIZING_POROSITY[int(pc.get("dim", 2))])
    return pc


def initial_overlap(cfg: Config) -> str:
    """How the generated overlaps enter the engine: ``[pack] initial_overlap``, elastic when the start is
    prepared by compaction (nothing is booked)."""
    return "elastic" if _compacts(cfg) else cfg["pack"]["initial_overlap"]


def prepare_start(cfg: Config, sim, root, settings, params, log=print) -> dict | None:
    """Creep the loaded ``sim`` to ``[pack] porosity`` (prepare = "compact"; None otherwise, ``sim``
    untouched) under the study's chemical ``settings`` (:func:`chemcompact.adapters.compaction_settings`)
    and ``params`` (:func:`chemcompact.adapters.study_params`). Writes ``prepare.json`` and ``prepare_runlog.csv`` into the study folder ``root``;
    a target the loaded pack is already below, or one creep does not reach at this stress, is refused
    with a one-line InputError naming the key and the fix."""
    if not _compacts(cfg):
        return None
    from chemcompact.results import RUNLOG_COLUMNS, Table
    from dem.compaction import sample_porosity
    from dem.prepare import compact_to_porosity

    root = Path(root)
    target = float(cfg["pack"]["porosity"])
    stress = cfg["loading"]["stress"] / 1e6
    phi0 = sample_porosity(sim)[0]
    if phi0 <= target:
        raise InputError(f"[pack] porosity = {target:g} is above the porosity {phi0:.4f} the pack has after "
                         f"mechanical loading at {stress:g} MPa, so creep cannot prepare it: give [pack] porosity "
                         f"below {phi0:.4f}, or [pack] prepare = \"generate\"")
    t_max = PREPARE_T_FACTOR * cfg["stages"]["t_end"]
    (root / PREPARE_RUNLOG).unlink(missing_ok=True)
    runlog = Table(root / PREPARE_RUNLOG, RUNLOG_COLUMNS)
    p = compact_to_porosity(sim, settings, target, params=params, runlog=runlog, t_max=t_max)
    if not p.reached:
        why = {"arrested": "creep arrests (every contact at sigma_a <= sigma_c)", "saturated": "the pore fluid saturates",
               "t_end": f"creep has not reached it in {t_max / SECONDS_PER_YEAR:.3g} years"}.get(p.stop_reason, p.stop_reason)
        raise InputError(f"[pack] porosity = {target:g} is below what the pack reaches by creep at {stress:g} MPa, "
                         f"{cfg['loading']['temperature'] - 273.15:g} °C: {why} at porosity {p.porosity:.4f}: give "
                         f"[pack] porosity above {p.porosity:.4f}, or [pack] prepare = \"generate\"")
    sim.set_strain_reference()
    info = {"prepare": "compact", "target": target, "porosity_loaded": p.porosity_loaded, "porosity": p.porosity,
            "time_s": p.time, "n_chem_steps": p.n_chem_steps, "stop_reason": p.stop_reason,
            "mass_dissolved_kg": p.mass_dissolved, "mass_precipitated_kg": p.mass_precipitated,
            "mass_exported_kg": p.mass_exported, "mass_solution_kg": p.mass_solution,
            "budget_rel_error": p.budget_rel_error, "wall_time_s": p.wall_time_s,
            "path": [list(x) for x in p.path[:: max(1, len(p.path) // 200)]] + [list(p.path[-1])]}
    write_text(root / PREPARE_FILE, json.dumps(info, indent=1) + "\n")
    log(f"preparation: crept from porosity {p.porosity_loaded:.4f} (loaded) to {p.porosity:.4f} (target "
        f"{target:.4f}) in {p.time:.3e} s ({p.time / SECONDS_PER_YEAR:.3g} years, {p.n_chem_steps} chemical steps, "
        f"{p.wall_time_s:.1f} s); the study's time starts at 0 there")
    return info


def read_preparation(folder) -> dict:
    """``prepare.json`` of a study folder: {} when the study was not prepared by compaction (or not yet)."""
    f = Path(folder) / PREPARE_FILE
    if not f.exists():
        return {}
    try:
        return json.loads(f.read_text())
    except ValueError:
        return {}
