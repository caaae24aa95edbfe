"""2-D Stokes permeability: analytic and published checks (porescale.stokes)."""

import functools

import numpy as np
import pytest

from chemcompact_core.errors import InputError
from porescale.synthetic import random_pack
from porescale.snapshot import Snapshot
from porescale.square_array import square_array_drag
from porescale.stokes import converged_permeability, stokes_permeability, stokes_tensor_periodic_2d


#: Sangani & Acrivos (1982, Int. J. Multiphase Flow 8, 343), Table 1: square array of
#: cylinders, transverse flow, dimensionless drag per unit length F / (mu U) against the
#: solid fraction c, U the superficial velocity (as tabulated in Basilisk's
#: src/test/cylinders.c). Darcy: k = mu U L^2 / F, i.e. k / a^2 = (pi / c) / (F / mu U).
SANGANI_ACRIVOS_SQUARE = {0.05: 15.56, 0.1: 24.83, 0.2: 51.53, 0.3: 102.90, 0.4: 217.89,
                          0.5: 532.55, 0.6: 1.763e3, 0.7: 1.352e4, 0.75: 1.263e5}


@functools.lru_cache
def drag_square_array(c):
    """Reference F / (mu U): the table, except at c = 0.75, where the table's 1.263e5 is
    0.975 % low (test_square_array_reference_solution) and the independent fundamental-
    solution value (porescale.square_array, converged to 7 digits: 1.275316e5) is used."""
    return square_array_drag(c)[0] if c == 0.75 else SANGANI_ACRIVOS_SQUARE[c]


def k_square_array(a, c):
    """Permeability [m^2] of the square array of cylinders of radius a at solid fraction c."""
    return a * a * (np.pi / c) / drag_square_array(c)


def test_square_array_reference_solution():
    """The fundamental-solution reference (porescale.square_array: no mesh, no FE) reproduces
    Sangani & Acrivos' Table 1 to its 4 digits (measured at all nine c: |dF/F| <= 3.3e-4,
    the largest at 0.6: 1763.57 against 1.763e3), except at c = 0.75, where the table is
    0.975 % below it (1.263e5 against 1.27532e5; the FE solver, mesh-converged to 1e-5,
    gives 1.27532e5 too): the reason the FE tests use this value there. Converged: 16 and 24
    singularities per circle agree to 5e-5 at c = 0.75 (40 per circle: 1.275316e5)."""
    for c in (0.3, 0.7):
        K, res = square_array_drag(c, n_src=12, n_col=80)
        assert abs(K / SANGANI_ACRIVOS_SQUARE[c] - 1) < 5e-4 and res < 1e-5
    K16 = square_array_drag(0.75, n_src=16, n_col=120)[0]
    K = drag_square_array(0.75)
    assert abs(K16 / K - 1) < 1e-4
    assert 0.0095 < K / SANGANI_ACRIVOS_SQUARE[0.75] - 1 < 0.0100


def square_cell(a, c):
    L = np.sqrt(np.pi * a * a / c)
    return Snapshot(np.array([[L / 2, L / 2]]), np.array([a]), [0, 0], [L, L], hydraulic_factor=1.0)


def test_plane_poiseuille_slot():
    """No-slip slot of height H: k = H^2/12 (P2 velocity is exact for the parabola)."""
    H, L = 1e-4, 3e-4
    snap = Snapshot(np.zeros((0, 2)), np.zeros(0), [0, 0], [L, H])
    for io_bc in ("normal-flow", "traction"):
        r = stokes_permeability(snap, 0, resolution=2, side_bc="no-slip", io_bc=io_bc)
        assert r.percolates
        assert abs(r.k / (H * H / 12) - 1) < 1e-3
        assert abs(r.Q_out - H ** 3 / (12 * 1e-3 * L)) < 1e-3 * r.Q_out   # dP = 1 Pa, mu = 1e-3


def test_free_slip_slot_is_plug_flow_limit():
    """Free-slip sides and no grains: no wall drag, so the flux is unbounded -> k huge
    (guards against free-slip being silently applied as no-slip)."""
    H, L = 1e-4, 3e-4
    snap = Snapshot(np.array([[L / 2, H / 2]]), np.array([0.2 * H]), [0, 0], [L, H], hydraulic_factor=1.0)
    k_free = stokes_permeability(snap, 0, resolution=3).k
    k_noslip = stokes_permeability(snap, 0, resolution=3, side_bc="no-slip").k
    assert k_free > 3 * k_noslip


