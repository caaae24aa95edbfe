"""The study pipeline: pack -> mechanical loading -> chemical compaction -> permeability per stage.

Every step is a plain function of plain data, and every step writes its result atomically into
the study folder (:mod:`chemcompact.folder` lists its files) before the next one starts, so
rerunning a config skips what is finished and a run killed at any moment (SIGKILL included)
resumes from its last file or checkpoint. Each step first checks and records which config keys
it is made from (:mod:`chemcompact.provenance`); the library objects it runs on come from the
config through :mod:`chemcompact.adapters`.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, is_dataclass, replace
from pathlib import Path

import numpy as np

from chemcompact import checks
from chemcompact.adapters import (
    compaction_settings,
    material_from_config,
    stage_settings,
    stage_snapshot,
    stage_times,
    study_pack,
    study_params,
)
from chemcompact.checks import check_up_front, stokes_unknowns
from chemcompact.config import SECONDS_PER_YEAR, Config
from chemcompact.folder import (
    STEP_FILES,
    Paths,
    check_out_dir,
    discard_compaction,
    plots_current,
    step_artefacts,
    study_finished,
)
from chemcompact.lock import folder_lock
from chemcompact.prepare import initial_overlap, prepare_start
from chemcompact.progress import Progress
from chemcompact.provenance import (
    begin_step,
    check_step,
    claim_folder,
    lock_name,
    read_provenance,
    record_step,
    resolved_config_text,
    software_versions,
)
from chemcompact.results import RUNLOG_COLUMNS, Table, read_csv, stage_columns
from chemcompact_core.atomic import write_text
from chemcompact_core.errors import DamagedFileError, InputError, require
from dem import vtk as dvtk
from dem.compaction import (
    check_settings,
    compact,
    has_checkpoint,
    read_latest_checkpoint,
)
from dem.packing import Pack
from dem.simulation import Simulation
from porescale.snapshot import Snapshot, read_snapshot, write_snapshot
from porescale.stage import (
    AXES,
    StageSettings,
    stage_permeability,
    stokes_domain,
    write_stage_networks,
    write_stage_vtk,
)

__all__ = ["STOKES_COST", "check_stokes_fits", "check_stokes_window", "check_study", "describe_distribution", "export_stage", "fmt_time",
           "load_mechanically", "make_pack", "make_plots", "run_compaction", "run_permeability", "run_study",
           "stage_row", "stokes_estimate",
           # the names of chemcompact.adapters, .folder and .provenance, read from here by existing callers
           "STEP_FILES", "Paths", "begin_step", "check_out_dir", "check_step", "claim_folder", "compaction_settings",
           "lock_name", "material_from_config", "read_provenance", "record_step", "resolved_config_text",
           "software_versions", "stage_settings", "stage_snapshot", "stage_times", "step_artefacts", "study_pack",
           "study_params"]


def make_pack(cfg: Config, paths: Paths, log=print):
    """Step 1: the pack (skipped when ``pack.npz`` exists)."""
    begin_step(cfg, paths, "pack")
    if paths.pack.exists():
        return Pack.load(paths.pack)
    t0 = time.perf_counter()
    pack = study_pack(cfg)
    pack.save(paths.pack)
    record_step(cfg, paths, "pack", "done")
    aim = (f"generated at jamming, sized at porosity {pack.target_porosity:.4f}; creep prepares "
           f"[pack] porosity {float(cfg['pack']['porosity']):.4f}" if cfg["pack"].get("prepare") == "compact"
           else f"target {pack.target_porosity:.4f}")
    log(f"pack: {pack.n} grains, {describe_distribution(cfg)}, porosity {pack.porosity:.4f} "
        f"({aim}) in {time.perf_counter() - t0:.1f} s")
    return pack


def describe_distribution(cfg: Config) -> str:
    """The grain sizes of the study in words, e.g. ``gaussian 160-320 µm``."""
    r = cfg.resolved["pack"]
    kind = r["distribution"]
    if kind == "uniform":
        return f"uniform {r['d_um']:g} µm"
    if kind in ("linear", "gaussian"):
        return f"{kind} {r['d_lo_um']:g}-{r['d_hi_um']:g} µm"
    if kind == "bimodal":
        (a, b), (fa, fb) = r["bimodal_d_um"], r["bimodal_volume_fractions"]
        return f"bimodal {a:g}/{b:g} µm at {fa:g}/{fb:g} by volume"
    return f"{len(r['diameters_um'])} listed diameters"


def load_mechanically(cfg: Config, pack, paths: Paths, log=print):
    """Step 2: servo the sample to the applied effective stress and relax (skipped when done)."""
    begin_step(cfg, paths, "load")
    if paths.loaded.exists():
        return Simulation.load(paths.loaded)
    t0 = time.perf_counter()
    sim = pack.to_simulation(material_from_config(cfg, pack), overlaps=initial_overlap(cfg),
                             contact_state=("chemistry",))
    sim.set_loading(cfg["loading"]["mode"], cfg["loading"]["stress"])
    res = sim.relax(tol=cfg["mechanics"]["relax_tol"], on_fail="raise")
    sim.set_strain_reference()
    log(f"mechanical loading: {res.steps} steps, unbalanced ratio {res.ratio:.2e}, "
        f"{time.perf_counter() - t0:.1f} s")
    # [pack] prepare = "compact": creep to [pack] porosity (chemcompact.prepare)
    prepare_start(cfg, sim, paths.root, compaction_settings(cfg, ()), study_params(cfg), log)
    sim.save(paths.loaded)
    record_step(cfg, paths, "load", "done")
    return sim


def check_study(cfg: Config, log=print) -> None:
    """Reject, before any work starts, settings the chemical run would refuse (T above melting, ...)
    and a Stokes window or memory the expected pack does not allow (:func:`chemcompact.checks.check_up_front`:
    a default window too large for a small sample shrinks to fit, said in the log)."""
    check_settings(compaction_settings(cfg, stage_times(cfg)), study_params(cfg))
    check_up_front(cfg, STOKES_COST, log)


def export_stage(sim, chem, cfg: Config, paths: Paths, stage: int, t: float, metadata: dict | None = None,
                 vtk: bool = True) -> Path:
    """Write the stage snapshot and (``vtk``) the particle/contact VTK files of this stage."""
    porosity = float(getattr(chem, "porosity", math.nan))
    snap = stage_snapshot(sim, cfg, stage, t, porosity, metadata)
    write_snapshot(paths.snapshot(stage), snap)
    if cfg["output"]["vtk"] and vtk:
        c = sim.contacts
        pairs = np.stack([c.i, c.j], axis=1) if len(c) else np.zeros((0, 2), int)
        extra = {"u_ch": c.u_ch}
        for name, attr in (("sigma_a", "sigma_a"), ("c_int", "C_int")):
            val = getattr(chem, attr, None)
            if val is not None and np.size(val) == len(c):
                extra[name] = np.asarray(val, float)
        fp = dvtk.write_particles(paths.vtk / f"particles_{stage:04d}.vtu", sim.positions, sim.radii,
                                  velocity=sim.velocities)
        fc = dvtk.write_contacts(paths.vtk / f"contacts_{stage:04d}.vtu", sim.positions, pairs,
                                 normal_force=c.fn, overlap=c.overlap, extra=extra)
        _register(paths.vtk / "particles.pvd", t, fp)
        _register(paths.vtk / "contacts.pvd", t, fc)
    return paths.snapshot(stage)


def _same_grains(a: Snapshot, b: Snapshot) -> bool:
    return np.array_equal(a.centers, b.centers) and np.array_equal(a.radii, b.radii)


def _unchanged_since(paths: Paths, stage: int, sim) -> bool:
    """True when the latest earlier stage snapshot holds exactly the current grains."""
    earlier = [k for k in range(stage - 1, -1, -1) if paths.snapshot(k).exists()]
    if not earlier:
        return False
    snap = read_snapshot(paths.snapshot(earlier[0]))
    return np.array_equal(snap.centers, sim.positions) and np.array_equal(snap.radii, sim.radii)


def _register(pvd: Path, t: float, file: Path, part: int = 0) -> None:
    """Add ``file`` to a .pvd series once (re-exports after a resume replace the entry)."""
    series = dvtk.PVDSeries(pvd, resume=True)
    series.entries = [e for e in series.entries if Path(e[2]).name != Path(file).name]
    series.add(t, file, part)


def fmt_time(t: float) -> str:
    """A simulated time for messages: seconds and years."""
    return f"{t:.3e} s ({t / SECONDS_PER_YEAR:.3g} years)"


def run_compaction(cfg: Config, sim, paths: Paths, log=print, progress: Progress | None = None):
    """Step 3: the chemical run with stage exports; resumes from its checkpoint.

    Every stage 1..n gets a snapshot at the state's real time: after an arrest the state no longer
    changes, so those stages carry the arrest time, ``arrested = 1`` and their nominal time in
    ``time_nominal_s`` (their VTK files are not repeated).
    """
    begin_step(cfg, paths, "compact")
    if paths.compaction_done.exists():
        return json.loads(paths.compaction_done.read_text())
    params = study_params(cfg)
    times = stage_times(cfg)
    settings = compaction_settings(cfg, times)
    runlog = Table(paths.runlog, RUNLOG_COLUMNS)
    if has_checkpoint(paths.checkpoint):
        try:
            st, used = read_latest_checkpoint(paths.checkpoint, log)[1::2]
        except DamagedFileError as exc:
            raise DamagedFileError(f"{exc}, or rerun with --restart") from None
        log(f"resuming from step {st.step} (t = {fmt_time(st.time)}) of {used.name}")

    def on_stage(stage, t, sim_, chem):
        t_state = float(runlog.rows[-1]["time_s"]) if runlog.rows else 0.0
        arrested = t_state < t * (1.0 - 1e-9)        # a stage after the arrest: the state is older
        unchanged = _unchanged_since(paths, stage, sim_)
        if stage > len(times) and unchanged:
            return  # the end state is the last stage's
        export_stage(sim_, chem, cfg, paths, stage, t_state,
                     {"arrested": int(arrested), "time_nominal_s": float(t)}, vtk=not unchanged)
        note = f" (arrested; stage time {fmt_time(t)})" if arrested else ""
        log(f"stage {stage}: t = {fmt_time(t_state)}, porosity {getattr(chem, 'porosity', math.nan):.4f}{note}")

    t0 = time.perf_counter()
    report = None
    if progress is not None:
        t_end, t_ref = settings.t_end, cfg["stages"].get("t_first", 3600.0)

        def report(info):  # simulated time on a log scale: seconds to millennia in one bar
            frac = math.log1p(info["time"] / t_ref) / math.log1p(t_end / t_ref)
            progress.set(frac * progress.total, f"t={info['time'] / SECONDS_PER_YEAR:.3g} y phi={info['porosity']:.4f}")

    result = compact(sim, settings, params=params, runlog=runlog, on_stage=on_stage, checkpoint=paths.checkpoint,
                     checkpoint_every=cfg["stages"]["checkpoint_every"], progress=report)
    if progress is not None:
        progress.close()
    summary = asdict(result) if is_dataclass(result) else dict(result)
    split = dict(getattr(result, "wall_split_s", None) or {})
    summary = {k: v for k, v in summary.items() if isinstance(v, (int, float, str, bool))}
    summary["wall_time_s"] = time.perf_counter() - t0
    write_text(paths.compaction_done, json.dumps(summary, indent=1))
    record_step(cfg, paths, "compact", "done")
    log(f"compaction: stopped by {summary.get('stop_reason')} at t = {fmt_time(summary.get('time', math.nan))} "
        f"after {summary.get('n_chem_steps')} chemical steps"
        + (" (wall: " + ", ".join(f"{part} {v:.1f} s" for part, v in split.items()) + ")" if split else ""))
    return summary


# Stokes cost model for the one-line estimate before each solve (measured here on a loaded 2-core machine;
# after each solve of a run its measured unknowns and seconds per unknown replace the constants):
# unknowns ~ C * (box volume / r_med^dim) * resolution^p. Not proportional to the pore volume: a denser
# stage has narrower channels, which the mesh refines (demo, 300 disks at resolution 2.5: 76 k unknowns
# at porosity 0.196, 102 k at 0.139). 2-D: 60-150 disks at resolution 2-4 (C 11.7-13.2, p from 2 -> 4);
# 3-D: 30 spheres at resolution 1 and 1.5 (C 473-475: the 3-D mesh is set by the grain surfaces and
# necks more than by the resolution at those sizes). 3-D at least ``grain`` x grain centres x
# resolution^3 (porescale.stokes.converge.UNKNOWNS_PER_GRAIN: 100-1,000 spheres at resolution 1.25-2.7,
# where the count grows as resolution^3). Memory per unknown from the README's Stokes benchmarks
# (762 MB / 0.21 M unknowns in 2-D, 2.7 GB / 0.65 M in 3-D).
STOKES_COST = {2: dict(C=12.4, p=1.6, bytes=3.6e3, s=7.5e-5),
               3: dict(C=474.0, p=0.52, bytes=4.2e3, s=3.5e-4, grain=700.0)}


def stokes_estimate(snap: Snapshot, resolution: float, measured: dict | None = None, box=None,
                    levels: int = 1, ranks: int = 1) -> dict:
    """Expected unknowns, memory [bytes] and wall time [s] of one Stokes k of ``snap`` (of the window
    ``box = (lo, hi)`` when given) at ``resolution``: ``n`` and ``memory`` of that solve (the finest
    level; on ``ranks`` >= 2, the distributed PETSc path's ranks and serial part on this machine,
    :func:`chemcompact.checks.petsc_machine_memory`), ``time`` of all ``levels``
    (:func:`porescale.stokes.level_time_factor`; a measured time already counts them)."""
    from porescale.stokes.converge import level_time_factor

    c = dict(STOKES_COST[snap.dim])
    r_med = float(np.median(snap.hydraulic_radii))
    lo, hi = (snap.lo, snap.hi) if box is None else box
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    n_grains = int(np.count_nonzero(np.all((snap.centers >= lo) & (snap.centers <= hi), axis=1)))
    vol = float(np.prod(hi - lo))
    n = stokes_unknowns(snap.dim, vol, r_med, n_grains, resolution, STOKES_COST)
    x = n / c["C"]
    if measured and measured.get("x"):
        n = measured["n"] / measured["x"] * x
    if measured and measured.get("n"):
        t = n * measured["s"] / measured["n"]
    else:
        t = n * c["s"] * level_time_factor(levels, snap.dim)
    memory = checks.petsc_machine_memory(n, ranks) if ranks > 1 else n * c["bytes"]
    return dict(n=n, x=x, memory=memory, time=t)


def _ranks(snap: Snapshot, settings) -> int:
    """MPI ranks of the stage's Stokes solves (``stokes_ranks`` of a 3-D ``petsc`` solve, else 1)."""
    petsc = getattr(settings, "stokes_solver", "builtin") == "petsc" and snap.dim == 3
    return int(getattr(settings, "stokes_ranks", 1)) if petsc else 1


