"""A 3-D cylinder study (the Fig. 17 geometry, tiny) through the whole pipeline: Stokes on a
window of the cylinder on every axis, reported in the stage row and written to VTK."""

import math

import meshio
import numpy as np
import pytest

from chemcompact.cli import main
from chemcompact.results import read_csv
from tiny_studies import tiny_cylinder



def test_cylinder_study_gives_window_stokes_k_on_three_axes_with_vtk(tmp_path):
    """75 spheres in a 0.55 x 1 mm cylinder, Stokes at stage 0 only on the cube window holding
    8 grain centres (resolution 1: 10-24 k unknowns per axis, 2.6-5.4 s each; whole test 15.8 s at
    load average ~4 on the shared 2-core machine, most of it the three Stokes solves).

    Asserted are properties, not values of one path: k > 0 and finite on all 3 axes, the window
    inside the cylinder (half cross-section diagonal <= R) with >= 8 centres, the row's window the
    VTK mesh's box, mean velocity along the flow axis, and a stage without Stokes has no window.
    Measured (seed 3): k_stokes 2.3e-11 / 1.9e-11 / 1.3e-11 m^2 (x / y / z) on a 0.458 mm cube of
    8 grains; the network k beside it is of the whole cylinder (another domain: walls, 75 grains).
    Over --perturb 3 (other seeds) k_stokes spans 1.3-2.9e-11 m^2 on every axis (an 8-grain window is
    no representative volume: x up to 43 %, z up to 124 % from p0), so only k > 0 is asserted; all 6
    variants of --perturb 5 pass, 7.6-15.9 s each (p0 pays the imports), loaded 2-core machine. One
    seed (p1, pack seed 1003) needs the GMRES fallback of a singular direct solve
    (porescale.stokes.solvers.solve_blocks): the test runs that seed. Not marked ``trajectory``: nothing asserted
    depends on the path (the same holds for every variant measured), and a variant costs 8-16 s.
    """
    cfg = tmp_path / "cyl.toml"
    cfg.write_text(tiny_cylinder(seed=1003))
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--out", str(out), "--quiet"]) == 0
    rows = read_csv(out / "results.csv")
    r0, r1 = rows[0], rows[1]
    R = 0.55e-3
    assert r0["stokes_window"] == 1 and r0["stokes_window_grains"] >= 8 and r0["side_bc"] == "free-slip"
    assert r0["cal_mirror"] == 1        # a cylinder: mirrored across its mantle and end faces
    edges = np.array([r0[f"stokes_window_{a}_m"] for a in "xyz"])
    assert np.ptp(edges) <= 1e-9 * edges.max()                                 # a cube, the same for every axis
    assert math.hypot(edges[0] / 2, edges[1] / 2) <= R * (1 + 1e-9)            # inside the cylinder
    for a, ax in zip(range(3), "xyz"):
        k = r0[f"k_stokes_{ax}_m2"]
        assert math.isfinite(k) and k > 0
        m = meshio.read(out / "vtk" / f"stokes_{ax}_0000.vtu")
        lo, hi = m.points.min(axis=0), m.points.max(axis=0)
        assert np.allclose(hi - lo, edges, rtol=1e-6)                           # the mesh is the window
        assert set(m.point_data) >= {"velocity", "pressure"} and m.cells[0].type == "tetra"
        assert np.mean(m.point_data["velocity"][:, a]) > 0                      # flow from inlet (p = 1) to outlet
        assert (out / "vtk" / f"stokes_{ax}.pvd").read_text().count("stokes_") == 1
        assert math.isfinite(r0[f"k_cal_{ax}_m2"]) and r0[f"k_cal_{ax}_m2"] > 0
        assert math.isfinite(r0[f"k_cal_window_{ax}_m2"]) and r0[f"k_cal_window_{ax}_m2"] > 0  # the window's network
        assert math.isnan(r1[f"k_cal_window_{ax}_m2"])                         # no Stokes window at stage 1
    assert math.isnan(r1["k_stokes_x_m2"]) and math.isnan(r1["stokes_window"])  # stokes_stages = [0]
    # the window's own porosity (exact on the window box), not the whole cylinder's
    from chemcompact_core.region import Region, porosity
    from porescale.snapshot import read_snapshot

    snap = read_snapshot(out / "snapshots" / "stage_0000.npz")
    lo = 0.5 * (snap.lo + snap.hi) - edges / 2
    assert r0["stokes_window_porosity"] == pytest.approx(
        porosity(snap.centers, snap.radii, Region.box(lo, lo + edges), rel_tol=1e-4), abs=2e-4)
    assert abs(r0["stokes_window_porosity"] - r0["porosity"]) > 1e-3
    assert math.isnan(r1["stokes_window_porosity"])                             # no Stokes at stage 1
    for r in (r0, r1):                                                          # free-slip mantle: outside the validated range
        assert "free_slip_mantle" in r["flags"].split(";")