# Measured at the default resolution 6 (k / reference - 1; flow-through one cell, periodic cell
# with the grain centred / on the corner):
#   c = 0.05 +0.012 / +0.012 / +0.012 %   0.1 -0.010 / -0.010 / -0.010 %   0.2 -0.000 / +0.000 / +0.000 %
#   0.3 +0.002 / +0.003 / +0.005 %        0.4 -0.022 / -0.033 / -0.024 %   0.5 -0.014 / -0.040 / -0.028 %
#   0.6 -0.043 / -0.060 / -0.074 %        0.7 +0.002 / -0.008 / -0.024 %   0.75 -0.001 / -0.014 / -0.010 %
# (0.75 against the fundamental-solution value; against the table it is -0.97 %).


@pytest.mark.parametrize("c", [0.1, 0.3, 0.5, 0.6, 0.7, 0.75])
def test_square_array_flow_through_vs_sangani_acrivos(c):
    """One cell of a square array (free-slip sides = symmetry planes, normal inflow =
    exact periodic condition for this symmetric cell) at the default resolution."""
    a = 1e-4
    r = stokes_permeability(square_cell(a, c), 0, keep_fields=False)
    assert abs(r.k / k_square_array(a, c) - 1) < 0.005
    assert r.flux_mismatch < 1e-8
    assert r.mesh_stats["n_grains_changed"] == 0 and r.mesh_stats["n_fillers"] == 0


@pytest.mark.parametrize("c", [0.2, 0.5, 0.7, 0.75])
@pytest.mark.parametrize("where", ["centre", "corner"])
def test_periodic_tensor_vs_sangani_acrivos(c, where):
    """Truly periodic cell (gmsh setPeriodic + DOF identification, body force) at the
    default resolution, grain in the centre or on the corner: the table to 0.5 %,
    isotropic (k_xx = k_yy) to 0.1 %, k_xy ~ 0."""
    a = 1e-4
    L = np.sqrt(np.pi * a * a / c)
    x = [L / 2, L / 2] if where == "centre" else [0.0, 0.0]
    kt, info = stokes_tensor_periodic_2d((np.array([x]), np.array([a]), [0, 0], [L, L]), return_info=True)
    kref = k_square_array(a, c)
    assert abs(kt[0, 0] / kref - 1) < 0.005
    assert abs(kt[1, 1] / kt[0, 0] - 1) < 1e-3
    assert abs(kt[0, 1]) < 1e-4 * kref and abs(kt[0, 1] - kt[1, 0]) < 1e-6 * kref
    assert info["solver"].startswith(("PARDISO (MKL, pypardiso", "spsolve (SuperLU"))   # direct_solve, as flow-through


@pytest.mark.parametrize("c, resolution", [(0.77, 16), (0.78, 6), (np.pi / 4, 6)])
def test_periodic_tensor_near_touching_does_not_crash(c, resolution):
    """A grain on the corner at c = 0.77 must not crash the periodic mesher ('periodic mesh faces
    do not match' when snapping changes 3 of the 4 corner images). Snapping through the periodic
    images changes every image alike, up to touching (c = pi / 4); the message says so."""
    a = 1e-4
    L = np.sqrt(np.pi * a * a / c)
    where = [[0.0, 0.0]] if resolution > 6 else [[0.0, 0.0], [L / 2, L / 2], [0.1 * L, 0.37 * L]]
    for x in where:
        kt, info = stokes_tensor_periodic_2d((np.array([x]), np.array([a]), [0, 0], [L, L]),
                                             resolution=resolution, return_info=True)
        assert np.all(np.isfinite(kt)) and kt[0, 0] >= 0
        assert abs(kt[1, 1] - kt[0, 0]) <= 1e-3 * kt[0, 0] + 1e-14 * a * a
        assert "near-contact snapping" in info["message"]


