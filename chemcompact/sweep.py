"""Sweeps: run many study configs over Dask and merge their stage tables.

Each config runs :func:`chemcompact.pipeline.run_study` in its own folder
(``<out>/<config stem>``), so a sweep is as resumable as a single study. The
merged table (``<out>/sweep.csv``) has one row per stage of every study, with
the study name in the first column.

Every study runs in a Dask worker thread, never the main thread (gmsh is initialised
non-interruptibly for that, porescale/poremesh.py), and one at a time per worker process: for
studies in parallel on one machine, start workers as ``dask worker ADDRESS --nworkers N
--nthreads 1`` (the default LocalCluster does this).
"""

from __future__ import annotations

import threading
from pathlib import Path

from chemcompact.atomic import write_text
from chemcompact.errors import require
from chemcompact.results import read_csv, stage_columns

# One study at a time per worker process: gmsh is one global session per process and Numba's
# parallel kernels must not be entered from two threads at once, so a worker with several
# threads (``dask worker`` starts one per core) runs its studies one after another.
_STUDY_LOCK = threading.Lock()


def _run_one(config_path: str, out_dir: str) -> str:
    """Run one study in a Dask worker (a worker thread, not the main one); return its results.csv."""
    from chemcompact.config import load_config
    from chemcompact.pipeline import run_study

    cfg = load_config(config_path)
    with _STUDY_LOCK:
        return str(run_study(cfg, out_dir, log=lambda *a, **k: None).results)


def run_sweep(configs: list[Path], out: Path, scheduler: str | None = None, n_workers: int = 2,
              threads_per_worker: int = 1, log=print) -> Path:
    """Run every config (a LocalCluster by default, or the Dask scheduler at ``scheduler``)."""
    from distributed import Client, LocalCluster

    from chemcompact.config import load_config

    require(len(configs) > 0, "sweep got no configs: give one or more study TOML files")
    names = [Path(c).stem for c in configs]
    require(len(set(names)) == len(names), "two sweep configs share a file name: give every config a unique name")
    dims = {load_config(c)["pack"]["dim"] for c in configs}  # validates every config before starting
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=threads_per_worker, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    try:
        futures = [client.submit(_run_one, str(Path(c).resolve()), str((out / n).resolve()), key=f"study-{n}", pure=False)
                   for c, n in zip(configs, names)]
        results = client.gather(futures)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    cols = ["study"] + stage_columns(max(dims))
    lines = [",".join(cols)]
    for name, res in zip(names, results):
        for row in read_csv(res):
            lines.append(",".join([name] + [repr(row[c]) if isinstance(row.get(c), float) else str(row.get(c, "nan"))
                                            for c in cols[1:]]))
        log(f"sweep: {name} done")
    table = out / "sweep.csv"
    write_text(table, "\n".join(lines) + "\n")
    return table
