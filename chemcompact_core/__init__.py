"""The ground floor of chemcompact: what the science packages and the application share.

Errors with one-line messages (:mod:`~chemcompact_core.errors`), atomic file writes
(:mod:`~chemcompact_core.atomic`) and versioned ``.npz`` files (:mod:`~chemcompact_core.npz`), exact
disk/sphere union geometry (:mod:`~chemcompact_core.geometry`), the sample region and its porosity
(:mod:`~chemcompact_core.region`), cell grids for neighbour search (:mod:`~chemcompact_core.cells`),
Delaunay/power triangulation
(:mod:`~chemcompact_core.triangulation`) and the Numba cache guard
(:mod:`~chemcompact_core.numba_cache`). It imports numpy, scipy, numba and the standard
library only, and never :mod:`dem`, :mod:`porescale` or :mod:`chemcompact`.

Importing it (as every package with cached Numba kernels does first) drops stale Numba machine
code after a source edit and serialises cache saves of processes that compile at once, whatever
a user imports first. Numba itself is not imported here.
"""

from chemcompact_core import numba_cache as _numba_cache

_numba_cache.check()        # stale Numba machine code after a source edit can crash: drop it first
_numba_cache.guard_saves()  # two processes compiling one kernel at once must not mix up its cache entries

from chemcompact_core.atomic import atomic_path, write_text  # noqa: E402
from chemcompact_core.errors import (  # noqa: E402
    ChemcompactError, ConvergenceError, ImplausibleValueWarning, InputError, MeshError, StudyError, require,
)

__all__ = ["ChemcompactError", "ConvergenceError", "ImplausibleValueWarning", "InputError", "MeshError",
           "StudyError", "atomic_path", "require", "write_text"]