def _level_note(settings) -> str:
    """The levels of each Stokes k, for the estimate line."""
    if settings.converge:
        return " x up to 5 levels (converge)"
    if settings.stokes_levels < 2:
        return ""
    from porescale.stokes.converge import LEVEL_FACTOR

    return f", {settings.stokes_levels} levels (coarser ones / {LEVEL_FACTOR[3]:g}^i in 3-D, / {LEVEL_FACTOR[2]:g}^i in 2-D)"


def _stage_domain(snap, settings) -> dict:
    """:func:`stokes_domain` of a stage, its refusal naming the stage and the window setting."""
    try:
        return stokes_domain(snap, settings)
    except InputError as exc:
        raise InputError(f"stage {snap.stage}: [permeability] stokes_window_grains = "
                         f"{settings.stokes_window_grains}: {exc}") from None


def check_stokes_fits(snaps, settings, log=print) -> None:
    """Refuse (one line, naming the fix) before any Stokes solve a stage whose Stokes solve is estimated
    not to fit this machine's memory (:func:`stokes_estimate`, :func:`chemcompact.checks.fit_text`)."""
    for snap in snaps:
        dom = _stage_domain(snap, settings)
        est = stokes_estimate(snap, settings.stokes_resolution, None, (dom["lo"], dom["hi"]),
                              ranks=_ranks(snap, settings))
        if est["memory"] > checks.machine_memory():
            fix = ", a smaller window ([permeability] stokes_window_grains)" if snap.dim == 3 else ""
            ranks = " or use more MPI ranks" if checks.ranks_needed(est["n"], checks.machine_memory()) else ""
            raise InputError(f"stage {snap.stage}: the Stokes solve of {dom['n_grains']} grains at resolution "
                             f"{settings.stokes_resolution:g} (~{est['n'] / 1e6:.3g} M unknowns) "
                             f"{checks.fit_text(est['n'], est['memory'])}: lower [permeability] stokes_resolution"
                             f"{fix}{ranks}")


