"""Old import path of :mod:`porescale.stokes.meshworker`, kept for one release (the same module
object); ``python -m porescale.meshworker`` still runs the helper."""
import sys

import porescale.stokes.meshworker as _module

if __name__ == "__main__":
    _module.main(sys.argv[1:])
else:
    sys.modules[__name__] = _module
