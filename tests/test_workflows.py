"""Smoke tests of the paper-figure workflows in --quick mode (the scripts in workflows/).

--quick runs one seed per variant in this process, so every verdict is a plain comparison marked "(1 seed,
spread not measured)"; the fig13 test runs two seeds over two Dask workers and judges on their spread.
Verdicts on time histories are printed at three fixed times ("[t = ... yr]") as well as at the end.

Not marked ``trajectory``: the eight scripts take about 10 min per variant on the loaded 2-core
machine (fig07, fig09, fig14, fig16, fig18 1.5-2 min each), so three perturbed variants would
overrun the 10-minute budget of ``make test``. Each script takes ``--seeds`` (pack seeds): the
full and medium modes run three and judge on their spread."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _run(script: str, out: Path, *extra: str):
    proc = subprocess.run([sys.executable, str(ROOT / "workflows" / script), "--quick", "--out", str(out), *extra],
                          capture_output=True, text=True, timeout=900)
    verdicts = [line for line in proc.stdout.splitlines() if line.startswith(("PASS", "FAIL", "UNRESOLVED"))]
    return proc, verdicts


def _one_seed(verdicts):
    return all("(1 seed, spread not measured)" in v for v in verdicts)


def test_fig13_quick_two_seeds_in_parallel_reproduce_the_temperature_finding(tmp_path):
    """Two seeds per temperature through the Dask sweep, each in its own folder; the verdicts are judged
    on the seed spread (at the end, at three fixed times, and the time to lose the same porosity)."""
    out = tmp_path / "fig13"
    proc, verdicts = _run("fig13_temperature.py", out, "--seeds", "2", "--workers", "2")
    assert len(verdicts) == 5, proc.stdout + proc.stderr
    assert sum("[t = " in v for v in verdicts) == 3, "\n".join(verdicts)
    assert proc.returncode == 0 and all(v.startswith("PASS:") for v in verdicts), "\n".join(verdicts)
    assert all("over 2 seeds" in v for v in verdicts), "\n".join(verdicts)
    assert "sweep: 4 studies on 2 local worker processes" in proc.stdout, proc.stdout
    for t in ("T150C", "T300C"):
        assert all((out / t / f"seed{s}" / "runlog.csv").exists() for s in (1, 2))
        assert "compaction: stopped by" in (out / t / "seed1" / "log.txt").read_text()  # the worker's log
    rows = (out / "fig13.csv").read_text().splitlines()
    assert len(rows) == 3 and all(r.split(",")[1:3] == ["2", "1;2"] for r in rows[1:])  # header + two temperatures
    assert (out / "fig13_porosity.png").read_bytes()[:4] == b"\x89PNG"


def test_fig11_quick_more_fines_lose_more_porosity_and_permeability_faster(tmp_path):
    out = tmp_path / "fig11"
    proc, verdicts = _run("fig11_bimodal.py", out)
    assert len(verdicts) == 6, proc.stdout + proc.stderr   # porosity at arrest + 3 fixed times, k_avg, speed
    assert sum("[t = " in v for v in verdicts) == 3, "\n".join(verdicts)
    assert proc.returncode == 0 and all(v.startswith("PASS") for v in verdicts), "\n".join(verdicts)
    assert _one_seed(verdicts), "\n".join(verdicts)
    assert (out / "fig11.csv").read_text().count("\n") == 4  # header + uniform + two bimodal ratios
    assert (out / "fig11_kavg.png").read_bytes()[:4] == b"\x89PNG"


def test_fig12_quick_finer_grains_creep_faster_at_equal_strain(tmp_path):
    out = tmp_path / "fig12"
    proc, verdicts = _run("fig12_grain_size_rate.py", out)
    assert len(verdicts) == 1, proc.stdout + proc.stderr
    assert proc.returncode == 0 and verdicts[0].startswith("PASS (1 seed, spread not measured)"), verdicts[0]
    assert (out / "fig12.csv").read_text().count("\n") == 3  # header + two sizes
    assert (out / "fig12_rate.png").read_bytes()[:4] == b"\x89PNG"


def test_fig07_quick_dem_against_the_two_grain_model(tmp_path):
    """(1) a regular DEM lattice follows the two-grain model; (2) a Gaussian pack loses porosity faster
    in the first 10 days (from the same porosity before loading, mechanical loading included)."""
    out = tmp_path / "fig07"
    proc, verdicts = _run("fig07_twograin.py", out)
    assert len(verdicts) == 2, proc.stdout + proc.stderr
    assert proc.returncode == 0 and all(v.startswith("PASS") for v in verdicts), "\n".join(verdicts)
    assert "deterministic" in verdicts[0] and "(1 seed, spread not measured)" in verdicts[1], "\n".join(verdicts)
    assert (out / "fig07.png").read_bytes()[:4] == b"\x89PNG"


def test_fig16_quick_permeability_parallel_to_loading_exceeds_perpendicular(tmp_path):
    """Fig. 16: network (Eq. 28) and Stokes both find k_par > k_perp at the last percolating stage.
    The paper's "parallel > average (Eq. 31)" is a known, documented model difference
    (docs/figures.md): the script must still print it as a verdict, with its reason."""
    out = tmp_path / "fig16"
    proc, verdicts = _run("fig16_anisotropy.py", out)
    assert len(verdicts) == 3, proc.stdout + proc.stderr
    par_perp = [v for v in verdicts if "parallel > perpendicular" in v]
    assert len(par_perp) == 2 and all(v.startswith("PASS") for v in par_perp), "\n".join(verdicts)
    average = [v for v in verdicts if "average" in v]
    assert len(average) == 1 and "sec. 4.4" in average[0], average
    assert (out / "39MPa" / "seed1" / "permeability_vs_time.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "fig16.csv").read_text().count("\n") == 2  # header + the one variant


def test_fig09_quick_scaled_pack_arrests_at_the_same_porosity(tmp_path):
    """Fig. 9 quick mode (40 grains): both of the paper's verdicts are printed (at this size even
    "fastest" is pack noise; it passes at 400 grains, docs/figures.md). What must hold at any size
    is the model property behind "furthest" failing: the finest pack scaled x2 arrests at the same
    porosity (a 2-D pack is scale-free) and takes longer (creep rates go as 1/d)."""
    import re

    out = tmp_path / "fig09"
    proc, verdicts = _run("fig09_gaussian_gradation.py", out)
    assert len(verdicts) == 5, proc.stdout + proc.stderr   # furthest at arrest, fastest, lost most at 3 times
    assert sum("[t = " in v for v in verdicts) == 3 and _one_seed(verdicts), "\n".join(verdicts)
    note = [line for line in proc.stdout.splitlines() if line.startswith("NOTE: model property")]
    assert len(note) == 1, proc.stdout
    m = re.search(r"arrests at porosity ([0-9.]+) against ([0-9.]+), and takes ([0-9.]+) times", note[0])
    phi_scaled, phi_fine, slower = (float(g) for g in m.groups())
    assert abs(phi_scaled - phi_fine) < 0.02 * phi_fine, note[0]
    assert slower > 1.2, note[0]
    assert (out / "fig09.csv").read_text().count("\n") == 4  # header + three gradations
    assert (out / "fig09_porosity.png").read_bytes()[:4] == b"\x89PNG"


def test_fig14_quick_higher_load_gives_more_chemical_strain(tmp_path):
    """Fig. 14: strain grows with the load (loads A, C, E). The k_avg-monotone check is printed too;
    in a 40-grain pack one flow path can move the mean by a few per cent (docs/figures.md)."""
    out = tmp_path / "fig14"
    proc, verdicts = _run("fig14_loads.py", out)
    assert len(verdicts) == 5, proc.stdout + proc.stderr
    strain = [v for v in verdicts if "more chemical strain" in v]
    assert len(strain) == 4 and all(v.startswith("PASS") for v in strain), "\n".join(verdicts)  # end + 3 times
    assert (out / "fig14.csv").read_text().count("\n") == 4  # header + three loads
    assert (out / "fig14_kavg.png").read_bytes()[:4] == b"\x89PNG"


def test_fig18_quick_judges_3d_against_2d_and_the_phi_phi0_control(tmp_path):
    """Both Fig. 18 findings are judged (absolute loss and the phi/phi0 control, the paper's same initial
    porosity) and the exit status follows the verdicts. The verdicts themselves are not asserted: quick
    mode (40 disks / 60 spheres, 10 years, one seed) is too small for the paper's claim. Before the
    mass-consistent growth (issue 11) it passed by 4 % (3-D 5.49e7 s against 2-D 5.70e7 s to lose 0.040);
    with it the 2-D pack loses more (0.089 against 0.080) and 3-D takes 6.44e7 s against 5.60e7 s to lose
    0.0447: a FAIL of one small seed, which is why the claim is judged on full-mode ensembles
    (docs/figures.md). Over seeds 1-3 (issue 11) the first verdict is UNRESOLVED (3-D 5.3e7-8.5e7 s,
    2-D 3.4e7-6.4e7 s to lose 0.0478): seed spread; the phi/phi0 control FAILs for every seed, since the
    60-sphere box needs a mean initial overlap of 0.08-0.10 of the radius to reach 0.38 (the disks 0.04-0.05)."""
    out = tmp_path / "fig18"
    proc, verdicts = _run("fig18_3d_vs_2d.py", out)
    assert len(verdicts) == 2, proc.stdout + proc.stderr
    assert "3-D loses porosity faster" in verdicts[0], verdicts[0]
    assert all(v.split()[0].rstrip(":") in ("PASS", "FAIL", "UNRESOLVED") for v in verdicts), "\n".join(verdicts)
    assert "phi/phi0" in verdicts[1] and "final loss / phi0" in verdicts[1], verdicts[1]
    assert proc.returncode == int(any(v.startswith("FAIL") for v in verdicts)), "\n".join(verdicts)
    assert (out / "fig18_relative.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "fig18.csv").read_text().count("\n") == 3  # header + 2-D + 3-D
    assert (out / "fig18_porosity.png").read_bytes()[:4] == b"\x89PNG"
