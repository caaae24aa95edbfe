"""The study pipeline: pack -> mechanical loading -> chemical compaction -> permeability per stage.

Every step is a plain function of plain data, and every step writes its result
atomically into the output folder before the next one starts, so rerunning a
config skips what is finished and a run killed at any moment (SIGKILL
included) resumes from its last file or checkpoint:

==========================  ==================================================
``pack.npz``                the generated pack (:class:`dem.packing.Pack`)
``loaded.npz``              DEM state in equilibrium under the applied stress
``compaction.ckpt.npz``     rolling checkpoint of the chemical run
``runlog.csv``              one row per chemical step
``snapshots/stage_NNNN.npz``  stage snapshots (:mod:`porescale.snapshot`)
``results.csv``             one row per stage: porosity, strains, k per method and axis
``vtk/*.pvd``               ParaView series: particles, contacts, pore flow, network
``plots/*.png``             figures
``compaction.json``         how the chemical run ended (written when it is done)
==========================  ==================================================
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path

import numpy as np

from chemcompact.atomic import write_text
from chemcompact.config import Config
from chemcompact.errors import require
from chemcompact.progress import Progress
from chemcompact.results import RUNLOG_COLUMNS, Table, read_csv, stage_columns
from porescale.snapshot import Snapshot, read_snapshot, write_snapshot


@dataclass
class Paths:
    """File layout of one study's output folder."""

    root: Path

    def __post_init__(self):
        self.root = Path(self.root)

    pack = property(lambda s: s.root / "pack.npz")
    loaded = property(lambda s: s.root / "loaded.npz")
    checkpoint = property(lambda s: s.root / "compaction.ckpt.npz")
    compaction_done = property(lambda s: s.root / "compaction.json")
    runlog = property(lambda s: s.root / "runlog.csv")
    results = property(lambda s: s.root / "results.csv")
    snapshots = property(lambda s: s.root / "snapshots")
    vtk = property(lambda s: s.root / "vtk")
    plots = property(lambda s: s.root / "plots")

    def snapshot(self, stage: int) -> Path:
        return self.snapshots / f"stage_{stage:04d}.npz"


def stage_times(cfg: Config) -> np.ndarray:
    """Export times [s] of the chemical stages 1..n (stage 0 is t = 0, after mechanical loading)."""
    st = cfg["stages"]
    n, t_end = st["n_stages"], st["t_end"]
    if st["spacing"] == "log":
        t_first = min(st["t_first"], t_end)
        return np.geomspace(t_first, t_end, n) if n > 1 else np.array([t_end])
    return np.linspace(t_end / n, t_end, n)


# ----------------------------------------------------------------------------- steps
def make_pack(cfg: Config, paths: Paths, log=print):
    """Step 1: the pack (skipped when ``pack.npz`` exists)."""
    from dem.packing import Pack, pack_from_config

    if paths.pack.exists():
        return Pack.load(paths.pack)
    t0 = time.perf_counter()
    pack = pack_from_config(cfg["pack"])
    pack.save(paths.pack)
    log(f"pack: {pack.n} grains, porosity {pack.porosity:.4f} (target {pack.target_porosity:.4f}) "
        f"in {time.perf_counter() - t0:.1f} s")
    return pack


def material_from_config(cfg: Config, pack):
    from dem.state import Material

    m = cfg["mechanics"]
    kn = m["normal_stiffness"] if m["stiffness"] == "linear" else 0.0
    return Material(E_c=m["contact_modulus"], kn=kn, kappa=m["stiffness_ratio"], friction=m["friction"],
                    local_damping=m["local_damping"], thickness=pack.thickness)


def load_mechanically(cfg: Config, pack, paths: Paths, log=print):
    """Step 2: servo the sample to the applied effective stress and relax (skipped when done)."""
    from dem.simulation import Simulation

    if paths.loaded.exists():
        return Simulation.load(paths.loaded)
    t0 = time.perf_counter()
    sim = pack.to_simulation(material_from_config(cfg, pack), overlaps=cfg["pack"]["initial_overlap"],
                             n_contact_state=_n_state())
    sim.set_loading(cfg["loading"]["mode"], cfg["loading"]["stress"])
    res = sim.relax(tol=cfg["mechanics"]["relax_tol"], on_fail="raise")
    sim.set_strain_reference()
    sim.save(paths.loaded)
    log(f"mechanical loading: {res.steps} steps, unbalanced ratio {res.ratio:.2e}, "
        f"{time.perf_counter() - t0:.1f} s")
    return sim


def _n_state() -> int:
    from dem import compaction

    return compaction.N_STATE


def study_params(cfg: Config):
    """The chemistry parameter set of the study (``quartz`` or a TOML file overriding it)."""
    from dem.params import load_params

    name = cfg["chemistry"]["parameters"]
    return load_params(None if name == "quartz" else name)


