"""The library route: diameters in, SI warnings, one table of step defaults, Snapshot.from_simulation."""

import warnings

import numpy as np
import pytest

from chemcompact_core.errors import ImplausibleValueWarning
from dem.compaction import CompactionSettings
from dem.psd import Bimodal, Gaussian, Linear, RadiusList, Uniform


def _caught(fn):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        out = fn()
    return out, [str(x.message) for x in w if issubclass(x.category, ImplausibleValueWarning)]


def test_distributions_from_diameters_halve_every_size():
    assert Gaussian.from_diameters(160e-6, 320e-6) == Gaussian(80e-6, 160e-6)
    assert Linear.from_diameters(100e-6, 200e-6) == Linear(50e-6, 100e-6)
    assert Uniform.from_diameters(180e-6) == Uniform(90e-6)
    assert Bimodal.from_diameters(100e-6, 180e-6, 0.3) == Bimodal(50e-6, 90e-6, 0.3)
    assert RadiusList.from_diameters([100e-6, 200e-6]).radii == (50e-6, 100e-6)


def test_si_entry_points_warn_once_on_values_meant_in_other_units():
    _, w = _caught(lambda: CompactionSettings(temperature=150, stress=20, t_end=100))   # °C, MPa, years
    assert len(w) == 3 and "below 200 K" in w[0] and "below 1 kPa" in w[1] and "below one day" in w[2]
    _, w = _caught(lambda: CompactionSettings(temperature=573.15, stress=20e6, t_end=3e9))
    assert w == []


@pytest.mark.parametrize("dim", [2, 3])
def test_library_and_pipeline_share_one_table_of_step_defaults(dim):
    from chemcompact.adapters import compaction_settings
    from chemcompact.config import validate
    from dem.step_defaults import STEP_DEFAULTS

    lib = CompactionSettings.pipeline_defaults(dim, temperature=573.15, stress=20e6)
    pipe = compaction_settings(validate({"pack": {"dim": dim}}), [1e6])
    for name in STEP_DEFAULTS[dim]:
        assert getattr(lib, name) == getattr(pipe, name) == STEP_DEFAULTS[dim][name], name
    assert lib.loading == pipe.loading == "oedometric"
    assert STEP_DEFAULTS[2]["frac_overlap"] != CompactionSettings(temperature=573.15, stress=2e7).frac_overlap


def test_snapshot_from_simulation_keeps_strains_and_the_loading_axis():
    from dem.packing import generate_pack
    from porescale.snapshot import Snapshot

    pack = generate_pack(Gaussian.from_diameters(160e-6, 320e-6), porosity=0.42, dim=3, n=40, seed=2)
    sim = pack.to_simulation()
    sim.set_strain_reference()
    sim.set_loading("oedometric", 5e6)
    sim.relax(tol=1e-3, on_fail="return")
    snap = Snapshot.from_simulation(sim, stage=3, time=10.0)
    assert snap.loading_axis == 2 and snap.dim == 3 and snap.stage == 3 and snap.time == 10.0
    e = sim.strain()
    assert abs(e[2]) > 1e-6                                         # the servo moved the z platen
    assert snap.metadata["strain_axial"] == e[2] and snap.metadata["strain_vol"] == pytest.approx(e.sum())
    np.testing.assert_array_equal(snap.centers, sim.positions)
    lo, hi = sim.box()
    np.testing.assert_array_equal(snap.lo, lo)
    np.testing.assert_array_equal(snap.hi, hi)
    assert snap.shape == "box" and snap.hydraulic_factor == 1.0
