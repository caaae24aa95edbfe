"""Old import path of :mod:`porescale.stokes.vtk`, kept for one release (the same module object)."""
import sys

import porescale.stokes.vtk as _module

sys.modules[__name__] = _module
