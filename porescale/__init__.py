"""Pore-scale permeability of a compaction stage.

Reads a :class:`porescale.snapshot.Snapshot` (the only thing it takes from the
DEM) and computes permeability two ways: the paper's capillary network
(Zheng & Elsworth 2012, Eq. 26-31) and a Stokes solve on the real pore space
(gmsh + scikit-fem).
"""

import chemcompact_core as _core  # noqa: F401,E402  (the Numba cache guard runs before any kernel of this package is compiled)
