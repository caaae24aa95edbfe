"""The distributed PETSc path started from a process outside MPI: the refinement study and a study's
stage rows on several ranks (porescale.stokes.petsc_dist.solve_on_ranks), and the memory model the
Stokes estimate line reads (porescale.stokes.petsc_dist.ranks_needed).

The solver tests run only where the PETSc extra and mpiexec are installed; the model tests always run.
"""

import math
import shutil

import pytest

import porescale.stokes as st
from chemcompact import checks
from chemcompact.pipeline import stage_row, stokes_estimate
from chemcompact_core.errors import InputError
from porescale.stage import StageSettings
from porescale.stokes import petsc as petsc_stokes
from porescale.stokes import petsc_dist
from porescale.synthetic import random_pack

needs_mpi = pytest.mark.skipif(not petsc_stokes.available() or shutil.which("mpiexec") is None,
                               reason="the PETSc extra (petsc4py, mpi4py) or mpiexec is not installed: make petsc")


@needs_mpi
def test_converged_k_on_two_ranks_is_the_builtin_k():
    """The refinement study of an 8-sphere random pack (resolutions 1.4 and 1.75, 19.9 k and ~37 k
    unknowns) with every level solved by the distributed path on 2 MPI ranks: each level's k,
    the extrapolated k and its error estimate are the built-in study's to 1e-4 (each iterative
    solve stops on the mass balance at FLUX_TOL = 1e-5; measured 3e-9 to 5e-7), with the same
    unknowns; each level's result names the ranks and has every rank's peak memory."""
    snap = random_pack(8, dim=3, phi=0.35, seed=4, hydraulic_factor=1.0)
    kw = dict(start_resolution=1.4, rtol=1e-9, max_levels=2, overlap=False)
    ref = st.converged_permeability(snap, 0, **kw)
    dist = st.converged_permeability(snap, 0, solver="petsc", ranks=2, **kw)
    assert dist["n_unknowns"] == ref["n_unknowns"] and len(ref["k_levels"]) == 2
    for kd, kb in zip(dist["k_levels"], ref["k_levels"]):
        assert kb > 0 and abs(kd / kb - 1) < 1e-4, (kd, kb)
    assert abs(dist["k"] / ref["k"] - 1) < 1e-4
    assert abs(dist["k_error"] - ref["k_error"]) < 1e-3 * ref["k_error"] + 1e-4
    res = dist["result"]
    assert "2 MPI ranks" in res.solver and res.flux_mismatch < st.FLUX_TOL
    assert len(res.mesh_stats["peak_mb_per_rank"]) == 2 and res.mesh_stats["ranks"] == 2


def test_ranks_need_the_petsc_solver_and_a_whole_number():
    """``ranks`` without solver='petsc', or not a whole number >= 1, is one line before any meshing."""
    snap = random_pack(4, dim=3, phi=0.35, seed=0, hydraulic_factor=1.0)
    with pytest.raises(InputError, match="give solver='petsc'"):
        st.level_permeability(snap, 0, 1.0, ranks=2)
    for bad in (0, 1.5, True):
        with pytest.raises(InputError, match="whole number of MPI ranks") as e:
            st.converged_permeability(snap, 0, ranks=bad)
        assert "\n" not in str(e.value)


