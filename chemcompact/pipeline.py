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
``results.partial.csv``     stage rows while the study runs (renamed when every stage is done)
``results.csv``             one row per stage: time, arrested flag, porosity, strains, k per method
                            and axis (only written once the whole study is done)
``vtk/*.pvd``               ParaView series: particles, contacts, pore flow, network
``networks/*.npz``          each stage's percolating networks in OpenPNM's names (:mod:`porescale.openpnm_io`)
``plots/*.png``             figures
``compaction.json``         how the chemical run ended (written when it is done)
``config.toml``             the config as given (the latest one every step here agrees with)
``resolved_config.toml``    every key the study used, defaults filled in, with version and lock
``provenance.json``         per step: the hash and the resolved config keys it was made from
==========================  ==================================================

Provenance: each step (``pack``, ``load``, ``compact``, ``permeability``) records the hash of
the resolved config keys it reads (:data:`chemcompact.config.STEP_INPUTS`) before it writes
anything; a folder whose recorded steps disagree with the config is refused with one line, so a
folder never mixes two studies, and a folder that finished no step never blocks.
"""

from __future__ import annotations

import json
import math
import os
import time
import warnings
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path

import numpy as np

from chemcompact_core.atomic import write_text
from chemcompact.config import SECONDS_PER_YEAR, STEPS, Config, dump_toml
from chemcompact_core.errors import ImplausibleValueWarning, InputError, require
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
    results_partial = property(lambda s: s.root / "results.partial.csv")
    provenance = property(lambda s: s.root / "provenance.json")
    config = property(lambda s: s.root / "config.toml")
    resolved_config = property(lambda s: s.root / "resolved_config.toml")
    snapshots = property(lambda s: s.root / "snapshots")
    vtk = property(lambda s: s.root / "vtk")
    networks = property(lambda s: s.root / "networks")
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


# ----------------------------------------------------------------------------- provenance
STEP_FILES = {"pack": ("pack.npz",), "load": ("loaded.npz",),
              "compact": ("compaction.ckpt.npz", "compaction.json", "runlog.csv", "snapshots"),
              "permeability": ("results.partial.csv", "results.csv")}


def step_artefacts(paths: Paths, step: str) -> list[str]:
    """Names of the files of ``step`` present in the folder (a non-empty ``snapshots/`` counts)."""
    out = []
    for name in STEP_FILES[step]:
        f = paths.root / name
        if f.is_dir():
            if any(f.glob("stage_*.npz")):
                out.append(name + "/")
        elif f.exists():
            out.append(name)
    return out


def check_out_dir(out: str | Path) -> Path:
    """The output folder, checked before any work: not a file, and creatable."""
    root = Path(out)
    require(not root.exists() or root.is_dir(), f"--out {root} is an existing file, not a folder: give a folder path")
    for parent in root.parents:
        require(not parent.exists() or parent.is_dir(),
                f"--out {root}: {parent} is a file, not a folder: give a folder path")
        if parent.exists():
            break
    return root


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
    from importlib import metadata

    import chemcompact

    out = {"chemcompact": chemcompact.__version__}
    for pkg in ("numpy", "numba", "scipy", "gmsh", "scikit-fem", "meshio"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "absent"
    return out


def read_provenance(paths: Paths) -> dict:
    if not paths.provenance.exists():
        return {"steps": {}}
    try:
        d = json.loads(paths.provenance.read_text())
    except ValueError:
        raise InputError(f"{paths.provenance} is not valid JSON: delete the folder or give another --out") from None
    d.setdefault("steps", {})
    return d


def _legacy_records(paths: Paths) -> dict:
    """Step records of a folder written before provenance.json existed, from its config.toml."""
    from chemcompact.config import load_config

    if not paths.config.exists():
        return {}
    try:
        old = load_config(paths.config)
    except InputError:
        return {}
    return {step: {"hash": old.step_hash(step), "inputs": old.step_inputs(step)} for step in STEPS}


def _difference(old: dict, new: dict) -> str:
    """The first resolved key that differs between two ``step_inputs``, as text."""
    from chemcompact.config import _toml_value

    for sec in list(new) + [x for x in old if x not in new]:        # schema order: options before their keys
        a, b = old.get(sec, {}), new.get(sec, {})
        for k in list(b) + [x for x in a if x not in b]:
            if a.get(k, "(unset)") != b.get(k, "(unset)"):
                fmt = lambda v: v if v == "(unset)" else _toml_value(v)
                return f"[{sec}] {k} = {fmt(a.get(k, '(unset)'))} there, {fmt(b.get(k, '(unset)'))} here"
    return "same keys, other version of the code"


def check_step(cfg: Config, paths: Paths, step: str, prov: dict | None = None) -> None:
    """Refuse (one line) when ``step``'s files in the folder were made from other config keys."""
    files = step_artefacts(paths, step)
    if not files:
        return
    prov = read_provenance(paths) if prov is None else prov
    rec = prov["steps"].get(step) or _legacy_records(paths).get(step)
    require(rec is not None, f"{paths.root} holds results ({', '.join(files)}) without a provenance record: "
            "give another --out or delete the folder")
    if rec["hash"] != cfg.step_hash(step):
        raise InputError(f"{paths.root} holds results of a different config ({step}: {', '.join(files)}; "
                         f"{_difference(rec.get('inputs', {}), cfg.step_inputs(step))}): "
                         "give another --out or delete the folder")


def claim_folder(cfg: Config, paths: Paths, log=print) -> None:
    """Check every step the folder holds against ``cfg``; then store config.toml, resolved_config.toml."""
    check_out_dir(paths.root)
    paths.root.mkdir(parents=True, exist_ok=True)
    prov = read_provenance(paths)
    for step in STEPS:
        check_step(cfg, paths, step, prov)
    if cfg.text and (not paths.config.exists() or paths.config.read_text() != cfg.text):
        write_text(paths.config, cfg.text)
    text = resolved_config_text(cfg)
    if not paths.resolved_config.exists() or paths.resolved_config.read_text() != text:
        write_text(paths.resolved_config, text)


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
    """Store in provenance.json that ``step`` was ``state`` ("started" / "done") with ``cfg``'s keys."""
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
    check_step(cfg, paths, step)
    paths.root.mkdir(parents=True, exist_ok=True)
    record_step(cfg, paths, step, "started")


# ----------------------------------------------------------------------------- steps
def make_pack(cfg: Config, paths: Paths, log=print):
    """Step 1: the pack (skipped when ``pack.npz`` exists)."""
    from dem.packing import Pack, pack_from_config

    begin_step(cfg, paths, "pack")
    if paths.pack.exists():
        return Pack.load(paths.pack)
    t0 = time.perf_counter()
    try:
        pack = pack_from_config(cfg["pack"], max_overlap=cfg["pack"]["max_overlap"])
    except InputError as exc:   # the generator's hint names its argument; name the config keys
        msg = str(exc).replace("raise the porosity or max_overlap", "raise [pack] porosity or [pack] max_overlap")
        raise InputError(msg.replace("max_overlap=", "[pack] max_overlap = ")) from None
    pack.save(paths.pack)
    record_step(cfg, paths, "pack", "done")
    log(f"pack: {pack.n} grains, {describe_distribution(cfg)}, porosity {pack.porosity:.4f} "
        f"(target {pack.target_porosity:.4f}) in {time.perf_counter() - t0:.1f} s")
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


def material_from_config(cfg: Config, pack):
    from dem.state import Material

    m = cfg["mechanics"]
    kn = m["normal_stiffness"] if m["stiffness"] == "linear" else 0.0
    mat = Material(E_c=m["contact_modulus"], kn=kn, kappa=m["stiffness_ratio"], friction=m["friction"],
                   local_damping=m["local_damping"], thickness=pack.thickness)
    if m["cementation"]:
        from dem.cementation import cement_material

        mat = cement_material(mat, pack.radii, cfg["pack"]["dim"], m["cement_tensile_strength"],
                              m["cement_shear_strength"])
    return mat


def load_mechanically(cfg: Config, pack, paths: Paths, log=print):
    """Step 2: servo the sample to the applied effective stress and relax (skipped when done)."""
    from dem.simulation import Simulation

    begin_step(cfg, paths, "load")
    if paths.loaded.exists():
        return Simulation.load(paths.loaded)
    t0 = time.perf_counter()
    sim = pack.to_simulation(material_from_config(cfg, pack), overlaps=cfg["pack"]["initial_overlap"],
                             n_contact_state=_n_state())
    sim.set_loading(cfg["loading"]["mode"], cfg["loading"]["stress"])
    res = sim.relax(tol=cfg["mechanics"]["relax_tol"], on_fail="raise")
    sim.set_strain_reference()
    sim.save(paths.loaded)
    record_step(cfg, paths, "load", "done")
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
    """The chemical run's settings of a study (SI). The config's keys carry their units, so the
    library's "meant in other units?" warning (e.g. t_end below a day) is not raised here."""
    from dem.compaction import CompactionSettings

    ld = cfg["loading"]
    nu = cfg["numerics"]
    ch = cfg["chemistry"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ImplausibleValueWarning)
        return CompactionSettings(temperature=ld["temperature"], stress=ld["stress"], system=ld["system"],
                                  exchange_rate=ld["exchange_rate"], pore_fluid=ld["pore_fluid"], loading=ld["mode"],
                                  t_end=cfg["stages"]["t_end"], stage_times=tuple(float(t) for t in times),
                                  frac_overlap=nu["chem_frac_overlap"], frac_stress=nu["chem_frac_stress"],
                                  relax_tol=nu["chem_relax_tol"], dt_resolve_fraction=nu["chem_resolve_fraction"],
                                  transient_fraction=nu["chem_transient_fraction"], growth_mode=nu["growth_mode"],
                                  pore_diffusivity=ld["pore_diffusivity"],
                                  pore_domain_rebuild_steps=ld["pore_domain_rebuild_steps"],
                                  cementation=cfg["mechanics"]["cementation"],
                                  cement_fraction=cfg["mechanics"]["cement_fraction"],
                                  load_by=ld["load_by"], fixed_dt=nu["chem_fixed_dt"],
                                  contact_area=ch["contact_area"], eq9_force_length=ch["eq9_force_length"])


def snapshot_of(sim, cfg: Config, stage: int, t: float, porosity: float, metadata: dict | None = None) -> Snapshot:
    """The stage snapshot of the current DEM state (the only thing porescale sees)."""
    return Snapshot.from_simulation(sim, stage=stage, time=t, porosity=porosity,
                                    hydraulic_factor=cfg["permeability"]["hydraulic_factor"] if sim.dim == 2 else 1.0,
                                    metadata={"stress_Pa": cfg["loading"]["stress"],
                                              "temperature_K": cfg["loading"]["temperature"], **(metadata or {})})


def export_stage(sim, chem, cfg: Config, paths: Paths, stage: int, t: float, metadata: dict | None = None,
                 vtk: bool = True) -> Path:
    """Write the stage snapshot and (``vtk``) the particle/contact VTK files of this stage."""
    from dem import vtk as dvtk

    porosity = float(getattr(chem, "porosity", math.nan))
    snap = snapshot_of(sim, cfg, stage, t, porosity, metadata)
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
    from dem.vtk import PVDSeries

    series = PVDSeries(pvd, resume=True)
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
    from dem.compaction import compact, resume_simulation

    begin_step(cfg, paths, "compact")
    if paths.compaction_done.exists():
        return json.loads(paths.compaction_done.read_text())
    params = study_params(cfg)
    times = stage_times(cfg)
    settings = compaction_settings(cfg, times)
    runlog = Table(paths.runlog, RUNLOG_COLUMNS)
    if paths.checkpoint.exists():
        st = resume_simulation(paths.checkpoint)[1]
        log(f"resuming from step {st['step']} (t = {fmt_time(st['time'])}) of {paths.checkpoint.name}")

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

    result = compact(sim, params, settings, runlog=runlog, on_stage=on_stage, checkpoint=paths.checkpoint,
                     checkpoint_every=cfg["stages"]["checkpoint_every"], progress=report)
    if progress is not None:
        progress.close()
    summary = asdict(result) if is_dataclass(result) else dict(result)
    summary = {k: v for k, v in summary.items() if isinstance(v, (int, float, str, bool))}
    summary["wall_time_s"] = time.perf_counter() - t0
    write_text(paths.compaction_done, json.dumps(summary, indent=1))
    record_step(cfg, paths, "compact", "done")
    log(f"compaction: stopped by {summary.get('stop_reason')} at t = {fmt_time(summary.get('time', math.nan))} "
        f"after {summary.get('n_chem_steps')} chemical steps")
    return summary


# Stokes cost model for the one-line estimate before each solve (measured here on a loaded 2-core machine;
# after each solve of a run its measured unknowns and seconds per unknown replace the constants):
# unknowns ~ C * (box volume / r_med^dim) * resolution^p. Not proportional to the pore volume: a denser
# stage has narrower channels, which the mesh refines (demo, 300 disks at resolution 2.5: 76 k unknowns
# at porosity 0.196, 102 k at 0.139). 2-D: 60-150 disks at resolution 2-4 (C 11.7-13.2, p from 2 -> 4);
# 3-D: 30 spheres at resolution 1 and 1.5 (C 473-475: the 3-D mesh is set by the grain surfaces and
# necks more than by the resolution). Memory per unknown from the README's Stokes benchmarks
# (762 MB / 0.21 M unknowns in 2-D, 2.7 GB / 0.65 M in 3-D).
STOKES_COST = {2: dict(C=12.4, p=1.6, bytes=3.6e3, s=7.5e-5), 3: dict(C=474.0, p=0.52, bytes=4.2e3, s=3.5e-4)}


def stokes_estimate(snap: Snapshot, resolution: float, measured: dict | None = None, box=None) -> dict:
    """Expected unknowns, memory [bytes] and wall time [s] of one Stokes solve of ``snap``
    (of the window ``box = (lo, hi)`` when given)."""
    c = dict(STOKES_COST[snap.dim])
    r_med = float(np.median(snap.hydraulic_radii))
    lo, hi = (snap.lo, snap.hi) if box is None else box
    x = float(np.prod(np.asarray(hi) - np.asarray(lo))) / r_med ** snap.dim * resolution ** c["p"]
    n = c["C"] * x
    if measured and measured.get("x"):
        n = measured["n"] / measured["x"] * x
    s_per = measured["s"] / measured["n"] if measured and measured.get("n") else c["s"]
    return dict(n=n, x=x, memory=n * c["bytes"], time=n * s_per)


def stage_row(snap: Snapshot, settings, stokes: bool, log=print, measured: dict | None = None):
    """Permeability of one stage: network first, then Stokes axis by axis with a cost estimate before each."""
    import dataclasses

    from porescale.stage import AXES, stage_permeability, stokes_domain

    est = {}
    dom = None
    if stokes:
        try:
            dom = stokes_domain(snap, settings)
        except InputError as exc:
            raise InputError(f"stage {snap.stage}: [permeability] stokes_window_grains = "
                             f"{settings.stokes_window_grains}: {exc}") from None
        if dom["window"] is not None:
            log(f"stage {snap.stage} stokes: window of {dom['n_grains']} grains, "
                f"{' x '.join(f'{e * 1e3:.3g}' for e in dom['hi'] - dom['lo'])} mm at the sample centre "
                f"({settings.side_bc} faces; [permeability] stokes_window_grains)")

    def before(axis):
        est.update(stokes_estimate(snap, settings.stokes_resolution, measured,
                                   None if dom is None else (dom["lo"], dom["hi"])))
        log(f"stage {snap.stage} stokes {AXES[axis]}: ~{est['n']:.2g} unknowns, ~{est['memory'] / 1e9:.2g} GB, "
            f"~{est['time']:.2g} s (estimate; resolution {settings.stokes_resolution:g})"
            + (" x up to 5 levels (converge)" if settings.converge else ""))

    def after(axis, res, wall):
        if res.percolates and measured is not None and res.n_unknowns and not settings.converge:
            measured.update(n=float(res.n_unknowns), x=est["x"], s=wall)
        log(f"stage {snap.stage} stokes {AXES[axis]}: k = {res.k:.3e} m² ({res.n_unknowns} unknowns, {wall:.1f} s)")

    return stage_permeability(snap, dataclasses.replace(settings, stokes=stokes), before_stokes=before,
                              after_stokes=after)


def run_permeability(cfg: Config, paths: Paths, log=print, progress: Progress | None = None) -> Table:
    """Step 4: network + Stokes permeability of every exported stage not yet in the stage table.

    Rows go to ``results.partial.csv``; once every stage of a finished compaction has its row the
    file becomes ``results.csv``, so a results.csv is always complete. A stage whose grains are
    those of the previous one (after an arrest) gets that stage's permeability, not a new solve.
    """
    from porescale.stage import StageSettings, write_stage_networks, write_stage_vtk

    begin_step(cfg, paths, "permeability")
    pc = cfg["permeability"]
    settings = StageSettings(network=pc["network"], stokes=pc["stokes"], stokes_resolution=pc["stokes_resolution"],
                             converge=pc["converge"], mu=pc["viscosity"], side_bc=pc["side_bc"],
                             stokes_solver=pc.get("stokes_solver", "builtin"))
    if settings.stokes:
        settings.stokes_window_grains = pc["stokes_window_grains"]
        settings.stokes_window_box = pc["stokes_window_box"]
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
                   if k.startswith(("k_", "stokes_window")) or k in ("hydraulic_factor", "side_bc", "cal_mirror")}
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
    """Step 5: figures from the run log and the stage table; says what it skipped and why."""
    from chemcompact import plots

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
        out += plots.plot_stages(rows, paths.plots, cfg["pack"]["dim"], t_arrest=t_arrest, skipped=skipped)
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
    from porescale.stage import StageSettings, stokes_domain

    pc = cfg["permeability"]
    if not pc["stokes"] or not (pack.shape == "cylinder" or pc["stokes_window_box"]):
        return
    snap = Snapshot(pack.centers, pack.radii, pack.lo, pack.hi, loading_axis=pack.dim - 1, shape=pack.shape,
                    cylinder_radius=pack.cylinder_radius)
    try:
        stokes_domain(snap, StageSettings(stokes_window_grains=pc["stokes_window_grains"],
                                          stokes_window_box=pc["stokes_window_box"]))
    except InputError as exc:
        raise InputError(f"the pack: [permeability] stokes_window_grains = {pc['stokes_window_grains']}: {exc}") from None


def run_study(cfg: Config, out_dir: str | Path, log=print, progress: Progress | None = None) -> Paths:
    """Run the whole study of ``cfg`` into ``out_dir`` (resumable; see module docstring)."""
    paths = Paths(check_out_dir(out_dir))
    check_study(cfg)
    claim_folder(cfg, paths, log)
    pack = make_pack(cfg, paths, log)
    check_stokes_window(cfg, pack)
    sim = None if paths.compaction_done.exists() else load_mechanically(cfg, pack, paths, log)
    run_compaction(cfg, sim, paths, log, progress)
    run_permeability(cfg, paths, log, progress)
    if cfg["output"]["plots"]:
        make_plots(cfg, paths, log=lambda *a: None)
    return paths
