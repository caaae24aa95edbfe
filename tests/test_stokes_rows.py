"""Every stage row's Stokes k states its error (``k_stokes_err_<axis>`` from ``stokes_levels`` levels);
``stokes_window_grains = 0`` solves the whole sample; a Stokes solve that cannot fit this machine is
refused with one line before any solve."""

import math

import pytest

from chemcompact import checks
from chemcompact.cli import main
from chemcompact.results import read_csv, stage_columns
from chemcompact_core.errors import InputError
from porescale.stokes import SAFETY, level_error
from tiny_studies import tiny_cylinder

#: the stage table's columns in the order every existing results.csv has them: new ones only follow
COLUMNS_3D = ["stage", "time_s", "arrested", "time_nominal_s", "porosity", "hydraulic_factor", "strain_axial",
              "strain_vol", "side_bc", "cal_mirror",
              "k_cal_x_m2", "k_cal_y_m2", "k_cal_z_m2", "k_eq28_x_m2", "k_eq28_y_m2", "k_eq28_z_m2",
              "k_hr_x_m2", "k_hr_y_m2", "k_hr_z_m2", "k_stokes_x_m2", "k_stokes_y_m2", "k_stokes_z_m2",
              "stokes_window", "stokes_window_grains", "stokes_window_x_m", "stokes_window_y_m", "stokes_window_z_m",
              "k_cal_window_x_m2", "k_cal_window_y_m2", "k_cal_window_z_m2", "k_avg_eq31_m2",
              "stokes_window_porosity", "flags"]

WHOLE_CYLINDER = tiny_cylinder(seed=1003, window_grains=0, permeability_extra='side_bc = "no-slip"\n',
                               output_extra="vtk = false\n")


def test_the_error_columns_follow_every_existing_column():
    assert stage_columns(3)[:len(COLUMNS_3D)] == COLUMNS_3D
    assert stage_columns(3)[len(COLUMNS_3D):] == ["k_stokes_err_x", "k_stokes_err_y", "k_stokes_err_z",
                                                  "stokes_levels"]
    two = [c for c in COLUMNS_3D if not c.endswith(("z_m2", "z_m"))]
    assert stage_columns(2) == two + ["k_stokes_err_x", "k_stokes_err_y", "stokes_levels"]


def test_the_level_error_is_richardsons_error_of_the_finest_k():
    """On k(h) = k* (1 + c h^2) (order 2, the extrapolation's order) the estimate is SAFETY x the
    true relative error of the finest level, whatever the ratio; on order-1 data over three levels
    the observed order replaces 2 and the estimate still covers the true error."""
    k_star, c = 2.0e-11, 0.3
    for r in ([1.6, 2.0], [2.0 / 1.5, 2.0], [1.28, 1.6, 2.0]):
        k = [k_star * (1 + c / x ** 2) for x in r]
        true = abs(k[-1] - k_star) / k[-1]
        assert level_error(r, k) == pytest.approx(SAFETY * true, rel=1e-9)
    r = [1.28, 1.6, 2.0]
    k = [k_star * (1 - c / x) for x in r]
    assert level_error(r, k) >= abs(k[-1] - k_star) / k[-1]
    assert math.isnan(level_error([2.0], [1e-11])) and math.isnan(level_error([1.6, 2.0], [0.0, 0.0]))


def test_the_rank_model_of_the_petsc_path():
    """The distributed path's model (porescale.stokes.petsc_dist: per rank c0 + b n / ranks, the
    serial meshing c0 + m n in one process): the fewest ranks that fit, none when the serial part
    alone is larger than the machine."""
    from porescale.stokes import petsc_dist as pd
    n, c0, b = 1.0e6, pd.RANK_CONSTANT_BYTES, pd.RANK_BYTES_PER_UNKNOWN
    need1 = c0 + b * n
    assert checks.ranks_needed(n, need1) == 1
    assert checks.ranks_needed(n, need1 * 0.99) == 2
    have = c0 + b * n / 2.5
    p = checks.ranks_needed(n, have)
    assert pd.rank_memory(n, p) <= have < pd.rank_memory(n, p - 1) and p == 3
    assert checks.ranks_needed(n, 0.99 * pd.serial_memory(n)) is None
    assert "fits this machine (1 of 2 GB)" == checks.fit_text(n, 1e9, 2e9)
    assert "no MPI rank count fits" in checks.fit_text(n, 3e9, 0.99 * pd.serial_memory(n))
    assert "needs 2 MPI ranks" in checks.fit_text(n, 1.01 * need1, 0.99 * need1)


def test_a_2d_stage_row_carries_a_positive_finite_error_per_axis():
    """40 disks, resolution 2 (direct solves, ~1 s): two levels (2 and 2 / 1.5) per axis; the row's
    k is the plain solve at the configured resolution, bit for bit."""
    from dem.packing import generate_pack
    from dem.psd import Gaussian
    from porescale.snapshot import Snapshot
    from porescale.stage import StageSettings, stage_permeability
    from porescale.stokes import stokes_permeability

    p = generate_pack(Gaussian.from_diameters(160e-6, 320e-6), porosity=0.2, dim=2, n=40, seed=4)
    snap = Snapshot(centers=p.centers, radii=p.radii, lo=p.lo, hi=p.hi, porosity=p.porosity, hydraulic_factor=0.9)
    sp = stage_permeability(snap, StageSettings(network=False, stokes_resolution=2.0))
    assert sp.row["stokes_levels"] == 2
    for a, ax in enumerate("xy"):
        err = sp.row[f"k_stokes_err_{ax}"]
        assert math.isfinite(err) and err > 0
        assert sp.stokes_levels[a]["resolutions"] == pytest.approx([2.0 / 1.5, 2.0])
        assert sp.row[f"k_stokes_{ax}_m2"] == stokes_permeability(snap, a, resolution=2.0).k
    one = stage_permeability(snap, StageSettings(network=False, stokes_resolution=2.0, stokes_levels=1))
    assert one.row["stokes_levels"] == 1 and math.isnan(one.row["k_stokes_err_x"])
    assert one.row["k_stokes_x_m2"] == sp.row["k_stokes_x_m2"]


