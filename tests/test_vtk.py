"""VTK files read back with meshio and pyvista; the pvd lists the files with times."""

import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pytest

from chemcompact_core.errors import InputError
from dem.vtk import PVDSeries, write_contacts, write_particles, write_walls


def test_particles_contacts_walls_and_series(tmp_path):
    pv = pytest.importorskip("pyvista")
    rng = np.random.default_rng(0)
    c = rng.random((6, 2))
    r = np.linspace(0.1, 0.2, 6)
    vel = rng.random((6, 2))
    stress = rng.random((6, 2, 2))
    mat = np.array([0, 1, 0, 1, 2, 2])
    fp = write_particles(tmp_path / "p_0.vtu", c, r, velocity=vel, force=-vel, stress=stress, material=mat,
                         extra={"concentration": np.arange(6.0)})
    pairs = np.array([[0, 1], [1, 2], [3, 5]])
    fc = write_contacts(tmp_path / "c_0.vtu", c, pairs, normal_force=[1.0, 2.0, 3.0], overlap=[1e-3, 2e-3, 0],
                        extra={"area": [0.1, 0.2, 0.3], "state": np.ones((3, 2))})
    fw = write_walls(tmp_path / "w.vtu", [0, 0], [1, 1])
    fcyl = write_walls(tmp_path / "cyl.vtu", [0, 0, 0], [2, 2, 4], shape="cylinder", cylinder_radius=1.0)

    m = meshio.read(fp)
    assert np.allclose(m.points[:, :2], c) and np.all(m.points[:, 2] == 0)
    assert np.allclose(m.point_data["radius"], r)
    assert np.allclose(m.point_data["velocity"][:, :2], vel)
    assert np.allclose(m.point_data["stress"].reshape(6, 3, 3)[:, :2, :2], stress)
    assert np.array_equal(m.point_data["material"], mat)
    g = pv.read(fp)
    assert g.n_points == 6 and g.n_cells == 6
    assert np.allclose(g.point_data["concentration"], np.arange(6.0))
    assert np.allclose(g.point_data["force"][:, :2], -vel)

    m = meshio.read(fc)
    assert np.array_equal(m.cells_dict["line"], pairs)
    assert np.allclose(m.cell_data["normal_force"][0], [1, 2, 3])
    g = pv.read(fc)
    assert g.n_cells == 3 and np.allclose(g.cell_data["area"], [0.1, 0.2, 0.3])
    assert np.allclose(g.cell_data["overlap"], [1e-3, 2e-3, 0])
    assert pv.read(fw).n_cells == 4 and pv.read(fcyl).bounds[5] == pytest.approx(4.0)

    s = PVDSeries(tmp_path / "run.pvd")
    s.add(0.0, fp)
    s.add(0.0, fc, part=1)
    fp2 = write_particles(tmp_path / "p_1.vtu", c, r)
    s.add(3600.0, fp2)
    root = ET.parse(tmp_path / "run.pvd").getroot()
    rows = [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]
    assert rows == [(0.0, "p_0.vtu"), (0.0, "c_0.vtu"), (3600.0, "p_1.vtu")]
    assert len(PVDSeries(tmp_path / "run.pvd", resume=True)) == 3
    reader = pv.get_reader(str(tmp_path / "run.pvd"))
    assert list(reader.time_values) == [0.0, 3600.0]
    assert not list(tmp_path.glob(".*"))  # no temp files left behind


def test_bad_input(tmp_path):
    with pytest.raises(InputError, match="one radius per grain"):
        write_particles(tmp_path / "p.vtu", np.zeros((3, 2)), [1.0, 2.0])
    with pytest.raises(InputError, match="vtu"):
        write_particles(tmp_path / "p.vtk", np.zeros((1, 2)), [1.0])
    with pytest.raises(InputError, match="one per contact"):
        write_contacts(tmp_path / "c.vtu", np.zeros((3, 2)), [[0, 1]], overlap=[1.0, 2.0])
