"""Discrete element model of granular rock with a pressure-solution contact law.

Disks in 2-D and spheres in 3-D with one API (Zheng & Elsworth 2012, sections 3.1-3.2).
"""

import chemcompact_core as _core  # noqa: F401,E402  (the Numba cache guard runs before any kernel of this package is compiled)
