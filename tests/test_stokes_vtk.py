"""VTK output of the Stokes fields reads back with meshio."""

import meshio
import numpy as np

from porescale.synthetic import random_pack
from porescale.stokes import stokes_permeability, write_flow_vtk


def test_vtk_roundtrip(tmp_path):
    snap = random_pack(10, phi=0.4, seed=2, hydraulic_factor=0.9)
    r = stokes_permeability(snap, 0, resolution=2)
    path = write_flow_vtk(tmp_path / "flow.vtu", r)
    m = meshio.read(path)
    assert m.points.shape == (r.points.shape[1], 3)
    assert m.point_data["velocity"].shape == (len(m.points), 3)
    assert np.allclose(m.point_data["velocity"][:, :2], r.velocity)
    assert np.allclose(m.point_data["pressure"], r.pressure)
    # the k in the file says which grains the flow saw (an unstated factor 0.9 gives 2.35 x k);
    # read by VTK itself (meshio's VTU reader ignores field data)
    import pyvista as pv
    fd = pv.read(path).field_data
    assert fd["hydraulic_factor"][0] == 0.9 == r.hydraulic_factor
    assert fd["permeability"][0] == r.k and fd["axis"][0] == 0
    # inlet at p = 1 Pa, outlet at 0
    assert abs(m.point_data["pressure"].max() - 1.0) < 0.05 and abs(m.point_data["pressure"].min()) < 0.05
    assert not list(tmp_path.glob(".flow.vtu.*"))            # no temp file left behind
