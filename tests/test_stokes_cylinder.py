"""Stokes flow along a whole cylindrical sample (the Fig. 17 geometry) with a no-slip mantle:
Hagen-Poiseuille, the mantle's near-contact snapping, and the calls that need a window."""

import numpy as np
import pytest

from chemcompact_core.errors import InputError
from porescale.poremesh import prepare_grains
from porescale.snapshot import Cylinder
from porescale.snapshot import Snapshot
from porescale.stokes import stokes_permeability

R, H = 1e-3, 2e-3


def _cylinder(centers, radii, **kw):
    return Snapshot(np.asarray(centers, float), np.asarray(radii, float), np.array([-R, -R, 0.0]),
                    np.array([R, R, H]), loading_axis=2, shape="cylinder", cylinder_radius=R, hydraulic_factor=1.0,
                    **kw)


def test_empty_cylinder_is_hagen_poiseuille():
    """No grain in the tube (the one grain lies above it, dropped; it sets the mesh scale r = 0.4 R):
    Q = pi R^4 dP / (8 mu L), so k = Q mu L / (A dP) = R^2 / 8 with A = pi R^2. The mantle is
    meshed by straight chords (inscribed), so every level lies below and rises with resolution;
    Richardson (order 2) from resolutions 1.5 and 2 gives R^2 / 8 to +0.04 % (levels -1.9 %,
    -1.1 %); tolerance 0.5 %. Exact flux balance (a conservation law): < 1e-5."""
    snap = _cylinder([[0.0, 0.0, H + 0.5e-3]], [0.4e-3])
    exact = R * R / 8
    levels = [stokes_permeability(snap, 2, resolution=res, side_bc="no-slip", keep_fields=False) for res in (1.5, 2.0)]
    k1, k2 = (r.k for r in levels)
    assert k1 < k2 < exact
    k_rich = k2 + (k2 - k1) / ((2.0 / 1.5) ** 2 - 1)
    assert abs(k_rich / exact - 1) < 5e-3
    assert all(r.percolates and r.flux_mismatch < 1e-5 for r in levels)
    assert levels[0].mesh_stats["cross_section"] == pytest.approx(np.pi * R * R)


def test_mantle_near_contacts_are_snapped_like_a_wall():
    """The mantle is a no-slip wall for the near-contact rule (factor 1): a grain at gap 0.005 r
    (below half the band) is bridged by a filler on its radial foot point, one at 0.015 r is
    opened to >= the snap target, one at 0.3 r is left alone; a grain outside the cylinder whose
    cap inside is thinner than g_min r is dropped, one reaching in by 0.5 r is kept."""
    r = 1e-4
    cyl = Cylinder(2, (0.0, 0.0), R)
    gaps = [0.005, 0.015, 0.3]
    c = [[R - r * (1 + g), 0.0, 1e-3 * (k + 1) * 0.5] for k, g in enumerate(gaps)]
    c += [[0.0, R + r * (1 - 0.01), 1e-3], [0.0, -(R + r * 0.5), 1e-3]]
    lo, hi = np.array([-R, -R, 0.0]), np.array([R, R, H])
    ff = np.array([0.0, 0.0, 2.0])
    c2, r2, info = prepare_grains(np.array(c), np.full(len(c), r), lo, hi, face_factor=ff, cylinder=cyl)
    assert info["n_caps_dropped"] == 1
    assert info["n_faces_snapped"] == 2 and info["n_fillers"] == 1
    grains, fill = c2[:4], c2[4:]
    gap_after = (R - np.linalg.norm(grains[:3, :2], axis=1) - r2[:3]) / r
    assert gap_after[0] == pytest.approx(0.005)                 # bridged: radius kept
    assert gap_after[1] >= 0.015 and gap_after[1] >= 0.02 * 0.9   # opened out of the band
    assert gap_after[2] == pytest.approx(0.3, rel=0.2)
    assert np.linalg.norm(fill[0, :2]) == pytest.approx(R)         # filler on the mantle


def test_whole_cylinder_needs_its_axis_and_a_no_slip_mantle():
    snap = _cylinder([[0.0, 0.0, 1e-3]], [0.4e-3])
    with pytest.raises(InputError, match="no-slip"):
        stokes_permeability(snap, 2, resolution=1.0)                      # free-slip mantle: not meshed
    with pytest.raises(InputError, match="window"):
        stokes_permeability(snap, 0, resolution=1.0, side_bc="no-slip")   # across the axis: a window
