"""The optional PETSc back end of the 3-D Stokes solve (porescale.stokes.petsc).

The solver tests run only where the extra is installed (``make petsc``); the default install
and CI skip them. The error paths without the extra always run.
"""

import json
import os
import shutil
import subprocess
import sys

import pytest
from test_stokes_3d import k_simple_cubic, sc_cell

import porescale.stokes as st
from chemcompact_core.errors import InputError
from porescale.snapshot import write_snapshot
from porescale.stokes import petsc as petsc_stokes
from porescale.stokes import solvers
from porescale.synthetic import random_pack

needs_petsc = pytest.mark.skipif(not petsc_stokes.available(),
                                 reason="the PETSc extra (petsc4py, mpi4py) is not installed: make petsc")


@needs_petsc
def test_petsc_solve_matches_builtin_and_zick_homsy(monkeypatch):
    """Both iterative solvers on the same one-sphere simple cubic cell (resolution 3, 27.8 k
    unknowns; the direct path switched off): the same k to 1e-4 (measured 4e-7: each stops
    on the mass balance at FLUX_TOL = 1e-5), both within 2 % of Zick & Homsy (measured
    +1.24 %, the mesh's error), and PETSc's mass balance below FLUX_TOL (DIRECT_MAX_3D, read
    by porescale.stokes.solvers, set to 0: both solves stay iterative whatever its default, asserted below)."""
    monkeypatch.setattr(solvers, "DIRECT_MAX_3D", 0)
    a, c = 1e-4, 0.125
    snap = sc_cell(a, c)
    rb = st.stokes_permeability(snap, 0, resolution=3, keep_fields=False)
    rp = st.stokes_permeability(snap, 0, resolution=3, keep_fields=False, solver="petsc")
    assert rp.solver.startswith("PETSc GMRES + fieldsplit") and rb.solver.startswith("GMRES")
    assert rp.n_unknowns == rb.n_unknowns > 20_000
    assert rp.flux_mismatch < st.FLUX_TOL
    assert abs(rp.k / rb.k - 1) < 1e-4
    assert abs(rp.k / k_simple_cubic(a, c) - 1) < 0.02


