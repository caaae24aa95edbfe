"""Layout of the contact law's data: the named slots of the parameter vector and the columns of
the per-contact float state.

Parameters: the force kernels read one float64 vector ``params`` (:func:`pack_params` of a
:class:`dem.state.Material`); ``P_*`` name its slots. They are module-level ints, so a Numba
kernel that indexes ``params[P_KN]`` compiles them in as constants (the compiled code is that of
a literal index).

Per-contact state (``PairStore.state``, one row per neighbour pair, like the history of LAMMPS
granular sub-models): each sub-model declares how many columns it keeps there
(``STATE_COLUMNS`` of :mod:`.normal`, :mod:`.tangential`, :mod:`.bond`, :mod:`.damping`; all 0:
their history has arrays of its own, ``us``, ``bfn``, ``bfs``, ``barea``), and the state users
outside the force kernel (the pressure-solution chemistry, the cementation) get fixed columns
after them, in the order of :data:`STATE_USERS`. A Simulation built with
``contact_state=("chemistry",)`` holds the columns :func:`state_columns` gives.
"""

from __future__ import annotations

import numpy as np

from chemcompact_core.errors import InputError

from . import bond, damping, normal, tangential

__all__ = [
    "CEMENTATION_STATE_COLUMNS",
    "CHEMISTRY_STATE_COLUMNS",
    "MECHANICAL_STATE_COLUMNS",
    "N_PARAMS",
    "P_BOND_KN",
    "P_BOND_KS",
    "P_BOND_RADIUS_FACTOR",
    "P_BOND_SHEAR_STRENGTH",
    "P_BOND_TENSILE_STRENGTH",
    "P_E_C",
    "P_FRICTION",
    "P_KAPPA",
    "P_KN",
    "P_THICKNESS",
    "P_VISCOUS_DAMPING",
    "P_WALL_FRICTION",
    "STATE_USERS",
    "pack_params",
    "state_columns",
    "state_offset",
]

P_E_C = 0                       # contact modulus E_c of the deformability method [Pa]
P_THICKNESS = 1                 # thickness t of 2-D disks [m]
P_KAPPA = 2                     # stiffness ratio κ = k_n / k_s
P_FRICTION = 3                  # particle–particle Coulomb μ
P_VISCOUS_DAMPING = 4           # critical-damping ratio β of the contact dashpots
P_BOND_RADIUS_FACTOR = 5        # λ: bond radius R̄ = λ min(r_i, r_j) (Eq. 18)
P_BOND_KN = 6                   # bond normal stiffness per area k̄_n [Pa/m]
P_BOND_KS = 7                   # bond shear stiffness per area k̄_s [Pa/m]
P_BOND_TENSILE_STRENGTH = 8     # σ̄_c [Pa]
P_BOND_SHEAR_STRENGTH = 9       # τ̄_c [Pa]
P_WALL_FRICTION = 10            # particle–wall Coulomb μ
P_KN = 11                       # k_n of the linear model [N/m] (0: deformability stiffness)
N_PARAMS = 12

_FIELDS = ((P_E_C, "E_c"), (P_THICKNESS, "thickness"), (P_KAPPA, "kappa"), (P_FRICTION, "friction"),
           (P_VISCOUS_DAMPING, "viscous_damping"), (P_BOND_RADIUS_FACTOR, "bond_radius_factor"),
           (P_BOND_KN, "bond_kn"), (P_BOND_KS, "bond_ks"), (P_BOND_TENSILE_STRENGTH, "bond_tensile_strength"),
           (P_BOND_SHEAR_STRENGTH, "bond_shear_strength"), (P_WALL_FRICTION, "wall_friction"), (P_KN, "kn"))


def pack_params(mat) -> np.ndarray:
    """The kernel parameter vector of a :class:`dem.state.Material` (slots ``P_*``)."""
    out = np.zeros(N_PARAMS, dtype=np.float64)
    for k, name in _FIELDS:
        out[k] = getattr(mat, name)
    return out


#: columns of the per-contact state the force kernel's sub-models keep
MECHANICAL_STATE_COLUMNS = normal.STATE_COLUMNS + tangential.STATE_COLUMNS + bond.STATE_COLUMNS + damping.STATE_COLUMNS

#: state users outside the force kernel and their column counts, in column order: the
#: pressure-solution chemistry (film concentration C_int, film initialised flag) and the
#: cementation (cement volume in the neck, dem.cementation)
STATE_USERS = (("chemistry", 2), ("cementation", 1))


def state_offset(user: str) -> int:
    """First per-contact state column of ``user`` (a name of :data:`STATE_USERS`)."""
    col = MECHANICAL_STATE_COLUMNS
    for name, n in STATE_USERS:
        if name == user:
            return col
        col += n
    raise KeyError(user)


def state_columns(users=()) -> int:
    """Columns of per-contact state a Simulation needs for the sub-models and ``users`` (names of
    :data:`STATE_USERS`); columns are fixed, so a user's count includes the columns before it."""
    if isinstance(users, str):
        users = (users,)
    known = [name for name, _ in STATE_USERS]
    n = MECHANICAL_STATE_COLUMNS
    for u in users:
        if u not in known:
            raise InputError(f"unknown contact-state user {u!r}: use one of {', '.join(known)}")
        n = max(n, state_offset(u) + dict(STATE_USERS)[u])
    return n


#: columns a Simulation needs for the pressure-solution chemistry (dem.compaction)
CHEMISTRY_STATE_COLUMNS = state_columns(("chemistry",))
#: columns a Simulation needs for chemistry with cementation (the chemistry's, then the cement volume)
CEMENTATION_STATE_COLUMNS = state_columns(("cementation",))
