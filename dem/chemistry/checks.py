"""Input checks shared by the pressure-solution modules: float arrays and the dimension."""

from __future__ import annotations

import numpy as np

from chemcompact_core.errors import InputError, require

__all__ = ["as_f64", "check_dim"]


def as_f64(x, name, allow_inf=False):
    """``x`` as a contiguous float64 array; a one-line InputError when it is not numeric or not
    finite (``allow_inf``: infinities allowed, NaN not)."""
    try:
        a = np.ascontiguousarray(np.asarray(x, dtype=np.float64))
    except (TypeError, ValueError):
        raise InputError(f"{name} is not numeric: give an array of floats") from None
    ok = ~np.isnan(a) if allow_inf else np.isfinite(a)
    require(np.all(ok), f"{name} has a non-finite value: give finite numbers")
    return a


def check_dim(dim):
    """Refuse a dimension other than 2 (disks) or 3 (spheres)."""
    require(dim in (2, 3), f"dim {dim!r} is not 2 or 3: give dim=2 (disks) or dim=3 (spheres)")
