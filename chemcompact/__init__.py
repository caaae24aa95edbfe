"""chemcompact: chemo-mechanical compaction of granular rock.

The science lives in two packages: :mod:`dem` (discrete elements with the
pressure-solution contact law) and :mod:`porescale` (pore network and Stokes
permeability of a compaction stage). This package holds what both share
(errors, atomic file writes) and the user-facing pipeline and command line.
"""

__version__ = "0.1.0"

from chemcompact import numba_cache as _numba_cache

_numba_cache.check()      # stale Numba machine code after a source edit can crash: drop it first
_numba_cache.guard_saves()  # two processes compiling one kernel at once must not mix up its cache entries