def stage_row(snap: Snapshot, settings, stokes: bool, log=print, measured: dict | None = None):
    """Permeability of one stage: network first, then Stokes axis by axis with a cost estimate before each."""
    est = {}
    dom = None
    if stokes:
        dom = _stage_domain(snap, settings)
        if dom["window"] is not None:
            log(f"stage {snap.stage} stokes: window of {dom['n_grains']} grains, "
                f"{' x '.join(f'{e * 1e3:.3g}' for e in dom['hi'] - dom['lo'])} mm at the sample centre "
                f"({settings.side_bc} faces; [permeability] stokes_window_grains)")

    def before(axis):
        ranks = _ranks(snap, settings)
        est.update(stokes_estimate(snap, settings.stokes_resolution, measured,
                                   None if dom is None else (dom["lo"], dom["hi"]), settings.stokes_levels, ranks))
        fits = checks.fit_text(est["n"], est["memory"])
        on = f", {ranks} MPI ranks" if ranks > 1 else ""
        log(f"stage {snap.stage} stokes {AXES[axis]}: ~{est['n']:.2g} unknowns, ~{est['memory'] / 1e9:.2g} GB, "
            f"~{est['time']:.2g} s (estimate; resolution {settings.stokes_resolution:g}{on}"
            f"{_level_note(settings)}); " + fits)
        if est["memory"] > checks.machine_memory():
            ranks = ", or more MPI ranks" if checks.ranks_needed(est["n"], checks.machine_memory()) else ""
            raise InputError(f"stage {snap.stage} stokes {AXES[axis]}: {fits}: lower [permeability] "
                             f"stokes_resolution, or give a smaller window ([permeability] stokes_window_grains)"
                             f"{ranks}")

    def after(axis, res, wall, lev):
        if res.percolates and measured is not None and res.n_unknowns and not settings.converge:
            measured.update(n=float(res.n_unknowns), x=est["x"], s=wall)
        err = lev.get("k_error", math.nan)
        note = (f" ± {100 * err:.2g} % (estimated error, {len(lev['resolutions'])} levels at resolution "
                f"{'/'.join(f'{r:.3g}' for r in lev['resolutions'])})" if math.isfinite(err) else "")
        log(f"stage {snap.stage} stokes {AXES[axis]}: k = {res.k:.3e} m²{note} ({res.n_unknowns} unknowns, "
            f"{wall:.1f} s)")

    return stage_permeability(snap, replace(settings, stokes=stokes), before_stokes=before, after_stokes=after)


