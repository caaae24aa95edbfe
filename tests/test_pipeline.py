"""End-to-end: config -> pack -> loading -> compaction -> stages -> permeability -> VTK/plots, resumable."""

import os
import signal
import subprocess
import sys
import time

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
        for m in ("cal", "eq28", "hr", "stokes"):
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
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "different config" in err[0] and "t_end_years = 0.05 there, 0.2 here" in err[0]


@pytest.mark.trajectory
def test_study_folder_says_what_made_it(study):
    """resolved_config.toml holds every used default, the version and lock; it replays to the same hashes."""
    import json

    import chemcompact
    from chemcompact.config import STEPS, load_config

    text = (study / "resolved_config.toml").read_text()
    assert f"# chemcompact {chemcompact.__version__}, lock: " in text
    resolved = load_config(study / "resolved_config.toml")
    assert resolved.resolved["pack"]["distribution"] == "gaussian" and resolved.resolved["pack"]["d_lo_um"] == 160.0
    assert resolved.resolved["mechanics"]["contact_modulus_GPa"] == 10.0        # a default, not in the input
    prov = json.loads((study / "provenance.json").read_text())
    assert {s: prov["steps"][s]["hash"] for s in STEPS} == {s: resolved.step_hash(s) for s in STEPS}
    assert all(prov["steps"][s]["state"] == "done" for s in STEPS)
    assert prov["software"]["chemcompact"] == chemcompact.__version__ and prov["lock"]


@pytest.mark.trajectory
def test_results_rows_after_arrest_carry_the_arrest_time(study):
    rows = read_csv(study / "results.csv")
    summary = __import__("json").loads((study / "compaction.json").read_text())
    for r in rows:
        assert r["arrested"] in (0, 1)
        if r["arrested"]:
            assert summary["stop_reason"] == "arrested"
            assert r["time_s"] == pytest.approx(summary["time"], rel=1e-12) and r["time_s"] < r["time_nominal_s"]
        else:
            assert r["time_s"] == r["time_nominal_s"]
    assert not (study / "results.partial.csv").exists()


BIMODAL = """
[pack]
distribution = "bimodal"
n_grains = 24
porosity = 0.2
"""
GAUSS = """
[pack]
n_grains = 24
porosity = 0.2
[stages]
t_end_years = 0.002
n_stages = 1
[permeability]
stokes = false
[output]
vtk = false
plots = false
"""


def test_pack_pack_compact_run_replay_is_refused(tmp_path, capsys):
    """pack bimodal.toml, then pack, compact or run another config into the same folder: refused with
    one line naming the differing key, never a silent reuse of the bimodal pack."""
    (tmp_path / "bimodal.toml").write_text(BIMODAL)
    (tmp_path / "gauss.toml").write_text(GAUSS)
    f = str(tmp_path / "f")
    assert main(["pack", str(tmp_path / "bimodal.toml"), "--out", f, "--quiet"]) == 0
    for cmd in ("pack", "compact", "run"):
        capsys.readouterr()
        assert main([cmd, str(tmp_path / "gauss.toml"), "--out", f, "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "holds results of a different config (pack: pack.npz" in err[0]
        assert '[pack] distribution = "bimodal" there, "gaussian" here' in err[0]
    assert "bimodal" in (tmp_path / "f" / "config.toml").read_text()       # the folder still says bimodal


def test_a_config_left_by_a_run_that_finished_no_step_does_not_block(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(GAUSS.replace("n_grains = 24", "n_grains = 24\nmax_overlap = 0.0\nporosity_=1").replace("porosity_=1", ""))
    f = tmp_path / "f"
    assert main(["pack", str(bad), "--out", str(f), "--quiet"]) == 2          # no overlap allowed: pack fails
    err = capsys.readouterr().err
    assert "[pack] max_overlap" in err and "raise [pack] porosity" in err    # the hint names real config keys
    assert (f / "config.toml").exists() and not (f / "pack.npz").exists()
    good = tmp_path / "good.toml"
    good.write_text(GAUSS)
    assert main(["pack", str(good), "--out", str(f), "--quiet"]) == 0
    assert (f / "config.toml").read_text() == GAUSS


def test_out_naming_an_existing_file_is_one_line_error(tmp_path, capsys):
    (tmp_path / "g.toml").write_text(GAUSS)
    (tmp_path / "afile").write_text("x")
    for cmd in ("run", "pack", "compact"):
        assert main([cmd, str(tmp_path / "g.toml"), "--out", str(tmp_path / "afile")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "is an existing file, not a folder" in err[0]
    assert main(["run", str(tmp_path / "g.toml"), "--out", str(tmp_path / "afile" / "sub")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_version_and_keys(capsys):
    import chemcompact

    with pytest.raises(SystemExit) as ex:
        main(["--version"])
    assert ex.value.code == 0 and capsys.readouterr().out.strip() == f"chemcompact {chemcompact.__version__}"
    assert main(["keys"]) == 0
    out = capsys.readouterr().out
    assert "stress_MPa" in out and "0 < x <= 1000 MPa" in out and "[permeability]" in out
    assert main(["keys", "--dim", "3"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "chem_frac_overlap" in x)
    assert " 1.0 " in line                                                # the 3-D default


@pytest.mark.trajectory
def test_sigkill_mid_run_resumes_to_identical_results(perturbation, tmp_path):
    """Exact for every pack seed (3, 1003, 2003, 3003: p0-p3). 0.5 years: ~90 chemical steps, the kill
    comes at the first checkpoint (step 5)."""
    cfg = _config(tmp_path, t_end=0.5, plots="false", seed=perturbation.seed(3))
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
    rerun = subprocess.run(cmd[:-1] + ["--out", str(killed)], check=True, env=env, timeout=600,
                           capture_output=True, text=True)
    assert "resuming from step " in rerun.stderr and "(t = " in rerun.stderr
    a, b = read_csv(full / "runlog.csv"), read_csv(killed / "runlog.csv")
    assert a == b
    for f in sorted((full / "snapshots").glob("*.npz")):
        np.testing.assert_array_equal(np.load(f)["centers"], np.load(killed / "snapshots" / f.name)["centers"])


def test_plot_says_what_it_skipped_and_why(tmp_path, capsys):
    (tmp_path / "g.toml").write_text(GAUSS)
    f = tmp_path / "f"
    assert main(["pack", str(tmp_path / "g.toml"), "--out", str(f), "--quiet"]) == 0
    assert main(["plot", str(f)]) == 0
    err = capsys.readouterr().err
    assert "skipped porosity/strain plots: no runlog.csv" in err
    assert "skipped permeability plots: no results.csv" in err and "skipped pack plots: no stage snapshots" in err
    assert main(["plot", str(tmp_path / "nothing")]) == 2
    assert "is not a study folder" in capsys.readouterr().err


def test_lock_name_is_the_header_line_of_the_lock_file_or_unlocked(tmp_path):
    from chemcompact.pipeline import lock_name

    assert lock_name(tmp_path) == "unlocked"
    (tmp_path / "requirements.lock").write_text("# chemcompact lock 2026-12-17, python 3.12\nnumpy==2.1.0\n")
    assert lock_name(tmp_path) == "requirements.lock: chemcompact lock 2026-12-17, python 3.12"
