"""Smoke tests of the paper-figure workflows in --smoke mode (the scripts in workflows/): --quick's packs,
seeds and verdicts with the coarser chemical step of a 3-D study (chemcompact.config.NUMERICS_3D), about
half the time; the same code path, other numbers.

What they check is the plumbing every script owes its user, whatever the path: it runs to the end, prints
each of the paper's findings as a verdict (PASS, FAIL or UNRESOLVED on seed ensembles, NOT JUDGED on one
seed; "[t = ... yr]" at three fixed times as well as at the end where the claim is about a time history),
exits with status 1 exactly when a verdict FAILs, else 3 when a finding is NOT JUDGED, else 0, and writes
its table and figures. --quick runs one seed per variant (40 grains), so every finding is
"NOT JUDGED (one seed: spread not measured; ...)" and the exit status is 3 unless a deterministic check
FAILs; the fig13 test runs two seeds over two Dask workers and checks that the verdicts are judged on
their spread.

Which way a one-seed quick verdict goes is a property of one DEM path, so it is not asserted:
the paper's claims are judged on seed ensembles in the full and medium modes (docs/figures.md), and the
model properties behind them are trajectory tests with perturbed variants (tests/test_compaction.py:
finer grains faster, higher temperature faster and further, closed against open, the two-grain lattice,
the x2-scaled pack arresting at the same porosity). Not marked ``trajectory`` for that reason: nothing
asserted here depends on the path, and the eight scripts take ~2 min of a worker (--quick: ~3.5 min).
"""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _run(script: str, out: Path, *extra: str):
    proc = subprocess.run([sys.executable, str(ROOT / "workflows" / script), "--smoke", "--out", str(out), *extra],
                          capture_output=True, text=True, timeout=900)
    verdicts = [line for line in proc.stdout.splitlines() if line.startswith(("PASS", "FAIL", "UNRESOLVED", "NOT JUDGED"))]
    return proc, verdicts


def _one_seed(verdicts):
    return all(v.startswith("NOT JUDGED (one seed: spread not measured; the plain comparison ") for v in verdicts)


def _status(verdict: str) -> str:
    return "NOT JUDGED" if verdict.startswith("NOT JUDGED") else verdict.split()[0].rstrip(":")


def _judged(proc, verdicts, n, at_times=0):
    """``n`` verdicts, ``at_times`` of them at fixed times, each judged, and the exit status follows them."""
    text = "\n".join(verdicts)
    assert len(verdicts) == n, proc.stdout + proc.stderr
    assert sum("[t = " in v for v in verdicts) == at_times, text
    statuses = [_status(v) for v in verdicts]
    assert all(s in ("PASS", "FAIL", "UNRESOLVED", "NOT JUDGED") for s in statuses), text
    expected = 1 if "FAIL" in statuses else 3 if "NOT JUDGED" in statuses else 0
    assert proc.returncode == expected, proc.stdout + proc.stderr


def test_fig13_quick_two_seeds_in_parallel_judge_the_temperature_finding(tmp_path):
    """Two seeds per temperature through the Dask sweep, each in its own folder; the verdicts are judged
    on the seed spread (at the end, at three fixed times, and the time to lose the same porosity)."""
    out = tmp_path / "fig13"
    proc, verdicts = _run("fig13_temperature.py", out, "--seeds", "2", "--workers", "2")
    _judged(proc, verdicts, 5, at_times=3)
    assert all("over 2 seeds" in v for v in verdicts), "\n".join(verdicts)
    assert "sweep: 4 studies on 2 local worker processes" in proc.stdout, proc.stdout
    for t in ("T150C", "T300C"):
        assert all((out / t / f"seed{s}" / "runlog.csv").exists() for s in (1, 2))
        assert "compaction: stopped by" in (out / t / "seed1" / "log.txt").read_text()  # the worker's log
    rows = (out / "fig13.csv").read_text().splitlines()
    assert len(rows) == 3 and all(r.split(",")[1:3] == ["2", "1;2"] for r in rows[1:])  # header + two temperatures
    assert (out / "fig13_porosity.png").read_bytes()[:4] == b"\x89PNG"


