"""Stage snapshot: the one file format between :mod:`dem` and :mod:`porescale`.

A snapshot is the pack geometry at one compaction stage. The DEM writes it,
``porescale`` reads it and nothing else from the DEM.

File format (version 1): a NumPy ``.npz`` archive, written atomically, with

=================  =========  ==========================================
key                shape      meaning (SI units)
=================  =========  ==========================================
``format``         ()         the string ``"chemcompact-snapshot"``
``version``        ()         integer format version (1)
``centers``        (N, dim)   grain centres [m]
``radii``          (N,)       current grain radii [m] (after growth, Eq. 17)
``initial_radii``  (N,)       radii before any reprecipitation [m]
``lo``, ``hi``     (dim,)     axis-aligned sample bounds [m]
``shape``          ()         ``"box"`` or ``"cylinder"`` (3-D only; axis
                              along ``loading_axis``, centred in the box,
                              radius ``cylinder_radius``)
``cylinder_radius`` ()        [m], 0 for a box
``loading_axis``   ()         index of the axis the load is applied along
``time``           ()         simulated time since chemistry started [s]
``stage``          ()         stage index (0 = after mechanical loading)
``porosity``       ()         porosity measured by the DEM [-]
``thickness``      ()         2-D disk thickness [m] (1 in 3-D, unused)
``hydraulic_factor`` ()       radius factor for flow (grains shrunk for flow
                              only; 2-D default 0.9, 3-D 1.0)
``metadata``       ()         JSON string: anything else (config, stress,
                              temperature, strains), informational only
=================  =========  ==========================================
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from chemcompact_core.errors import require
from chemcompact_core.npz import NpzFormat, read_npz, write_npz
from chemcompact_core.region import Region
from chemcompact_core.region import porosity as region_porosity

__all__ = ["FORMAT", "VERSION", "SNAPSHOT_FORMAT", "Cylinder", "DemState", "Snapshot", "write_snapshot",
           "read_snapshot"]

FORMAT = "chemcompact-snapshot"
VERSION = 1
_KEYS = ("centers", "radii", "initial_radii", "lo", "hi", "shape", "cylinder_radius", "loading_axis", "time",
         "stage", "porosity", "thickness", "hydraulic_factor", "metadata")
SNAPSHOT_FORMAT = NpzFormat(what="chemcompact snapshot", writer="write_snapshot", tag=FORMAT, version=VERSION,
                            required=_KEYS)


class DemState(Protocol):
    """What :meth:`Snapshot.from_simulation` reads of a DEM state (``dem.simulation.Simulation``
    provides it; porescale never imports dem):

    - ``dim`` (2 or 3), ``positions`` (N, dim) [m], ``radii`` (N,) [m];
    - ``box()`` -> (lo, hi), the sample bounds [m]; ``strain()`` -> (dim,) engineering strains
      since the strain reference, compression positive;
    - ``mat.thickness``: the 2-D disk thickness [m];
    - ``walls.geometry``: ``"box"`` or ``"cylinder"``; for a cylinder, ``walls.names`` (the wall
      names, the cylinder wall named ``"cyl"``) and ``walls.pos`` (each wall's position, the
      cylinder wall's being its radius [m]).
    """

    dim: int
    positions: np.ndarray
    radii: np.ndarray
    mat: object
    walls: object

    def box(self) -> tuple: ...

    def strain(self) -> np.ndarray: ...


@dataclass(frozen=True)
class Cylinder:
    """A cylindrical sample: ``axis`` (the cylinder axis), ``center`` (its two coordinates on the
    other axes, in axis order) and ``radius`` [m]; the end faces are the box faces normal to ``axis``."""

    axis: int
    center: tuple
    radius: float

    @property
    def perp(self) -> list:
        return [a for a in range(3) if a != self.axis]

    @classmethod
    def of(cls, sample) -> Cylinder:
        """The cylinder of a ``Snapshot`` or ``Domains`` of shape ``"cylinder"``: its axis is the loading
        axis, centred in the box ``lo..hi``."""
        t = [a for a in range(3) if a != int(sample.loading_axis)]
        mid = 0.5 * (np.asarray(sample.lo, float) + np.asarray(sample.hi, float))
        return cls(int(sample.loading_axis), tuple(float(v) for v in mid[t]), float(sample.cylinder_radius))

    def radial(self, x):
        """(..., 3) points -> (...) distance from the axis and (..., 2) unit radial vectors (perp axes)."""
        v = np.asarray(x, float)[..., self.perp] - np.asarray(self.center, float)
        rr = np.linalg.norm(v, axis=-1)
        return rr, v / np.maximum(rr, 1e-300)[..., None]

    def scaled(self, origin, s) -> Cylinder:
        o = np.asarray(origin, float)[self.perp]
        return Cylinder(self.axis, tuple((np.asarray(self.center, float) - o) / s), self.radius / s)


@dataclass
class Snapshot:
    """Pack geometry at one compaction stage (see module docstring)."""

    centers: np.ndarray
    radii: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    loading_axis: int = 1
    time: float = 0.0
    stage: int = 0
    porosity: float = float("nan")
    shape: str = "box"
    cylinder_radius: float = 0.0
    thickness: float = 1.0
    hydraulic_factor: float | None = None
    initial_radii: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        self.centers = np.ascontiguousarray(self.centers, dtype=float)
        self.radii = np.ascontiguousarray(self.radii, dtype=float)
        self.lo = np.asarray(self.lo, dtype=float)
        self.hi = np.asarray(self.hi, dtype=float)
        require(self.centers.ndim == 2 and self.centers.shape[1] in (2, 3),
                f"snapshot centers have shape {self.centers.shape}: give an (N, 2) or (N, 3) array")
        require(self.radii.shape == (len(self.centers),),
                f"snapshot radii have shape {self.radii.shape}: give one radius per centre ({len(self.centers)})")
        require(bool(np.all(self.radii > 0)),
                f"snapshot radius {self.radii.min() if self.radii.size else 0:g} m is not positive: give radii > 0")
        require(self.lo.shape == (self.dim,) and self.hi.shape == (self.dim,) and bool(np.all(self.hi > self.lo)),
                "snapshot bounds are invalid: give lo < hi with one entry per dimension")
        require(self.shape in ("box", "cylinder"), f"snapshot shape {self.shape!r} is unknown: use 'box' or 'cylinder'")
        require(0 <= self.loading_axis < self.dim,
                f"loading_axis {self.loading_axis} is out of range: use 0..{self.dim - 1}")
        if self.hydraulic_factor is None:
            self.hydraulic_factor = 0.9 if self.dim == 2 else 1.0
        require(0 < self.hydraulic_factor <= 1,
                f"hydraulic_factor {self.hydraulic_factor} is outside (0, 1]: give a factor in (0, 1]")
        if self.initial_radii is None:
            self.initial_radii = self.radii.copy()
        self.initial_radii = np.ascontiguousarray(self.initial_radii, dtype=float)

    @property
    def dim(self) -> int:
        return self.centers.shape[1]

    @property
    def n(self) -> int:
        return len(self.radii)

    @property
    def hydraulic_radii(self) -> np.ndarray:
        """Radii used for flow only (the same for network and Stokes)."""
        return self.radii * self.hydraulic_factor

    @property
    def region(self) -> Region:
        """The sample region: the box ``lo..hi`` (2-D: disks of ``thickness``) or the cylinder along the
        loading axis, centred in the box (3-D)."""
        if self.shape == "cylinder" and self.dim == 3:
            return Region.from_bounds(self.lo, self.hi, shape="cylinder", radius=self.cylinder_radius,
                                      axis=self.loading_axis)
        return Region.box(self.lo, self.hi, thickness=self.thickness)

    # --- from a DEM state: one call that keeps the strains and the loading axis
    @classmethod
    def from_simulation(cls, sim: DemState, *, stage: int = 0, time: float = 0.0, porosity: float = float("nan"),
                        loading_axis: int | None = None, hydraulic_factor: float | None = None,
                        metadata: dict | None = None) -> Snapshot:
        """Snapshot of a DEM state ``sim`` (a ``dem.simulation.Simulation``; what is read of it is
        :class:`DemState`: porescale does not import dem).

        Keeps the sample bounds and shape (a cylinder keeps its radius), the disk thickness, the
        loading axis (the last one, y in 2-D and z in 3-D: the axis the servo loads; give
        ``loading_axis`` to override) and the strains relative to ``sim.set_strain_reference()``
        in ``metadata`` (``strain_axial`` along the loading axis, ``strain_vol``).
        """
        lo, hi = (np.asarray(b, dtype=float) for b in sim.box())
        dim = int(sim.dim)
        axis = dim - 1 if loading_axis is None else int(loading_axis)
        strain = np.asarray(sim.strain(), dtype=float)
        walls = sim.walls
        shape = walls.geometry
        radius = float(walls.pos[list(walls.names).index("cyl")]) if shape == "cylinder" else 0.0
        meta = {"strain_axial": float(strain[axis]) if 0 <= axis < dim else float("nan"),
                "strain_vol": float(np.sum(strain)), **(metadata or {})}
        return cls(centers=np.array(sim.positions, dtype=float), radii=np.array(sim.radii, dtype=float),
                   lo=lo, hi=hi, loading_axis=axis, time=float(time), stage=int(stage), porosity=float(porosity),
                   shape=shape, cylinder_radius=radius, thickness=float(sim.mat.thickness),
                   hydraulic_factor=hydraulic_factor, metadata=meta)

    def __repr__(self) -> str:
        stored = np.isfinite(self.__dict__.get("_porosity", np.nan))
        phi = f"{self.porosity:.4f}" + ("" if stored else " (computed)")
        box = "x".join(f"{e:.3g}" for e in self.hi - self.lo)
        return (f"Snapshot({self.dim}-D {self.shape}, {self.n} grains, box {box} m, stage {self.stage}, "
                f"t={self.time:.3g} s, porosity {phi}, hydraulic_factor {self.hydraulic_factor:g} "
                f"(flow sees radii x {self.hydraulic_factor:g}))")


def _porosity_get(self) -> float:
    """Porosity of the sample: the stored value, or -- when none was stored (NaN) -- the
    exact porosity of the grains (actual radii) in the box or cylinder, computed on demand
    (2-D: exact disk-union area; 3-D: slab quadrature to 1e-4) and cached for this geometry."""
    v = self.__dict__.get("_porosity", float("nan"))
    if np.isfinite(v):
        return v
    key = (self.centers.tobytes(), self.radii.tobytes(), self.lo.tobytes(), self.hi.tobytes(),
           self.shape, self.cylinder_radius, self.loading_axis)
    cache = self.__dict__.get("_porosity_cache")
    if cache is not None and cache[0] == key:
        return cache[1]
    phi = region_porosity(self.centers, self.radii, self.region, rel_tol=1e-4)
    self.__dict__["_porosity_cache"] = (key, float(phi))
    return float(phi)


def _porosity_set(self, value) -> None:
    self.__dict__["_porosity"] = float(value)


# ``porosity`` stays an ordinary constructor argument (NaN = not measured); reading it
# gives the stored value or the exact one computed from the geometry
Snapshot.porosity = property(_porosity_get, _porosity_set)


def write_snapshot(path: str | Path, snap: Snapshot) -> Path:
    """Write ``snap`` atomically to ``path`` (``.npz``) and return the path."""
    return write_npz(path, SNAPSHOT_FORMAT, dict(
        centers=snap.centers, radii=snap.radii, initial_radii=snap.initial_radii,
        lo=snap.lo, hi=snap.hi, shape=np.array(snap.shape),
        cylinder_radius=np.array(snap.cylinder_radius), loading_axis=np.array(snap.loading_axis),
        time=np.array(snap.time), stage=np.array(snap.stage), porosity=np.array(snap.porosity),
        thickness=np.array(snap.thickness), hydraulic_factor=np.array(snap.hydraulic_factor),
        metadata=np.array(json.dumps(snap.metadata, default=float)),
    ))


def read_snapshot(path: str | Path) -> Snapshot:
    """Read a snapshot written by :func:`write_snapshot`, checking format, version and keys."""
    data = read_npz(path, SNAPSHOT_FORMAT)
    return Snapshot(
        centers=data["centers"], radii=data["radii"], initial_radii=data["initial_radii"],
        lo=data["lo"], hi=data["hi"], shape=str(data["shape"]),
        cylinder_radius=float(data["cylinder_radius"]), loading_axis=int(data["loading_axis"]),
        time=float(data["time"]), stage=int(data["stage"]), porosity=float(data["porosity"]),
        thickness=float(data["thickness"]), hydraulic_factor=float(data["hydraulic_factor"]),
        metadata=json.loads(str(data["metadata"])),
    )
