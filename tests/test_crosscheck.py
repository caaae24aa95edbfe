"""Capillary network vs. Stokes permeability on packs made by the DEM (docs/crosscheck.md).

Two DEM compaction sequences of 60-disk packs from ``dem.packing.generate_pack``, both under
uniaxial strain (lateral walls fixed, top wall servoed):

* ``oedometric``: Gaussian pack, mechanical loading to 20 and 60 MPa (dem.simulation);
* ``chemical``: uniform pack, pressure-solution compaction at 20 MPa, 300 C, open system,
  stages at 0, 1e7 s and 1e8 s (dem.compaction.compact, Eq. 3-25).

Every stage gets k from the network (Stokes-calibrated, Eq. 28, hydraulic radius), Eq. 31, and Stokes
(Taylor-Hood, resolution 1.5 elements per median radius, shown adequate below). The packs
use seeds (7, 8) that are NOT in the data set that fixed the bands (benchmarks/crosscheck.py,
seeds 101/102, mechanical loading only): the chemical stages also test that the band carries
over to the other compaction mechanism.

Perturbed (``--perturb``: 1e-12 jitter of the generated pack), measured over p0-p3 (the
chemical sequence at the pipeline's creep step 0.3, not the settings' default 0.1): porosity loss 0.0706 .. 0.0707
(oedometric) and 0.0497 .. 0.0501 (chemical), > 0.04; k_Stokes,x last / first 0.079 .. 0.080 and
0.174 .. 0.176 (< 0.5); the largest stage-to-stage ratio of any k 0.40 .. 0.85 (< 1); k_y / k_x at the
last stage 2.52 .. 2.55 / 2.01 .. 2.01 (Stokes, > 1.5), 2.34 .. 2.37 / 2.27 .. 2.29 (hr), 2.12 .. 2.13 /
1.95 .. 1.96 (lub) and 2.43 .. 2.46 / 2.01 .. 2.02 (calibrated) (> 1.2); every ratio inside its band with
the ranges eq28 0.137 .. 0.481, hr 0.236 .. 0.358, lub 0.770 .. 0.922 (spread <= 0.003 each); Stokes
resolution 1.5 vs 3 differs by 0.38 .. 0.56 % (< 2 %, 4x). The thresholds are the model claims above, far outside that spread.
"""

import math

import numpy as np
import pytest

from chemcompact.crosscheck import (
    box_snapshot,
    chemical_sequence,
    compare,
    dem_pack,
    lubrication_permeability,
    oedometric_sequence,
)
from porescale.network import network_permeabilities
from porescale.stokes import stokes_permeability

RES = 1.5
# k_network / k_Stokes bands established in docs/crosscheck.md from benchmarks/crosscheck.py: 18 DEM packs
# (3 PSDs x generated porosity 0.15/0.20/0.25 x seeds 101, 102; 60 disks) x 4 oedometric stages (0, 20, 40,
# 60 MPa) x 2 axes = 144 values, 2-D, hydraulic factor 0.9, hydraulic porosity 0.26-0.39. Band = observed
# [min, max] widened by a factor 1.2 each way: the largest leave-one-pack-out exceedance (a pack's ratios
# vs. the envelope of the other 17 packs) was 1.195 (eq28), 1.115 (hr), 1.15 (lub).
# "lub" is the lubrication-throat diagnostic network (porescale.crosscheck.lubrication_domains).
OBSERVED = {"eq28": (0.1057, 1.1486), "hr": (0.1313, 0.3878), "lub": (0.6208, 0.9809)}
MARGIN = 1.2
BAND = {m: (lo / MARGIN, hi * MARGIN) for m, (lo, hi) in OBSERVED.items()}


def _rows(snaps):
    rows = [compare(s, resolution=RES) for s in snaps]
    for s, r in zip(snaps, rows):
        for a, ax in enumerate("xy"):
            r[f"k_lub_{ax}"] = lubrication_permeability(s, a)
            r[f"ratio_lub_{ax}"] = r[f"k_lub_{ax}"] / r[f"k_stokes_{ax}"]
    return snaps, rows


