"""One writer per study folder: two real processes on one folder, a lock left by a killed process,
the lock's release, and the commands that take it (chemcompact.lock)."""

import errno
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from chemcompact import lock
from chemcompact.lock import LOCK_FILE, FolderInUse, folder_lock, study_folder_of

ROOT = Path(__file__).resolve().parent.parent

# a study that runs for minutes: the process that wins the folder is still running when the other
# is refused, and is killed then
LONG = """
[pack]
n_grains = 24
porosity = 0.2
seed = {seed}
[loading]
temperature_C = {T}
[stages]
t_end_years = 1000.0
n_stages = 40
t_first_s = 1.0e5
[permeability]
stokes = false
[output]
vtk = false
plots = false
"""

REFUSED = re.compile(r"^error: (.+) is in use by pid (\d+) \((.+)\) since \d\d:\d\d: (.+)$")


def _cli(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "chemcompact.cli", args[0], "-q", *args[1:]],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _config(tmp_path, name, T=300, seed=2):
    p = tmp_path / f"{name}.toml"
    p.write_text(LONG.format(T=T, seed=seed))
    return p


def _holder(folder):
    """A process that holds ``folder``'s lock until its stdin closes."""
    code = ("import sys; from chemcompact.lock import folder_lock\n"
            f"with folder_lock({str(folder)!r}, command='holder --test'):\n"
            "    print('held', flush=True); sys.stdin.read()\n")
    p = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def _race(tmp_path, cfg_a, cfg_b):
    """Start ``run`` of both configs into one folder together; return (winner, loser, loser's stderr, folder)."""
    out = tmp_path / "study"
    a, b = _cli("run", str(cfg_a), "--out", str(out)), _cli("run", str(cfg_b), "--out", str(out))
    procs = {a.pid: a, b.pid: b}
    t0 = time.time()
    while all(p.poll() is None for p in (a, b)):
        assert time.time() - t0 < 300, "neither run was refused"
        time.sleep(0.05)
    loser = a if a.poll() is not None else b
    winner = b if loser is a else a
    err = loser.stderr.read()
    still_running = winner.poll() is None
    t0 = time.time()            # the winner has claimed the folder (config.toml) before it is killed
    while winner.poll() is None and not (out / "provenance.json").exists() and time.time() - t0 < 120:
        time.sleep(0.05)
    winner.send_signal(signal.SIGKILL)
    winner.wait()
    for p in (a, b):
        p.stdout.close()
        p.stderr.close()
    assert still_running, "the loser was not refused while the winner ran"
    assert loser.returncode == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    m = REFUSED.match(lines[0])
    assert m, lines[0]
    assert int(m.group(2)) == winner.pid and procs[int(m.group(2))] is winner
    assert m.group(3).startswith("chemcompact run ") and m.group(4) == "wait for it or give another --out"
    assert Path(m.group(1)) == out
    return winner, loser, out


def test_two_runs_of_one_config_into_one_folder_one_is_refused_at_once(tmp_path):
    cfg = _config(tmp_path, "same")
    _race(tmp_path, cfg, cfg)


