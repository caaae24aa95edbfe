"""Angular-interval bookkeeping on circles: the Green integral of arcs, and the union of the
angular intervals of a circle that other disks (or region edges) cover.

The 2-D union area (:mod:`.union2d`) integrates ``(x dy - y dx)/2`` along the parts of every circle
that no other disk covers; these kernels keep the covered intervals and integrate the rest.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["TWO_PI", "arc_integral", "push_interval", "sort_pairs", "sort_pairs_any", "covered_integral",
           "clip_unit"]

TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------------------------
# Numba kernels: angular interval bookkeeping
# _NOT_LITERAL: a jitted caller that passes a constant (``m = 0`` before a loop of ``m = push_interval(..m..)``,
# or a ``False`` flag) makes Numba compile the callee, and everything it calls, once more for
# Literal[int](0) / Literal[bool](False). ``int(0)`` and ``bool(False)`` are plain int64 / bool: one
# compile per kernel (tests/test_numba_compile.py checks that no kernel has a literal signature).
# --------------------------------------------------------------------------------------
@njit(cache=True)
def arc_integral(cx, cy, r, a, b):
    """∫ (x dy − y dx)/2 along the circle (cx, cy, r) counter-clockwise from angle a to b."""
    return 0.5 * (r * r * (b - a) + r * cx * (math.sin(b) - math.sin(a)) - r * cy * (math.cos(b) - math.cos(a)))


@njit(cache=True)
def push_interval(lo, hi, m, center, half):
    """Append the angular interval [center − half, center + half] (split at 0/2π); return new count."""
    if half <= 0.0:
        return m
    if half >= math.pi:
        lo[m] = 0.0
        hi[m] = TWO_PI
        return m + 1
    a = (center - half) % TWO_PI
    b = a + 2.0 * half
    if b <= TWO_PI:
        lo[m] = a
        hi[m] = b
        return m + 1
    lo[m] = a
    hi[m] = TWO_PI
    lo[m + 1] = 0.0
    hi[m + 1] = b - TWO_PI
    return m + 2


@njit(cache=True)
def sort_pairs(lo, hi, m):
    """Sort the first m (lo, hi) pairs by lo in place (insertion sort: m is small)."""
    for k in range(1, m):
        a = lo[k]
        b = hi[k]
        q = k - 1
        while q >= 0 and lo[q] > a:
            lo[q + 1] = lo[q]
            hi[q + 1] = hi[q]
            q -= 1
        lo[q + 1] = a
        hi[q + 1] = b


@njit(cache=True)
def sort_pairs_any(lo, hi, m):
    if m <= 48:
        sort_pairs(lo, hi, m)
    else:
        o = np.argsort(lo[:m])
        a = lo[:m][o]
        b = hi[:m][o]
        lo[:m] = a
        hi[:m] = b


@njit(cache=True)
def covered_integral(cx, cy, r, lo, hi, m):
    """Green integral over the union of the m angular intervals of circle (cx, cy, r) (sorts them)."""
    if m == 0:
        return 0.0
    sort_pairs_any(lo, hi, m)
    tot = 0.0
    ca = lo[0]
    cb = hi[0]
    for k in range(1, m):
        a = lo[k]
        b = hi[k]
        if a > cb:
            tot += arc_integral(cx, cy, r, ca, cb)
            ca = a
            cb = b
        elif b > cb:
            cb = b
    if cb - ca >= TWO_PI:
        return math.pi * r * r
    tot += arc_integral(cx, cy, r, ca, cb)
    return tot


@njit(cache=True)
def clip_unit(c):
    if c > 1.0:
        return 1.0
    if c < -1.0:
        return -1.0
    return c