@pytest.fixture(scope="module")
def oedometric(perturbation):
    pack = perturbation.pack(dem_pack(60, 0.2, seed=7, psd="gaussian"))
    return _rows(oedometric_sequence(pack, stresses=(2e7, 6e7)))


@pytest.fixture(scope="module")
def chemical(perturbation):
    pack = perturbation.pack(dem_pack(60, 0.2, seed=8, psd="uniform"))
    return _rows(chemical_sequence(pack, stress=20e6, temperature=573.15, stage_times=(1e7,), t_end=1e8,
                                   frac_overlap=0.3))   # the pipeline's creep step (default here 0.1)


@pytest.fixture(params=["oedometric", "chemical"])
def sequence(request, perturbation):     # perturbation: declared, the variant reaches the parametrisation
    return request.getfixturevalue(request.param)


def _measure(request, name, value):
    """Record ``value`` for the perturbation spread summary, per sequence."""
    seq = request.node.callspec.params.get("sequence", "oedometric")
    return request.getfixturevalue("perturbation").measure(f"{seq}:{name}", value)


@pytest.mark.trajectory
def test_dem_sequence_compacts(sequence, request):
    snaps, _ = sequence
    phi = [s.porosity for s in snaps]
    eps = [s.metadata["strain_axial"] for s in snaps]
    assert phi[0] > phi[1] > phi[2] and _measure(request, "porosity_loss", phi[0] - phi[2]) > 0.04
    assert 0 < eps[1] < eps[2]
    # uniaxial strain: lateral walls held, only the top (loading axis y) moved
    np.testing.assert_array_equal(snaps[2].hi[0], snaps[0].hi[0])
    assert snaps[2].hi[1] < snaps[0].hi[1]


@pytest.mark.trajectory
def test_network_and_stokes_decrease_with_compaction(sequence, request):
    _, rows = sequence
    for key in ("k_stokes_x", "k_stokes_y", "k_cal_x", "k_cal_y", "k_eq28_x", "k_eq28_y", "k_hr_x", "k_hr_y",
                "k_avg_eq31"):
        k = [r[key] for r in rows]
        assert all(v > 0 for v in k), key
        assert k[0] > k[1] > k[2], f"{key} does not decrease: {k}"
        _measure(request, f"{key}_min_stage_ratio", max(k[1] / k[0], k[2] / k[1]))
    # and strongly: the last stage has lost more than half of the Stokes permeability along x
    assert _measure(request, "k_stokes_x_last/first", rows[2]["k_stokes_x"] / rows[0]["k_stokes_x"]) < 0.5


@pytest.mark.trajectory
def test_ordering_of_directions(sequence, request):
    """Oedometric compaction: k parallel to the load (y) > perpendicular (x), Fig. 16.

    Stokes, the hydraulic-radius network and the lubrication network agree on the ordering
    (31/31 anisotropic stages of the benchmark data). Eq. 28 is not tested for it: a scalar
    per-domain permeability from n, V_void and d0 never sees the throat aperture, and in the
    data it orders the directions like Stokes in only 17 of 31 stages -- chance
    (docs/crosscheck.md).
    """
    _, rows = sequence
    first, last = rows[0], rows[-1]
    c_stokes = _measure(request, "stokes_y/x_last", last["k_stokes_y"] / last["k_stokes_x"])
    assert c_stokes > 1.5
    for m in ("cal", "hr", "lub"):     # cal: 2.44 / 2.02 measured (p0)
        assert _measure(request, f"{m}_y/x_last", last[f"k_{m}_y"] / last[f"k_{m}_x"]) > 1.2, m
    # anisotropy grows with uniaxial strain
    assert first["k_stokes_y"] / first["k_stokes_x"] < c_stokes
    assert first["k_hr_y"] / first["k_hr_x"] < last["k_hr_y"] / last["k_hr_x"]


