"""Figures (matplotlib, PNG) from the run log and the stage table.

Each function takes plain rows (lists of dicts as read by
:func:`chemcompact.results.read_csv`) and writes one PNG atomically.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.colors import Normalize
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from chemcompact.config import SECONDS_PER_YEAR
from chemcompact.references import KOZENY_CONSTANT, fontainebleau_k, kozeny_carman
from chemcompact.results import AXES, METHODS, column
from chemcompact_core.atomic import atomic_path

__all__ = ["AXIS_STYLE", "METHOD_COLOR", "METHOD_LABEL", "WINDOW_LABEL", "add_k_phi_references", "plot_pack_stress",
           "plot_runlog", "plot_stages"]

METHOD_LABEL = {"cal": "network (Stokes-calibrated)", "eq28": "network (Eq. 28)", "hr": "network (hydraulic radius)", "stokes": "Stokes"}
AXIS_STYLE = {"x": "-", "y": "--", "z": ":"}


def _save(fig, path: Path, extra=()) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png", bbox_extra_artists=list(extra) or None)
    plt.close(fig)
    return path


def _years(t):
    return np.asarray(t) / SECONDS_PER_YEAR


def _mark_arrest(ax, t_arrest_s) -> None:
    if t_arrest_s is not None and np.isfinite(t_arrest_s) and t_arrest_s > 0:
        ty = float(_years(t_arrest_s))
        ax.axvline(ty, color="0.3", ls=":", lw=1.2, label=f"arrest ({ty:.3g} years)")


def plot_runlog(rows: list[dict], out_dir: str | Path, label: str = "", t_arrest: float | None = None) -> list[Path]:
    """Porosity vs time, strain vs time, and strain rate vs volumetric strain (paper Fig. 9, 12, 14).

    ``t_arrest`` [s]: the arrest time, marked as a dotted vertical line.
    """
    out_dir = Path(out_dir)
    t = _years(column(rows, "time_s"))
    keep = t > 0
    paths = []
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.semilogx(t[keep], column(rows, "porosity")[keep], label=label or "porosity")
    _mark_arrest(ax, t_arrest)
    ax.set(xlabel="time [years]", ylabel="porosity [-]", title="Porosity evolution")
    if t_arrest is not None or label:
        ax.legend(fontsize=8)
    paths.append(_save(fig, out_dir / "porosity_vs_time.png"))
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.semilogx(t[keep], column(rows, "strain_axial")[keep], label="axial")
    ax.semilogx(t[keep], column(rows, "strain_vol")[keep], "--", label="volumetric")
    _mark_arrest(ax, t_arrest)
    ax.set(xlabel="time [years]", ylabel="strain [-]", title="Compaction strain")
    ax.legend(fontsize=8, handlelength=3)
    paths.append(_save(fig, out_dir / "strain_vs_time.png"))
    fig, ax = plt.subplots(figsize=(5, 3.5))
    rate, ev = column(rows, "strain_rate_vol_per_s"), column(rows, "strain_vol")
    ok = (rate > 0) & np.isfinite(ev)
    ax.semilogy(ev[ok], rate[ok])
    ax.set(xlabel="volumetric strain [-]", ylabel="volumetric strain rate [1/s]", title="Strain rate (paper Fig. 12)")
    paths.append(_save(fig, out_dir / "strain_rate_vs_strain.png"))
    return paths


METHOD_COLOR = {"cal": "C3", "eq28": "C0", "hr": "C1", "stokes": "C2", "cal_window": "C4"}
#: labels where the Stokes k is of a window: the network methods are of the whole sample
WINDOW_LABEL = {"cal": "network (Stokes-calibrated), whole sample", "eq28": "network (Eq. 28), whole sample",
                "hr": "network (hydraulic radius), whole sample", "stokes": "Stokes, window",
                "cal_window": "network (Stokes-calibrated), window"}


def _windowed(rows: list[dict]) -> np.ndarray:
    """Rows whose Stokes k is of a window of the sample (``stokes_window = 1``)."""
    w = column(rows, "stokes_window")
    return np.isfinite(w) & (w == 1)


def add_k_phi_references(ax, phi, grain_diameter: float, dim: int) -> tuple[list, list]:
    """Draw the reference k-φ lines over the porosity range of ``phi`` (fractions, padded by 20 %):
    Kozeny-Carman of the pack's grain diameter (m; :func:`chemcompact.references.kc_grain_diameter`)
    and the Fontainebleau sandstone trend (Bourbié & Zinszner 1985). Returns legend handles, labels."""
    p = np.asarray(phi, dtype=float)
    p = p[np.isfinite(p) & (p > 0) & (p < 1)]
    if p.size == 0:
        return [], []
    grid = np.linspace(max(0.8 * p.min(), 0.01), min(1.2 * p.max(), 0.6), 60)
    kc = kozeny_carman(grid, grain_diameter, dim)
    shape = "spheres" if dim == 3 else "disks as cylinders"
    labels = [f"Kozeny-Carman, d = {grain_diameter * 1e6:.0f} µm, c_K = {KOZENY_CONSTANT:g} ({shape})",
              "Fontainebleau sandstone (Bourbié & Zinszner 1985)"]
    h = [ax.plot(grid, kc, color="0.55", lw=1.0, ls=(0, (6, 2)), label=labels[0])[0],
         ax.plot(grid, fontainebleau_k(grid), color="0.55", lw=1.0, ls=(0, (1, 1.5)), label=labels[1])[0]]
    return h, labels


def plot_stages(rows: list[dict], out_dir: str | Path, dim: int, t_arrest: float | None = None,
                skipped: list | None = None, grain_diameter: float | None = None) -> list[Path]:
    """Permeability vs time and vs porosity for each method and direction (paper Fig. 11, 14, 16).

    Colour = method, line style = flow axis; the two legends (outside the axes, so they cover no
    curve) show both. A Stokes k carries its estimated discretisation error (``k_stokes_err_<axis>``)
    as an error bar. ``skipped`` (a list) receives one line per method without values and why.
    ``grain_diameter`` (m): the k-φ plot also shows Kozeny-Carman of that grain size and the
    Fontainebleau sandstone trend (:func:`add_k_phi_references`).
    """
    out_dir = Path(out_dir)
    t, phi = _years(column(rows, "time_s")), column(rows, "porosity")
    win = _windowed(rows)
    labels = WINDOW_LABEL if win.any() else METHOD_LABEL
    # a window's k (Stokes, its calibrated network) is at the window's own porosity; a table without it
    # (written before the column existed) keeps the whole sample's, and says so
    phi_own = column(rows, "stokes_window_porosity")
    unknown = win & ~np.isfinite(phi_own)
    phi_win = np.where(win & ~unknown, phi_own, phi)
    if unknown.any() and skipped is not None:
        stages = ", ".join(str(r.get("stage", "?")) for r, u in zip(rows, unknown) if u)
        skipped.append(f"the window porosity of stage {stages} (no stokes_window_porosity in the table): its "
                       "window Stokes k is plotted at the whole sample's porosity")
    paths = []
    shown = set()
    for xname, x0, fname, logx in (("time [years]", t, "permeability_vs_time.png", True),
                                   ("porosity [-]", phi, "permeability_vs_porosity.png", False)):
        fig, ax = plt.subplots(figsize=(7.2, 4))
        methods, axes = [], []
        for m in METHODS + (("cal_window",) if win.any() else ()):
            x = phi_win if (not logx and m in ("stokes", "cal_window")) else x0
            for a in AXES[:dim]:
                k = column(rows, f"k_{m}_{a}_m2")
                ok = np.isfinite(k) & (k > 0) & np.isfinite(x) & ((x > 0) if logx else True)
                if ok.any():
                    ax.plot(x[ok], k[ok], AXIS_STYLE[a], color=METHOD_COLOR[m], marker="o", ms=3, lw=1.4)
                    if m == "stokes":   # the estimated discretisation error of each Stokes k (k_stokes_err_*)
                        e = column(rows, f"k_stokes_err_{a}")[ok]
                        has = np.isfinite(e)
                        if has.any():
                            ax.errorbar(x[ok][has], k[ok][has], yerr=k[ok][has] * e[has], fmt="none",
                                        ecolor=METHOD_COLOR[m], elinewidth=1.0, capsize=2.5)
                    methods.append(m) if m not in methods else None
                    axes.append(a) if a not in axes else None
                    shown.add(m)
        x = x0
        kav = column(rows, "k_avg_eq31_m2")
        ok = np.isfinite(kav) & (kav > 0) & ((x > 0) if logx else True)
        if ok.any():
            ax.plot(x[ok], kav[ok], "-.", color="0.2", lw=1.2)
        if logx:
            _mark_arrest(ax, t_arrest)
        ref_h, ref_l = ([], []) if logx or grain_diameter is None else add_k_phi_references(ax, phi, grain_diameter, dim)
        ax.set_yscale("log")
        if logx:
            ax.set_xscale("log")
        ax.set(xlabel=xname if logx or not win.any() else "porosity [-] (Stokes and network of the window: "
               "the window's; the others: the whole sample's)", ylabel="permeability [m²]")
        h1 = [Line2D([], [], color=METHOD_COLOR[m], marker="o", ms=4, lw=2) for m in methods]
        l1 = [labels[m] for m in methods]
        if ok.any():
            h1.append(Line2D([], [], color="0.2", ls="-.", lw=1.2))
            l1.append("average (Eq. 31)" + (", whole sample" if win.any() else ""))
        if logx and t_arrest is not None and np.isfinite(t_arrest) and t_arrest > 0:
            h1.append(Line2D([], [], color="0.3", ls=":", lw=1.2))
            l1.append(f"arrest ({_years(t_arrest):.3g} years)")
        h1, l1 = h1 + ref_h, l1 + ref_l
        if h1:
            leg = ax.legend(h1, l1, title="method (colour)", fontsize=7, title_fontsize=7,
                            loc="upper left", bbox_to_anchor=(1.02, 1.0))
            ax.add_artist(leg)
            lab = {"x": "x", "y": "y", "z": "z"}
            if dim == 2:
                lab["y"] = "y (loading)"
            else:
                lab["z"] = "z (loading)"
            leg2 = ax.legend([Line2D([], [], color="k", ls=AXIS_STYLE[a], lw=1.4) for a in axes], [lab[a] for a in axes],
                      title="flow axis (line)", fontsize=7, title_fontsize=7, handlelength=4,
                      loc="lower left", bbox_to_anchor=(1.02, 0.0))
        paths.append(_save(fig, out_dir / fname, extra=(leg, leg2) if h1 else ()))
    if skipped is not None:
        if np.any(t <= 0):
            skipped.append("stage 0 (t = 0) in permeability_vs_time.png: t = 0 is not on a log time axis "
                           "(it is in permeability_vs_porosity.png)")
        why = {"stokes": "no Stokes values (stokes = false, or no percolating solve)",
               "cal": "no calibrated network values (network = false, or not percolating)",
               "eq28": "no network values (network = false, or not percolating)",
               "hr": "no hydraulic-radius network values (network = false, or not percolating)"}
        skipped.extend(f"{METHOD_LABEL[m]} in the permeability plots: {why[m]}" for m in METHODS if m not in shown)
    return paths


def plot_pack_stress(centers, radii, pairs, sigma_a, path: str | Path, lo=None, hi=None, title="",
                     vmax: float | None = None) -> Path:
    """Picture of a 2-D pack (or the mid-section of a 3-D one) with contacts coloured by contact stress σ_a.

    Lengths in mm; ``vmax`` [Pa] fixes the top of the σ_a colour scale (give the largest σ_a of all
    stages so every stage's picture shares one scale).
    """
    centers, radii = np.asarray(centers, float), np.asarray(radii, float)
    pairs, sigma_a = np.asarray(pairs, int).reshape(-1, 2), np.asarray(sigma_a, float)
    dim = centers.shape[1]
    section = ""
    if dim == 3:  # section through the middle of the sample, normal to y
        ymid = 0.5 * (centers[:, 1].min() + centers[:, 1].max()) if lo is None else 0.5 * (lo[1] + hi[1])
        h = np.abs(centers[:, 1] - ymid)
        cut = h < radii
        idx = np.flatnonzero(cut)
        remap = -np.ones(len(radii), int)
        remap[idx] = np.arange(len(idx))
        keep = cut[pairs[:, 0]] & cut[pairs[:, 1]] if len(pairs) else np.zeros(0, bool)
        pairs, sigma_a = remap[pairs[keep]], sigma_a[keep]
        radii = np.sqrt(radii[idx] ** 2 - h[idx] ** 2)
        centers = centers[idx][:, [0, 2]]
        section = (f"mid-section y = {ymid * 1e3:.3g} mm ({len(idx)} grains cut; contacts between cut grains, "
                   "drawn in the plane)")
    mm = 1e3
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.add_collection(PatchCollection([Circle(c * mm, r * mm) for c, r in zip(centers, radii)],
                                      facecolor="0.85", edgecolor="0.4", linewidth=0.3))
    if len(pairs):
        segs = np.stack([centers[pairs[:, 0]], centers[pairs[:, 1]]], axis=1) * mm
        top = (vmax if vmax is not None else float(np.max(sigma_a)) if len(sigma_a) else 1.0) / 1e6
        lc = LineCollection(segs, array=sigma_a / 1e6, cmap="inferno_r", linewidths=1.5,
                            norm=Normalize(0.0, max(top, 1e-12)))
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, shrink=0.7, label="contact stress σ_a [MPa]")
    lo = centers.min(axis=0) - radii.max() if lo is None else np.asarray(lo)[[0, -1]]
    hi = centers.max(axis=0) + radii.max() if hi is None else np.asarray(hi)[[0, -1]]
    ax.set(xlim=(lo[0] * mm, hi[0] * mm), ylim=(lo[1] * mm, hi[1] * mm), aspect="equal",
           xlabel="x [mm]", ylabel=f"{'z' if dim == 3 else 'y'} (loading axis) [mm]")
    ax.set_title(title + (f"\n{section}" if section else ""), fontsize=9)
    return _save(fig, Path(path))