def test_the_estimate_line_gives_the_ranks_of_the_model(monkeypatch):
    """A stage whose Stokes solve does not fit this machine: the estimate line printed before the
    solve says so and gives the ranks of this machine's memory the distributed model asks for,
    the fewest ``R`` with ``c0 + b n / R`` within the memory (here 3, the memory set between the
    model's 3- and 2-rank figures); where the meshing (the serial part) alone exceeds the memory,
    no rank count; with ``stokes_ranks = 2`` the line names the ranks and the memory is the ranks'
    and the serial part's together. Refused before any meshing (no PETSc needed)."""
    snap = random_pack(30, dim=3, phi=0.4, seed=1, hydraulic_factor=1.0)
    settings = StageSettings(network=False, stokes=True, stokes_resolution=2.0, stokes_levels=1)
    n = stokes_estimate(snap, 2.0)["n"]
    have = 0.5 * (petsc_dist.rank_memory(n, 3) + petsc_dist.rank_memory(n, 2))
    assert petsc_dist.serial_memory(n) < have < stokes_estimate(snap, 2.0)["memory"]
    monkeypatch.setattr(checks, "machine_memory", lambda: have)
    lines = []
    with pytest.raises(InputError, match="does not fit this machine"):
        stage_row(snap, settings, True, log=lines.append, measured={})
    line = next(s for s in lines if s.startswith("stage 0 stokes x: ~"))
    assert "does not fit this machine" in line and "it needs 3 MPI ranks of this machine's memory" in line, line
    assert f"{petsc_dist.rank_memory(n, 3) / 1e9:.3g} GB per rank" in line
    assert petsc_dist.ranks_needed(n, have) == 3
    monkeypatch.setattr(checks, "machine_memory", lambda: 0.9 * petsc_dist.serial_memory(n))
    lines.clear()
    with pytest.raises(InputError):
        stage_row(snap, settings, True, log=lines.append, measured={})
    assert "no MPI rank count fits" in lines[-1] and "serial meshing alone needs" in lines[-1]
    two = StageSettings(network=False, stokes=True, stokes_resolution=2.0, stokes_levels=1, stokes_solver="petsc",
                        stokes_ranks=2)
    lines.clear()
    with pytest.raises(InputError):
        stage_row(snap, two, True, log=lines.append, measured={})
    need = 2 * petsc_dist.rank_memory(n, 2) + petsc_dist.serial_memory(n)
    assert "2 MPI ranks" in lines[-1] and f"~{need / 1e9:.2g} GB" in lines[-1], lines[-1]


def test_stokes_ranks_is_checked_when_the_config_loads():
    """``[permeability] stokes_ranks`` below 1 or not an integer is one line naming the key."""
    from chemcompact.config import validate
    for bad, words in ((0, "below the allowed range"), (2.5, "wrong type")):
        with pytest.raises(InputError, match=rf"\[permeability\] stokes_ranks = .*{words}") as e:
            validate({"pack": {"dim": 3}, "permeability": {"stokes_ranks": bad}})
        assert "\n" not in str(e.value)


@needs_mpi
def test_a_study_on_two_ranks_has_the_whole_cylinder_k_beside_its_network(tmp_path, capsys):
    """The tiny whole-cylinder study of tests/test_stokes_rows.py (~75 spheres, axial flow, no-slip
    mantle, resolution 1) with ``stokes_solver = "petsc"``, ``stokes_ranks = 2``,
    ``stokes_window_grains = 0``: stage 0's row carries the whole-sample Stokes k, from the
    distributed path on 2 ranks, equal to the built-in solve of the same snapshot to 1e-4 (each
    iterative solve stops on the mass balance at 1e-5), its error estimate, and the calibrated
    network k of the same cylinder; the estimate line names the 2 ranks."""
    from tiny_studies import tiny_cylinder

    from chemcompact.cli import main
    from chemcompact.results import read_csv
    from porescale.snapshot import read_snapshot
    cfg = tmp_path / "cyl.toml"
    cfg.write_text(tiny_cylinder(seed=1003, window_grains=0, output_extra="vtk = false\n",
                                 permeability_extra='side_bc = "no-slip"\nstokes_solver = "petsc"\nstokes_ranks = 2\n'))
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    r0 = read_csv(out / "results.csv")[0]
    assert r0["stokes_window"] == 0 and r0["stokes_levels"] == 2
    snap = read_snapshot(out / "snapshots" / "stage_0000.npz")
    assert r0["stokes_window_grains"] == len(snap.centers)
    ref = st.stokes_permeability(snap, 2, resolution=1.0, side_bc="no-slip", keep_fields=False)
    assert ref.k > 0 and abs(r0["k_stokes_z_m2"] / ref.k - 1) < 1e-4, (r0["k_stokes_z_m2"], ref.k)
    assert math.isfinite(r0["k_stokes_err_z"]) and r0["k_stokes_err_z"] > 0
    assert math.isfinite(r0["k_cal_z_m2"]) and r0["k_cal_z_m2"] > 0
    assert "stage 0 stokes z: ~" in err and ", 2 MPI ranks" in err and "fits this machine" in err
    assert 'stokes_ranks = 2' in (out / "resolved_config.toml").read_text()
