"""Rigid walls: axis-aligned planar box walls, a 3-D cylinder, and the stress servo.

Each wall has a kind (0 plane, 1 cylinder), an axis, a side (−1: lower wall,
its normal into the sample is +axis; +1: upper wall), a position (plane
coordinate, or cylinder radius), a velocity along its axis (planes; the
cylinder is fixed) and, for the cylinder, its centre in the x–y plane.
Names: ``"x-"``, ``"x+"``, ``"y-"``, ``"y+"``, ``"z-"``, ``"z+"``, ``"cyl"``.

Servo (PFC style): a servoed wall moves with v = side · G (σ_measured − σ_target),
G = α_s A / (Σ k_n,wall · dt) where Σ k_n,wall is the stiffness of the
particle contacts on that wall (α_s = 0.5 by default), |v| ≤ v_max. With no
contact the wall approaches at v_max. Wall stress = compressive normal force /
area: plane area = product of the other box extents (× thickness in 2-D),
platen area π R² and cylinder area 2π R H for the cylinder sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from chemcompact_core.errors import InputError, require

__all__ = [
    "AXES",
    "KIND_CYLINDER",
    "KIND_PLANE",
    "Walls",
    "area_tables",
    "check_servo_target",
    "servo",
    "wall_area",
]

AXES = "xyz"
KIND_PLANE, KIND_CYLINDER = 0, 1


@dataclass
class Walls:
    """Struct of arrays of rigid walls plus servo state (see module docstring)."""

    names: list
    kind: np.ndarray
    axis: np.ndarray
    side: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    center: np.ndarray
    target: np.ndarray          # servo target stress [Pa], nan = not servoed
    vmax: np.ndarray            # servo velocity cap [m/s], nan = auto (set by Simulation)
    dim: int
    gain: float = 0.5

    @property
    def n(self) -> int:
        return len(self.kind)

    @property
    def geometry(self) -> str:
        return "cylinder" if np.any(self.kind == KIND_CYLINDER) else "box"

    @classmethod
    def box(cls, lo, hi) -> Walls:
        """2·dim planar walls bounding the box lo < x < hi."""
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        require(lo.ndim == 1 and lo.shape == hi.shape and lo.size in (2, 3),
                f"box bounds have shapes {lo.shape} and {hi.shape}: give lo and hi with 2 or 3 entries each (dim 2 or 3)")
        require(bool(np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))), "box bounds contain NaN or inf: give finite bounds")
        bad = np.flatnonzero(hi <= lo)
        require(bad.size == 0, f"box hi[{bad[0] if bad.size else 0}] <= lo: give hi > lo on every axis")
        dim = lo.size
        names, kind, axis, side, pos = [], [], [], [], []
        for a in range(dim):
            for s, p in ((-1, lo[a]), (1, hi[a])):
                names.append(f"{AXES[a]}{'-' if s < 0 else '+'}")
                kind.append(KIND_PLANE)
                axis.append(a)
                side.append(s)
                pos.append(p)
        return cls._make(names, kind, axis, side, pos, np.zeros((len(kind), 2)), dim)

    @classmethod
    def cylinder(cls, radius: float, z_lo: float, z_hi: float, center=(0.0, 0.0)) -> Walls:
        """3-D cylinder (axis z, given radius and x–y centre) with planar platens z_lo, z_hi."""
        for name, v in (("radius", radius), ("z_lo", z_lo), ("z_hi", z_hi)):
            require(isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(float(v)),
                    f"cylinder {name} {v!r} is not a finite number: give a finite float")
        require(radius > 0, f"cylinder radius {radius:g} m is not positive: give radius > 0")
        require(z_hi > z_lo, f"cylinder z_hi {z_hi:g} <= z_lo {z_lo:g}: give z_hi > z_lo")
        c = np.asarray(center, dtype=float)
        require(c.shape == (2,), f"cylinder center has shape {c.shape}: give (cx, cy)")
        cen = np.zeros((3, 2))
        cen[2] = c
        return cls._make(["z-", "z+", "cyl"], [0, 0, 1], [2, 2, 2], [-1, 1, 1], [z_lo, z_hi, radius], cen, 3)

    @classmethod
    def _make(cls, names, kind, axis, side, pos, center, dim):
        nw = len(kind)
        return cls(names=list(names), kind=np.array(kind, np.int64), axis=np.array(axis, np.int64),
                   side=np.array(side, np.int64), pos=np.array(pos, float), vel=np.zeros(nw),
                   center=np.ascontiguousarray(center, dtype=float), target=np.full(nw, np.nan),
                   vmax=np.full(nw, np.nan), dim=dim)

    def index(self, name) -> int:
        """Wall index from a name like ``"z+"`` or an int."""
        if isinstance(name, (int, np.integer)):
            require(0 <= int(name) < self.n, f"wall index {name} is out of range: use 0..{self.n - 1}")
            return int(name)
        require(name in self.names, f"unknown wall {name!r}: use one of {', '.join(self.names)}")
        return self.names.index(name)

    def bounds(self):
        """(lo, hi) of the sample: plane wall positions; the cylinder gives centre ± R in x, y."""
        lo = np.full(self.dim, np.nan)
        hi = np.full(self.dim, np.nan)
        for k in range(self.n):
            if self.kind[k] == KIND_PLANE:
                (lo if self.side[k] < 0 else hi)[self.axis[k]] = self.pos[k]
            else:
                for a in range(2):
                    lo[a] = self.center[k, a] - self.pos[k]
                    hi[a] = self.center[k, a] + self.pos[k]
        return lo, hi

    def inside(self, x: np.ndarray) -> np.ndarray:
        """Mask of centres strictly inside all walls."""
        ok = np.ones(len(x), bool)
        for k in range(self.n):
            if self.kind[k] == KIND_PLANE:
                xa = x[:, self.axis[k]]
                ok &= (xa > self.pos[k]) if self.side[k] < 0 else (xa < self.pos[k])
            else:
                rho = np.hypot(x[:, 0] - self.center[k, 0], x[:, 1] - self.center[k, 1])
                ok &= rho < self.pos[k]
        return ok

    def arrays(self) -> dict:
        return {"w_kind": self.kind, "w_axis": self.axis, "w_side": self.side, "w_pos": self.pos, "w_vel": self.vel,
                    "w_center": self.center, "w_target": self.target, "w_vmax": self.vmax,
                    "w_names": np.array(self.names), "w_dim": np.array(self.dim), "w_gain": np.array(self.gain)}

    @classmethod
    def from_arrays(cls, d) -> Walls:
        return cls(names=[str(s) for s in d["w_names"]], kind=d["w_kind"].copy(), axis=d["w_axis"].copy(),
                   side=d["w_side"].copy(), pos=d["w_pos"].copy(), vel=d["w_vel"].copy(),
                   center=d["w_center"].copy(), target=d["w_target"].copy(), vmax=d["w_vmax"].copy(),
                   dim=int(d["w_dim"]), gain=float(d["w_gain"]))


def area_tables(walls: Walls):
    """Index of the lower/upper plane wall per axis (−1 if none) and the cylinder index (−1)."""
    lo_idx = np.full(3, -1, np.int64)
    hi_idx = np.full(3, -1, np.int64)
    cyl = -1
    for k in range(walls.n):
        if walls.kind[k] == KIND_PLANE:
            (lo_idx if walls.side[k] < 0 else hi_idx)[walls.axis[k]] = k
        else:
            cyl = k
    return lo_idx, hi_idx, cyl


@njit(cache=True)
def wall_area(wi, wkind, waxis, wpos, lo_idx, hi_idx, cyl, dim, thick):
    """Area a wall's normal force acts on (see module docstring)."""
    if wkind[wi] == 1:
        h = wpos[hi_idx[2]] - wpos[lo_idx[2]]
        return 2.0 * math.pi * wpos[wi] * h
    if cyl >= 0:
        return math.pi * wpos[cyl] * wpos[cyl]
    a = waxis[wi]
    area = 1.0
    for b in range(dim):
        if b != a:
            area *= wpos[hi_idx[b]] - wpos[lo_idx[b]]
    if dim == 2:
        area *= thick
    return area


@njit(cache=True)
def servo(wkind, waxis, wside, wpos, wvel, target, vmax, gain, kref, wforce, wstiff,
          lo_idx, hi_idx, cyl, dim, thick, dt):
    """Set servoed wall velocities v = side·G(σ − σ_t), G = gain·A/(Σk dt), |v| ≤ vmax."""
    for wi in range(wkind.size):
        if not (target[wi] > 0.0):
            continue
        area = wall_area(wi, wkind, waxis, wpos, lo_idx, hi_idx, cyl, dim, thick)
        k = wstiff[wi]
        if k <= 0.0:
            k = kref
        sig = wforce[wi] / area
        vv = wside[wi] * gain * area / (k * dt) * (sig - target[wi])
        if vv > vmax[wi]:
            vv = vmax[wi]
        elif vv < -vmax[wi]:
            vv = -vmax[wi]
        wvel[wi] = vv


def check_servo_target(value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"target stress {value!r} is not a number: give a stress in Pa > 0") from None
    require(math.isfinite(v) and v > 0, f"target stress {v:g} Pa is not positive: give a compressive stress > 0 Pa")
    return v
