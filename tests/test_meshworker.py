"""The mesh helper process (porescale.stokes.meshworker) and converged_permeability's overlap."""

import os

import numpy as np
import pytest

from chemcompact_core.errors import InputError
from porescale.stokes.meshworker import MeshWorker
from porescale.poremesh import build_pore_mesh
from porescale.synthetic import random_pack
from porescale.stokes import converged_permeability
from porescale.stokes.converge import predicted_unknowns
from porescale.stokes.permeability import mesh_job


def _pack():
    return random_pack(12, dim=3, phi=0.4, seed=3, hydraulic_factor=1.0)


def test_helper_mesh_is_the_in_process_mesh():
    """The helper runs build_pore_mesh on the same arguments: with one gmsh thread the mesh
    is the in-process one, node for node; its error comes back as the same one-line error;
    the predicted unknowns bound the solve's (measured 1.64-1.70 x; the overlap test below)."""
    snap = _pack()
    args, kwargs = mesh_job(snap, 0, 1.5)
    ref = build_pore_mesh(*args, **kwargs)
    with MeshWorker(1) as w:
        w.submit(1.5, *args, **kwargs)
        pm, wall, peak = w.result()
        assert np.array_equal(pm.points, ref.points) and np.array_equal(pm.cells, ref.cells)
        assert {k: len(v) for k, v in pm.boundaries.items()} == {k: len(v) for k, v in ref.boundaries.items()}
        assert wall > 0 and peak > 10e6 and pm.stats["mesh_threads"] == 1
        w.submit(-1, *args, **dict(kwargs, resolution=-1.0))
        with pytest.raises(InputError, match="resolution -1.0 is not positive"):
            w.result()


def test_helper_meshes_with_the_threads_it_is_given():
    """The helper sets the gmsh thread count where build_pore_mesh reads it
    (porescale.poremesh.build.MESH_THREADS): the mesh records the count asked for."""
    args, kwargs = mesh_job(_pack(), 0, 1.0)
    with MeshWorker(2) as w:
        w.submit(1.0, *args, **kwargs)
        pm, _, _ = w.result()
    assert pm.stats["mesh_threads"] == 2


def test_helper_killed_mid_mesh_leaves_nothing():
    """Closing the helper while it meshes (a level that turned out not to be needed) kills
    it and removes its temporary directory (the cached pore solid)."""
    snap = _pack()
    args, kwargs = mesh_job(snap, 0, 3.0)
    w = MeshWorker(1)
    w.submit(3.0, *args, **kwargs)
    w.close()
    assert w.proc.poll() is not None
    assert not os.path.exists(w.tmp)


def test_overlapped_levels_equal_sequential_levels():
    """converged_permeability with the helper meshing one level ahead gives the sequential
    run's levels bit for bit: the same meshes (one gmsh thread), and a deterministic solve
    (pyamg's set-up seeded; before, two sequential runs differed by 2e-9-1e-8). The study's
    wall time is reported beside the levels'."""
    snap = _pack()
    kw = dict(start_resolution=1.2, rtol=1e-9, max_levels=3)        # three levels, never converged
    seq = converged_permeability(snap, 1, overlap=False, **kw)
    ovl = converged_permeability(snap, 1, overlap=True, **kw)
    assert not seq["overlap"] and ovl["overlap"]
    assert seq["n_unknowns"] == ovl["n_unknowns"] and len(ovl["k_levels"]) == 3
    assert ovl["k_levels"] == seq["k_levels"]
    # the first level is meshed in-process (the helper starts on the second), the others by the helper
    assert ["t_mesh_helper" in st for st in ovl["stats_levels"]] == [False, True, True]
    assert ovl["wall"] > 0 and seq["wall"] >= 0.99 * sum(seq["wall_levels"])
    st0 = ovl["stats_levels"][0]
    assert ovl["n_unknowns"][0] <= predicted_unknowns(st0["n_nodes"], st0["n_cells"]) < 2 * ovl["n_unknowns"][0]


def test_overlapped_levels_equal_sequential_levels_2d():
    """The same in 2-D (on by default there from 20 k predicted unknowns): the levels of a
    30-disk pack bit for bit, and the predicted unknowns bound the count (measured 1.13 x)."""
    snap = random_pack(30, phi=0.5, seed=2, hydraulic_factor=0.9)
    kw = dict(start_resolution=2.0, rtol=1e-9, max_levels=3)
    seq = converged_permeability(snap, 0, overlap=False, **kw)
    ovl = converged_permeability(snap, 0, overlap=True, **kw)
    assert ovl["overlap"] and ovl["k_levels"] == seq["k_levels"] and ovl["n_unknowns"] == seq["n_unknowns"]
    st0 = ovl["stats_levels"][0]
    assert ovl["n_unknowns"][0] <= predicted_unknowns(st0["n_nodes"], st0["n_cells"], 2) < 1.5 * ovl["n_unknowns"][0]


def test_unknown_keyword_is_named():
    with pytest.raises(InputError, match=r"unknown keyword\(s\) \['resolutoin'\]"):
        converged_permeability(_pack(), 0, resolutoin=2.0)
