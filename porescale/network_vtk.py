"""VTK output of the capillary network (ParaView-readable ``.vtu``).

Points are domain centroids (z = 0 in 2-D), line cells are the flow paths
(centroid to centroid). Cell data: ``conductance`` [m^3/(s Pa)], ``k_local``
[m^2], ``flow`` [m^3/s, from the first to the second point], ``open_area``
[m^2], ``active`` (A_v > 0). Point data: ``pressure`` [Pa] (NaN where the
domain was dropped from the solve), ``porosity``, ``void_volume`` [m^3],
``inlet``/``outlet`` flags of the result's axis.
"""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from chemcompact_core.atomic import atomic_path
from porescale.network import NetworkResult, flow_faces

__all__ = ["write_network_vtk"]


def write_network_vtk(path: str | Path, result: NetworkResult) -> Path:
    """Write ``result``'s network atomically to ``path`` (``.vtu``) and return the path."""
    path = Path(path)
    dom = result.domains
    pts = np.zeros((dom.n_domains, 3))
    pts[:, :dom.dim] = dom.centroid
    _, inl, out, _, _ = flow_faces(dom, result.axis)
    with atomic_path(path, suffix=".vtu") as tmp:
        mesh = meshio.Mesh(
            points=pts,
            cells=[("line", dom.pair.astype(np.int64))],
            point_data={"pressure": np.asarray(result.pressures, float), "porosity": dom.porosity,
                        "void_volume": dom.void_volume, "inlet": inl.astype(np.int32),
                        "outlet": out.astype(np.int32)},
            cell_data={"conductance": [np.asarray(result.conductance, float)],
                       "k_local": [np.asarray(result.k_local, float)],
                       "flow": [np.asarray(result.flows, float)],
                       "open_area": [dom.open_area],
                       "active": [(dom.open_area > 0).astype(np.int32)]},
        )
        meshio.write(str(tmp), mesh, file_format="vtu")
    return path
