"""The command line as a user meets it: progress on a terminal and in a log file, Ctrl-C during
gmsh, resume messages, and a stage table that never looks complete before the study is."""

import io
import os
import signal
import subprocess
import sys
import time

from chemcompact.cli import main
from chemcompact.progress import Progress
from chemcompact.results import read_csv

SMALL = """
[pack]
n_grains = 24
porosity = 0.2
seed = 2
[stages]
t_end_years = 0.01
n_stages = 2
t_first_s = 1.0e5
[permeability]
{perm}
[output]
vtk = false
plots = false
"""


def _cfg(tmp_path, perm="stokes = false", name="small"):
    p = tmp_path / f"{name}.toml"
    p.write_text(SMALL.format(perm=perm))
    return p


class _Stream(io.StringIO):
    def __init__(self, tty):
        super().__init__()
        self._tty = tty

    def isatty(self):
        return self._tty


def test_progress_bar_only_on_a_terminal_and_messages_never_on_its_tail():
    log = _Stream(tty=False)
    p = Progress("compaction", stream=log, min_interval=0.0)
    p.set(0.5, "t=1 y")
    p.message("stage 1: t = ...")
    assert log.getvalue() == "stage 1: t = ...\n"                       # a log file gets the line alone
    term = _Stream(tty=True)
    p = Progress("compaction", stream=term, min_interval=0.0)
    p.set(0.5, "t=1 y")
    child = p.child("permeability", 2)
    child.update()
    p.message("stage 1: t = ...")
    out = term.getvalue()
    assert out.count("compaction [") == 1 and "permeability [" in out
    bar_end = out.rindex("permeability [")
    assert out[bar_end:].split("\r\x1b[K", 1)[1] == "stage 1: t = ...\n"  # the bar line erased first


def _run_cli(args, tty: bool, timeout=600):
    cmd = [sys.executable, "-m", "chemcompact.cli", *args]
    if not tty:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)
        return r.returncode, r.stderr
    import pty

    master, slave = pty.openpty()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=timeout)
    os.close(master)
    return proc.returncode, b"".join(chunks).decode(errors="replace")


def test_progress_on_a_tty_and_in_a_log_file(tmp_path):
    cfg = _cfg(tmp_path)
    rc, log = _run_cli(["compact", str(cfg), "--out", str(tmp_path / "log")], tty=False)
    assert rc == 0 and "stage 2: t = " in log
    assert "[#" not in log and "[-" not in log and "\r" not in log and "ETA" not in log
    rc, term = _run_cli(["compact", str(cfg), "--out", str(tmp_path / "tty")], tty=True)
    assert rc == 0 and "compaction [" in term and "ETA" in term
    for line in term.replace("\r\n", "\n").split("\n"):                  # no message after a stale bar tail
        if "stage 2: t = " in line:
            assert line.rsplit("\r\x1b[K", 1)[-1].startswith("stage 2: t = ")


def test_ctrl_c_during_a_stokes_solve_prints_the_resume_hint_and_the_rerun_finishes(tmp_path):
    cfg = _cfg(tmp_path, perm="stokes_resolution = 6.0\nstokes_stages = [0]")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "chemcompact.cli", "run", str(cfg), "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seen = []
    deadline = time.time() + 600
    for line in proc.stderr:
        seen.append(line)
        if "stokes x: ~" in line or time.time() > deadline:
            break
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    rest = proc.stderr.read()
    rc = proc.wait(timeout=300)
    assert any("stokes x: ~" in s and "unknowns" in s and "GB" in s for s in seen), seen
    assert rc == 130 and "interrupted: rerun the same command to resume" in rest, rest
    assert not (out / "results.csv").exists()
    rc, log = _run_cli(["run", str(cfg), "--out", str(out)], tty=False)
    assert rc == 0, log
    rows = read_csv(out / "results.csv")
    assert [r["stage"] for r in rows] == [0, 1, 2] and rows[0]["k_stokes_y_m2"] > 0
    assert all(r["k_stokes_y_m2"] != r["k_stokes_y_m2"] for r in rows[1:])     # NaN: Stokes at stage 0 only
    rc, log = _run_cli(["run", str(cfg), "--out", str(out), "--stokes-stages", "1"], tty=False)
    assert rc == 2 and "different config (permeability: results.csv" in log   # Stokes settings are part of it


def test_an_interrupted_permeability_step_leaves_only_a_partial_table(tmp_path, monkeypatch, capsys):
    from chemcompact import pipeline

    cfg = _cfg(tmp_path)
    out = tmp_path / "out"
    real, calls = pipeline.stage_row, []

    def flaky(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(pipeline, "stage_row", flaky)
    assert main(["run", str(cfg), "--out", str(out)]) == 130
    assert "interrupted: rerun the same command to resume" in capsys.readouterr().err
    assert not (out / "results.csv").exists()
    assert [r["stage"] for r in read_csv(out / "results.partial.csv")] == [0]
    monkeypatch.setattr(pipeline, "stage_row", real)
    assert main(["run", str(cfg), "--out", str(out)]) == 0
    assert "resuming permeability at stage 1 (1 of 3 stages done)" in capsys.readouterr().err
    assert [r["stage"] for r in read_csv(out / "results.csv")] == [0, 1, 2]
    assert not (out / "results.partial.csv").exists()


def test_run_flags_override_the_permeability_section_and_say_so(tmp_path, capsys):
    cfg = _cfg(tmp_path, perm="stokes_resolution = 3.0")
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--out", str(out), "--no-stokes"]) == 0
    err = capsys.readouterr().err
    assert "override: [permeability] stokes = false (command line; config: true)" in err
    assert "dropped: [permeability] stokes_resolution is unused with stokes = false" in err
    assert "stokes" not in err.split("override")[-1].split("\n", 2)[-1].replace("stokes_resolution", "")
    assert "stokes = false" in (out / "config.toml").read_text()
    rows = read_csv(out / "results.csv")
    assert all(r["k_stokes_x_m2"] != r["k_stokes_x_m2"] for r in rows)   # NaN: no Stokes solve
    assert main(["run", str(cfg), "--no-stokes", "--stokes-resolution", "2", "--out", str(tmp_path / "o2")]) == 2


def test_stokes_estimate_before_each_axis_is_within_a_factor_two():
    """The one-line estimate before a Stokes solve (a 3-D solve runs minutes; the user sees its size first).
    Measured (estimate / actual unknowns, 2 seeds x 24 and 60 disks x resolution 2 and 4, both axes):
    0.70-1.04, smaller packs lower (boundary layers); the test allows 0.5-2."""
    import re

    from dem.packing import generate_pack
    from dem.psd import Gaussian
    from porescale.snapshot import Snapshot
    from porescale.stage import StageSettings

    from chemcompact.pipeline import stage_row

    p = generate_pack(Gaussian.from_diameters(160e-6, 320e-6), porosity=0.2, dim=2, n=40, seed=4)
    snap = Snapshot(centers=p.centers, radii=p.radii, lo=p.lo, hi=p.hi, porosity=p.porosity)
    lines = []
    sp = stage_row(snap, StageSettings(stokes_resolution=3.0), True, lines.append, measured=None)
    est = [float(m.group(1)) for m in (re.search(r"~([0-9.e+]+) unknowns", s) for s in lines) if m]
    assert len(est) == 2 and all("GB" in s for s in lines[::2])
    for axis, e in enumerate(est):
        assert 0.5 < e / sp.stokes[axis].n_unknowns < 2.0
