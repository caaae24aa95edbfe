"""Old import path of :mod:`porescale.stokes.transfer`, kept for one release (the same module object)."""
import sys

import porescale.stokes.transfer as _module

sys.modules[__name__] = _module
