"""Old path of :mod:`chemcompact_core.geometry`, kept for one release (the same module object)."""

import sys

import chemcompact_core.geometry as _module

sys.modules[__name__] = _module