@pytest.mark.parametrize("c", [0.3, 0.75])
def test_periodic_tensor_isotropic_wherever_the_grain_sits(c):
    """Square cell: the same tensor (to 0.1 %) whether the grain sits in the centre, on the
    corner, on an edge, anywhere or with its circle through a cell corner (the size function
    sees every periodic image; the cell is shifted off corner tangencies, and a small pore
    piece on a face is kept: c = 0.3 at (0.13, 0.71) L and through a corner crashed with
    unmatched face curves). Measured (all five positions, c = 0.3 and 0.75):
    |k_yy / k_xx - 1| <= 2.8e-5, spread of k_xx <= 5.3e-5."""
    a = 1e-4
    L = np.sqrt(np.pi * a * a / c)
    rl = a / L
    ks = []
    where = [[0.5, 0.5], [0.13, 0.71], [0.2, 1 - np.sqrt(rl ** 2 - 0.04)]] + ([[0, 0], [0.5, 0.02]] if c > 0.5 else [])
    for x in where:
        kt = stokes_tensor_periodic_2d((np.array([x]) * L, np.array([a]), [0, 0], [L, L]))
        assert abs(kt[1, 1] / kt[0, 0] - 1) < 1e-3
        ks.append(kt[0, 0])
    assert np.ptp(ks) < 1e-3 * np.mean(ks)
    assert abs(np.mean(ks) / k_square_array(a, c) - 1) < 0.005


def test_periodic_tensor_oblique_cell_is_symmetric():
    """Two grains on a diagonal: k_xy != 0, and Onsager symmetry k_xy = k_yx holds."""
    L = 4e-4
    c = np.array([[1e-4, 1e-4], [2.6e-4, 2.2e-4]])
    r = np.array([0.8e-4, 0.5e-4])
    kt = stokes_tensor_periodic_2d((c, r, [0, 0], [L, L]), resolution=6)
    assert abs(kt[0, 1]) > 0.02 * kt[0, 0]
    assert abs(kt[0, 1] - kt[1, 0]) < 1e-3 * abs(kt[0, 1])
    assert np.all(np.linalg.eigvalsh(0.5 * (kt + kt.T)) > 0)


def test_random_pack_flux_conservation_and_directions():
    snap = random_pack(40, phi=0.5, seed=3, hydraulic_factor=0.9)
    for axis in (0, 1):
        r = stokes_permeability(snap, axis, resolution=3)
        assert r.percolates and r.k > 0
        assert r.flux_mismatch < 1e-8                       # inlet flux = outlet flux
        assert r.velocity.shape == (r.points.shape[1], 2)


def test_non_percolating_wall_gives_zero():
    """A column of overlapping grains across the sample blocks x-flow but not y-flow."""
    L = 1e-3
    y = np.linspace(0, L, 12)
    c = np.column_stack([np.full_like(y, L / 2), y])
    snap = Snapshot(c, np.full(len(y), 0.06e-3), [0, 0], [L, L], hydraulic_factor=1.0)
    rx = stokes_permeability(snap, 0, resolution=3)
    assert rx.k == 0.0 and not rx.percolates
    assert "does not percolate" in rx.message and "\n" not in rx.message
    ry = stokes_permeability(snap, 1, resolution=3)
    assert ry.percolates and ry.k > 0


def test_mesh_convergence_small_pack():
    snap = random_pack(30, phi=0.5, seed=1, hydraulic_factor=0.9)
    out = converged_permeability(snap, 0, start_resolution=2, rtol=0.01, max_levels=5, factor=1.5)
    assert out["converged"]
    k = out["k_levels"]
    assert abs(k[-1] - k[-2]) < 0.01 * k[-1]
    assert out["n_unknowns"] == sorted(out["n_unknowns"])    # refinement adds unknowns


def test_bad_input_is_one_line_error():
    snap = random_pack(5, phi=0.3, seed=0)
    with pytest.raises(InputError, match="axis 2 is out of range"):
        stokes_permeability(snap, 2)
    with pytest.raises(InputError, match="side_bc"):
        stokes_permeability(snap, 0, side_bc="slip")


def test_scalar_block_assembly_equals_vector_assembly():
    """A and B built from the scalar P2 basis equal skfem's vector-element assembly."""
    from skfem import MeshTet, MeshTri

    from porescale.stokes.forms import assemble_2d, assemble_vector
    for m in (MeshTri().refined(2), MeshTet().refined(1)):
        dim = m.p.shape[0]
        _, _, A, B, _ = assemble_2d(m, dim)
        A2, B2 = assemble_vector(m, dim)
        assert abs(A - A2).max() < 1e-12 and abs(B - B2).max() < 1e-12