def run_permeability(cfg: Config, paths: Paths, log=print, progress: Progress | None = None) -> Table:
    """Step 4: network + Stokes permeability of every exported stage not yet in the stage table.

    Rows go to ``results.partial.csv``; once every stage of a finished compaction has its row the
    file becomes ``results.csv``, so a results.csv is always complete. A stage whose grains are
    those of the previous one (after an arrest) gets that stage's permeability, not a new solve.
    """
    begin_step(cfg, paths, "permeability")
    pc = cfg["permeability"]
    settings = stage_settings(cfg)
    files = sorted(paths.snapshots.glob("stage_*.npz"))
    require(files, f"no stage snapshots in {paths.snapshots}: run the compaction step first")
    dim = read_snapshot(files[0]).dim
    stage_of = {f: int(f.stem.split("_")[1]) for f in files}
    if paths.results.exists() and not paths.results_partial.exists():
        table = Table(paths.results, stage_columns(dim))
        if {int(r["stage"]) for r in table.rows} >= set(stage_of.values()):
            return table
        os.replace(paths.results, paths.results_partial)
    table = Table(paths.results_partial, stage_columns(dim))
    done = {int(r["stage"]) for r in table.rows}
    todo = [f for f in files if stage_of[f] not in done]
    if done and todo:
        log(f"resuming permeability at stage {stage_of[todo[0]]} ({len(done)} of {len(files)} stages done)")
    wanted = set(pc["stokes_stages"]) if pc["stokes_stages"] else None
    if settings.stokes:        # every stage's Stokes solve must fit before the first one starts
        check_stokes_fits([s for s in map(read_snapshot, todo) if wanted is None or s.stage in wanted], settings, log)
    bar = progress.child("permeability", len(todo)) if progress else None
    measured: dict = {}
    for f in todo:
        snap = read_snapshot(f)
        meta = {"arrested": int(snap.metadata.get("arrested", 0)),
                "time_nominal_s": float(snap.metadata.get("time_nominal_s", snap.time))}
        prev = [g for g in files if stage_of[g] < snap.stage]
        twin = read_snapshot(prev[-1]) if prev else None
        rows = {int(r["stage"]): r for r in table.rows}
        stokes = settings.stokes and (wanted is None or snap.stage in wanted)
        twin_stokes = twin is not None and settings.stokes and (wanted is None or twin.stage in wanted)
        if twin is not None and _same_grains(twin, snap) and twin.stage in rows and twin_stokes == stokes:
            row = {k: v for k, v in rows[twin.stage].items()
                   if k.startswith(("k_", "stokes_window")) or k in ("hydraulic_factor", "side_bc", "cal_mirror", "flags",
                                                                       "stokes_levels")}
            table.append({**row, "stage": snap.stage, "time_s": snap.time, "porosity": snap.porosity,
                          "strain_axial": snap.metadata.get("strain_axial", math.nan),
                          "strain_vol": snap.metadata.get("strain_vol", math.nan), **meta})
            log(f"stage {snap.stage}: grains unchanged since stage {twin.stage} (arrested at "
                f"t = {fmt_time(snap.time)}): permeability of stage {twin.stage}")
        else:
            sp = stage_row(snap, settings, stokes, log, measured)
            if cfg["output"]["vtk"]:
                for p in write_stage_vtk(sp, paths.vtk, snap.stage):
                    _register(paths.vtk / f"{p.stem.rsplit('_', 1)[0]}.pvd", snap.time, p)
            write_stage_networks(sp, paths.networks, snap.stage)
            table.append({**sp.row, **meta})
            for m in sp.messages:
                log(f"stage {snap.stage}: {m}")
        if bar:
            bar.update()
    if bar:
        bar.close()
    table.rows.sort(key=lambda r: int(r["stage"]))
    table.flush()
    if paths.compaction_done.exists():
        os.replace(paths.results_partial, paths.results)
        record_step(cfg, paths, "permeability", "done")
        table = Table(paths.results, stage_columns(dim))
    return table


