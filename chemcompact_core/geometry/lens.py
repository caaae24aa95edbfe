"""The overlap lens of two grains: area of two overlapping disks, volume of two overlapping spheres.

The one home of the lens formulas (the pair overlap of Zheng & Elsworth 2012, Appendix A):
:func:`lens_area` and :func:`lens_volume` (vectorised, checked input), :func:`lens_area_open`
(vectorised, no checks: radii 0 allowed) and :func:`lens_measure` (a scalar Numba kernel, area × t
in 2-D or volume in 3-D, for other kernels to call). A distance inside ``|r1 - r2|`` gives the
smaller grain, beyond ``r1 + r2`` zero.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from chemcompact_core.errors import require

__all__ = ["lens_area", "lens_area_open", "lens_measure", "lens_volume"]


def lens_area(r1, r2, d):
    """Area (m²) of the overlap lens of two disks of radii r1, r2 at centre distance d (vectorised)."""
    r1 = np.asarray(r1, dtype=np.float64)
    r2 = np.asarray(r2, dtype=np.float64)
    d = np.abs(np.asarray(d, dtype=np.float64))
    require(bool(np.all(r1 > 0) and np.all(r2 > 0)), "lens_area radius is not positive: give r1, r2 > 0")
    r1, r2, d = np.broadcast_arrays(r1, r2, d)
    out = np.zeros(r1.shape)
    inside = d <= np.abs(r1 - r2)
    out[inside] = np.pi * np.minimum(r1, r2)[inside] ** 2
    part = (~inside) & (d < r1 + r2)
    a, b, s = r1[part], r2[part], d[part]
    ca = np.clip((s * s + a * a - b * b) / (2 * s * a), -1, 1)
    cb = np.clip((s * s + b * b - a * a) / (2 * s * b), -1, 1)
    k = np.clip((-s + a + b) * (s + a - b) * (s - a + b) * (s + a + b), 0, None)
    out[part] = a * a * np.arccos(ca) + b * b * np.arccos(cb) - 0.5 * np.sqrt(k)
    return out if out.ndim else float(out)


def lens_area_open(d, a, b):
    """Area of the intersection of two disks of radii a, b at centre distance d (vectorised), without
    input checks: zero radii and d = 0 give the limits (the throat sections of :mod:`porescale.throats`
    have vertex disks of radius 0)."""
    d = np.maximum(d, 1e-300)
    full = d <= np.abs(a - b)
    none = d >= a + b
    ca = np.clip((d * d + a * a - b * b) / (2 * d * np.maximum(a, 1e-300)), -1, 1)
    cb = np.clip((d * d + b * b - a * a) / (2 * d * np.maximum(b, 1e-300)), -1, 1)
    k = (-d + a + b) * (d + a - b) * (d - a + b) * (d + a + b)
    lens = a * a * np.arccos(ca) + b * b * np.arccos(cb) - 0.5 * np.sqrt(np.maximum(k, 0.0))
    return np.where(none, 0.0, np.where(full, np.pi * np.minimum(a, b) ** 2, lens))


def lens_volume(r1, r2, d):
    """Volume (m³) of the overlap lens of two spheres of radii r1, r2 at centre distance d (vectorised)."""
    r1 = np.asarray(r1, dtype=np.float64)
    r2 = np.asarray(r2, dtype=np.float64)
    d = np.abs(np.asarray(d, dtype=np.float64))
    require(bool(np.all(r1 > 0) and np.all(r2 > 0)), "lens_volume radius is not positive: give r1, r2 > 0")
    r1, r2, d = np.broadcast_arrays(r1, r2, d)
    out = np.zeros(r1.shape)
    inside = d <= np.abs(r1 - r2)
    out[inside] = 4.0 / 3.0 * np.pi * np.minimum(r1, r2)[inside] ** 3
    part = (~inside) & (d < r1 + r2)
    a, b, s = r1[part], r2[part], d[part]
    out[part] = np.pi * (a + b - s) ** 2 * (s * s + 2 * s * b - 3 * b * b + 2 * s * a + 6 * a * b - 3 * a * a) / (12 * s)
    return out if out.ndim else float(out)


@njit(cache=True)
def lens_measure(a, b, s, dim, t):
    """Overlap lens of radii a, b at centre distance s: volume (3-D) or area × t (2-D); the scalar
    Numba form of :func:`lens_volume` / :func:`lens_area` for kernels (same formulas)."""
    if s <= abs(a - b):
        m = min(a, b)
        return 4.0 / 3.0 * math.pi * m ** 3 if dim == 3 else t * math.pi * m * m
    if s >= a + b:
        return 0.0
    if dim == 3:
        return math.pi * (a + b - s) ** 2 * (s * s + 2 * s * b - 3 * b * b + 2 * s * a + 6 * a * b - 3 * a * a) / (12 * s)
    ca = min(max((s * s + a * a - b * b) / (2 * s * a), -1.0), 1.0)
    cb = min(max((s * s + b * b - a * a) / (2 * s * b), -1.0), 1.0)
    k = max((-s + a + b) * (s + a - b) * (s - a + b) * (s + a + b), 0.0)
    return t * (a * a * math.acos(ca) + b * b * math.acos(cb) - 0.5 * math.sqrt(k))
