"""Old import path of :mod:`porescale.stokes.direct`, kept for one release (the same module object)."""
import sys

import porescale.stokes.direct as _module

sys.modules[__name__] = _module
