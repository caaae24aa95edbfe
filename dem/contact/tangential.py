"""Linear tangential spring with Coulomb slip.

The spring displacement u_s (history, a vector in the contact plane) grows by
the relative tangential velocity × dt; the force on i is F_s = k_s u_s, capped at
μ F_n by rescaling u_s (slip).
"""

import math

from numba import njit

__all__ = ["STATE_COLUMNS", "coulomb_spring", "rotate_into_plane"]

STATE_COLUMNS = 0     # per-contact state columns (dem.contact.layout): the spring displacement u_s has an array of its own (``us``)


@njit(cache=True, inline="always")
def rotate_into_plane(u0, u1, u2, n0, n1, n2):
    """Project a history vector onto the current tangent plane, keeping its length."""
    mag2 = u0 * u0 + u1 * u1 + u2 * u2
    if mag2 == 0.0:
        return 0.0, 0.0, 0.0
    d = u0 * n0 + u1 * n1 + u2 * n2
    p0 = u0 - d * n0
    p1 = u1 - d * n1
    p2 = u2 - d * n2
    pm2 = p0 * p0 + p1 * p1 + p2 * p2
    if pm2 == 0.0:
        return 0.0, 0.0, 0.0
    s = math.sqrt(mag2 / pm2)
    return p0 * s, p1 * s, p2 * s


@njit(cache=True, inline="always")
def coulomb_spring(u0, u1, u2, vt0, vt1, vt2, dt, ks, mu, fn):
    """Update u_s and return (u_s, F_s, sliding). Slip keeps |F_s| = μ F_n."""
    u0 += vt0 * dt
    u1 += vt1 * dt
    u2 += vt2 * dt
    f0 = ks * u0
    f1 = ks * u1
    f2 = ks * u2
    fmax = mu * fn
    fm2 = f0 * f0 + f1 * f1 + f2 * f2
    sliding = False
    if fm2 > fmax * fmax:
        sliding = True
        if fm2 > 0.0:
            s = fmax / math.sqrt(fm2)
            f0 *= s
            f1 *= s
            f2 *= s
            u0 *= s
            u1 *= s
            u2 *= s
    return u0, u1, u2, f0, f1, f2, sliding