@needs_petsc
@pytest.mark.skipif(shutil.which("mpiexec") is None, reason="no mpiexec")
def test_mpi_two_ranks_give_the_serial_k(tmp_path):
    """``mpiexec -n 2 python -m porescale.stokes.petsc_main`` on an 8-sphere random pack
    (resolution 1.4, 19.9 k unknowns: the iterative path) returns the built-in serial k to
    1e-4 (measured 3e-6) with its mass balance below FLUX_TOL, and exits (no rank left
    waiting at the end)."""
    snap = random_pack(8, dim=3, phi=0.35, seed=4, hydraulic_factor=1.0)
    path = write_snapshot(tmp_path / "stage_0000.npz", snap)
    ref = st.stokes_permeability(snap, 0, resolution=1.4, keep_fields=False)
    assert ref.n_unknowns > st.DIRECT_MAX_3D
    out = tmp_path / "k.json"
    run = subprocess.run(["mpiexec", "--allow-run-as-root", "--oversubscribe", "-n", "2", sys.executable, "-m",
                          "porescale.stokes.petsc_main", str(path), "--axis", "x", "--resolution", "1.4", "--out", str(out)],
                         capture_output=True, text=True, timeout=240, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert run.returncode == 0, run.stderr[-2000:]
    row = json.loads(out.read_text().splitlines()[0])
    assert row["ranks"] == 2 and "2 MPI ranks" in row["solver"]
    assert row["n_unknowns"] == ref.n_unknowns
    assert row["mass_balance"] < st.FLUX_TOL
    assert abs(row["k_m2"] / ref.k - 1) < 1e-4


def test_solver_name_and_missing_extra_give_one_line_errors(monkeypatch):
    """An unknown solver name, and 'petsc' without the extra, fail before any meshing with
    one line that says what to do."""
    snap = random_pack(4, dim=3, phi=0.35, seed=0, hydraulic_factor=1.0)
    with pytest.raises(InputError, match="'pets' is unknown: use 'builtin' or 'petsc'"):
        st.stokes_permeability(snap, 0, solver="pets")
    asked = []
    monkeypatch.setattr(petsc_stokes, "available", lambda: asked.append(1) and False)   # read by check_solver
    for call in (lambda: st.stokes_permeability(snap, 0, solver="petsc"),
                 lambda: st.converged_permeability(snap, 0, solver="petsc")):
        with pytest.raises(InputError, match="make petsc") as e:
            call()
        assert "\n" not in str(e.value)
    assert len(asked) == 2


def test_config_petsc_without_the_extra(monkeypatch):
    """``[permeability] stokes_solver = "petsc"`` is refused at load time when the extra is
    missing (not after hours of compaction), and names the fix."""
    from chemcompact.config import validate
    monkeypatch.setattr(petsc_stokes, "available", lambda: False)
    with pytest.raises(InputError, match=r"stokes_solver = \"petsc\" needs petsc4py.*make petsc"):
        validate({"pack": {"dim": 3}, "permeability": {"stokes_solver": "petsc"}})
    cfg = validate({"pack": {"dim": 3}, "permeability": {"stokes_solver": "builtin"}})
    assert cfg["permeability"]["stokes_solver"] == "builtin"


def test_old_module_command_runs_the_mpi_entry():
    """``python -m porescale.petsc_stokes`` (README, Makefile, CLI message) runs the MPI entry
    :mod:`porescale.stokes.petsc_main` (``--help`` needs no PETSc), and the old import path is
    the same module object as the new one."""
    import porescale.petsc_stokes as old
    assert old is petsc_stokes
    run = subprocess.run([sys.executable, "-m", "porescale.petsc_stokes", "--help"], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0 and "SNAPSHOT" in run.stdout.upper() and "--axis" in run.stdout, run.stderr[-2000:]


def test_row_blocks_cover_the_rows():
    """Each rank's block of rows: contiguous, covering 0..n, sizes differing by at most one."""
    import numpy as np
    for n, size in ((10, 3), (7, 7), (5, 8), (1_000_003, 4)):
        s = petsc_stokes.row_blocks(n, size)
        assert s[0] == 0 and s[-1] == n and len(s) == size + 1
        assert np.ptp(np.diff(s)) <= 1 and np.all(np.diff(s) >= 0)


def test_cli_refuses_to_run_a_study_on_several_mpi_ranks(monkeypatch, capsys, tmp_path):
    """``mpiexec -n 2 chemcompact run`` would run the whole study twice into one folder: it
    stops at once with one line pointing to the MPI entry point, and writes nothing."""
    from chemcompact.cli import main
    monkeypatch.setenv("OMPI_COMM_WORLD_SIZE", "2")
    assert main(["run", "workflows/configs/demo.toml", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip()
    assert "2 MPI ranks" in err and "python -m porescale.petsc_stokes" in err and "\n" not in err
    assert not (tmp_path / "s").exists()


@needs_petsc
def test_study_with_stokes_solver_petsc_gives_the_builtin_k(tmp_path):
    """The tiny 3-D cylinder study of tests/test_pipeline_3d.py (75 spheres, Stokes on an
    8-grain window at stage 0), run twice from one pack: ``stokes_solver = "petsc"`` gives the
    built-in study's k on every axis to 1e-4 (the same meshes; where a window has more than
    DIRECT_MAX_3D unknowns each iterative solve stops on the mass balance at 1e-5; where
    fewer, both use the same direct solve), and the config records the choice. Not marked
    ``trajectory``: both studies integrate the same compaction path, whatever the seed or
    jitter, so what is asserted is the solvers' agreement on one geometry, not a property of
    the path (measured, seed 1003: 4e-7, 5e-6, 4e-7 on x, y, z)."""
    from tiny_studies import tiny_cylinder

    from chemcompact.cli import main
    from chemcompact.results import read_csv
    ks = {}
    for solver in ("builtin", "petsc"):
        cfg = tmp_path / f"{solver}.toml"
        text = tiny_cylinder(1003, permeability_extra=f'stokes_solver = "{solver}"\n')
        cfg.write_text(text.replace("stokes_resolution = 1.0", "stokes_resolution = 1.4"))
        out = tmp_path / solver
        assert main(["run", str(cfg), "--out", str(out), "--quiet"]) == 0
        ks[solver] = read_csv(out / "results.csv")[0]
        assert f'stokes_solver = "{solver}"' in (out / "resolved_config.toml").read_text()
    for ax in "xyz":
        kb, kp = ks["builtin"][f"k_stokes_{ax}_m2"], ks["petsc"][f"k_stokes_{ax}_m2"]
        assert kb > 0 and abs(kp / kb - 1) < 1e-4, (ax, kb, kp)


def test_partition_elements_is_balanced_and_spatial():
    """Recursive coordinate bisection of 10,001 random centroids into 2, 3 and 5 parts: every
    element in one part, part sizes within one element of ``ne / parts``, and with 2 parts
    the cut is a plane normal to the longest axis (x here): the two parts' x ranges do not overlap."""
    import numpy as np

    from porescale.stokes.petsc_dist import partition_elements
    rng = np.random.default_rng(0)
    c = rng.random((3, 10_001)) * np.array([[3.0], [1.0], [1.0]])
    for k in (2, 3, 5):
        part = partition_elements(c, k)
        counts = np.bincount(part, minlength=k)
        assert counts.sum() == 10_001 and len(counts) == k
        assert counts.max() - counts.min() <= 2, counts
    part = partition_elements(c, 2)
    assert c[0, part == 0].max() <= c[0, part == 1].min()


def test_global_numbering_is_a_bijection_onto_contiguous_rank_blocks():
    """The distributed numbering of 3 velocity components (some DOFs fixed) and pressures over
    3 ranks: fixed DOFs get -1, the free ones and the pressures take 0..n-1 once each, and
    rank r's block starts[r]:starts[r+1] holds exactly the unknowns it owns, velocities first."""
    import numpy as np

    from porescale.stokes.petsc_dist import global_numbering
    rng = np.random.default_rng(1)
    ns, npr, size = 50, 12, 3
    owner_u, owner_p = rng.integers(0, size, ns), rng.integers(0, size, npr)
    free = [np.sort(rng.choice(ns, 40 - 5 * c, replace=False)) for c in range(3)]
    umap, pmap, starts, nu_rank = global_numbering(owner_u, free, owner_p, size)
    n = sum(len(f) for f in free) + npr
    allx = np.concatenate([umap[c][free[c]] for c in range(3)] + [pmap])
    assert starts[-1] == n and np.array_equal(np.sort(allx), np.arange(n))
    for c in range(3):
        fixed = np.setdiff1d(np.arange(ns), free[c])
        assert np.all(umap[c][fixed] == -1)
    for r in range(size):
        lo, hi = starts[r], starts[r + 1]
        u_r = np.concatenate([umap[c][free[c][owner_u[free[c]] == r]] for c in range(3)])
        p_r = pmap[owner_p == r]
        assert np.array_equal(np.sort(u_r), np.arange(lo, lo + nu_rank[r]))
        assert np.array_equal(np.sort(p_r), np.arange(lo + nu_rank[r], hi))


@needs_petsc
@pytest.mark.skipif(shutil.which("mpiexec") is None, reason="no mpiexec")
def test_distributed_two_ranks_give_the_serial_k(tmp_path):
    """``petsc_main --distributed`` on the 8-sphere pack of the test above (resolution 1.4,
    19.9 k unknowns), each rank assembling only its share of the elements: on 2 ranks with the
    mesh read by both, on 2 ranks each reading only its own share written by ``--partition 2``,
    and on 1 rank: the built-in serial k to 1e-4 (each solve stops on the mass balance at
    FLUX_TOL = 1e-5; measured 3e-9 to 7e-7), the same unknown count, the mass balance below
    FLUX_TOL, both ranks holding about half of the elements and rows; shares written for 2
    ranks are refused on 1 rank with one line."""
    snap = random_pack(8, dim=3, phi=0.35, seed=4, hydraulic_factor=1.0)
    path = write_snapshot(tmp_path / "stage_0000.npz", snap)
    ref = st.stokes_permeability(snap, 0, resolution=1.4, keep_fields=False)
    mesh, parts = tmp_path / "mesh.pkl", str(tmp_path / "parts")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    mpi = ["mpiexec", "--allow-run-as-root", "--oversubscribe", "-n"]
    cmd = [sys.executable, "-m", "porescale.stokes.petsc_main", str(path), "--axis", "x", "--resolution", "1.4"]
    for n, extra in ((2, ["--save-mesh", str(mesh)]), (2, ["--parts", parts]), (1, ["--mesh", str(mesh)])):
        if "--parts" in extra:
            prep = subprocess.run(cmd + ["--mesh", str(mesh), "--partition", "2", "--parts", parts],
                                  capture_output=True, text=True, timeout=120, env=env)
            assert prep.returncode == 0, prep.stderr[-2000:]
        out = tmp_path / f"k{n}.json"
        run = subprocess.run(mpi + [str(n)] + cmd + ["--distributed", "--out", str(out)] + extra,
                             capture_output=True, text=True, timeout=240, env=env)
        assert run.returncode == 0, run.stderr[-2000:]
        row = json.loads(out.read_text().splitlines()[0])
        out.unlink()
        assert row["ranks"] == n and len(row["peak_mb_per_rank"]) == n
        assert row["n_unknowns"] == ref.n_unknowns
        assert row["mass_balance"] < st.FLUX_TOL
        assert abs(row["k_m2"] / ref.k - 1) < 1e-4, (n, extra, row["k_m2"], ref.k)
        if n == 2:
            assert min(row["n_elements_per_rank"]) >= 0.49 * sum(row["n_elements_per_rank"])
            assert min(row["n_rows_per_rank"]) >= 0.45 * row["n_unknowns"]
    run = subprocess.run(mpi + ["1"] + cmd + ["--distributed", "--parts", parts], capture_output=True, text=True,
                         timeout=120, env=env)
    assert run.returncode == 2 and "holds 2 parts, not 1" in run.stderr
