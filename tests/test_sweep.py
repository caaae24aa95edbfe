"""`chemcompact sweep` runs real studies (Stokes on) in Dask worker threads and merges their tables.

Run the way users run it: the CLI in its own process, once against a ``dask scheduler`` and a
``dask worker`` started as separate processes on 127.0.0.1, once through the default
LocalCluster. Dask runs every task outside the main thread, where gmsh can fail
(``signal only works in main thread``). Each study: 40 disks, one stage, coarse Stokes mesh.

Not marked ``trajectory`` (two Dask clusters and four Stokes studies per variant would cost ~1 min
more each): what they assert is plumbing (each merged row is its own study's row) plus one ordering
that tells the two studies apart, the 300 C study losing more porosity than the 150 C one, which no
path can reverse: the dissolution rate constant differs 185-fold (k+ 5.7e-8 against 3.1e-10).
"""

import contextlib
import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from chemcompact.results import read_csv

ROOT = Path(__file__).resolve().parents[1]

CFG = """
[pack]
dim = 2
n_grains = 40
porosity = 0.2
seed = 1
[loading]
stress_MPa = 30.0
temperature_C = {temp}
[stages]
t_end_years = 0.02
n_stages = 1
t_first_s = 1.0e5
[permeability]
stokes = true
stokes_resolution = 1.5
[output]
vtk = false
plots = false
"""

STUDIES = (("cool", 150.0), ("hot", 300.0))


def _env():
    """The test's own checkout first on the path of every process it starts."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


def _configs(tmp_path):
    paths = []
    for name, temp in STUDIES:
        p = tmp_path / f"{name}.toml"
        p.write_text(CFG.format(temp=temp))
        paths.append(str(p))
    return paths


def _sweep(args, timeout=150):
    run = subprocess.run([sys.executable, "-m", "chemcompact.cli", "sweep", *args, "--quiet"], cwd=ROOT,
                         env=_env(), capture_output=True, text=True, timeout=timeout, check=False)
    assert run.returncode == 0, run.stdout + run.stderr


def _check_merged(out):
    """One merged row per stage of each study, the studies' own values, finite Stokes k, and the
    hotter study compacting more over the same time (Arrhenius rates, lower sigma_c)."""
    with open(out / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["study"] for r in rows} == {n for n, _ in STUDIES}
    loss = {}
    for name, _ in STUDIES:
        own = read_csv(out / name / "results.csv")
        mine = [r for r in rows if r["study"] == name]
        assert len(mine) == len(own) == 2  # stage 0 and one compaction stage
        for col in ("porosity", "k_stokes_x_m2", "k_stokes_y_m2", "k_eq28_x_m2"):
            assert [float(r[col]) for r in mine] == [row[col] for row in own]
        for r in mine:
            for col in ("k_stokes_x_m2", "k_stokes_y_m2"):
                k = float(r[col])
                assert math.isfinite(k) and 1e-16 < k < 1e-8, (name, col, k)
        loss[name] = float(mine[0]["porosity"]) - float(mine[-1]["porosity"])
    assert loss["hot"] > loss["cool"] > 0


def _start(cmd, log):
    return subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def _stop(proc):
    """SIGTERM the process group (a nanny and its worker), SIGKILL what is left after 10 s."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


@pytest.fixture
def dask_scheduler(tmp_path):
    """A `dask scheduler` and one `dask worker` (nanny, two threads, as `dask worker` gives on two
    cores), separate processes listening on 127.0.0.1 only; stopped even when the test fails."""
    sched_file = tmp_path / "scheduler.json"
    procs = []
    with contextlib.ExitStack() as stack:
        logs = [stack.enter_context(open(tmp_path / f"{n}.log", "w")) for n in ("scheduler", "worker")]
        stack.callback(lambda: [_stop(p) for p in reversed(procs)])
        procs.append(_start([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                             "--no-dashboard", "--scheduler-file", str(sched_file)], logs[0]))
        deadline = time.monotonic() + 60
        while not sched_file.exists():
            assert procs[0].poll() is None, (tmp_path / "scheduler.log").read_text()
            assert time.monotonic() < deadline, "dask scheduler did not start in 60 s"
            time.sleep(0.2)
        time.sleep(0.2)  # the file is written in one go, but give the writer a moment
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(_start([sys.executable, "-m", "dask", "worker", address, "--host", "127.0.0.1",
                             "--nthreads", "2", "--no-dashboard", "--death-timeout", "30"], logs[1]))
        from distributed import Client
        with Client(address, timeout=30) as client:
            client.wait_for_workers(1, timeout=60)
        yield address