def test_fig11_quick_judges_more_fines_more_loss(tmp_path):
    """The figure's findings, and the same findings from starts prepared by the model's own compaction
    (``--controls prepared``): every prepared pack starts at the figure's porosity (0.18 quick, within one
    chemical step below it: 1.7e-4 to 7.8e-4 with the smoke step, seed 1) with nothing booked, and the CSV says how long the creep took."""
    import csv

    out = tmp_path / "fig11"
    proc, verdicts = _run("fig11_bimodal.py", out, "--controls", "prepared")
    _judged(proc, verdicts, 12, at_times=6)   # porosity at arrest + 3 fixed times, k_avg, speed; twice
    assert _one_seed(verdicts), "\n".join(verdicts)
    assert sum("prepared by compaction" in v for v in verdicts) == 6, "\n".join(verdicts)
    assert (out / "fig11.csv").read_text().count("\n") == 4  # header + uniform + two bimodal ratios
    assert (out / "fig11_kavg.png").read_bytes()[:4] == b"\x89PNG"
    rows = list(csv.DictReader((out / "fig11_prepared.csv").open()))
    assert [r["variant"] for r in rows] == ["uniform-180 prepared", "bimodal-9:1 prepared", "bimodal-5:5 prepared"]
    for r in rows:
        assert float(r["pack_prepare_mean"]) == 1.0 and float(r["pack_booked_overlap_mean"]) == 0.0
        assert 0.18 - 2e-3 < float(r["porosity_initial_mean"]) <= 0.18 + 1e-6   # smoke step: up to 8e-4 below
        assert float(r["pack_prepare_time_s_mean"]) > 0
        assert float(r["pack_porosity_loaded_mean"]) > 0.19    # 40 grains jam at 0.21-0.24
    assert (out / "fig11_prepared.png").read_bytes()[:4] == b"\x89PNG"
    assert "crept from" in proc.stdout


def test_fig12_quick_judges_finer_grains_creep_faster(tmp_path):
    out = tmp_path / "fig12"
    proc, verdicts = _run("fig12_grain_size_rate.py", out)
    _judged(proc, verdicts, 1)
    assert _one_seed(verdicts), verdicts[0]
    assert (out / "fig12.csv").read_text().count("\n") == 3  # header + two sizes
    assert (out / "fig12_rate.png").read_bytes()[:4] == b"\x89PNG"


def test_fig07_quick_dem_against_the_two_grain_model(tmp_path):
    """(1) a regular DEM lattice follows the two-grain model; (2) a Gaussian pack loses porosity faster
    in the first 10 days (from the same porosity before loading, mechanical loading included)."""
    out = tmp_path / "fig07"
    proc, verdicts = _run("fig07_twograin.py", out)
    _judged(proc, verdicts, 2)
    assert "deterministic" in verdicts[0] and _status(verdicts[0]) in ("PASS", "FAIL"), "\n".join(verdicts)
    assert _one_seed(verdicts[1:]), "\n".join(verdicts)
    assert (out / "fig07.png").read_bytes()[:4] == b"\x89PNG"


