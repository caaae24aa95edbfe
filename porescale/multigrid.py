"""Old import path of :mod:`porescale.stokes.multigrid`, kept for one release (the same module object)."""
import sys

import porescale.stokes.multigrid as _module

sys.modules[__name__] = _module