def test_sweep_with_stokes_on_a_separate_scheduler_and_worker(tmp_path, dask_scheduler):
    out = tmp_path / "sweep"
    _sweep([*_configs(tmp_path), "--out", str(out), "--scheduler", dask_scheduler])
    _check_merged(out)


def test_sweep_with_stokes_on_the_default_local_cluster(tmp_path):
    """... and its rerun writes no file: no worker's log.txt, no sweep.csv (times and bytes)."""
    out = tmp_path / "sweep"
    _sweep([*_configs(tmp_path), "--out", str(out), "--workers", "2"])
    _check_merged(out)
    before = _files(out)
    assert {out / n / "log.txt" for n, _ in STUDIES} <= set(before)
    _sweep([*_configs(tmp_path), "--out", str(out), "--workers", "2"])
    assert _files(out) == before


def test_pore_mesh_in_a_worker_thread_keeps_pythons_sigint_handler():
    """gmsh, initialised non-interruptibly, meshes outside the main thread and leaves Python's
    SIGINT handler in place in the main thread (so Ctrl-C raises KeyboardInterrupt there)."""
    from concurrent.futures import ThreadPoolExecutor

    import numpy as np

    from porescale.poremesh import build_pore_mesh

    centers = np.array([[1.0, 1.0], [3.0, 1.2], [1.1, 3.0], [3.0, 3.1]]) * 1e-4
    radii = np.full(4, 0.8e-4)
    lo, hi = np.zeros(2), np.full(2, 4e-4)
    handler = signal.getsignal(signal.SIGINT)
    with ThreadPoolExecutor(1) as pool:  # .result() re-raises a failure here, in the main thread
        in_thread = pool.submit(build_pore_mesh, centers, radii, lo, hi, axis=0, resolution=2.0).result(timeout=60)
    main = build_pore_mesh(centers, radii, lo, hi, axis=0, resolution=2.0)
    assert signal.getsignal(signal.SIGINT) is handler is signal.default_int_handler
    assert in_thread.points.shape == main.points.shape and main.points.shape[1] > 0


