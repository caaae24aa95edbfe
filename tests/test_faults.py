"""Faults end in one line and keep what was computed: a file system that refuses writes (read-only,
disk full), a rerun of a finished study (writes nothing), a failing VTK write after `permeability`
computed k, and damaged checkpoints (the previous one takes over, to the same results)."""

import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from chemcompact.cli import error_line, main
from chemcompact_core import atomic
from chemcompact_core.errors import DamagedFileError, OutputError
from dem.compaction import previous_checkpoint, read_latest_checkpoint

TINY = """
[pack]
dim = 2
n_grains = 24
porosity = 0.2
seed = 2
[stages]
t_end_years = 0.01
n_stages = 2
t_first_s = 1.0e5
checkpoint_every = 5
[permeability]
stokes = false
[output]
vtk = false
plots = true
"""


def _config(tmp_path, name="tiny"):
    p = tmp_path / f"{name}.toml"
    p.write_text(TINY)
    return p


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("faults")
    assert main(["run", str(_config(tmp)), "--out", str(tmp / "out"), "--quiet"]) == 0
    return tmp / "out"


def _refuse_writes_under(monkeypatch, folder, code):
    """os.replace (the atomic writer's last step) raises OSError(code) for targets under ``folder``:
    what a read-only or full file system does (chmod does not stop root, who runs CI)."""
    real = os.replace

    def replace(src, dst, *a, **k):
        if str(dst).startswith(str(folder)):
            raise OSError(code, os.strerror(code), str(dst))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(atomic.os, "replace", replace)


def _one_error_line(err):
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


@pytest.mark.parametrize("code, words", [(errno.EROFS, "Read-only file system: give a writable --out"),
                                         (errno.ENOSPC, "No space left on device: free disk space or give another --out")])
