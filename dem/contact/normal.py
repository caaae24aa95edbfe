"""Linear normal spring with the pressure-solution hook.

F_n = k_n · max(δ − u_ch, 0): Hooke's law on the mechanical part of the overlap
(Fig. 5 segment OA); the chemical overlap u_ch (Eq. 19) carries no force, so a
growing u_ch at constant geometry relaxes the contact (segment AB is reached when
the particles move to restore equilibrium).
"""

from numba import njit

__all__ = ["STATE_COLUMNS", "hooke"]

STATE_COLUMNS = 0     # per-contact state columns (dem.contact.layout): the overlap and u_ch have arrays of their own


@njit(cache=True, inline="always")
def hooke(kn, delta, u_ch):
    d = delta - u_ch
    if d > 0.0:
        return kn * d
    return 0.0