def test_sweep_in_process_runs_every_study_and_names_the_failed_one_in_one_line(tmp_path, capsys):
    """--workers 1 runs the studies in this process; a study that fails (a 3-D porosity the packer cannot
    reach, found only when its pack is built) does not stop the other, and the command ends with one
    line naming it (exit status 2). The finished study keeps its file's text, comment included."""
    from chemcompact.cli import main

    no_stokes = CFG.format(temp=300.0).replace("stokes = true", "stokes = false").replace("stokes_resolution = 1.5\n", "")
    good = tmp_path / "good.toml"
    good.write_text("# the user's comment\n" + no_stokes.replace("n_grains = 40", "n_grains = 20"))
    bad = tmp_path / "bad.toml"
    bad.write_text(no_stokes.replace("dim = 2", "dim = 3"))
    out = tmp_path / "sweep"
    assert main(["sweep", str(bad), str(good), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: study bad failed (1 of 2 failed;"), err
    assert "unreachable" in err[0] and "rerun" in err[0], err
    assert len(read_csv(out / "good" / "results.csv")) == 2
    assert (out / "good" / "config.toml").read_text() == good.read_text()


# the task each Dask worker runs (chemcompact.sweep.run_study_job), in a worker thread of its own
# process as Dask runs it; the exception it raises is printed as Dask hands it back (type: message)
WORKER = """
import sys, threading
from chemcompact.sweep import run_study_job
failed = []
def job():
    try:
        run_study_job(sys.argv[1], sys.argv[2], sys.argv[3], 1)
    except Exception as exc:
        failed.append(exc)
t = threading.Thread(target=job)
t.start()
t.join()
if failed:
    print(f"{type(failed[0]).__name__}: {failed[0]}", file=sys.stderr)
    sys.exit(2)
"""

# 24 disks over 1,000 years: minutes of work, so the first worker is still running when the second starts
LONG = CFG.format(temp=300.0).replace("n_grains = 40", "n_grains = 24").replace("t_end_years = 0.02", "t_end_years = 1000.0") \
    .replace("n_stages = 1", "n_stages = 40").replace("stokes = true", "stokes = false").replace("stokes_resolution = 1.5\n", "")


def test_two_sweep_workers_on_one_study_folder_the_second_is_refused_naming_the_first(tmp_path):
    """Two worker processes given the same study folder (two sweeps into one --out): the second is
    refused at once (within its start-up), in one line naming the first worker's pid and study."""
    from chemcompact.lock import LOCK_FILE

    cfg = tmp_path / "long.toml"
    cfg.write_text(LONG)
    out = tmp_path / "sweep" / "long"
    first = subprocess.Popen([sys.executable, "-c", WORKER, str(cfg), "long", str(out)], cwd=ROOT, env=_env(),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        while True:                         # the first worker holds the folder
            assert first.poll() is None, first.stderr.read()
            assert time.monotonic() - t0 < 60, "the first worker did not lock its folder in 60 s"
            try:
                if json.loads((out / LOCK_FILE).read_text())["pid"] == first.pid:
                    break
            except (OSError, ValueError, KeyError):
                pass
            time.sleep(0.05)
        time.sleep(0.5)
        t1 = time.monotonic()
        second = subprocess.run([sys.executable, "-c", WORKER, str(cfg), "long", str(out)], cwd=ROOT, env=_env(),
                                capture_output=True, text=True, timeout=120, check=False)
        assert first.poll() is None, "the first worker ended before the second was refused"
    finally:
        first.kill()
        first.communicate()
    lines = second.stderr.strip().splitlines()
    assert second.returncode == 2 and len(lines) == 1, second.stderr
    assert re.fullmatch(rf"FolderInUse: {re.escape(str(out))} is in use by pid {first.pid} \(chemcompact sweep: "
                        r"study long\) since \d\d:\d\d: wait for it or give the sweep another --out", lines[0]), lines[0]
    assert time.monotonic() - t1 < 60


def _files(folder):
    """Every file under ``folder``: its modification time and bytes."""
    return {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in sorted(folder.rglob("*")) if p.is_file()}


def test_a_sweep_rerun_runs_only_the_unfinished_studies_and_rewrites_sweep_csv_only_when_it_changes(tmp_path, capsys):
    """Two 20-disk studies (no Stokes), in this process. A rerun of the finished sweep writes no file
    (times and bytes), says in one line per study that it is finished, exit status 0; a study made
    unfinished (its results.csv deleted) is the only one that runs: its table comes back byte-identical,
    so sweep.csv keeps its time; a third study added runs alone and sweep.csv gets its rows."""
    from chemcompact.cli import main

    small = CFG.replace("n_grains = 40", "n_grains = 20").replace("stokes = true", "stokes = false") \
        .replace("stokes_resolution = 1.5\n", "")
    cfgs = []
    for name, temp in (("cool", 150.0), ("hot", 300.0), ("warm", 200.0)):
        cfgs.append(tmp_path / f"{name}.toml")
        cfgs[-1].write_text(small.format(temp=temp))
    out = tmp_path / "sweep"
    sweep = lambda *c: main(["sweep", *map(str, c), "--out", str(out), "--workers", "1"])
    assert sweep(*cfgs[:2]) == 0
    capsys.readouterr()
    before = _files(out)
    assert len(before) > 10 and out / "sweep.csv" in before

    assert sweep(*cfgs[:2]) == 0
    cap = capsys.readouterr()
    assert _files(out) == before
    assert cap.err.splitlines() == [f"{out / n}: the study is finished, nothing to do" for n in ("cool", "hot")]
    assert cap.out.strip() == str(out / "sweep.csv")

    (out / "hot" / "results.csv").unlink()
    assert sweep(*cfgs[:2]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[:2] == [f"{out / 'cool'}: the study is finished, nothing to do", "--- hot"], err
    after = _files(out)
    hot = out / "hot"
    assert after[hot / "results.csv"][1] == before[hot / "results.csv"][1]
    assert {p: v for p, v in after.items() if hot not in p.parents} == \
        {p: v for p, v in before.items() if hot not in p.parents}       # sweep.csv included: same content

    assert sweep(*cfgs) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[:3] == [f"{out / n}: the study is finished, nothing to do" for n in ("cool", "hot")] + ["--- warm"]
    rows = read_csv(out / "sweep.csv")
    assert [r["study"] for r in rows] == ["cool", "cool", "hot", "hot", "warm", "warm"]
    assert [r["porosity"] for r in rows[4:]] == [r["porosity"] for r in read_csv(out / "warm" / "results.csv")]
    assert (out / "sweep.csv").read_bytes().startswith(before[out / "sweep.csv"][1])
    kept = {p: v for p, v in _files(out).items() if out / "warm" not in p.parents and p.name != "sweep.csv"}
    assert kept == {p: v for p, v in after.items() if p.name != "sweep.csv"}
