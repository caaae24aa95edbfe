"""`chemcompact permeability SNAPSHOT`: the Stokes levels of each k (--levels, as [permeability]
stokes_levels) and the whole sample (--window-grains 0, as stokes_window_grains = 0), on a tiny
2-D pack (25 disks, resolution 1.5: ~1-2 k unknowns per solve, well under a second each)."""

import json
import math

import numpy as np
import pytest

from chemcompact.cli import main
from porescale.snapshot import Snapshot, write_snapshot


@pytest.fixture(scope="module")
def snapshot(tmp_path_factory):
    """25 disks of radius 40 µm on a jittered 100 µm lattice: open pores along x and y."""
    rng = np.random.default_rng(4)
    g = (np.stack(np.meshgrid(np.arange(5), np.arange(5), indexing="ij"), axis=-1).reshape(-1, 2) + 0.5) * 1e-4
    centers = g + rng.uniform(-5e-6, 5e-6, g.shape)
    path = tmp_path_factory.mktemp("perm") / "stage_0000.npz"
    write_snapshot(path, Snapshot(centers, np.full(25, 4e-5), np.zeros(2), np.full(2, 5e-4), porosity=0.5))
    return path


def _row(capsys, *args):
    assert main(["permeability", *map(str, args), "--resolution", "1.5", "--quiet"]) == 0
    return json.loads(capsys.readouterr().out)


def test_levels_gives_the_error_estimate_and_keeps_the_finest_solve(snapshot, capsys):
    """--levels 1: no estimate (NaN); --levels 3: the same finest k bit for bit (the coarser levels
    only estimate its error), a finite error, and the row says 3 levels."""
    one, three = _row(capsys, snapshot, "--levels", "1"), _row(capsys, snapshot, "--levels", "3")
    assert one["stokes_levels"] == 1 and three["stokes_levels"] == 3
    for a in "xy":
        assert one[f"k_stokes_{a}_m2"] == three[f"k_stokes_{a}_m2"] > 0
        assert math.isnan(one[f"k_stokes_err_{a}"])
        assert math.isfinite(three[f"k_stokes_err_{a}"]) and 0 <= three[f"k_stokes_err_{a}"] < 1


@pytest.mark.parametrize("flag, value, words", [("--levels", "0", "[permeability] stokes_levels"),
                                                ("--levels", "6", "[permeability] stokes_levels"),
                                                ("--window-grains", "-1", "[permeability] stokes_window_grains")])
def test_out_of_range_flags_are_one_line_naming_flag_and_key(snapshot, capsys, flag, value, words):
    assert main(["permeability", str(snapshot), flag, value, "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {flag} ({words}) = {value}"), err


def test_window_grains_0_is_the_whole_sample(snapshot, capsys):
    """A box with --window-box: 0 grains solves the whole box (the k of no window), 9 a window of it."""
    whole = _row(capsys, snapshot, "--levels", "1")
    zero = _row(capsys, snapshot, "--levels", "1", "--window-box", "--window-grains", "0")
    nine = _row(capsys, snapshot, "--levels", "1", "--window-box", "--window-grains", "9")
    assert zero["stokes_window"] == whole["stokes_window"] == 0 and zero["stokes_window_grains"] == 25
    for a in "xy":
        assert zero[f"k_stokes_{a}_m2"] == whole[f"k_stokes_{a}_m2"]
    assert nine["stokes_window"] == 1 and 9 <= nine["stokes_window_grains"] < 25


def test_window_grains_0_on_a_cylinder_needs_a_no_slip_mantle(tmp_path, capsys):
    rng = np.random.default_rng(0)
    x = rng.random((40, 3)) * np.array([1.0, 1.0, 2.0]) * 1e-3
    snap = tmp_path / "cyl.npz"
    write_snapshot(snap, Snapshot(x, np.full(40, 5e-5), np.zeros(3), np.array([1.0, 1.0, 2.0]) * 1e-3,
                                  loading_axis=2, shape="cylinder", cylinder_radius=5e-4))
    assert main(["permeability", str(snap), "--window-grains", "0", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: --window-grains 0 solves the whole cylinder, with its mantle a wall: add --side-bc "
                   "no-slip, or give --window-grains >= 1 for a window"]
