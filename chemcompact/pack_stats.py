"""Starting-state statistics of a study and their use as covariates: do the packs of a comparison start alike?

For a study folder, :func:`pack_stats` measures (and caches in ``pack_stats.json``):

* ``booked_overlap``: the mean grain overlap / smaller radius of the generated pack that the study books
  as stress-free chemical overlap (``[pack] initial_overlap = "chemical"``; 0 when it is elastic or the
  pack was generated above jamming);
* ``porosity_generated`` and ``coordination_generated``: the generated pack's porosity and overlapping
  pairs per grain;
* at t = 0 (``loaded.npz``, the pack after the mechanical loading): ``coordination`` (force-carrying
  grain contacts per grain, walls excluded), the contact stresses σ_a/σ_c of Eq. 3-4 over the grain
  contacts (``sigma_ratio_mean``, ``_p10``, ``_p50``, ``_p90``, the force-weighted mean ``_fw`` and
  the share of creeping contacts ``creeping_fraction``), and the bond-orientational order
  ``bond_order`` (ψ6 in 2-D, Steinhardt q6 in 3-D, :mod:`dem.structure`), and ``chemical_overlap``: the mean
  chemical overlap u_ch / smaller radius of the grain contacts, booked or made by creep;
* the preparation (``[pack] prepare``, :mod:`chemcompact.prepare`): ``prepare`` (0 generated, 1 prepared by
  compaction), ``porosity_loaded`` (the porosity after mechanical loading, before any creep), and for a
  prepared start ``prepare_time_s`` (the creep it took) and ``prepare_chem_steps`` (0 for a generated one).

:func:`pack_columns` gives them per variant and seed in the form of the ``judged`` argument of
:func:`chemcompact.experiments.ensemble_table`, so every figure CSV carries them;
:func:`covariate_report` regresses an outcome on one of them across all runs of a comparison, and
prints the slope, its 95 % interval, the correlation and the variant means adjusted to the common
mean of the covariate (analysis of covariance with one common slope): where the starts still differ,
this says how much of a difference between variants the start explains.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from chemcompact_core.atomic import write_text
from chemcompact_core.errors import InputError

__all__ = ["EQUAL_OVERLAP", "STAT_NAMES", "covariate_report", "pack_columns", "pack_stats", "regress", "start_covariates"]

STAT_NAMES = ("booked_overlap", "porosity_generated", "coordination_generated", "coordination", "sigma_ratio_mean",
              "sigma_ratio_p10", "sigma_ratio_p50", "sigma_ratio_p90", "sigma_ratio_fw", "creeping_fraction",
              "bond_order", "chemical_overlap", "prepare", "prepare_time_s", "prepare_chem_steps",
              "porosity_loaded")
EQUAL_OVERLAP = 0.015   # [pack] target_overlap of the figures' equal-start variants (the packs' booked overlaps
                        # at the paper's porosity span 0.013-0.026 at 400 grains)
EQUAL_RTOL = 0.1        # a covariate whose runs lie within this fraction of its mean counts as equal
_CACHE = "pack_stats.json"
_VERSION = 2


def _nan_stats() -> dict:
    return {k: math.nan for k in STAT_NAMES}


def pack_stats(folder: str | Path, refresh: bool = False) -> dict:
    """The starting-state statistics of the study in ``folder`` (module docstring); NaN for what the
    folder does not hold yet (no pack, not loaded). Cached in ``pack_stats.json`` next to the pack."""
    from chemcompact.config import load_config
    from chemcompact.folder import Paths

    p = Paths(folder)
    cache = p.root / _CACHE
    if not p.pack.exists() or not p.config.exists():
        return _nan_stats()
    stamp = [p.pack.stat().st_mtime_ns, p.loaded.stat().st_mtime_ns if p.loaded.exists() else 0]
    if cache.exists() and not refresh:
        try:
            old = json.loads(cache.read_text())
            if old.get("version") == _VERSION and old.get("stamp") == stamp:
                return {k: float(old["stats"].get(k, math.nan)) for k in STAT_NAMES}
        except (ValueError, KeyError, TypeError):
            pass
    try:
        cfg = load_config(p.config)
    except InputError:   # a folder whose config this version no longer reads: nothing measured
        return _nan_stats()
    out = _nan_stats()
    out.update(_generated(p.pack, cfg))
    if p.loaded.exists():
        out.update(_loaded(p.loaded, cfg))
        out.update(_prepared(p.root, cfg))
    write_text(cache, json.dumps({"version": _VERSION, "stamp": stamp, "stats": out}, indent=1) + "\n")
    return out


def _generated(path, cfg) -> dict:
    from chemcompact.prepare import initial_overlap
    from dem.packing import Pack

    pk = Pack.load(path)
    booked = float(pk.mean_overlap) if initial_overlap(cfg) == "chemical" else 0.0
    return {"booked_overlap": booked, "porosity_generated": float(pk.porosity),
            "coordination_generated": float(pk.coordination)}


def _loaded(path, cfg) -> dict:
    from chemcompact.adapters import compaction_settings, stage_times, study_params
    from dem.chemistry import contact_law
    from dem.simulation import Simulation
    from dem.structure import bond_order, neighbour_pairs, stress_summary

    sim = Simulation.load(path)
    s = compaction_settings(cfg, stage_times(cfg))
    c = sim.contacts
    r, x = sim.radii, sim.positions
    from dem.compaction import sample_porosity

    out = {"bond_order": bond_order(x, neighbour_pairs(x, r)), "coordination": 0.0, "chemical_overlap": 0.0,
           "porosity_loaded": sample_porosity(sim)[0]}
    if len(c):
        out["chemical_overlap"] = float(np.mean(np.asarray(c.u_ch, float) / np.minimum(r[c.i], r[c.j])))
        F = np.maximum(np.asarray(c.fn, float), 0.0)
        loaded = F > 0
        out["coordination"] = 2.0 * float(loaded.sum()) / len(r)
        law = contact_law(study_params(cfg), s.temperature, F, r[c.i], r[c.j], r[c.i] + r[c.j] - c.overlap, sim.dim,
                          thickness=sim.mat.thickness, contact_area=s.contact_area, force_length=s.eq9_force_length)
        st = stress_summary(law.sigma_a[loaded], law.sigma_c, F[loaded])
        out.update({"sigma_ratio_mean": st["mean"], "sigma_ratio_p10": st["p10"], "sigma_ratio_p50": st["p50"],
                    "sigma_ratio_p90": st["p90"], "sigma_ratio_fw": st["force_weighted"],
                    "creeping_fraction": st["above"]})
    return out


def _prepared(root, cfg) -> dict:
    from chemcompact.prepare import read_preparation

    if cfg["pack"].get("prepare", "generate") != "compact":
        return {"prepare": 0.0, "prepare_time_s": 0.0, "prepare_chem_steps": 0.0}
    info = read_preparation(root)
    return {"prepare": 1.0, "prepare_time_s": float(info.get("time_s", math.nan)),
            "prepare_chem_steps": float(info.get("n_chem_steps", math.nan)),
            "porosity_loaded": float(info.get("porosity_loaded", math.nan))}


def pack_columns(ensembles: dict, names=STAT_NAMES) -> dict:
    """``{"pack_<name>": {label: per-seed values}}`` for every statistic: the ``judged`` form of
    :func:`chemcompact.experiments.ensemble_table` (ensembles: label -> Ensemble of Outcomes)."""
    stats = {lab: [pack_stats(o.folder) for o in e.runs.values()] for lab, e in ensembles.items()}
    return {f"pack_{k}": {lab: np.array([d[k] for d in v], float) for lab, v in stats.items()} for k in names}


def regress(x, y) -> dict:
    """Least squares y = a + b x: slope ``b``, its 95 % half-interval ``b_ci`` (Student t, n - 2 dof),
    correlation ``r``, two-sided ``p`` of b = 0 and ``n``; NaN where it is not defined."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    n = int(x.size)
    nan = {"a": math.nan, "b": math.nan, "b_ci": math.nan, "r": math.nan, "p": math.nan, "n": n}
    if n < 3 or np.ptp(x) == 0:
        return nan
    from scipy.stats import t as student

    xm, ym = x.mean(), y.mean()
    sxx, sxy, syy = ((x - xm) ** 2).sum(), ((x - xm) * (y - ym)).sum(), ((y - ym) ** 2).sum()
    b = sxy / sxx
    a = ym - b * xm
    r = sxy / math.sqrt(sxx * syy) if syy > 0 else math.nan
    res = y - a - b * x
    se = math.sqrt(max((res ** 2).sum(), 0.0) / (n - 2) / sxx)
    tq = float(student.ppf(0.975, n - 2))
    p = float(2 * student.sf(abs(b) / se, n - 2)) if se > 0 else 0.0
    return {"a": float(a), "b": float(b), "b_ci": tq * se, "r": float(r), "p": p, "n": n}


