"""Damping sub-models.

* ``dashpot``: viscous contact damping, force −2β√(m_eff k) v_rel (β = critical
  damping ratio); returns the force on particle i along the relative-velocity axis.
* ``local``: PFC local non-viscous damping, F_d = −α |F| sign(v) per component.
"""

import math

from numba import njit

__all__ = ["STATE_COLUMNS", "dashpot", "local"]

STATE_COLUMNS = 0     # per-contact state columns (dem.contact.layout): no history


@njit(cache=True, inline="always")
def dashpot(beta, k, meff, vrel):
    """Dashpot force on i for relative velocity vrel (of j w.r.t. i) along an axis."""
    if beta == 0.0:
        return 0.0
    return 2.0 * beta * math.sqrt(meff * k) * vrel


@njit(cache=True, inline="always")
def local(alpha, f, v):
    """Force component after PFC local damping: f − α |f| sign(v)."""
    if v > 0.0:
        return f - alpha * abs(f)
    if v < 0.0:
        return f + alpha * abs(f)
    return f
