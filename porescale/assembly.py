"""Old import path of :mod:`porescale.stokes.assemble`, kept for one release (the same module object)."""
import sys

import porescale.stokes.assemble as _module

sys.modules[__name__] = _module
