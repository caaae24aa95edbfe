"""A pack's start prepared by the model's own compaction: creep to a target porosity.

A 2-D pack at the paper's porosities (10-16 %) lies below the jamming porosity of disks, so a
generator reaches it only by overlapping the grains, and how much overlap a gradation needs depends
on the packer. The paper reads that overlap as interpenetration that has already happened by pressure
solution (sec. 4.1). :func:`compact_to_porosity` makes that reading literal: a pack generated at
jamming and loaded to the study's stress is compacted by the chemical driver itself
(:func:`dem.compaction.compact`: Eq. 1-25, mechanical re-equilibration after every chemical step)
until its porosity first reaches the target. Every pack of a comparison then starts from the same
kind of state -- contacts that creep made, at the study's stress and temperature -- whatever its
gradation.

The driver runs unchanged; its progress callback, called after each completed chemical step (the
pack re-equilibrated, the pore fluid reconciled, the run-log row written), stops it the first time
the porosity is at or below the target. The state handed back is that step's: positions, radii, the
contacts with their chemical overlap ``u_ch`` and the per-contact film column. The porosity therefore
lands within one chemical step's porosity change below the target (:attr:`Preparation.overshoot`).
A pack whose creep arrests (every contact at σ_a <= σ_c, Eq. 6), whose pore fluid saturates, or that
reaches ``t_max`` first, stops above the target: :attr:`Preparation.reached` is False and the
caller decides (the study pipeline refuses it with a one-line error).
"""

from __future__ import annotations

import math
import time as _time
import warnings
from dataclasses import dataclass, field, replace

from chemcompact_core.errors import ImplausibleValueWarning, require
from dem.compaction import CompactionSettings, compact, sample_porosity

__all__ = ["MemoryLog", "Preparation", "compact_to_porosity"]


class MemoryLog:
    """A run log held in memory (``rows`` of dicts over ``columns``): what :func:`dem.compaction.compact`
    writes its rows to when no file is wanted."""

    def __init__(self, columns):
        self.columns = list(columns)
        self.rows: list[dict] = []

    def flush(self) -> None:
        """Nothing to write: the rows stay in memory."""

    def truncate(self, n: int) -> None:
        self.rows = self.rows[:n]


@dataclass
class Preparation:
    """How a preparation by creep went (SI units)."""

    target: float                 # porosity asked for
    porosity_loaded: float        # after mechanical loading, before any creep
    porosity: float               # at the end of the preparation
    reached: bool                 # porosity <= target
    stop_reason: str              # "target" | "already" (loaded porosity <= target) | the driver's stop reason
    time: float                   # s of chemical creep the preparation took
    n_chem_steps: int
    mass_dissolved: float = 0.0   # kg, silica budget of the preparation (dem.chemistry.MassBudget)
    mass_precipitated: float = 0.0
    mass_exported: float = 0.0
    mass_solution: float = 0.0
    budget_rel_error: float = 0.0
    wall_time_s: float = 0.0
    path: list = field(default_factory=list)   # [(time s, porosity)] per chemical step, from t = 0

    @property
    def overshoot(self) -> float:
        """How far below the target the porosity landed (0 when not reached)."""
        return self.target - self.porosity if self.reached else 0.0


class _Reached(Exception):
    """Raised from the progress callback to stop the driver once the target porosity is reached."""


def compact_to_porosity(sim, settings: CompactionSettings, target: float, *, params=None, runlog=None,
                        t_max: float | None = None) -> Preparation:
    """Compact ``sim`` by chemical creep under ``settings`` until its porosity is at or below ``target``.

    sim: a :class:`dem.simulation.Simulation` with the chemistry's contact state, loaded or not (the
    driver servos it to ``settings.stress`` first); modified in place. ``settings``: the study's
    chemical settings; its stage times and cementation are dropped (a preparation has no stages and
    installs no bonds), ``t_end`` becomes ``t_max`` (default: ``settings.t_end``). ``runlog``: a
    table with the driver's run-log columns (rows, columns, flush, truncate), e.g. :class:`MemoryLog`
    or ``chemcompact.results.Table``; its rows are the preparation's porosity path and mass budget
    (without one the budget reads 0 and ``porosity_loaded`` is measured before the driver's loading).
    Returns a :class:`Preparation`; ``sim`` holds the prepared state."""
    require(isinstance(target, (int, float)) and 0.0 < float(target) < 1.0,
            f"target porosity {target!r} is not in (0, 1): give e.g. 0.16")
    target = float(target)
    t_end = float(settings.t_end if t_max is None else t_max)
    with warnings.catch_warnings():   # a short t_max is the caller's choice, not a unit slip
        warnings.simplefilter("ignore", ImplausibleValueWarning)
        s = replace(settings, stage_times=(), t_end=t_end, cementation=False)
    wall0 = _time.perf_counter()
    path: list = []
    phi_before = sample_porosity(sim)[0] if runlog is None else math.nan

    def progress(info):
        path.append((float(info["time"]), float(info["porosity"])))
        if info["porosity"] <= target:
            raise _Reached

    stopped = "target"
    try:
        res = compact(sim, s, params=params, runlog=runlog, progress=progress)
        stopped = res.stop_reason
    except _Reached:
        pass
    if runlog is not None:
        runlog.flush()
    rows = runlog.rows if runlog is not None else []
    first, last = (rows[0], rows[-1]) if rows else ({}, {})
    phi0 = float(first.get("porosity", math.nan)) if rows else phi_before
    phi = path[-1][1] if path else phi0
    if phi0 <= target and stopped == "target":
        stopped = "already"
    n = len(path)
    return Preparation(target=target, porosity_loaded=phi0, porosity=phi, reached=phi <= target,
                       stop_reason=stopped,
                       time=path[-1][0] if path else 0.0, n_chem_steps=n,
                       mass_dissolved=float(last.get("mass_dissolved_kg", 0.0)),
                       mass_precipitated=float(last.get("mass_precipitated_kg", 0.0)),
                       mass_exported=float(last.get("mass_exported_kg", 0.0)),
                       mass_solution=float(last.get("mass_solution_kg", 0.0)),
                       budget_rel_error=float(last.get("mass_error_rel", 0.0)),
                       wall_time_s=_time.perf_counter() - wall0,
                       path=[(0.0, phi0)] + path)