def test_window_restricts_the_domain():
    snap = random_pack(40, phi=0.5, seed=5, hydraulic_factor=0.9)
    lo, hi = snap.lo, snap.hi
    wlo, whi = lo + 0.25 * (hi - lo), lo + 0.75 * (hi - lo)
    r = stokes_permeability(snap, 1, resolution=2.5, window=(wlo, whi))
    assert r.percolates and r.k > 0
    assert np.all(r.points.min(axis=1) >= wlo - 1e-12) and np.all(r.points.max(axis=1) <= whi + 1e-12)
    with pytest.raises(InputError, match="window"):
        stokes_permeability(snap, 0, window=(whi, wlo))


@pytest.mark.parametrize("rfac", [0.6, 0.8])
def test_periodic_cell_without_open_pores_gives_zero(rfac):
    """r = 0.6 L leaves closed pockets at the corners (k = 0 up to round-off); r = 0.8 L
    leaves no pore space at all."""
    L = 1e-4
    kt = stokes_tensor_periodic_2d((np.array([[L / 2, L / 2]]), np.array([rfac * L]), [0, 0], [L, L]), resolution=3)
    assert np.all(np.abs(kt) < 1e-12 * L * L)


@pytest.mark.parametrize("seed", [1, 2])
def test_snapping_moves_k_by_less_than_one_percent(seed):
    """Dense 2-D pack (30 grains, hydraulic factor 1, 30 % of them within 1 % of touching):
    k with the default band g_min = 0.02 against a band ten times narrower (which changes
    almost nothing). Measured on seeds 1, 2, 3: -0.44 %, +0.16 %, -0.01 % (a
    pass-by-pass snapping rule: up to -2.4 %)."""
    snap = random_pack(30, phi=0.55, seed=seed, near_tangent=0.3, max_overlap=0.1, hydraulic_factor=1.0)
    r = stokes_permeability(snap, 0, resolution=3, keep_fields=False)
    r_fine = stokes_permeability(snap, 0, resolution=3, g_min=0.002, keep_fields=False)
    st = r.mesh_stats
    assert st["n_grains_changed"] + st["n_fillers"] > 3 and st["n_near_left"] == 0
    assert "near-contact snapping" in r.message and "porosity" in r.message
    assert abs(r.k / r_fine.k - 1) < 0.01


def test_symmetry_wall_gap_is_the_mirror_gap():
    """One cell of a square array at c = 0.76 has a grain-wall distance of 0.0166 a, inside
    the snapping band; shrinking the grain for it would put k +72 % off. The gap
    the flow sees is to the mirror image (0.033 a): nothing is snapped, and the
    flow-through k equals the periodic-cell k. At c = 0.77 (mirror gap 0.0199 a) the
    geometry is changed and the message says so."""
    a = 1e-4
    r = stokes_permeability(square_cell(a, 0.76), 0, resolution=6)
    assert r.mesh_stats["n_grains_changed"] == 0 and "snapping" not in r.message
    kt = stokes_tensor_periodic_2d(square_cell(a, 0.76), resolution=6)
    assert abs(r.k / kt[0, 0] - 1) < 0.005
    r77 = stokes_permeability(square_cell(a, 0.77), 0, resolution=6)
    assert r77.mesh_stats["n_grains_changed"] == 1 and "changed 1 grain radii" in r77.message
    assert r77.k < r.k


def test_hydraulic_factor_and_porosity_are_shown():
    """A 2-D Snapshot defaults to hydraulic factor 0.9. The factor shows in the repr, in every
    result and its message; the porosity is the exact one of the box when none is stored
    (never NaN)."""
    from chemcompact_core.geometry import porosity_2d
    a, c = 1e-4, 0.3
    L = np.sqrt(np.pi * a * a / c)
    snap = Snapshot(np.array([[L / 2, L / 2]]), np.array([a]), [0, 0], [L, L])
    assert snap.hydraulic_factor == 0.9 and "hydraulic_factor 0.9" in repr(snap)
    assert abs(snap.porosity - (1 - c)) < 1e-12 and "(computed)" in repr(snap)
    assert Snapshot(snap.centers, snap.radii, snap.lo, snap.hi, porosity=0.25).porosity == 0.25
    r = stokes_permeability(snap, 0, resolution=3, keep_fields=False)
    assert r.hydraulic_factor == 0.9 and "0.9 x radii" in r.message and "hydraulic_factor=0.9" in repr(r)
    _, info = stokes_tensor_periodic_2d(snap, resolution=3, return_info=True)
    assert info["hydraulic_factor"] == 0.9 and "0.9 x radii" in info["message"]
    assert abs(porosity_2d(snap.centers, snap.radii, snap.lo, snap.hi) - snap.porosity) < 1e-15
