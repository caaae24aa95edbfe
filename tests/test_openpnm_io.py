"""A stage's network exported in OpenPNM's vocabulary, read back, and solved by OpenPNM itself."""

import numpy as np
import pytest

from chemcompact_core.errors import InputError
from porescale.network import network_permeabilities, network_permeability
from porescale.openpnm_io import from_openpnm, load_openpnm, save_openpnm, solve_darcy, to_openpnm, to_openpnm_dict
from porescale.snapshot import Snapshot
from porescale.stage import StageSettings, stage_permeability, write_stage_networks

A = 1e-4


def jittered_pack_2d(nx=12, ny=12, seed=0):
    """Dense, slightly overlapping polydisperse 2-D pack (hexagonal lattice with jitter)."""
    rng = np.random.default_rng(seed)
    c = np.array([((i + 0.5 * (j % 2) + 0.25) * A, (j * 0.866 + 0.5) * A) for j in range(ny) for i in range(nx)])
    c += rng.normal(0, 0.05 * A, c.shape)
    r = A * rng.uniform(0.45, 0.56, len(c))
    return Snapshot(centers=c, radii=r, lo=np.zeros(2), hi=np.array([(nx + 0.25) * A, ny * 0.866 * A]))


def random_pack_3d(n=200, seed=2):
    rng = np.random.default_rng(seed)
    c = rng.random((n, 3)) * 1e-3
    return Snapshot(centers=c, radii=np.full(n, 0.09e-3), lo=[0, 0, 0], hi=[1e-3] * 3, loading_axis=2)


def packs():
    return [jittered_pack_2d(), random_pack_3d()]


@pytest.mark.parametrize("snap", packs(), ids=["2d", "3d"])
def test_export_save_load_round_trip_keeps_k(tmp_path, snap):
    """Exported arrays solve back to the project's k (a plain Laplacian, to 1e-9), and survive a file."""
    res = network_permeabilities(snap)
    for model, by_axis in res.items():
        for axis, r in by_axis.items():
            assert r.percolates, r.message
            net = to_openpnm_dict(r)
            assert np.all(net.arrays["throat.conns"][:, 0] < net.arrays["throat.conns"][:, 1])
            assert net.arrays["pore.inlet"].any() and net.arrays["pore.outlet"].any()
            assert not (net.arrays["pore.inlet"] & net.arrays["pore.outlet"]).any()
            assert np.all(net.arrays["throat.hydraulic_conductance"] > 0)
            assert net.permeability(solve_darcy(net)) == pytest.approx(r.k, rel=1e-9)
            back = load_openpnm(save_openpnm(tmp_path / f"{model}_{axis}.npz", net))
            assert back.model == model and back.axis == axis and back.k == r.k
            for key, v in net.arrays.items():
                np.testing.assert_array_equal(back.arrays[key], v)


def test_whole_network_export_keeps_every_path_of_the_sample():
    snap = jittered_pack_2d()
    r = network_permeability(snap, axis=0)
    full = to_openpnm_dict(r, percolating_only=False)
    perc = to_openpnm_dict(r)
    assert full.n_pores == r.domains.n_domains and full.n_throats == r.domains.n_paths
    assert perc.n_pores == r.n_domains <= full.n_pores
    # the whole sample's void volume is there, closed throats included with g = 0
    assert full.arrays["pore.volume"].sum() == pytest.approx(r.domains.void_volume.sum(), rel=1e-12)


def test_non_percolating_and_missing_files_are_one_line_errors(tmp_path):
    c = np.array([[0.5e-4, y * 1e-4] for y in range(5)] + [[1.5e-4, y * 1e-4] for y in range(5)])
    closed = Snapshot(centers=c, radii=np.full(len(c), 0.71e-4), lo=[0, 0], hi=[2e-4, 4e-4])
    r = network_permeability(closed, axis=0)
    assert not r.percolates
    with pytest.raises(InputError, match="does not percolate"):
        to_openpnm_dict(r)
    with pytest.raises(InputError, match="does not exist"):
        load_openpnm(tmp_path / "nope.npz")


@pytest.mark.parametrize("snap", packs(), ids=["2d", "3d"])
def test_openpnm_stokes_flow_returns_the_project_network_k(snap):
    """OpenPNM's StokesFlow on the exported network gives the project's k to 1e-6 (optional dependency)."""
    op = pytest.importorskip("openpnm")
    for axis, r in network_permeabilities(snap, models=("hydraulic_radius",))["hydraulic_radius"].items():
        net = to_openpnm_dict(r)
        pn = to_openpnm(net)
        water = op.phase.Phase(network=pn)
        water["throat.hydraulic_conductance"] = net.arrays["throat.hydraulic_conductance"]
        sf = op.algorithms.StokesFlow(network=pn, phase=water)
        sf.set_value_BC(pores=pn.pores("inlet"), values=net.dp)
        sf.set_value_BC(pores=pn.pores("outlet"), values=0.0)
        sf.run()
        Q = sf.rate(pores=pn.pores("outlet"), mode="group")[0]
        assert net.permeability(Q) == pytest.approx(r.k, rel=1e-6)
        back = from_openpnm(pn, like=net)
        np.testing.assert_array_equal(back.arrays["throat.conns"], net.arrays["throat.conns"])
        assert back.permeability(solve_darcy(back)) == pytest.approx(r.k, rel=1e-9)


def test_stage_writes_one_network_file_per_model_and_axis(tmp_path):
    sp = stage_permeability(jittered_pack_2d(), StageSettings(stokes=False))
    paths = write_stage_networks(sp, tmp_path, stage=3)
    assert sorted(p.name for p in paths) == [f"network_{m}_{a}_0003.npz" for m in sorted(("calibrated", "eq28", "hydraulic_radius"))
                                             for a in "xy"]
    for p in paths:
        net = load_openpnm(p)
        assert net.k == pytest.approx(sp.network[net.model][net.axis].k, rel=0)
