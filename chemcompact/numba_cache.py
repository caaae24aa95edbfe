"""Old path of :mod:`chemcompact_core.numba_cache`, kept for one release (the same module object)."""

import sys

import chemcompact_core.numba_cache as _module

sys.modules[__name__] = _module
