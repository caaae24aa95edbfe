"""Sweeps: run many study configs over Dask and merge their stage tables.

Each config runs :func:`chemcompact.pipeline.run_study` in its own folder
(``<out>/<config stem>``), so a sweep is as resumable as a single study. The
merged table (``<out>/sweep.csv``) has one row per stage of every study, with
the study name in the first column. The sweep holds its folder's lock (:mod:`chemcompact.lock`)
throughout, and the process that runs a study holds that study's folder: a second sweep into the
same folder, or a command on one of its studies, is refused at once.

A study already finished (:func:`chemcompact.folder.study_finished`) is not sent to a worker: it
is checked in this process against its config (under its lock, as ``chemcompact run`` checks it),
which writes nothing (figures older than their tables aside) and says in one line that it is
finished; only the unfinished studies run, and ``sweep.csv`` is rewritten only where its content
changes, so a rerun of a finished sweep writes nothing.

One study, or one worker, runs in this process; otherwise every study runs in a Dask worker
thread, not the main thread (gmsh is initialised non-interruptibly for that,
porescale/poremesh/build.py), and one at a time per worker process: for studies in parallel on
one machine, start workers as ``dask worker ADDRESS --nworkers N --nthreads 1`` (the default
LocalCluster does this).
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

import numba

from chemcompact_core.atomic import write_text
from chemcompact_core.errors import StudyError, require
from chemcompact.config import load_config, validate
from chemcompact.folder import Paths, study_finished
from chemcompact.lock import folder_lock
from chemcompact.pipeline import run_study
from chemcompact.results import read_csv, stage_columns

__all__ = ["run_studies", "run_study_job", "run_sweep"]

# One study at a time per worker process: gmsh is one global session per process and Numba's
# parallel kernels must not be entered from two threads at once, so a worker with several
# threads (``dask worker`` starts one per core) runs its studies one after another.
_STUDY_LOCK = threading.Lock()


def run_sweep(configs: list[Path], out: Path, scheduler: str | None = None, n_workers: int = 2,
              log=print) -> Path:
    """Run every study config file (:func:`run_studies`: a LocalCluster of ``n_workers`` processes, or
    the Dask scheduler at ``scheduler``) into ``<out>/<config stem>``; return the merged ``sweep.csv``.

    Each study keeps its file's own text (comments included) as its config.toml.
    """
    require(len(configs) > 0, "sweep got no configs: give one or more study TOML files")
    configs = [Path(c) for c in configs]
    names = [c.stem for c in configs]
    require(len(set(names)) == len(names), "two sweep configs share a file name: give every config a unique name")
    dims = {load_config(c)["pack"]["dim"] for c in configs}  # validates every config before starting
    out = Path(out)
    with folder_lock(out, log=log):     # one sweep per folder; each study locks its own folder too
        folders = run_studies([(n, c.resolve(), out / n) for n, c in zip(names, configs)], n_workers=n_workers,
                              scheduler=scheduler, log=log)
        cols = ["study"] + stage_columns(max(dims))
        lines = [",".join(cols)]
        for name, folder in zip(names, folders):
            for row in read_csv(folder / "results.csv"):
                lines.append(",".join([name] + [repr(row[c]) if isinstance(row.get(c), float)
                                                else str(row.get(c, "nan")) for c in cols[1:]]))
        table = out / "sweep.csv"
        text = "\n".join(lines) + "\n"
        if not (table.is_file() and table.read_text() == text):    # a finished sweep's rerun writes nothing
            write_text(table, text)
    return table


def _config(raw, name: str):
    """A study config from a raw dict, or from a TOML file (its text kept for config.toml)."""
    return load_config(raw) if isinstance(raw, (str, Path)) else validate(raw, name)


def run_study_job(raw, name: str, out_dir: str, numba_threads: int) -> str:
    """One study (raw config dict or TOML path) into ``out_dir``: the task a Dask worker runs; its log
    goes to ``out_dir/log.txt``. It holds the study folder's lock throughout, recorded as
    ``chemcompact sweep: study NAME`` so that a command refused there names the sweep's study; a
    folder another process holds is refused at once (:class:`chemcompact.lock.FolderInUse`, one line)."""
    numba.set_num_threads(max(1, min(numba_threads, numba.config.NUMBA_NUM_THREADS)))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with _STUDY_LOCK, folder_lock(out, command=f"chemcompact sweep: study {name}",
                                  hint="wait for it or give the sweep another --out"), \
            open(out / "log.txt", "a") as fh:
        run_study(_config(raw, name), out, log=lambda *a, **k: print(*a, file=fh, flush=True))
    return out_dir


def run_studies(jobs: list[tuple[str, dict | Path, Path]], n_workers: int | None = None,
                scheduler: str | None = None, log=print) -> list[Path]:
    """Run study jobs ``(name, config, folder)``; return their folders in the order given.

    ``config`` is a raw config dict, or the path of a study TOML file (whose text, comments included,
    the study keeps as its config.toml).

    One job, or ``n_workers=1``, runs in this process, one job after the other (log to ``log``); more run
    over a LocalCluster of ``n_workers`` processes (default: one per job, at most one per CPU core; numba
    threads split between them), or on the Dask scheduler at ``scheduler``; each worker's log goes to
    ``<folder>/log.txt``. Worker processes are spawned and import the calling script's ``__main__``
    again: a script that calls this must keep its work under ``if __name__ == "__main__":``. Every config is
    validated before anything starts. A job whose folder holds a finished study is checked in this process
    (:func:`chemcompact.pipeline.run_study`: its config against the folder, one line saying it is
    finished, nothing written) and sent to no worker. A failed job does not stop the others: all finish
    first, then the first failure is raised with its job name (the folders are resumable, so a rerun
    redoes only it).
    """
    require(len(jobs) > 0, "run_studies got no jobs: give one or more (name, config, folder)")
    names = [name for name, _, _ in jobs]
    require(len(set(names)) == len(names), "two study jobs share a name: give every job a unique name")
    folders = [Path(folder) for _, _, folder in jobs]
    require(len(set(f.resolve() for f in folders)) == len(folders),
            "two study jobs share an output folder: give every job its own folder")
    cfgs = [_config(raw, name) for name, raw, _ in jobs]
    todo = [k for k, folder in enumerate(folders) if not study_finished(Paths(folder))]
    for k in sorted(set(range(len(jobs))) - set(todo)):
        run_study(cfgs[k], folders[k], log=log)   # refuses another config's folder; says it is finished
    if todo:
        _run_unfinished([jobs[k] for k in todo], [cfgs[k] for k in todo], n_workers, scheduler, log)
    return folders


def _run_unfinished(jobs: list, cfgs: list, n_workers: int | None, scheduler: str | None, log) -> None:
    """Run the jobs ``(name, config, folder)`` of :func:`run_studies` not yet finished (``cfgs``: their
    validated configs): in this process, on a LocalCluster or on the scheduler at ``scheduler``."""
    names = [name for name, _, _ in jobs]
    folders = [Path(folder) for _, _, folder in jobs]
    if scheduler is None and len(jobs) == 1:
        log(f"--- {names[0]}")
        run_study(cfgs[0], folders[0], log=log)
        return
    failed = []
    if scheduler is None and n_workers == 1:
        for k, (name, cfg, folder) in enumerate(zip(names, cfgs, folders), 1):
            log(f"--- {name}")
            try:
                run_study(cfg, folder, log=log)
            except Exception as exc:        # the others still run; the first failure is raised below
                failed.append((name, exc))
                log(f"sweep: {name} FAILED ({k}/{len(jobs)}): {exc}")
        _raise_first(failed, len(jobs), "see the log above")
        return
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
        futures = {client.submit(run_study_job, raw, name, str(folder.resolve()), threads,
                                 key=f"study-{i}-{name}", pure=False): name
                   for i, (name, raw, folder) in enumerate(jobs)}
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
    _raise_first(failed, len(jobs), "see its log.txt, or rerun with one worker to run it in this process")


def _raise_first(failed: list, n_jobs: int, where: str) -> None:
    """One line for the first failed study (the folders are resumable: a rerun redoes only the failed)."""
    if failed:
        name, exc = failed[0]
        raise StudyError(f"study {name} failed ({len(failed)} of {n_jobs} failed; {where}; the folders are "
                         f"resumable: rerun to redo only the failed): {type(exc).__name__}: {exc}") from exc
