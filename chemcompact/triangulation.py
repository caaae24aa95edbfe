"""Old path of :mod:`chemcompact_core.triangulation`, kept for one release (the same module object)."""

import sys

import chemcompact_core.triangulation as _module

sys.modules[__name__] = _module
