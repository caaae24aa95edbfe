"""Shared machinery of the paper-figure workflows (``workflows/fig*.py``).

A figure is a set of *variants* of one base study (a raw config dict, as
TOML would give). :func:`run_variants` runs each through
:func:`chemcompact.pipeline.run_study` in its own folder (so figures are
resumable too), :func:`compare_plot` overlays their curves, and
:func:`verdict` prints ``PASS``/``FAIL`` for the paper's qualitative finding.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from chemcompact.config import SECONDS_PER_YEAR, drop_unused, validate
from chemcompact.results import column, read_csv


def merge(base: dict, over: dict) -> dict:
    """Deep merge of two raw config dicts (``over`` wins)."""
    out = copy.deepcopy(base)
    for sec, keys in over.items():
        out.setdefault(sec, {}).update(copy.deepcopy(keys))
    return out


@dataclass
class Outcome:
    """What one variant produced."""

    label: str
    folder: Path
    runlog: list = field(default_factory=list)
    results: list = field(default_factory=list)
    summary: dict = field(default_factory=dict)

    def col(self, name: str, table: str = "runlog") -> np.ndarray:
        return column(self.runlog if table == "runlog" else self.results, name)

    @property
    def porosity_loss(self) -> float:
        phi = self.col("porosity")
        return float(phi[0] - phi[-1]) if phi.size else math.nan

    def time_to_fraction(self, frac: float, of: float | None = None) -> float:
        """Time [s] at which the porosity loss first reaches ``frac`` × ``of`` (default: its own final loss)."""
        phi, t = self.col("porosity"), self.col("time_s")
        target = frac * (self.porosity_loss if of is None else of)
        hit = np.flatnonzero(phi[0] - phi >= target)
        return float(t[hit[0]]) if hit.size else math.inf


def run_variants(variants: dict[str, dict], out_root: str | Path, log=print) -> dict[str, Outcome]:
    """Run every variant (label -> raw config) into ``out_root/label``; return their outcomes."""
    from chemcompact.pipeline import run_study

    out_root = Path(out_root)
    outcomes = {}
    for label, raw in variants.items():
        folder = out_root / label
        raw, dropped = drop_unused(raw)    # a variant merged into the base leaves keys its options ignore
        cfg = validate(raw, f"{label}")
        log(f"--- {label}")
        for why in dropped:
            log(f"{label}: dropped from the base config: {why}")
        paths = run_study(cfg, folder, log=log)
        outcomes[label] = Outcome(label, folder, read_csv(paths.runlog) if paths.runlog.exists() else [],
                                  read_csv(paths.results) if paths.results.exists() else [],
                                  json.loads(paths.compaction_done.read_text()) if paths.compaction_done.exists() else {})
    return outcomes


def compare_plot(outcomes: dict[str, Outcome], path: str | Path, y: str = "porosity", x: str = "time_s",
                 table: str = "runlog", ylabel: str | None = None, logx: bool = True, logy: bool = False,
                 title: str = "") -> Path:
    """Overlay ``y`` vs ``x`` of every variant (time in years on the x axis)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from chemcompact.atomic import atomic_path

    fig, ax = plt.subplots(figsize=(5.5, 4))
    for o in outcomes.values():
        xs, ys = o.col(x, table), o.col(y, table)
        if x == "time_s":
            xs = xs / SECONDS_PER_YEAR
        ok = np.isfinite(xs) & np.isfinite(ys) & ((xs > 0) if logx else True) & ((ys > 0) if logy else True)
        ax.plot(xs[ok], ys[ok], marker="o" if table == "results" else None, ms=3, label=o.label)
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set(xlabel="time [years]" if x == "time_s" else x, ylabel=ylabel or y, title=title)
    ax.legend(fontsize=8)
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    plt.close(fig)
    return path


def verdict(name: str, ok: bool, detail: str) -> bool:
    """Print the paper-finding check as one ``PASS``/``FAIL`` line and return ``ok``."""
    print(f"{'PASS' if ok else 'FAIL'}: {name}: {detail}")
    return bool(ok)


def summary_table(outcomes: dict[str, Outcome], path: str | Path, extra: dict | None = None) -> Path:
    """One CSV row per variant: initial/final porosity, loss, arrest time, stop reason."""
    from chemcompact.atomic import write_text

    cols = ["variant", "porosity_initial", "porosity_final", "porosity_loss", "t_half_loss_s", "t_end_s", "stop_reason"]
    extra_cols = sorted(next(iter(extra.values()))) if extra else []
    lines = [",".join(cols + extra_cols)]
    for label, o in outcomes.items():
        phi, t = o.col("porosity"), o.col("time_s")
        vals = [label, phi[0] if phi.size else math.nan, phi[-1] if phi.size else math.nan, o.porosity_loss,
                o.time_to_fraction(0.5), t[-1] if t.size else math.nan, o.summary.get("stop_reason", "")]
        vals += [extra[label][k] for k in extra_cols]
        lines.append(",".join(repr(float(v)) if isinstance(v, float) else str(v) for v in vals))
    write_text(path, "\n".join(lines) + "\n")
    return Path(path)
