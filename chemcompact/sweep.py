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


def _run_study_job(raw: dict, name: str, out_dir: str, numba_threads: int) -> str:
    """One study from a raw config dict into ``out_dir`` (a Dask task); its log goes to ``out_dir/log.txt``."""
    import numba

    from chemcompact.config import validate
    from chemcompact.pipeline import run_study

    numba.set_num_threads(max(1, min(numba_threads, numba.config.NUMBA_NUM_THREADS)))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with _STUDY_LOCK, open(out / "log.txt", "a") as fh:
        run_study(validate(raw, name), out, log=lambda *a, **k: print(*a, file=fh, flush=True))
    return out_dir


def run_studies(jobs: list[tuple[str, dict, Path]], n_workers: int | None = None, scheduler: str | None = None,
                log=print) -> list[Path]:
    """Run study jobs ``(name, raw config dict, folder)``; return their folders in the order given.

    One job, or ``n_workers=1``, runs in this process, one job after the other (log to ``log``); more run
    over a LocalCluster of ``n_workers`` processes (default: one per job, at most one per CPU core; numba
    threads split between them), or on the Dask scheduler at ``scheduler``; each worker's log goes to
    ``<folder>/log.txt``. Worker processes are spawned and import the calling script's ``__main__``
    again: a script that calls this must keep its work under ``if __name__ == "__main__":``. Every config is
    validated before anything starts. A failed job does not stop the others: all finish first, then the
    first failure is raised with its job name (the folders are resumable, so a rerun redoes only it).
    """
    import os

    from chemcompact.config import validate
    from chemcompact.pipeline import run_study

    require(len(jobs) > 0, "run_studies got no jobs: give one or more (name, config, folder)")
    names = [name for name, _, _ in jobs]
    require(len(set(names)) == len(names), "two study jobs share a name: give every job a unique name")
    folders = [Path(folder) for _, _, folder in jobs]
    require(len(set(f.resolve() for f in folders)) == len(folders),
            "two study jobs share an output folder: give every job its own folder")
    cfgs = [validate(raw, name) for name, raw, _ in jobs]
    if scheduler is None and (len(jobs) == 1 or n_workers == 1):
        for (name, _, _), cfg, folder in zip(jobs, cfgs, folders):
            log(f"--- {name}")
            run_study(cfg, folder, log=log)
        return folders
    from distributed import Client, LocalCluster, as_completed

    cores = os.cpu_count() or 1
    n_workers = max(1, min(n_workers or len(jobs), len(jobs), cores) if scheduler is None else 1)
    threads = max(1, cores // n_workers)
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
        log(f"sweep: {len(jobs)} studies on {n_workers} local worker processes ({threads} numba threads each)")
    try:
        futures = {client.submit(_run_study_job, raw, name, str(folder.resolve()), threads,
                                 key=f"study-{i}-{name}", pure=False): name
                   for i, (name, raw, folder) in enumerate(jobs)}
        failed = []
        for k, fut in enumerate(as_completed(futures), 1):
            if fut.status == "error":
                failed.append((futures[fut], fut.exception()))
                log(f"sweep: {futures[fut]} FAILED ({k}/{len(jobs)}): {fut.exception()}")
            else:
                log(f"sweep: {futures[fut]} done ({k}/{len(jobs)})")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    if failed:
        name, exc = failed[0]
        raise RuntimeError(f"study {name} failed ({len(failed)} of {len(jobs)} failed; see its log.txt; the folders are "
                           f"resumable: rerun, or with one worker to run in this process): "
                           f"{type(exc).__name__}: {exc}") from exc
    return folders