def check_study(cfg: Config) -> None:
    """Reject settings the chemical run would refuse (T above melting, ...) before any work starts."""
    from dem.compaction import check_settings

    check_settings(compaction_settings(cfg, stage_times(cfg)), study_params(cfg))


def compaction_settings(cfg: Config, times):
    from dem.compaction import CompactionSettings

    ld = cfg["loading"]
    nu = cfg["numerics"]
    return CompactionSettings(temperature=ld["temperature"], stress=ld["stress"], system=ld["system"],
                              exchange_rate=ld["exchange_rate"], pore_fluid=ld["pore_fluid"], loading=ld["mode"],
                              t_end=cfg["stages"]["t_end"], stage_times=tuple(float(t) for t in times),
                              frac_overlap=nu["chem_frac_overlap"], frac_stress=nu["chem_frac_stress"],
                              relax_tol=nu["chem_relax_tol"], dt_resolve_fraction=nu["chem_resolve_fraction"],
                              transient_fraction=nu["chem_transient_fraction"], growth_mode=nu["growth_mode"],
                              pore_diffusivity=ld["pore_diffusivity"],
                              pore_domain_rebuild_steps=ld["pore_domain_rebuild_steps"])


def snapshot_of(sim, cfg: Config, stage: int, t: float, porosity: float) -> Snapshot:
    """The stage snapshot of the current DEM state (the only thing porescale sees)."""
    lo, hi = sim.box()
    pack_cfg = cfg["pack"]
    strain = sim.strain()
    axis = sim.dim - 1
    return Snapshot(centers=sim.positions.copy(), radii=sim.radii.copy(), lo=lo, hi=hi, loading_axis=axis,
                    time=float(t), stage=int(stage), porosity=float(porosity),
                    shape=pack_cfg["shape"] if sim.dim == 3 else "box",
                    cylinder_radius=float(pack_cfg["cylinder_radius"]) if pack_cfg["shape"] == "cylinder" else 0.0,
                    thickness=float(pack_cfg["thickness"]),
                    hydraulic_factor=cfg["permeability"]["hydraulic_factor"] if sim.dim == 2 else 1.0,
                    metadata={"strain_axial": float(strain[axis]), "strain_vol": float(np.sum(strain)),
                              "stress_Pa": cfg["loading"]["stress"],
                              "temperature_K": cfg["loading"]["temperature"]})


def export_stage(sim, chem, cfg: Config, paths: Paths, stage: int, t: float) -> Path:
    """Write the stage snapshot and the particle/contact VTK files of this stage."""
    from dem import vtk as dvtk

    porosity = float(getattr(chem, "porosity", math.nan))
    snap = snapshot_of(sim, cfg, stage, t, porosity)
    write_snapshot(paths.snapshot(stage), snap)
    if cfg["output"]["vtk"]:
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


def _unchanged_since(paths: Paths, stage: int, sim) -> bool:
    """True when the latest earlier stage snapshot holds exactly the current grains."""
    earlier = [k for k in range(stage - 1, -1, -1) if paths.snapshot(k).exists()]
    if not earlier:
        return False
    snap = read_snapshot(paths.snapshot(earlier[0]))
    return np.array_equal(snap.centers, sim.positions) and np.array_equal(snap.radii, sim.radii)


def _register(pvd: Path, t: float, file: Path, part: int = 0) -> None:
    """Add ``file`` to a .pvd series once (re-exports after a resume replace the entry)."""
    from dem.vtk import PVDSeries

    series = PVDSeries(pvd, resume=True)
    series.entries = [e for e in series.entries if Path(e[2]).name != Path(file).name]
    series.add(t, file, part)


def run_compaction(cfg: Config, sim, paths: Paths, log=print, progress: Progress | None = None):
    """Step 3: the chemical run with stage exports; resumes from its checkpoint."""
    from dem.compaction import compact

    if paths.compaction_done.exists():
        return json.loads(paths.compaction_done.read_text())
    params = study_params(cfg)
    settings = compaction_settings(cfg, stage_times(cfg))
    runlog = Table(paths.runlog, RUNLOG_COLUMNS)

    def on_stage(stage, t, sim_, chem):
        if _unchanged_since(paths, stage, sim_):
            return  # after an arrest every later stage repeats the arrested state: export it once
        export_stage(sim_, chem, cfg, paths, stage, t)
        log(f"stage {stage}: t = {t:.3e} s, porosity {getattr(chem, 'porosity', math.nan):.4f}")

    t0 = time.perf_counter()
    report = None
    if progress is not None:
        t_end, t_ref = settings.t_end, cfg["stages"]["t_first"]

        def report(info):  # simulated time on a log scale: seconds to millennia in one bar
            frac = math.log1p(info["time"] / t_ref) / math.log1p(t_end / t_ref)
            progress.set(frac * progress.total, f"t={info['time']:.2e}s phi={info['porosity']:.4f}")

    result = compact(sim, params, settings, runlog=runlog, on_stage=on_stage, checkpoint=paths.checkpoint,
                     checkpoint_every=cfg["stages"]["checkpoint_every"], progress=report)
    summary = asdict(result) if is_dataclass(result) else dict(result)
    summary = {k: v for k, v in summary.items() if isinstance(v, (int, float, str, bool))}
    summary["wall_time_s"] = time.perf_counter() - t0
    write_text(paths.compaction_done, json.dumps(summary, indent=1))
    log(f"compaction: stopped by {summary.get('stop_reason')} after {summary.get('n_chem_steps')} chemical steps")
    return summary


