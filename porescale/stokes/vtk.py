"""VTK output of a Stokes solution: the pore mesh with velocity and pressure.

Written atomically (``chemcompact_core.atomic.atomic_path``) with meshio as an
unstructured-grid ``.vtu`` file that ParaView reads directly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from chemcompact_core.atomic import atomic_path
from chemcompact_core.errors import require

__all__ = ["write_flow_vtk"]


def write_flow_vtk(path, result, domain: dict | None = None) -> Path:
    """Write ``result`` (a :class:`porescale.stokes.result.StokesResult` with fields) to ``path``.

    Point data: ``velocity`` (n, 3) [m/s] (z = 0 in 2-D so ParaView glyphs work) and
    ``pressure`` (n,) [Pa]; field data: ``permeability`` [m^2], ``axis`` and
    ``hydraulic_factor`` (the grains the flow saw were the radii times this factor); with
    ``domain`` (:func:`porescale.stage.stokes_domain`) also ``domain_lo``, ``domain_hi`` [m],
    ``window`` (1: a window of the sample, 0: the whole sample) and ``window_grains``.
    """
    import meshio

    require(result.points is not None and result.velocity is not None,
            "this Stokes result has no fields: solve with keep_fields=True and a percolating pack")
    path = Path(path)
    require(path.suffix in (".vtu", ".vtk"), f"VTK path {path} has suffix {path.suffix!r}: use .vtu or .vtk")
    dim = result.points.shape[0]
    pts = np.zeros((result.points.shape[1], 3))
    pts[:, :dim] = result.points.T
    vel = np.zeros((pts.shape[0], 3))
    vel[:, :dim] = result.velocity
    ctype = "triangle" if dim == 2 else "tetra"
    mesh = meshio.Mesh(
        pts, [(ctype, np.ascontiguousarray(result.cells.T))],
        point_data={"velocity": vel, "pressure": np.asarray(result.pressure, float)},
        field_data={"permeability": np.array([result.k]), "axis": np.array([result.axis]),
                    "hydraulic_factor": np.array([result.hydraulic_factor])},
    )
    if domain is not None:
        mesh.field_data.update(domain_lo=np.asarray(domain["lo"], float), domain_hi=np.asarray(domain["hi"], float),
                               window=np.array([int(domain["window"] is not None)]),
                               window_grains=np.array([int(domain["n_grains"])]))
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="vtu" if path.suffix == ".vtu" else "vtk")
        if path.suffix == ".vtu":
            _add_vtu_field_data(tmp, mesh.field_data)
    return path


def _add_vtu_field_data(path, data: dict) -> None:
    """meshio's VTU writer drops ``field_data``: add it as a ``<FieldData>`` block (ascii
    DataArrays of one tuple each) at the top of ``<UnstructuredGrid>``, where VTK reads it."""
    arrays = "".join(
        f'<DataArray type="{"Int64" if np.issubdtype(np.asarray(v).dtype, np.integer) else "Float64"}" '
        f'Name="{k}" NumberOfTuples="{np.asarray(v).size}" format="ascii">'
        f'{" ".join(repr(x) for x in np.asarray(v).ravel().tolist())}</DataArray>'
        for k, v in data.items())
    text = Path(path).read_text()
    tag = "<UnstructuredGrid>"
    require(tag in text, "meshio wrote no <UnstructuredGrid>: report this meshio version")
    Path(path).write_text(text.replace(tag, f"{tag}\n<FieldData>{arrays}</FieldData>", 1))
