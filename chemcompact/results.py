"""Result tables: the run log (one row per chemical step) and the stage table.

Both are CSV files with a header line, rewritten atomically on every append
so that a crash never leaves a half-written row and rows already written are
never lost. Columns are SI; the unit is in the column name.

Stage table columns (one row per compaction stage)::

    stage, time_s, arrested, time_nominal_s, porosity, hydraulic_factor, strain_axial, strain_vol, side_bc,
    cal_mirror,
    k_<method>_<axis>_m2   for method in cal (Stokes-calibrated network, the default), eq28, hr, stokes
                           and axis in x, y, z
    stokes_window, stokes_window_grains, stokes_window_<axis>_m
    k_cal_window_<axis>_m2 the calibrated network of the Stokes window (3-D; NaN without a window)
    k_avg_eq31_m2
    stokes_window_porosity the porosity of the Stokes box itself (the whole sample's without a window)
    flags                  codes of why the configuration is outside the validated range
                           (";"-separated, empty when validated; porescale.stage.FLAGS gives each
                           code's reason, porescale.stage.stage_flags the codes of a stage with
                           their reasons in words, which the log says per stage)
    k_stokes_err_<axis>    the estimated relative discretisation error of k_stokes_<axis>_m2
                           (Richardson, from its coarser levels: porescale.stokes.level_error;
                           NaN with one level or without a solve)
    stokes_levels          the Stokes levels of the row's k ([permeability] stokes_levels, or the
                           refinement study's with converge)

``side_bc`` is the side-wall condition of the calibrated network and Stokes ("free-slip" or
"no-slip"). The Stokes k is of the box in ``stokes_window_*`` (grain centres in it, edges):
``stokes_window = 1`` for a window of the sample (in a 3-D cylinder: a cube on its axis,
``[permeability] stokes_window_grains``; in a box with ``stokes_window_box``), with ``side_bc``
on its faces; 0 for the whole sample (a box, or ``stokes_window_grains = 0``: a whole cylinder
then has its Stokes k along its axis only, with a no-slip mantle). NaN when the stage had no Stokes solve. With a window the
network columns are of the whole sample, a different experiment; ``k_cal_window_<axis>_m2`` is
the calibrated network of the window itself (``porescale.mirror.window_domains``), the one to
hold against ``k_stokes_<axis>_m2`` (measured 1.06-1.20 x the window's Stokes k, docs/crosscheck.md).

``hydraulic_factor`` is the radius factor the flow saw (every k of the row is for grains
at ``radii x hydraulic_factor``; 2-D default 0.9).

``time_s`` is the time of the state the row describes; a stage after an arrest keeps the
arrested state, so it has ``arrested = 1``, the arrest time in ``time_s`` and its nominal
stage time in ``time_nominal_s``. Missing values are written as ``nan``.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from chemcompact_core.atomic import write_text

__all__ = ["AXES", "METHODS", "RUNLOG_COLUMNS", "Table", "column", "read_csv", "stage_columns"]

AXES = "xyz"
METHODS = ("cal", "eq28", "hr", "stokes")


def stage_columns(dim: int) -> list[str]:
    cols = ["stage", "time_s", "arrested", "time_nominal_s", "porosity", "hydraulic_factor", "strain_axial",
            "strain_vol", "side_bc", "cal_mirror"]
    cols += [f"k_{m}_{a}_m2" for m in METHODS for a in AXES[:dim]]
    cols += ["stokes_window", "stokes_window_grains"] + [f"stokes_window_{a}_m" for a in AXES[:dim]]
    cols += [f"k_cal_window_{a}_m2" for a in AXES[:dim]]
    cols += ["k_avg_eq31_m2", "stokes_window_porosity", "flags"]
    return cols + [f"k_stokes_err_{a}" for a in AXES[:dim]] + ["stokes_levels"]


RUNLOG_COLUMNS = [
    "step", "time_s", "dt_s", "porosity", "strain_vol", "strain_axial", "strain_rate_vol_per_s",
    "n_contacts", "n_active", "sigma_a_mean_Pa", "sigma_a_max_Pa", "c_pore_kg_m3",
    "c_pore_min_kg_m3", "c_pore_max_kg_m3",
    "mass_dissolved_kg", "mass_solution_kg", "mass_precipitated_kg", "mass_exported_kg", "mass_error_rel",
    "mech_steps",
]


class Table:
    """A CSV table that is appended row by row and rewritten atomically."""

    def __init__(self, path: str | Path, columns: list[str]):
        self.path = Path(path)
        self.columns = list(columns)
        self.rows: list[dict] = []
        if self.path.exists():
            self.rows = read_csv(self.path)

    def append(self, row: dict) -> None:
        unknown = set(row) - set(self.columns)
        if unknown:
            raise KeyError(f"unknown columns {sorted(unknown)} for {self.path.name}")
        self.rows.append({c: row.get(c, math.nan) for c in self.columns})
        self.flush()

    def truncate(self, n: int) -> None:
        """Keep only the first ``n`` rows (used when resuming from a checkpoint)."""
        self.rows = self.rows[:n]
        self.flush()

    def flush(self) -> None:
        """Rewrite the file atomically. A row's CSV line is formatted once and kept with the row
        object it came from (a long run log is flushed at every checkpoint: formatting every row
        each time made the flushes quadratic); a row replaced, reordered or edited in place by
        rebinding is formatted again, since the cache is matched by identity and position."""
        cache = getattr(self, "_lines", [])
        lines = []
        for i, r in enumerate(self.rows):
            if i < len(cache) and cache[i][0] is r and cache[i][1] == len(r):
                lines.append(cache[i])
                continue
            buf = io.StringIO()
            csv.DictWriter(buf, fieldnames=self.columns, lineterminator="\n").writerow(
                {c: _fmt(r.get(c, math.nan)) for c in self.columns})
            lines.append((r, len(r), buf.getvalue()))
        self._lines = lines
        head = io.StringIO()
        csv.DictWriter(head, fieldnames=self.columns, lineterminator="\n").writeheader()
        write_text(self.path, head.getvalue() + "".join(line for _, _, line in lines))


def _fmt(v) -> str:
    if isinstance(v, float):
        return repr(v)
    return str(v)


def column(rows: list[dict], name: str) -> np.ndarray:
    """One column of table rows as a float array (missing cells are NaN)."""
    return np.array([float(r.get(name, math.nan)) for r in rows], dtype=float)


def read_csv(path: str | Path) -> list[dict]:
    """Read a table written by :class:`Table`; numbers become floats (ints stay ints)."""
    with open(path, newline="") as fh:
        return [{k: _parse(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def _parse(v: str):
    try:
        return int(v)
    except ValueError:
        try:
            return float(v)
        except ValueError:
            return v
