"""Old path of :mod:`chemcompact_core.atomic`, kept for one release (the same module object)."""

import sys

import chemcompact_core.atomic as _module

sys.modules[__name__] = _module