def test_a_refused_write_is_one_line_naming_the_file_and_rc_2(tmp_path, monkeypatch, capsys, code, words):
    out = tmp_path / "out"
    _refuse_writes_under(monkeypatch, out, code)
    assert main(["pack", str(_config(tmp_path)), "--out", str(out), "--quiet"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert line.startswith(f"error: cannot write {out}/") and line.endswith(words), line


def test_a_refused_write_outside_the_atomic_writer_is_one_line_and_a_bug_keeps_its_traceback():
    exc = OSError(errno.EROFS, "Read-only file system", "plots/porosity.png")
    assert error_line(exc) == "cannot write plots/porosity.png: Read-only file system: give a writable --out"
    assert error_line(OutputError("a/b.csv", OSError(errno.ENOSPC, "No space left on device"))) == \
        "cannot write a/b.csv: No space left on device: free disk space or give another --out"
    assert error_line(OSError(errno.EBADF, "Bad file descriptor")) is None      # not the user's to fix


def test_rerun_of_a_finished_study_writes_nothing(study, tmp_path):
    cfg = _config(tmp_path, "copy")                     # same keys, another path: the header would differ
    def mtimes():  # every file and sub-folder; the folder itself and its lock file change with the lock
        return {p: p.stat().st_mtime_ns for p in study.rglob("*") if p.name != ".chemcompact.lock"}

    before = mtimes()
    assert main(["run", str(cfg), "--out", str(study), "--quiet"]) == 0
    assert mtimes() == before and len(before) > 10


ROOT = Path(__file__).resolve().parents[1]
# run "$@" in a mount namespace of its own where the folder $1 is a read-only bind mount of itself:
# a read-only file system for that folder alone, gone with the process (chmod does not stop root)
READ_ONLY = 'mount --bind "$1" "$1" && mount -o remount,bind,ro "$1" && shift && exec "$@"'


def _on_read_only(folder, *command):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run(["unshare", "-m", "sh", "-c", READ_ONLY, "sh", str(folder), *command], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=120, check=False)


@pytest.fixture
def read_only(tmp_path):
    """Skips where this process may not mount (not root, no user namespaces, no unshare)."""
    probe = tmp_path / "probe"
    probe.mkdir()
    try:
        r = _on_read_only(probe, "sh", "-c", f"! touch {probe}/x 2>/dev/null")
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"cannot make a read-only mount here: {exc}")
    if r.returncode != 0 or (probe / "x").exists():
        pytest.skip(f"cannot make a read-only mount here (unshare -m; mount --bind -o remount,ro): {r.stderr.strip()}")
    return _on_read_only


def _mtimes(folder):
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*")}


def test_rerun_of_a_finished_study_on_a_read_only_folder_is_one_line_and_rc_0(study, tmp_path, read_only):
    before = _mtimes(study)
    r = read_only(study, sys.executable, "-m", "chemcompact.cli", "run", str(_config(tmp_path, "copy")),
                  "--out", str(study))
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip().splitlines() == [f"{study}: the study is finished, nothing to do"], r.stderr
    assert r.stdout.strip() == str(study / "results.csv")
    assert _mtimes(study) == before and any(p.suffix == ".png" for p in before)


def test_an_unfinished_study_on_a_read_only_folder_is_one_line_and_rc_2(study, tmp_path, read_only):
    run = _unfinished_copy(study, tmp_path)
    before = _mtimes(run)
    for command in ("run", "compact"):
        r = read_only(run, sys.executable, "-m", "chemcompact.cli", command, str(run / "config.toml"), "--out",
                      str(run), "--quiet")
        assert r.returncode == 2, r.stderr
        line = _one_error_line(r.stderr)
        assert line.startswith(f"error: cannot write {run}/") and \
            line.endswith("Read-only file system: give a writable --out"), line
    assert _mtimes(run) == before


def test_permeability_prints_k_before_a_failing_vtk_write(study, tmp_path, monkeypatch, capsys):
    vtk = tmp_path / "vtk"
    _refuse_writes_under(monkeypatch, vtk, errno.EROFS)
    snap = study / "snapshots" / "stage_0001.npz"
    assert main(["permeability", str(snap), "--no-stokes", "--vtk", str(vtk), "--quiet"]) == 2
    cap = capsys.readouterr()
    row = json.loads(cap.out)
    assert row["k_cal_x_m2"] > 0 and np.isfinite(row["k_cal_x_m2"])
    line = _one_error_line(cap.err)
    assert line.startswith(f"error: cannot write {vtk}/") and line.endswith("give a writable --vtk folder")


def _truncate(path):
    with open(path, "r+b") as fh:
        fh.truncate(path.stat().st_size // 2)


def _unfinished_copy(study, tmp_path):
    """The finished study as it was before its last checkpoint: compaction.json gone, so `compact`
    resumes from the checkpoints."""
    run = tmp_path / "run"
    shutil.copytree(study, run)
    (run / "compaction.json").unlink()
    return run


def test_damaged_newest_checkpoint_falls_back_to_the_previous_one_to_identical_results(study, tmp_path, capsys):
    run = _unfinished_copy(study, tmp_path)
    ck = run / "compaction.ckpt.npz"
    prev = previous_checkpoint(ck)
    assert prev.name == "compaction.ckpt.prev.npz" and prev.exists()      # the last two are kept
    step_prev = read_latest_checkpoint(prev)[1].step
    assert step_prev < read_latest_checkpoint(ck)[1].step
    _truncate(ck)
    assert main(["compact", str(run / "config.toml"), "--out", str(run)]) == 0
    err = capsys.readouterr().err
    assert f"checkpoint {ck} is damaged: resuming from the previous one, {prev.name}" in err
    assert f"resuming from step {step_prev} " in err
    assert (run / "runlog.csv").read_text() == (study / "runlog.csv").read_text()
    a, b = (json.loads((d / "compaction.json").read_text()) for d in (study, run))
    a.pop("wall_time_s"), b.pop("wall_time_s")
    a.pop("resumed_from_step"), b.pop("resumed_from_step")
    assert a == b
    for f in sorted((study / "snapshots").glob("*.npz")):
        np.testing.assert_array_equal(np.load(f)["centers"], np.load(run / "snapshots" / f.name)["centers"])
    assert read_latest_checkpoint(ck)[3] == ck                   # whole again, the previous one kept


def test_both_checkpoints_damaged_is_one_line_saying_to_delete_them(study, tmp_path, capsys):
    run = _unfinished_copy(study, tmp_path)
    ck = run / "compaction.ckpt.npz"
    _truncate(ck)
    _truncate(previous_checkpoint(ck))
    with pytest.raises(DamagedFileError, match="is damaged|are damaged"):
        read_latest_checkpoint(ck)
    assert main(["compact", str(run / "config.toml"), "--out", str(run), "--quiet"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert line == (f"error: checkpoint {ck} and {previous_checkpoint(ck)} are damaged: delete them to rerun "
                    "the compaction from its start (to the same results), or rerun with --restart")


@pytest.mark.parametrize("command", ["run", "compact"])
def test_restart_discards_damaged_checkpoints_in_one_line_and_reruns_to_identical_results(study, tmp_path, capsys,
                                                                                        command):
    """Both checkpoints truncated (no whole one left): ``--restart`` says in one line what it removes and
    reruns the compaction from loaded.npz; run log, end state and stage snapshots are those of the
    uninterrupted run, bit for bit (the compaction is deterministic), and ``run`` rewrites the same
    results.csv; pack.npz and loaded.npz are kept untouched."""
    run = _unfinished_copy(study, tmp_path)
    ck = run / "compaction.ckpt.npz"
    _truncate(ck)
    _truncate(previous_checkpoint(ck))
    kept = {n: (run / n).stat().st_mtime_ns for n in ("pack.npz", "loaded.npz")}
    assert main([command, str(run / "config.toml"), "--out", str(run), "--restart"]) == 0
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if x.startswith("--restart")]
    assert lines == ["--restart: discarded compaction.ckpt.npz, compaction.ckpt.prev.npz, runlog.csv, "
                     "3 stage snapshots, results.csv; the compaction restarts from loaded.npz"], err
    assert "damaged" not in err and "resuming" not in err
    assert (run / "runlog.csv").read_text() == (study / "runlog.csv").read_text()
    a, b = (json.loads((d / "compaction.json").read_text()) for d in (study, run))
    for d in (a, b):
        d.pop("wall_time_s")
    assert a == b
    names = sorted(f.name for f in (study / "snapshots").glob("*.npz"))
    assert names == sorted(f.name for f in (run / "snapshots").glob("*.npz")) and len(names) == 3
    for name in names:
        x, y = np.load(study / "snapshots" / name), np.load(run / "snapshots" / name)
        for key in ("centers", "radii"):
            np.testing.assert_array_equal(x[key], y[key])
    assert {n: (run / n).stat().st_mtime_ns for n in kept} == kept
    assert read_latest_checkpoint(ck)[3] == ck                   # whole checkpoints again
    if command == "run":
        assert (run / "results.csv").read_text() == (study / "results.csv").read_text()


def test_restart_of_a_finished_compaction_removes_nothing(study, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(study, run)
    before = sorted(p.name for p in run.rglob("*"))
    assert main(["compact", str(run / "config.toml"), "--out", str(run), "--restart"]) == 0
    assert f"--restart: the compaction of {run} is finished (compaction.json): nothing to restart" in \
        capsys.readouterr().err
    assert sorted(p.name for p in run.rglob("*")) == before


def test_plot_of_a_study_on_a_read_only_folder_is_one_line_and_rc_2(study, read_only):
    before = _mtimes(study)
    r = read_only(study, sys.executable, "-m", "chemcompact.cli", "plot", str(study), "--quiet")
    assert r.returncode == 2, r.stderr
    line = _one_error_line(r.stderr)
    assert line.startswith(f"error: cannot write {study}/plots/") and line.endswith(
        f"Read-only file system: the figures go into {study}/plots: plot a writable copy of the study folder"), line
    assert _mtimes(study) == before
