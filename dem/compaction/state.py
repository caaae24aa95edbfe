"""The compaction driver's state between chemical steps, and its checkpoint arrays."""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from dem import chemistry as ch
from dem import porefluid as _pf

__all__ = ["INT_FIELDS", "SCALAR_FIELDS", "WALL_PARTS", "DriverState", "WallClock"]

WALL_PARTS = ("mechanics", "chemistry", "geometry", "io")


class WallClock:
    """Wall time (time.perf_counter) of a run split by part: ``mechanics`` (loading, predictor,
    radii update, relaxation), ``chemistry`` (contact law, time step, concentrations, creep),
    ``geometry`` (porosity measure, growth, the solid the porosity sees, pore reconciliation) and
    ``io`` (checkpoints, run log, stage callbacks, progress). Parts nest: time spent in an inner
    part is booked to it and not to the part around it, so the totals add up to at most the wall
    time. Not part of the checkpointed state: a resumed run times only itself."""

    __slots__ = ("_stack", "_t", "totals")

    def __init__(self):
        self.totals = dict.fromkeys(WALL_PARTS, 0.0)
        self._stack: list[str] = []
        self._t = 0.0

    @contextmanager
    def part(self, name: str):
        """Book the wall time of the ``with`` block to ``name`` (one of WALL_PARTS)."""
        now = time.perf_counter()
        if self._stack:
            self.totals[self._stack[-1]] += now - self._t
        self._stack.append(name)
        self._t = now
        try:
            yield
        finally:
            now = time.perf_counter()
            self.totals[self._stack.pop()] += now - self._t
            self._t = now

    def split(self) -> dict:
        """Seconds per part so far (a copy)."""
        return dict(self.totals)

SCALAR_FIELDS = ("time", "dt_prev", "dt_nat", "V_p", "porosity", "porosity_initial", "C_pore", "eps_vol_prev",
                 "b_initial", "b_solution", "b_dissolved", "b_precipitated", "b_exported", "b_scale",
                 "solid_added", "sample_volume0", "solid_exact", "solid_pair", "porosity_exact", "growth_err_max",
                 "cement_added", "growth_lambda")   # checkpoint order: append only
INT_FIELDS = ("step", "next_stage", "mech_total", "relax_failures", "finished", "arrested", "n_exact", "saturated")


@dataclass
class DriverState:
    """Everything the driver carries between chemical steps besides the engine: time, step
    control, pore volume and concentration, the mass budget terms, the wall-contact films keyed
    by (particle, wall), the exact-porosity reference (3-D) and the per-domain pore fluid."""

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
    solid_added: float = 0.0       # kg, ρ × growth of the solid the porosity sees (sum over steps)
    sample_volume0: float = 0.0
    solid_exact: float = 0.0       # m³, exact union volume at the last exact measurement (3-D)
    solid_pair: float = 0.0        # m³, pairwise solid volume at that measurement
    porosity_exact: float = 0.0    # porosity then
    growth_err_max: float = 0.0    # worst step |seen solid gain − precipitated/ρ| / |precipitated/ρ| (0 where a checkpoint lacks it)
    cement_added: float = 0.0      # m³, cementation: cement volume apportioned to grain-grain contacts so far
    growth_lambda: float = 1.0     # growth_mode "union": the last step's scale λ of the Eq. 17 thickness (next start)
    n_exact: int = 0               # exact measurements so far
    saturated: int = 0             # compaction stopped by a saturated pore fluid (0 where a checkpoint lacks it)
    de_prev: np.ndarray = field(default_factory=lambda: np.zeros(3))   # strain increment of the last step
    # predictor "field": the whole move of each grain (N, dim) and wall over the last step (empty: none)
    u_field: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    u_field_walls: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wall_keys: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    wall_C: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pore: _pf.PoreDomains | None = None   # per-domain pore fluid (None: well-mixed)
    clock: WallClock = field(default_factory=WallClock, compare=False, repr=False)   # wall split, not saved
    # the solid the porosity sees at the last porosity measure, with the centres, radii and box it was
    # measured at (dem.compaction.sample.seen_solid_now); not saved: recomputed to the same bits
    solid_memo: tuple | None = field(default=None, compare=False, repr=False)

    def budget(self) -> ch.MassBudget:
        """The running mass budget (Eq. 13 balance) these fields hold."""
        return ch.MassBudget.from_terms(self.b_initial, self.b_solution, self.b_dissolved, self.b_precipitated,
                                        self.b_exported, self.b_scale)

    def store_budget(self, b: ch.MassBudget) -> None:
        """Keep the terms of ``b`` (plain floats, so the state writes into a checkpoint)."""
        self.b_initial, self.b_solution = b.initial_solution, b.solution
        self.b_dissolved, self.b_precipitated, self.b_exported = b.dissolved, b.precipitated, b.exported
        self.b_scale = b.scale

    def arrays(self) -> dict:
        d = {"cc_scalars": np.array([getattr(self, k) for k in SCALAR_FIELDS], dtype=float),
             "cc_ints": np.array([getattr(self, k) for k in INT_FIELDS], dtype=np.int64),
             "cc_wall_keys": self.wall_keys, "cc_wall_C": self.wall_C, "cc_de_prev": self.de_prev}
        if self.u_field.size:     # predictor "field" only: other checkpoints keep their arrays
            d.update(cc_u_field=self.u_field, cc_u_field_walls=self.u_field_walls)
        if self.pore is not None:
            d.update(self.pore.arrays())
        return d

    @classmethod
    def from_arrays(cls, d) -> DriverState:
        s = cls()
        for k, v in zip(SCALAR_FIELDS, d["cc_scalars"]):   # fields a shorter file lacks keep their defaults
            setattr(s, k, float(v))
        for k, v in zip(INT_FIELDS, d["cc_ints"]):
            setattr(s, k, int(v))
        s.wall_keys = d["cc_wall_keys"].astype(np.int64).copy()
        s.wall_C = d["cc_wall_C"].astype(float).copy()
        s.de_prev = d["cc_de_prev"].astype(float).copy()
        if "cc_u_field" in d:
            s.u_field = d["cc_u_field"].astype(float).copy()
            s.u_field_walls = d["cc_u_field_walls"].astype(float).copy()
        if "cc_pd_meta" in d:
            s.pore = _pf.PoreDomains.from_arrays(d)
        return s