def run_permeability(cfg: Config, paths: Paths, log=print, progress: Progress | None = None) -> Table:
    """Step 4: network + Stokes permeability of every exported stage not yet in ``results.csv``."""
    from porescale.stage import StageSettings, stage_permeability, write_stage_vtk

    pc = cfg["permeability"]
    settings = StageSettings(network=pc["network"], stokes=pc["stokes"], stokes_resolution=pc["stokes_resolution"],
                             converge=pc["converge"], mu=pc["viscosity"])
    files = sorted(paths.snapshots.glob("stage_*.npz"))
    require(files, f"no stage snapshots in {paths.snapshots}: run the compaction step first")
    dim = read_snapshot(files[0]).dim
    table = Table(paths.results, stage_columns(dim))
    done = {int(r["stage"]) for r in table.rows}
    todo = [f for f in files if int(f.stem.split("_")[1]) not in done]
    bar = progress.child("permeability", len(todo)) if progress else None
    for f in todo:
        snap = read_snapshot(f)
        sp = stage_permeability(snap, settings)
        if cfg["output"]["vtk"]:
            for p in write_stage_vtk(sp, paths.vtk, snap.stage):
                _register(paths.vtk / f"{p.stem.rsplit('_', 1)[0]}.pvd", snap.time, p)
        table.append(sp.row)
        for m in sp.messages:
            log(f"stage {snap.stage}: {m}")
        if bar:
            bar.update()
    if todo:
        table.rows.sort(key=lambda r: int(r["stage"]))
        table.flush()
    return table


def make_plots(cfg: Config, paths: Paths) -> list[Path]:
    """Step 5: figures from the run log and the stage table."""
    from chemcompact import plots

    out = []
    if paths.runlog.exists():
        out += plots.plot_runlog(read_csv(paths.runlog), paths.plots)
    if paths.results.exists():
        out += plots.plot_stages(read_csv(paths.results), paths.plots, cfg["pack"]["dim"])
    for f in sorted(paths.snapshots.glob("stage_*.npz")):
        snap = read_snapshot(f)
        vtu = paths.vtk / f"contacts_{snap.stage:04d}.vtu"
        pairs, sig = np.zeros((0, 2), int), np.zeros(0)
        if vtu.exists():
            import meshio

            m = meshio.read(vtu)
            if m.cells:
                pairs = m.cells[0].data
                sig = m.cell_data.get("sigma_a", [np.zeros(len(pairs))])[0]
        out.append(plots.plot_pack_stress(snap.centers, snap.radii, pairs, sig,
                                          paths.plots / f"pack_stress_{snap.stage:04d}.png", snap.lo, snap.hi,
                                          title=f"stage {snap.stage}, t = {snap.time:.3g} s, porosity {snap.porosity:.3f}"))
    return out


def keep_config(cfg: Config, paths: Paths) -> None:
    """Store the config beside its results; refuse to mix two different studies in one folder."""
    from chemcompact.config import validate
    import tomllib

    target = paths.root / "config.toml"
    if target.exists():
        old = validate(tomllib.loads(target.read_text()), str(target))
        require(old.sections == cfg.sections,
                f"{paths.root} holds results of a different config: give another --out or delete the folder")
    elif cfg.text:
        write_text(target, cfg.text)


def run_study(cfg: Config, out_dir: str | Path, log=print, progress: Progress | None = None) -> Paths:
    """Run the whole study of ``cfg`` into ``out_dir`` (resumable; see module docstring)."""
    paths = Paths(out_dir)
    paths.root.mkdir(parents=True, exist_ok=True)
    check_study(cfg)
    keep_config(cfg, paths)
    pack = make_pack(cfg, paths, log)
    sim = None if paths.compaction_done.exists() else load_mechanically(cfg, pack, paths, log)
    run_compaction(cfg, sim, paths, log, progress)
    run_permeability(cfg, paths, log, progress)
    if cfg["output"]["plots"]:
        make_plots(cfg, paths)
    return paths