def make_plots(cfg: Config, paths: Paths, log=print) -> list[Path]:
    """Step 5: figures from the run log and the stage table; says what it skipped and why (under the
    folder's lock: refused while another command writes the folder)."""
    with folder_lock(paths.root, hint="wait for it to finish", log=log):
        return _plots(cfg, paths, log)


def _plots(cfg: Config, paths: Paths, log=print) -> list[Path]:
    from chemcompact import plots
    from chemcompact.references import kc_grain_diameter

    out = []
    summary = json.loads(paths.compaction_done.read_text()) if paths.compaction_done.exists() else {}
    t_arrest = summary.get("time") if summary.get("stop_reason") == "arrested" else None
    if paths.runlog.exists():
        out += plots.plot_runlog(read_csv(paths.runlog), paths.plots, t_arrest=t_arrest)
    else:
        log(f"plot: skipped porosity/strain plots: no {paths.runlog.name} (the compaction has not started)")
    table = paths.results if paths.results.exists() else paths.results_partial
    if table.exists():
        rows = read_csv(table)
        skipped: list = []
        first = sorted(paths.snapshots.glob("stage_*.npz"))[:1]   # the study's grain size for Kozeny-Carman
        d_kc = kc_grain_diameter(read_snapshot(first[0]).initial_radii, cfg["pack"]["dim"]) if first else None
        out += plots.plot_stages(rows, paths.plots, cfg["pack"]["dim"], t_arrest=t_arrest, skipped=skipped,
                                 grain_diameter=d_kc)
        for why in skipped:
            log(f"plot: skipped {why}")
        if table == paths.results_partial:
            log(f"plot: permeability plots from {table.name}: the study is not finished")
    else:
        log(f"plot: skipped permeability plots: no {paths.results.name} (the permeability step has not run)")
    snaps = [read_snapshot(f) for f in sorted(paths.snapshots.glob("stage_*.npz"))]
    if not snaps:
        log(f"plot: skipped pack plots: no stage snapshots in {paths.snapshots}")
    stress = {}
    for snap in snaps:
        vtu = paths.vtk / f"contacts_{snap.stage:04d}.vtu"
        pairs, sig = np.zeros((0, 2), int), np.zeros(0)
        if vtu.exists():
            import meshio

            m = meshio.read(vtu)
            if m.cells:
                pairs = m.cells[0].data
                sig = m.cell_data.get("sigma_a", [np.zeros(len(pairs))])[0]
        elif snap.metadata.get("arrested") and stress:
            pairs, sig = stress[max(stress)]       # the arrested state: the contacts of the last VTK stage
        stress[snap.stage] = (pairs, sig)
    if snaps and not any(len(p) for p, _ in stress.values()):
        log("plot: pack plots without contact stress: no contacts_NNNN.vtu ([output] vtk = false)")
    vmax = max((float(np.max(s)) for _, s in stress.values() if len(s)), default=None)
    for snap in snaps:
        pairs, sig = stress[snap.stage]
        title = f"stage {snap.stage}, t = {snap.time / SECONDS_PER_YEAR:.3g} years, porosity {snap.porosity:.3f}"
        if snap.metadata.get("arrested"):
            title += " (arrested)"
        out.append(plots.plot_pack_stress(snap.centers, snap.radii, pairs, sig,
                                          paths.plots / f"pack_stress_{snap.stage:04d}.png", snap.lo, snap.hi,
                                          title=title, vmax=vmax))
    return out


