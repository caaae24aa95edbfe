"""Contact model composed of small sub-models (like LAMMPS granular sub-models).

Each part is one small ``@njit`` function; :mod:`dem.contact.kernel` composes
them in one force kernel (Numba inlines the calls); :mod:`.layout` names the slots of the
parameter vector and collects the per-contact state columns the sub-models declare:

* :mod:`.stiffness`  PFC deformability stiffness k_n = E_c A / L, k_s = k_n / κ
* :mod:`.normal`     linear (Hooke) normal spring with the pressure-solution hook
                     F_n = k_n max(δ − u_ch, 0) (Fig. 5 segment OA; u_ch, Eq. 19, carries no force)
* :mod:`.tangential` linear tangential spring with Coulomb slip |F_s| ≤ μ F_n
* :mod:`.bond`       parallel bond, incremental forces (Eq. 18), breakage at strength
* :mod:`.damping`    viscous contact dashpot (critical-damping ratio) and PFC local damping
"""

__all__ = ["bond", "damping", "kernel", "layout", "normal", "stiffness", "tangential"]
