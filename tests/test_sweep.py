"""`chemcompact sweep` over a 2-worker Dask LocalCluster merges the studies' stage tables."""

import csv

import pytest

from chemcompact.cli import main
from chemcompact.results import read_csv

CFG = """
[pack]
dim = 2
n_grains = 25
porosity = 0.2
seed = {seed}
[loading]
stress_MPa = 30.0
temperature_C = {temp}
[stages]
t_end_years = 0.02
n_stages = 1
t_first_s = 1.0e5
[permeability]
stokes = false
[output]
vtk = false
plots = false
"""


@pytest.mark.trajectory
def test_sweep_on_two_worker_local_cluster_merges_tables(perturbation, tmp_path):
    """Over pack seeds 1, 1001, 2001, 3001 (p0-p3): porosity lost at 300 C is 89 .. 120 times that
    at 150 C (1.0e-5 .. 3.7e-5, > 0): the ordering holds far outside the spread."""
    configs = []
    seed = perturbation.seed(1)
    for name, temp in (("cool", 150.0), ("hot", 300.0)):
        p = tmp_path / f"{name}.toml"
        p.write_text(CFG.format(seed=seed, temp=temp))
        configs.append(str(p))
    out = tmp_path / "sweep"
    assert main(["sweep", *configs, "--out", str(out), "--workers", "2", "--quiet"]) == 0
    with open(out / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["study"] for r in rows} == {"cool", "hot"}
    for name in ("cool", "hot"):
        own = read_csv(out / name / "results.csv")
        mine = [r for r in rows if r["study"] == name]
        assert len(mine) == len(own) >= 2
        assert [float(r["porosity"]) for r in mine] == [r["porosity"] for r in own]
    # same pack, hotter -> more porosity lost over the same time (Arrhenius rates, lower sigma_c)
    final = {n: float([r for r in rows if r["study"] == n][-1]["porosity"]) for n in ("cool", "hot")}
    first = {n: float([r for r in rows if r["study"] == n][0]["porosity"]) for n in ("cool", "hot")}
    assert first["hot"] - final["hot"] > first["cool"] - final["cool"] > 0