def covariate_report(name: str, outcome: dict, covariate: dict, covariate_name: str, fmt: str = ".4g",
                     log=print) -> dict:
    """Regress ``outcome`` (label -> per-seed values) on ``covariate`` (label -> per-seed values, same
    order) over all runs, and within variants (one common slope); print one ``COVARIATE:`` line and
    return ``{"pooled": regress(...), "within": regress(...), "adjusted": {label: mean}}``.

    ``adjusted``: each variant's mean outcome minus the within-variant slope times (its mean covariate -
    the mean covariate of all runs): the variant means at a common start, to set beside the verdict. A
    covariate within EQUAL_RTOL of its mean in every run is reported as equal, without a regression."""
    labels = [k for k in outcome if k in covariate]
    xs = {k: np.asarray(covariate[k], float) for k in labels}
    ys = {k: np.asarray(outcome[k], float) for k in labels}
    x_all = np.concatenate([xs[k] for k in labels]) if labels else np.zeros(0)
    y_all = np.concatenate([ys[k] for k in labels]) if labels else np.zeros(0)
    pooled = regress(x_all, y_all)
    xc = np.concatenate([xs[k] - np.nanmean(xs[k]) for k in labels]) if labels else np.zeros(0)
    yc = np.concatenate([ys[k] - np.nanmean(ys[k]) for k in labels]) if labels else np.zeros(0)
    within = regress(xc, yc)
    xbar = float(np.nanmean(x_all)) if x_all.size else math.nan
    b_w = within["b"] if math.isfinite(within["b"]) else 0.0
    adjusted = {k: float(np.nanmean(ys[k]) - b_w * (np.nanmean(xs[k]) - xbar)) for k in labels}
    if not x_all.size or np.nanmax(x_all) - np.nanmin(x_all) <= EQUAL_RTOL * abs(xbar):
        log(f"COVARIATE: {name}: {covariate_name} is the same in every run to within {EQUAL_RTOL:.0%} "
            f"({np.nanmin(x_all):{fmt}} - {np.nanmax(x_all):{fmt}}): equal starts on it, no regression")
    else:
        def g(v):
            return f"{v:{fmt}}" if math.isfinite(v) else "nan"

        log(f"COVARIATE: {name} on {covariate_name} over {pooled['n']} runs: slope {g(pooled['b'])} "
            f"+- {g(pooled['b_ci'])} (95 %), r = {g(pooled['r'])}, p = {g(pooled['p'])}; within variants slope "
            f"{g(within['b'])} +- {g(within['b_ci'])}, p = {g(within['p'])}; mean {covariate_name} "
            + ", ".join(f"{k} {g(float(np.nanmean(xs[k])))}" for k in labels)
            + (f"; means adjusted to {covariate_name} {g(xbar)}: " + ", ".join(f"{k} {g(v)}" for k, v in adjusted.items())
               if math.isfinite(within["b"]) else "; one run per variant: the pooled slope mixes the variants' own "
               "effect with the covariate's, so no adjusted means"))
    return {"pooled": pooled, "within": within, "adjusted": adjusted}


def start_covariates(name: str, ensembles: dict, outcome: dict, stats=("booked_overlap", "sigma_ratio_fw"),
                     log=print) -> dict:
    """:func:`covariate_report` of ``outcome`` (label -> per-seed values) on each starting-state statistic in
    ``stats`` of the runs of ``ensembles`` (label -> Ensemble); returns stat -> report."""
    cols = pack_columns(ensembles, stats)
    words = {"booked_overlap": "booked overlap", "chemical_overlap": "chemical overlap at t=0", "sigma_ratio_fw": "force-weighted sigma_a/sigma_c at t=0",
             "bond_order": "bond order", "coordination": "coordination at t=0"}
    return {k: covariate_report(name, outcome, cols[f"pack_{k}"], words.get(k, k), log=log) for k in stats}