def _random_snapshot(shape, n=200, seed=0):
    from porescale.snapshot import Snapshot

    rng = np.random.default_rng(seed)
    lo, hi = np.zeros(3), np.array([1.0, 1.0, 2.0])
    x = lo + rng.random((n, 3)) * (hi - lo)
    kw = dict(shape="cylinder", cylinder_radius=0.5, loading_axis=2) if shape == "cylinder" else dict(loading_axis=2)
    if shape == "cylinder":
        x = x[np.hypot(x[:, 0] - 0.5, x[:, 1] - 0.5) <= 0.45]
    return Snapshot(x, np.full(len(x), 0.05), lo, hi, **kw)


def test_stokes_domain_is_the_whole_box_unless_asked_and_a_window_in_a_cylinder():
    """The domain rule of the stage rows: box whole (or a centred window holding >= n centres when
    stokes_window_box), cylinder always a window inside it; a cylinder too small for the window
    is a one-line error naming the key (before any solve)."""
    from chemcompact_core.errors import InputError
    from chemcompact.pipeline import stage_row
    from porescale.stage import StageSettings, stokes_domain

    box = _random_snapshot("box")
    d = stokes_domain(box, StageSettings())
    assert d["window"] is None and d["n_grains"] == len(box.centers)
    d = stokes_domain(box, StageSettings(stokes_window_grains=40, stokes_window_box=True))
    assert 40 <= d["n_grains"] < len(box.centers)
    assert np.all(d["lo"] >= box.lo) and np.all(d["hi"] <= box.hi)
    d = stokes_domain(box, StageSettings(stokes_window_grains=150, stokes_window_box=True))
    assert d["n_grains"] >= 150 and np.allclose(d["hi"][:2] - d["lo"][:2], 1.0)   # x, y span the box, z grows
    cyl = _random_snapshot("cylinder")
    d = stokes_domain(cyl, StageSettings(stokes_window_grains=20))
    assert d["window"] is not None and d["n_grains"] >= 20
    assert np.hypot(*(0.5 * (d["hi"] - d["lo"])[:2])) <= 0.5 * (1 + 1e-9)
    with pytest.raises(InputError, match=r"stokes_window_grains = 500: .*ask for fewer grains"):
        stage_row(cyl, StageSettings(network=False), stokes=True, log=lambda *a: None)


def test_flags_name_the_unvalidated_configurations():
    """A box row carries no flag; a cylinder with a free-slip mantle, or a radius below 5 median
    grain radii, carries one naming why."""
    from porescale.snapshot import Snapshot
    from porescale.stage import StageSettings, stage_flags

    box, cyl = _random_snapshot("box"), _random_snapshot("cylinder")
    assert stage_flags(box, StageSettings()) == {} and stage_flags(box, StageSettings(side_bc="no-slip")) == {}
    assert stage_flags(cyl, StageSettings()) == {"free_slip_mantle": "free-slip cylinder mantle not validated"}
    assert stage_flags(cyl, StageSettings(side_bc="no-slip")) == {}                # R = 10 grain radii
    thin = Snapshot(cyl.centers, np.full(len(cyl.centers), 0.125), cyl.lo, cyl.hi, shape="cylinder",
                    cylinder_radius=0.5, loading_axis=2)                          # R = 4 grain radii
    assert stage_flags(thin, StageSettings(side_bc="no-slip")) == {
        "thin_cylinder": "cylinder radius 4 median grain radii < 5 not validated"}


def test_a_window_the_cylinder_pack_cannot_fill_is_refused_before_the_pack(tmp_path, capsys):
    """75 spheres cannot give an explicit 500-grain window: one line naming the key, before the
    pack is built (the default window shrinks to fit instead, tests/test_checks_up_front.py)."""
    cfg = tmp_path / "cyl.toml"
    cfg.write_text(tiny_cylinder(seed=3, window_grains=500))
    assert main(["run", str(cfg), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "error: [permeability] stokes_window_grains = 500: the cylinder's inscribed square prism holds" in err
    assert not (tmp_path / "out" / "pack.npz").exists()