def test_fig16_quick_judges_parallel_against_perpendicular_permeability(tmp_path):
    """Fig. 16: k_par against k_perp judged for the network (Eq. 28) and for Stokes at the last percolating
    stage. The paper's "parallel > average (Eq. 31)" is a known, documented model difference
    (docs/figures.md): the script must still print it as a verdict, with its reason."""
    out = tmp_path / "fig16"
    proc, verdicts = _run("fig16_anisotropy.py", out)
    _judged(proc, verdicts, 3)
    par_perp = [v for v in verdicts if "parallel > perpendicular" in v]
    assert len(par_perp) == 2, "\n".join(verdicts)
    average = [v for v in verdicts if "average" in v]
    assert len(average) == 1 and "sec. 4.4" in average[0], average
    assert (out / "39MPa" / "seed1" / "permeability_vs_time.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "fig16.csv").read_text().count("\n") == 2  # header + the one variant


def test_fig09_quick_judges_both_findings_and_prints_the_scale_note(tmp_path):
    """Fig. 9 quick mode (40 grains): both of the paper's verdicts are judged, and the model property
    behind "furthest" failing is printed with its numbers: the finest pack scaled x2 (its arrest
    porosity and how much longer it takes; tested with perturbed variants in tests/test_compaction.py)."""
    import re

    out = tmp_path / "fig09"
    proc, verdicts = _run("fig09_gaussian_gradation.py", out)
    _judged(proc, verdicts, 5, at_times=3)   # furthest at arrest, fastest, lost most at 3 times
    assert _one_seed(verdicts), "\n".join(verdicts)
    note = [line for line in proc.stdout.splitlines() if line.startswith("NOTE: model property")]
    assert len(note) == 1, proc.stdout
    m = re.search(r"arrests at porosity ([0-9.]+) against ([0-9.]+), and takes ([0-9.]+) times", note[0])
    assert m and all(0 < float(g) < 1e3 for g in m.groups()), note[0]
    assert (out / "fig09.csv").read_text().count("\n") == 4  # header + three gradations
    assert (out / "fig09_porosity.png").read_bytes()[:4] == b"\x89PNG"


def test_fig14_quick_judges_load_against_chemical_strain(tmp_path):
    """Fig. 14: strain against load (loads A, C, E) judged at the end and at three fixed times, and the
    k_avg-monotone check (in a 40-grain pack one flow path can move the mean by a few per cent)."""
    out = tmp_path / "fig14"
    proc, verdicts = _run("fig14_loads.py", out)
    _judged(proc, verdicts, 5, at_times=3)
    strain = [v for v in verdicts if "more chemical strain" in v]
    assert len(strain) == 4, "\n".join(verdicts)  # end + 3 times
    assert (out / "fig14.csv").read_text().count("\n") == 4  # header + three loads
    assert (out / "fig14_kavg.png").read_bytes()[:4] == b"\x89PNG"


def test_fig18_quick_judges_3d_against_2d_and_the_phi_phi0_control(tmp_path):
    """Both Fig. 18 findings (absolute loss and the phi/phi0 control, the paper's same initial
    porosity) and the 3-D anisotropy (k_z against k_x, k_y, calibrated network) are judged, and the
    exit status follows the verdicts. The verdicts themselves are not asserted: quick
    mode (40 disks / 60 spheres, 10 years, one seed) is too small for the paper's claim. With the
    whole-sphere growth (growth_mode 'sphere') it passes by 4 % (3-D 5.49e7 s against 2-D 5.70e7 s to lose
    0.040); with the mass-consistent growth (the default) the 2-D pack loses more (0.089 against 0.080) and 3-D takes 6.44e7 s against 5.60e7 s to lose
    0.0447: a FAIL of one small seed, which is why the claim is judged on full-mode ensembles
    (docs/figures.md). Over seeds 1-3 the first verdict is UNRESOLVED (3-D 5.3e7-8.5e7 s,
    2-D 3.4e7-6.4e7 s to lose 0.0478): seed spread; the phi/phi0 control FAILs for every seed, since the
    60-sphere box needs a mean initial overlap of 0.08-0.10 of the radius to reach 0.38 (the disks 0.04-0.05)."""
    out = tmp_path / "fig18"
    proc, verdicts = _run("fig18_3d_vs_2d.py", out)
    _judged(proc, verdicts, 3)
    assert "3-D loses porosity faster" in verdicts[0], verdicts[0]
    assert "k_z (parallel to loading) > k_x, k_y" in verdicts[2], verdicts[2]   # Fig. 16's anisotropy in 3-D
    assert "phi/phi0" in verdicts[1] and "final loss / phi0" in verdicts[1], verdicts[1]
    assert (out / "fig18_relative.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "fig18.csv").read_text().count("\n") == 3  # header + 2-D + 3-D
    assert (out / "fig18_porosity.png").read_bytes()[:4] == b"\x89PNG"


def test_fig14_largest_rise_leaves_out_the_rows_repeated_after_an_arrest():
    """The rows after an arrest repeat the arrested stage (same time, same k_avg): no time passed, so they
    are no stage-to-stage change. Counted, they make every run's largest rise exactly 0 and the
    "k_avg falls" verdict UNRESOLVED (0 against 0) in a full-mode ensemble."""
    import importlib

    import numpy as np
    import pytest

    sys.path.insert(0, str(ROOT / "workflows"))
    try:
        largest_rise = importlib.import_module("fig14_loads").largest_rise
    finally:
        sys.path.remove(str(ROOT / "workflows"))
    t = np.array([0.0, 1e6, 6e6, 3e7, 3e7, 3e7])
    assert largest_rise(np.array([4.0, 3.0, 2.5, 2.0, 2.0, 2.0]), t) == pytest.approx(2.5 / 3.0 - 1.0)  # smallest fall
    assert largest_rise(np.array([4.0, 4.2, 2.5, 2.0, 2.0, 2.0]), t) == pytest.approx(4.2 / 4.0 - 1.0)
    assert np.isnan(largest_rise(np.array([4.0, 4.0]), np.array([1.0, 1.0])))
