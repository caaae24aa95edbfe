"""Stokes-calibrated throat conductances (porescale.throats, docs/network.md "calibrated").

The size-factor table (porescale/data/throat_factors.json, benchmarks/throat_factors.py) must
reproduce a direct FEM Stokes solve of a canonical throat that is NOT one of its grid points,
to within the interpolation error; the free-slip wall rule (half of the mirrored two-disk
throat) must agree with a direct solve of a disk beside a free-slip wall.
"""

import numpy as np
import pytest

from porescale.throats import (
    triangle_shape,
    base_conductance_canonical,
    canonical_isosceles_3d,
    canonical_pair_2d,
    canonical_wall_2d,
    fem_conductance,
    isosceles_factor,
    isosceles_triangle,
    load_table,
    size_factor,
)


def _fem(snap, side_bc="free-slip"):
    """Richardson-extrapolated FEM conductance at the table's 2-D resolutions (4, 6)."""
    (g1, _), (g2, _) = (fem_conductance(snap, r, side_bc) for r in (4.0, 6.0))
    return g2 + (g2 - g1) / ((6.0 / 4.0) ** 2 - 1.0)


def test_table_records_its_fem_settings():
    t = load_table()["raw"]
    for name in ("pair_2d", "wall_2d", "lattice_3d", "isosceles_3d"):
        assert t[name]["fem"]["elements"] == "Taylor-Hood P2-P1" and t[name]["fem"]["g_min"] == 0.0
        # the FEM and the base integral agree in the lubrication limit: C -> 1 as the gap closes
        C = np.asarray(t[name]["C"])
        assert np.all(C > 0.3) and np.all(C < 3.0)
    c_small = np.asarray(t["pair_2d"]["C"])[0]
    assert np.all(np.abs(c_small - 1.0) < 0.01)


def test_interpolated_factor_matches_direct_fem_off_grid():
    """Gap 0.13 r1, radius ratio 1.5, half-length 0.6 r1: between grid points on all three axes.

    Interpolation error, measured: the table's neighbours (w 0.1/0.2, rho 1/2, ell 0.5/0.7) span
    C = 0.943 .. 0.976, the direct solve gives C = 0.967 and the table 0.965 (-0.22 %); the FEM
    levels differ by < 0.1 % (Richardson correction). Tolerance 1 %: 4x the measured error, and
    3x smaller than the C range of the neighbours (a wrong axis or lookup would exceed it).
    """
    w, rho, ell = 0.13, 1.5, 0.6
    g_fem = _fem(canonical_pair_2d(w, rho, ell))
    g_net = base_conductance_canonical("pair_2d", w, rho, ell) * size_factor("pair_2d", [w], [rho], [ell])[0]
    assert g_net == pytest.approx(g_fem, rel=0.01)


def test_free_slip_wall_is_half_the_mirrored_throat():
    """A disk at gap w from a free-slip wall = half of two disks at gap 2 w (the mirror image).

    Direct solve of the disk-wall cell (free-slip walls) against the calibrated mirror rule:
    measured difference 0.35 %; the no-slip wall table against its direct solve: 0.1 %.
    Tolerance 1 % (the interpolation bound above).
    """
    w, ell = 0.15, 0.6
    g_fem = _fem(canonical_wall_2d(w, ell), "free-slip")
    g_rule = 0.5 * base_conductance_canonical("pair_2d", 2 * w, 1.0, ell) * size_factor(
        "pair_2d", [2 * w], [1.0], [ell])[0]
    assert g_rule == pytest.approx(g_fem, rel=0.01)
    # and a no-slip wall carries about a quarter of it (Poiseuille: h^3/12 against (2h)^3/24)
    g_ns = _fem(canonical_wall_2d(w, ell), "no-slip")
    assert 0.2 < g_ns / g_fem < 0.3      # measured 0.254
    g_tab = base_conductance_canonical("wall_2d", w, 1.0, ell) * size_factor("wall_2d", [w], [ell])[0]
    assert g_tab == pytest.approx(g_ns, rel=0.01)


@pytest.mark.parametrize("beta, lam, ell", [(0.4, 0.06, 0.55), (0.07, 0.35, 0.3)])
def test_isosceles_factor_matches_direct_fem_off_grid(beta, lam, ell):
    """Two close edges and a far one, and one close edge and two far ones, between grid points on all
    three axes. Measured: table / direct FEM C = +4.7 % and +1.9 % (the neighbours span C 0.78-1.44
    and 0.68-1.02); the two FEM levels differ by < 2 %. Tolerance 8 %. The facet lookup (edge gaps
    sorted and matched to the isosceles family) must give the table value itself for an isosceles throat."""
    from benchmarks.throat_factors import resolutions, richardson

    res = resolutions("isosceles_3d", beta, lam)
    (g1, _), (g2, _) = (fem_conductance(canonical_isosceles_3d(beta, lam, ell), r) for r in res)
    c_fem = richardson(g1, g2, *res) / base_conductance_canonical("isosceles_3d", beta, lam, ell)
    side, _ = triangle_shape(isosceles_triangle(beta, lam))
    c_net = isosceles_factor(side[:, [1, 2, 0]], np.ones((1, 3)), np.array([ell]))[0]   # any vertex order
    assert c_net == pytest.approx(size_factor("isosceles_3d", [beta], [lam], [ell])[0], rel=1e-12)
    assert c_net == pytest.approx(c_fem, rel=0.08)
