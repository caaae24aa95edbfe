"""End-to-end: config -> pack -> loading -> compaction -> stages -> permeability -> VTK/plots, resumable."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import meshio
import numpy as np
import pytest

from chemcompact.cli import main
from chemcompact.results import read_csv

TINY = """
[pack]
dim = 2
n_grains = 30
porosity = 0.2
seed = {seed}
[loading]
stress_MPa = 30.0
temperature_C = 300.0
[stages]
t_end_years = {t_end}
n_stages = 2
t_first_s = 1.0e5
checkpoint_every = 5
[permeability]
stokes_resolution = 2.0
[output]
plots = {plots}
"""


def _config(tmp_path, name="tiny", t_end=0.05, plots="true", seed=3):
    p = tmp_path / f"{name}.toml"
    p.write_text(TINY.format(t_end=t_end, plots=plots, seed=seed))
    return p


@pytest.fixture(scope="module")
def study(tmp_path_factory, perturbation):
    tmp = tmp_path_factory.mktemp("study")
    cfg = _config(tmp, seed=perturbation.seed(3))
    assert main(["run", str(cfg), "--out", str(tmp / "out"), "--quiet"]) == 0
    return tmp / "out"


@pytest.mark.trajectory
def test_study_writes_every_stage_with_all_methods(study):
    """Over pack seeds 3, 1003, 2003, 3003 (p0-p3): porosity 0.192-0.197 -> 0.183-0.194 (loss
    0.0033 .. 0.0104 > 0), largest run-log mass error 5.9e-15 .. 9.4e-15 (conservation: 1e-9),
    every permeability finite and >= 8.6e-13 m²."""
    rows = read_csv(study / "results.csv")
    assert [r["stage"] for r in rows] == list(range(len(rows))) and len(rows) >= 3
    phi = [r["porosity"] for r in rows]
    assert all(0 < p < 1 for p in phi) and phi[-1] < phi[0]  # compaction removes porosity
    for r in rows:
        for m in ("eq28", "hr", "stokes"):
            for a in "xy":
                assert np.isfinite(r[f"k_{m}_{a}_m2"]) and r[f"k_{m}_{a}_m2"] >= 0
    runlog = read_csv(study / "runlog.csv")
    assert runlog[-1]["time_s"] <= 0.05 * 365.25 * 86400 * (1 + 1e-12)
    assert max(abs(r["mass_error_rel"]) for r in runlog) <= 1e-9


@pytest.mark.trajectory
def test_paraview_series_read_back_with_expected_arrays(study):
    import pyvista as pv

    for series, arrays in (("particles", {"radius", "velocity"}), ("contacts", {"normal_force", "sigma_a", "u_ch"})):
        pvd = study / "vtk" / f"{series}.pvd"
        files = [pvd.parent / f for f in __import__("re").findall(r'file="([^"]+)"', pvd.read_text())]
        assert len(files) >= 3 and len(set(files)) == len(files)
        m = meshio.read(files[-1])
        names = set(m.point_data) | set(m.cell_data)
        assert arrays <= names
        grid = pv.read(files[-1])
        assert arrays <= set(grid.array_names)
    flow = sorted((study / "vtk").glob("stokes_x_*.vtu"))
    assert flow and {"velocity", "pressure"} <= set(meshio.read(flow[0]).point_data)
    assert sorted((study / "plots").glob("*.png"))


@pytest.mark.trajectory
def test_rerun_skips_finished_stages(study):
    before = {p: p.stat().st_mtime_ns for p in (study / "results.csv", study / "runlog.csv")}
    t0 = time.perf_counter()
    assert main(["run", str(study / "config.toml"), "--out", str(study), "--quiet"]) == 0
    assert time.perf_counter() - t0 < 60
    assert {p: p.stat().st_mtime_ns for p in before} == before


def test_bad_config_exits_with_one_line_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[pack]\nporosity = 1.5\n")
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "porosity = 1.5" in err[0]


@pytest.mark.parametrize("body, match", [
    ("[loading]\ntemperature_C = 2000.0\n", "melting point"),
    ("[loading]\ntemperature_C = 380.0\n", "liquid water"),
])
def test_settings_the_chemistry_refuses_fail_before_any_work(tmp_path, capsys, body, match):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(body)
    assert main(["run", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0]
    assert not (tmp_path / "o" / "pack.npz").exists()


@pytest.mark.trajectory
def test_a_different_config_cannot_overwrite_a_study(study, perturbation, tmp_path, capsys):
    other = _config(tmp_path, "other", t_end=0.2, seed=perturbation.seed(3))
    assert main(["run", str(other), "--out", str(study)]) == 2
    assert "different config" in capsys.readouterr().err


@pytest.mark.trajectory
def test_sigkill_mid_run_resumes_to_identical_results(perturbation, tmp_path):
    """Exact for every pack seed (3, 1003, 2003, 3003: p0-p3)."""
    cfg = _config(tmp_path, t_end=2.0, plots="false", seed=perturbation.seed(3))
    env = dict(os.environ, PYTHONHASHSEED="0")
    cmd = [sys.executable, "-m", "chemcompact.cli", "compact", str(cfg), "--quiet"]
    full = tmp_path / "full"
    subprocess.run(cmd + ["--out", str(full)], check=True, env=env, timeout=600)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(cmd + ["--out", str(killed)], env=env)
    deadline = time.time() + 600
    while time.time() < deadline and not (killed / "compaction.ckpt.npz").exists():
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (killed / "compaction.json").exists(), "the run finished before it could be killed"
    subprocess.run(cmd + ["--out", str(killed)], check=True, env=env, timeout=600)
    a, b = read_csv(full / "runlog.csv"), read_csv(killed / "runlog.csv")
    assert a == b
    for f in sorted((full / "snapshots").glob("*.npz")):
        np.testing.assert_array_equal(np.load(f)["centers"], np.load(killed / "snapshots" / f.name)["centers"])
