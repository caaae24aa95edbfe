"""Pore-scale permeability of a compaction stage.

Reads a :class:`Snapshot` (the only thing it takes from the DEM) and computes permeability two
ways: the paper's capillary network (Zheng & Elsworth 2012, Eq. 26-31; :func:`network_permeability`)
and a Stokes solve on the real pore space (gmsh + scikit-fem; :func:`stokes_permeability`,
:func:`converged_permeability`). :func:`stage_permeability` runs both for one stage. Public names
are imported from their modules on first use (gmsh and scikit-fem only when a solve needs them).
"""

import chemcompact_core as _core  # noqa: F401,E402  (the Numba cache guard runs before any kernel of this package is compiled)
from chemcompact_core.lazy import lazy_exports

_EXPORTS = {
    "Snapshot": "porescale.snapshot",
    "write_snapshot": "porescale.snapshot",
    "StageSettings": "porescale.stage",
    "StagePermeability": "porescale.stage",
    "stage_permeability": "porescale.stage",
    "build_domains": "porescale.domains",
    "network_permeability": "porescale.network",
    "network_permeabilities": "porescale.network",
    "CONDUCTANCE_MODELS": "porescale.conductance",
    "stokes_permeability": "porescale.stokes",
    "converged_permeability": "porescale.stokes",
    "box_window": "porescale.stokes",
    "cylinder_window": "porescale.stokes",
    "write_network_vtk": "porescale.network_vtk",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