def check_stokes_window(cfg: Config, pack) -> None:
    """Refuse, before any DEM work, a Stokes window the pack cannot fill (the permeability step
    checks each stage snapshot again; grains move little between the pack and the stages)."""
    pc = cfg["permeability"]
    if not pc["stokes"] or not (pack.shape == "cylinder" or pc["stokes_window_box"]):
        return
    snap = Snapshot(pack.centers, pack.radii, pack.lo, pack.hi, loading_axis=pack.dim - 1, shape=pack.shape,
                    cylinder_radius=pack.cylinder_radius)
    try:
        stokes_domain(snap, StageSettings(stokes_window_grains=pc["stokes_window_grains"],
                                          stokes_window_box=pc["stokes_window_box"], side_bc=pc["side_bc"]))
    except InputError as exc:
        raise InputError(f"the pack: [permeability] stokes_window_grains = {pc['stokes_window_grains']}: {exc}") from None


def run_study(cfg: Config, out_dir: str | Path, log=print, progress: Progress | None = None,
              restart: bool = False) -> Paths:
    """Run the whole study of ``cfg`` into ``out_dir`` (resumable; see module docstring). ``restart``
    discards an unfinished compaction's checkpoints and what follows from them
    (:func:`chemcompact.folder.discard_compaction`) before it reruns from the last step fully written."""
    paths = Paths(check_out_dir(out_dir))
    check_study(cfg, log)
    with folder_lock(paths.root, log=log):       # one writer for the whole study (chemcompact.lock)
        claim_folder(cfg, paths, log)
        pack = make_pack(cfg, paths, log)
        check_stokes_window(cfg, pack)
        if restart:
            discard_compaction(paths, log)
        finished = study_finished(paths)     # a rerun of a finished study writes nothing
        sim = None if paths.compaction_done.exists() else load_mechanically(cfg, pack, paths, log)
        run_compaction(cfg, sim, paths, log, progress)
        run_permeability(cfg, paths, log, progress)
        if cfg["output"]["plots"] and not (finished and plots_current(paths)):
            make_plots(cfg, paths, log=lambda *a: None)
        if finished:
            log(f"{paths.root}: the study is finished, nothing to do")
    return paths
