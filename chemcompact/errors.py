"""Old path of :mod:`chemcompact_core.errors`, kept for one release (the same module object)."""

import sys

import chemcompact_core.errors as _module

sys.modules[__name__] = _module