@pytest.mark.trajectory
def test_ratio_in_established_band(sequence, request):
    _, rows = sequence
    for tag in BAND:
        v = [row[f"ratio_{tag}_{ax}"] for row in rows for ax in "xy"]
        _measure(request, f"ratio_{tag}_min", min(v))
        _measure(request, f"ratio_{tag}_max", max(v))
    for row in rows:
        for tag, (lo, hi) in BAND.items():
            for ax in "xy":
                v = row[f"ratio_{tag}_{ax}"]
                assert lo <= v <= hi, f"stage {row['stage']} {tag} {ax}: ratio {v:.3f} outside [{lo:.3f}, {hi:.3f}]"
    # the lubrication throat explains most of the gap: it is always closer to Stokes than the slit model
    for row in rows:
        for ax in "xy":
            assert abs(math.log(row[f"ratio_lub_{ax}"])) < abs(math.log(row[f"ratio_hr_{ax}"]))


# the target of the Stokes-calibrated network (porescale.throats): every ratio within 0.8 .. 1.25 and
# the anisotropy k_y / k_x within 15 % of Stokes. Measured on the 18-pack benchmark set (144 ratios):
# 0.929 .. 0.996 (median 0.968), anisotropy network / Stokes 0.975 .. 1.035 (docs/crosscheck.md).
CAL_BAND = (0.8, 1.25)
CAL_ANISO = 0.15


@pytest.mark.trajectory
def test_calibrated_network_matches_stokes(sequence, request):
    """The calibrated network gives Stokes' k on every stage and axis, and its anisotropy.

    Unlike the bands above this is the goal itself, not a measured envelope: the network's
    throats are sized by FEM solves of canonical throats, never fitted to these packs. Measured
    over p0-p3: ratios 0.916 .. 0.972 (oedometric) and 0.964 .. 0.974 (chemical);
    anisotropy network / Stokes 0.961 .. 0.999 and 1.002 .. 1.005: spread <= 0.003, two orders
    below the distance to the band edges.
    """
    _, rows = sequence
    for row in rows:
        for ax in "xy":
            v = _measure(request, f"ratio_cal_{ax}_stage{row['stage']}", row[f"ratio_cal_{ax}"])
            assert CAL_BAND[0] <= v <= CAL_BAND[1], f"stage {row['stage']} {ax}: k_cal / k_Stokes = {v:.3f}"
        a = (row["k_cal_y"] / row["k_cal_x"]) / (row["k_stokes_y"] / row["k_stokes_x"])
        assert abs(_measure(request, f"aniso_cal_stage{row['stage']}", a) - 1) <= CAL_ANISO


@pytest.mark.trajectory
def test_stokes_resolution_is_adequate(oedometric, perturbation):
    """The most compacted stage along x (narrowest throats): resolution 1.5 vs 3 within 2 %."""
    snaps, rows = oedometric
    fine = stokes_permeability(snaps[-1], 0, resolution=2 * RES, keep_fields=False)
    assert perturbation.measure("fine/coarse-1", abs(fine.k / rows[-1]["k_stokes_x"] - 1)) <= 0.02
    assert fine.n_unknowns > rows[-1]["stokes_unknowns_x"]


@pytest.mark.trajectory
def test_non_percolating_gives_zero_for_both(oedometric):
    snaps, _ = oedometric
    s = snaps[-1]
    closed = box_snapshot(s.centers, 1.3 * s.radii, s.lo, s.hi, initial_radii=s.initial_radii)
    net = network_permeabilities(closed)
    row = compare(closed, resolution=RES)
    for a, ax in enumerate("xy"):
        for model in ("calibrated", "eq28", "hydraulic_radius"):
            assert net[model][a].k == 0.0 and not net[model][a].percolates and net[model][a].message
        st = stokes_permeability(closed, a, resolution=RES, keep_fields=False)
        assert st.k == 0.0 and not st.percolates and st.message
        assert row[f"k_stokes_{ax}"] == 0.0 and row[f"k_eq28_{ax}"] == 0.0 and row[f"k_hr_{ax}"] == 0.0
        assert row[f"k_cal_{ax}"] == 0.0
        assert math.isnan(row[f"ratio_eq28_{ax}"]) and math.isnan(row[f"ratio_cal_{ax}"])
