"""The 3-D calibrated network on chemically compacted stages (porescale.throats, docs/network.md "Limits").

``tests/data/compacted_3d_stage11.npz`` is stage 11 of the project's own 3-D compaction
(``workflows/configs/network_3d_compacted.toml``, seed 1: 300 spheres, 40 MPa, 300 °C; whole-box
porosity 0.178, its central 60-grain ``box_window`` 0.120). Its grains overlap far deeper than a
loaded pack: edge gaps down to -0.5 r (median of the closest edge of a throat -0.32 r), which the
``isosceles_3d`` size-factor table must cover. The Stokes k of the same window (``STOKES_K``) is the
stored reference of ``benchmarks/network_3d_compacted.py`` (docs/results/network_3d_compacted.txt:
Taylor-Hood P2-P1 at resolution 1.25, free-slip faces; its two-level error estimate 8.7 / 13.8 / 15.8 %).
"""

from pathlib import Path

import numpy as np
import pytest

from porescale.mirror import window_domains
from porescale.network import network_permeability
from porescale.snapshot import read_snapshot
from porescale.stokes import box_window
from porescale.throats import (
    isosceles_lookup,
    isosceles_outside,
    load_table,
    triangle_shape,
)

SNAPSHOT = Path(__file__).with_name("data") / "compacted_3d_stage11.npz"
#: window Stokes k [m^2] along x, y, z (resolution 1.25; docs/results/network_3d_compacted.txt, stage 11)
STOKES_K = (6.111323313575190e-13, 5.823271243833554e-13, 9.582865102972238e-13)


@pytest.fixture(scope="module")
def window():
    snap = read_snapshot(SNAPSHOT)
    lo, hi = box_window(snap, 60)
    return window_domains(snap, lo, hi)


def test_table_covers_the_overlaps_of_a_compacted_stage(window):
    """The throats of the compacted window lie inside the isosceles table: lookups outside it (held at the
    table's edge) carry 5.4 % of the three-grain throat conductance (measured); with the table cut at gaps of
    -0.05 r, a loaded pack's range, they carry 82 %. Bound 10 %. The stage is compacted: the closest edge of
    the median throat overlaps by more than 0.25 r (measured 0.32 r), so the check is not vacuous."""
    assert isosceles_outside(window) < 0.10
    P, rv = window.points[window.facet_verts], window.point_radius[window.facet_verts]
    three = ((rv > 0).sum(axis=1) == 3) & (window.facet_open > 0)
    _, _, g1, _, _ = isosceles_lookup(triangle_shape(P[three])[0], rv[three])
    assert np.median(g1) < -0.25
    assert load_table()["raw"]["isosceles_3d"]["beta"][0] <= -0.45


def test_network_over_stokes_on_a_compacted_stage(window):
    """Window network / window Stokes k on the compacted stage, per axis, within the band measured on the
    compacted stages of two packs (benchmarks/network_3d_compacted.py, seeds 1 and 2, window porosity
    0.24-0.12, the 14 rows whose Stokes error estimate is <= 25 %): 1.07-2.16, this stage 1.18 / 2.16 / 2.01
    (x, y, z); seed 2 at the same stage 1.37 / 1.48. Band 0.95-2.4 (the measured range widened by 10 %).
    With the deep-overlap throats held at the table's -0.05 r edge this stage gives 1.49 / 2.67 / 2.45:
    y is outside the band."""
    ratio = np.array([network_permeability(axis=ax, domains=window).k / STOKES_K[ax] for ax in range(3)])
    assert np.all(ratio > 0.95) and np.all(ratio < 2.4), ratio


def test_deep_overlap_factor_matches_direct_fem_off_grid():
    """Two grains overlapping by 0.35 r, the third at 0.3 r from both (the commonest shape of a compacted
    throat), half-length 0.3 r: between grid points on all three axes (beta -0.45 / -0.25, lam 0.25 / 0.5,
    ell 0.2 / 0.4). Measured: direct FEM C = 0.728 (Richardson correction 1.9 %), table 0.735 (+0.9 %); the
    table's edge at a -0.05 r gap, where such throats were held, gives 0.887 (+22 %). Tolerance 6 %."""
    from benchmarks.throat_factors import resolutions, richardson
    from porescale.throats import (
        base_conductance_canonical,
        canonical_isosceles_3d,
        fem_conductance,
        size_factor,
    )

    beta, lam, ell = -0.35, 0.3, 0.3
    res = resolutions("isosceles_3d", beta, lam)
    (g1, _), (g2, _) = (fem_conductance(canonical_isosceles_3d(beta, lam, ell), r) for r in res)
    c_fem = richardson(g1, g2, *res) / base_conductance_canonical("isosceles_3d", beta, lam, ell)
    assert size_factor("isosceles_3d", [beta], [lam], [ell])[0] == pytest.approx(c_fem, rel=0.06)
