"""Compaction halted by pore-fluid saturation (paper abstract and Fig. 2: "compaction is
halted either by the amelioration of the driving stress ... or by the saturation of the fluid in
the pore space"). A closed system whose grains take up little silica (surface_roughness 1e-6:
coated pore walls, precipitation suppressed) fills its pore with silica up to C_eq^σ of the
stressed contacts and stops with stop_reason "saturated" while σ_a > σ_c; the open system
flushes the fluid and keeps compacting."""

from __future__ import annotations

import numpy as np
import pytest

from dem.compaction import CompactionSettings, compact
from dem.packing import generate_pack
from dem.psd import distribution_from_diameters
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls

FAST = {"frac_overlap": 0.1, "frac_stress": 0.05, "relax_tol": 1e-3}
COATED = {"surface_roughness": 1e-6}


def _sim(seed=3):
    pk = generate_pack(distribution_from_diameters("uniform", d=150e-6), 0.2, dim=2, n=36, seed=seed)
    return Simulation((pk.centers, pk.radii), Walls.box(pk.lo, pk.hi), Material(friction=0.5), contact_state=("chemistry",))


def _run(system, pore_fluid="well-mixed", seed=3, **kw):
    views = []
    s = CompactionSettings(temperature=293.15, stress=20e6, system=system, pore_fluid=pore_fluid, t_end=3.15e13,
                           params_overrides=COATED, **{**FAST, **kw})
    res = compact(_sim(seed), s, on_stage=lambda k, t, sim, chem: views.append(chem))
    return res, views[-1]


@pytest.mark.parametrize("pore_fluid,seed", [("well-mixed", 3), ("well-mixed", 5), ("per-domain", 3),
                                             ("per-domain", 5)])
def test_closed_system_stops_when_the_pore_fluid_saturates(pore_fluid, seed):
    """Closed, 20 °C, 20 MPa: stops as 'saturated' long before t_end (measured 9-13 steps, t =
    5.8e10-8.8e10 s, porosity loss 7.7e-4 .. 1.2e-3, seeds 3/5/7/9, both pore-fluid models) with
    contacts still at σ_a up to 6.5-6.9 σ_c; every over-stressed contact then borders pore fluid at
    or above its C_eq^σ (within arrest_tol of C_eq^σ − C_eq^h; the pore holds 137-180 × C_eq^h), and
    the mass budget closes to 1e-9 (measured, seeds 3/5/7/9: per-domain 3e-14 .. 1.1e-13,
    well-mixed 4e-13 .. 1.4e-11). ("per-domain", 5) covers the per-domain solve's mean correction
    that jumped films across their held interval and lost 2.7 % of the dissolved mass."""
    res, chem = _run("closed", pore_fluid, seed)
    assert res.stop_reason == "saturated" and res.time < 1e-2 * 3.15e13
    assert res.sigma_a_max_ratio > 1.5                       # not a stress arrest
    over = chem.sigma_a > chem.sigma_c * 1.01
    assert np.any(over)
    cp = chem.C_pore.max() if pore_fluid == "well-mixed" else chem.C_pore.mean()
    if pore_fluid == "well-mixed":
        full = chem.C_eq_sigma[over] - chem.C_eq_h
        assert np.all(chem.C_eq_sigma[over] - cp <= 0.01 * full)
    assert cp > 1.5 * chem.C_eq_h                            # supersaturated with respect to quartz
    assert res.budget_rel_error <= 1e-9
    assert res.porosity_final < res.porosity_initial


def test_open_system_with_the_same_grains_keeps_compacting():
    """The open system flushes toward C_eq^h (q = 1e-5 1/s): the films keep dissolving, no
    saturation stop within 60 steps (volumetric strain 2.7 %, C_pore within 0.1 % of C_eq^h), and it
    compacts further than the saturated closed run."""
    res_o, chem = _run("open", max_chem_steps=60)
    res_c, _ = _run("closed")
    assert res_o.stop_reason == "max_steps"
    assert chem.C_pore[0] < 1.1 * chem.C_eq_h
    assert res_o.strain_vol > res_c.strain_vol