def test_a_whole_cylinder_row_is_the_whole_sample_solve_with_its_error(tmp_path, capsys):
    """stokes_window_grains = 0 on a 75-sphere cylinder (0.55 x 1 mm), no-slip mantle, resolution 1,
    two levels: the row's Stokes k is exactly porescale's whole-cylinder solve of the stage snapshot,
    along the axis only, beside the calibrated network of that same cylinder; its error estimate is
    finite and positive, the estimate line says it fits, the result line gives the error.
    Measured on the shared 2-core machine at load 15-20 with stale Numba caches (so: an upper bound):
    the permeability step 470 s (network of the cylinder, levels 0.8 and 1: k_stokes_z 4.31e-11 m²
    +- 12.8 %, 96 k unknowns at resolution 1; the direct solve alone 36 s), k_cal_z 4.00e-11 m²;
    test_pipeline_3d's cylinder run of the same pack takes 15.8 s at load ~4."""
    from porescale.snapshot import read_snapshot
    from porescale.stokes import stokes_permeability

    cfg = tmp_path / "cyl.toml"
    cfg.write_text(WHOLE_CYLINDER)
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    rows = read_csv(out / "results.csv")
    assert list(rows[0]) == stage_columns(3)
    r0 = rows[0]
    assert r0["stokes_window"] == 0 and r0["stokes_levels"] == 2 and r0["side_bc"] == "no-slip"
    snap = read_snapshot(out / "snapshots" / "stage_0000.npz")
    assert r0["stokes_window_grains"] == len(snap.centers)
    direct = stokes_permeability(snap, 2, resolution=1.0, side_bc="no-slip")
    assert r0["k_stokes_z_m2"] == direct.k and direct.k > 0
    assert math.isfinite(r0["k_stokes_err_z"]) and r0["k_stokes_err_z"] > 0
    assert math.isfinite(r0["k_cal_z_m2"]) and r0["k_cal_z_m2"] > 0        # the network of the same cylinder
    for ax in "xy":                                                          # across a whole cylinder: no Stokes
        assert math.isnan(r0[f"k_stokes_{ax}_m2"]) and math.isnan(r0[f"k_stokes_err_{ax}"])
    assert all(math.isnan(r0[f"k_cal_window_{ax}_m2"]) for ax in "xyz")
    assert "stage 0 stokes z: ~" in err and "fits this machine" in err
    assert f"k = {r0['k_stokes_z_m2']:.3e} m² ± " in err and "2 levels at resolution 0.8/1" in err
    assert "stokes x, y: not solved (the whole cylinder" in err
    assert math.isnan(rows[1]["k_stokes_err_z"])                              # stokes_stages = [0]


def test_a_whole_cylinder_needs_a_no_slip_mantle(tmp_path, capsys):
    cfg = tmp_path / "cyl.toml"
    cfg.write_text(WHOLE_CYLINDER.replace('side_bc = "no-slip"\n', ""))
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--out", str(out)]) == 2
    lines = [s for s in capsys.readouterr().err.splitlines() if s.startswith("error:")]
    assert lines == ['error: [permeability] stokes_window_grains = 0 solves the whole cylinder, whose mantle is a '
                     'wall: set [permeability] side_bc = "no-slip", or stokes_window_grains >= 1 for a window']
    assert not (out / "pack.npz").exists()


def test_an_oversized_stokes_solve_is_one_line_before_any_solve(tmp_path, monkeypatch, capsys):
    """Up front (before the pack) and per stage (before the first solve, no row written): one line
    naming the fix and the ranks the PETSc model asks for."""
    from chemcompact.config import load_config
    from chemcompact.folder import Paths
    from chemcompact.pipeline import STOKES_COST, run_permeability
    from porescale.stokes import converge

    cfg = tmp_path / "cyl.toml"
    cfg.write_text(WHOLE_CYLINDER)
    need = checks.stokes_memory_estimate(load_config(cfg), STOKES_COST)
    monkeypatch.setattr(checks, "machine_memory", lambda: 0.5 * need)
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--out", str(out)]) == 2
    lines = [s for s in capsys.readouterr().err.splitlines() if s.startswith("error:")]
    assert len(lines) == 1 and lines[0].startswith("error: the Stokes solve needs ~"), lines
    assert "lower [permeability] stokes_resolution or stokes_window_grains (a smaller window)" in lines[0]
    assert not (out / "pack.npz").exists()
    # the stage check: a finished compaction, the permeability step refused before its first solve
    monkeypatch.setattr(checks, "machine_memory", lambda: 1e15)
    assert main(["compact", str(cfg), "--out", str(out), "--quiet"]) == 0

    def no_solve(*a, **k):
        raise AssertionError("a Stokes solve started")

    monkeypatch.setattr(converge, "stokes_permeability", no_solve)
    monkeypatch.setattr(checks, "machine_memory", lambda: 1e3)
    with pytest.raises(InputError, match=r"^stage 0: the Stokes solve of \d+ grains at resolution 1 .* does not fit "
                                         r"this machine .*: lower \[permeability\] stokes_resolution, a smaller window"):
        run_permeability(load_config(cfg), Paths(out), log=lambda *a: None)
    assert not (out / "results.csv").exists() and not (out / "results.partial.csv").exists()