def test_two_runs_of_different_configs_into_one_folder_the_folder_is_the_winners(tmp_path):
    hot, cold = _config(tmp_path, "hot", T=300), _config(tmp_path, "cold", T=200, seed=5)
    winner, _, out = _race(tmp_path, hot, cold)
    winner_cfg = hot if str(hot) in " ".join(winner.args) else cold
    assert (out / "config.toml").read_text() == winner_cfg.read_text()     # the refused run wrote nothing
    prov = json.loads((out / "provenance.json").read_text())
    temps = {rec["inputs"].get("loading", {}).get("temperature_C") for rec in prov["steps"].values()}
    assert temps <= {300 if winner_cfg is hot else 200, None}
    # the killed winner's lock file stays behind and blocks nothing: a second command works
    assert (out / LOCK_FILE).exists()
    r = subprocess.run([sys.executable, "-m", "chemcompact.cli", "plot", "-q", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=300, check=False)
    assert r.returncode == 0, r.stderr
    assert not (out / LOCK_FILE).exists()


def test_every_folder_writing_command_is_refused_while_another_holds_the_folder(tmp_path):
    cfg = _config(tmp_path, "small")
    out = tmp_path / "study"
    out.mkdir()
    (out / "config.toml").write_text(cfg.read_text())
    (out / "provenance.json").write_text('{"steps": {}}')
    holder = _holder(out)
    try:
        cmds = {"pack": _cli("pack", str(cfg), "--out", str(out)),
                "compact": _cli("compact", str(cfg), "--out", str(out)),
                "plot": _cli("plot", str(out)),
                "permeability": _cli("permeability", str(tmp_path / "no_such_snapshot.npz"), "--vtk", str(out / "vtk")),
                "sweep": _cli("sweep", str(cfg), "--out", str(out))}
        for name, p in cmds.items():
            _, err = p.communicate(timeout=300)
            assert p.returncode == 2, (name, err)
            m = REFUSED.match(err.strip())
            assert m and int(m.group(2)) == holder.pid and m.group(3) == "holder --test", (name, err)
    finally:
        holder.stdin.close()
        holder.wait(timeout=60)
        holder.stdout.close()
    assert holder.returncode == 0 and not (out / LOCK_FILE).exists()      # released when the holder ended
    r = subprocess.run([sys.executable, "-m", "chemcompact.cli", "plot", "-q", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=300, check=False)
    assert r.returncode == 0, r.stderr                                     # and the next command works


def test_provenance_is_neither_checked_nor_recorded_while_another_process_holds_the_folder(tmp_path):
    from chemcompact.config import load_config
    from chemcompact.folder import Paths
    from chemcompact.provenance import begin_step, claim_folder, record_step

    cfg, paths = load_config(_config(tmp_path, "small")), Paths(tmp_path / "study")
    holder = _holder(paths.root)
    try:
        for call in (lambda: claim_folder(cfg, paths), lambda: begin_step(cfg, paths, "pack"),
                     lambda: record_step(cfg, paths, "pack", "done")):
            with pytest.raises(FolderInUse, match=f"in use by pid {holder.pid} "):
                call()
    finally:
        holder.stdin.close()
        holder.wait(timeout=60)
        holder.stdout.close()
    assert not paths.provenance.exists() and not paths.config.exists()
    claim_folder(cfg, paths)                              # the holder gone, the folder is claimed
    assert paths.config.read_text() == cfg.text


def test_a_lock_file_without_a_holder_does_not_block(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          check=True)
    (tmp_path / LOCK_FILE).write_text(json.dumps({"pid": int(dead.stdout), "host": "x", "command": "chemcompact run",
                                                  "since": 0}))
    with folder_lock(tmp_path):
        rec = json.loads((tmp_path / LOCK_FILE).read_text())
        assert rec["pid"] == os.getpid()                   # taken over, with this process's record
    assert not (tmp_path / LOCK_FILE).exists()


def test_the_lock_is_reentrant_in_one_thread_and_refuses_another_thread(tmp_path):
    caught = []

    def other():
        try:
            with folder_lock(tmp_path, command="other"):
                caught.append("entered")
        except FolderInUse as exc:
            caught.append(str(exc))

    with folder_lock(tmp_path, command="first"):
        with folder_lock(tmp_path):                       # run_study -> claim_folder -> record_step
            assert (tmp_path / LOCK_FILE).exists()
        assert (tmp_path / LOCK_FILE).exists()            # the inner release keeps the outer lock
        t = threading.Thread(target=other)
        t.start()
        t.join()
    assert len(caught) == 1 and f"is in use by pid {os.getpid()} (first)" in caught[0]
    with folder_lock(tmp_path):                           # released: taken again
        pass


def test_without_flock_the_command_goes_on_with_a_warning(tmp_path, monkeypatch):
    def no_flock(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(lock.fcntl, "flock", no_flock)
    said = []
    with folder_lock(tmp_path, log=said.append):
        pass
    assert len(said) == 1 and said[0].startswith("warning:") and "No locks available" in said[0]


def test_on_a_folder_nothing_can_write_the_command_goes_on_silently(tmp_path, monkeypatch):
    real = os.open

    def read_only(path, flags, *a):
        if str(path).endswith(LOCK_FILE):
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return real(path, flags, *a)

    monkeypatch.setattr(lock.os, "open", read_only)
    said = []
    with folder_lock(tmp_path, log=said.append):
        pass
    assert said == []


def test_permeability_vtk_locks_the_study_folder_it_writes_into(tmp_path):
    study = tmp_path / "study"
    (study / "snapshots").mkdir(parents=True)
    (study / "provenance.json").write_text('{"steps": {}}')
    assert study_folder_of(study / "vtk" / "stage_3") == study.resolve()
    assert study_folder_of(study / "snapshots") == study.resolve()
    assert study_folder_of(tmp_path / "elsewhere") is None
