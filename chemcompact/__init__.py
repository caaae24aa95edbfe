"""chemcompact: chemo-mechanical compaction of granular rock -- the application.

The science lives in two packages: :mod:`dem` (discrete elements with the pressure-solution
contact law) and :mod:`porescale` (pore network and Stokes permeability of a compaction stage),
both on the ground floor :mod:`chemcompact_core`. This package holds the study configuration,
the pipeline that runs a study stage by stage, the command line, sweeps, experiments and plots.
"""

import chemcompact_core as _core  # noqa: F401  (runs the Numba cache guard first)
from chemcompact_core.lazy import lazy_exports

__version__ = "0.1.0"

_EXPORTS = {
    "Config": "chemcompact.config",
    "load_config": "chemcompact.config",
    "validate": "chemcompact.config",
    "run_study": "chemcompact.pipeline",
    "main": "chemcompact.cli",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
