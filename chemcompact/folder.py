"""The file layout of a study folder, and the files each study step writes into it.

==========================  ==================================================
``pack.npz``                the generated pack (:class:`dem.packing.Pack`)
``loaded.npz``              DEM state in equilibrium under the applied stress
``compaction.ckpt.npz``     rolling checkpoint of the chemical run (the one before it:
                            ``compaction.ckpt.prev.npz``)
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
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from chemcompact_core.errors import require

__all__ = ["STEP_FILES", "Paths", "check_out_dir", "discard_compaction", "plots_current", "step_artefacts",
           "study_finished"]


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


#: the files (and folders) each study step writes
STEP_FILES = {"pack": ("pack.npz",), "load": ("loaded.npz",),
              "compact": ("compaction.ckpt.npz", "compaction.ckpt.prev.npz", "compaction.json", "runlog.csv", "snapshots"),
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


def study_finished(paths: Paths) -> bool:
    """Whether every step of the study is done: the compaction ended (``compaction.json``) and every
    stage has its row (``results.csv``, no ``results.partial.csv``)."""
    return paths.compaction_done.exists() and paths.results.exists() and not paths.results_partial.exists()


def plots_current(paths: Paths) -> bool:
    """Whether ``plots/`` holds figures none of which is older than the tables they are drawn from
    (``results.csv``, ``runlog.csv``): a rerun of a finished study then draws nothing."""
    pngs = list(paths.plots.glob("*.png")) if paths.plots.is_dir() else []
    tables = [f.stat().st_mtime_ns for f in (paths.results, paths.runlog) if f.exists()]
    return bool(pngs) and min(f.stat().st_mtime_ns for f in pngs) >= max(tables, default=0)


def discard_compaction(paths: Paths, log=print) -> list[str]:
    """``--restart``: remove the files of an unfinished compaction and of the steps made from it (its
    checkpoints, run log, stage snapshots, stage tables), so that the compaction reruns from the last
    step fully written (``loaded.npz``, else the pack, else from scratch), to the results of an
    uninterrupted run. A finished compaction (``compaction.json``) is kept. Says in one line what it
    removed; returns the names."""
    if paths.compaction_done.exists():
        log(f"--restart: the compaction of {paths.root} is finished ({paths.compaction_done.name}): "
            "nothing to restart")
        return []
    gone = []
    for name in STEP_FILES["compact"] + STEP_FILES["permeability"]:
        f = paths.root / name
        if f.is_dir():
            snaps = sorted(f.glob("stage_*.npz"))
            for s in snaps:
                s.unlink()
            if snaps:
                gone.append(f"{len(snaps)} stage snapshot{'s' if len(snaps) > 1 else ''}")
        elif f.exists():
            f.unlink()
            gone.append(name)
    start = next((p.name for p in (paths.loaded, paths.pack) if p.exists()), None)
    whence = f"from {start}" if start else "from scratch"
    log(f"--restart: discarded {', '.join(gone) if gone else 'nothing (no compaction files)'}; "
        f"the compaction restarts {whence}")
    return gone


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


