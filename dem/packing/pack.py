"""The generated pack (:class:`Pack`, its file and its region) and its hand-over to the DEM engine
(:func:`to_simulation`: the grains, rigid walls on the region boundary, the real contact law)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from chemcompact_core.errors import require
from chemcompact_core.npz import NpzFormat, read_npz, write_npz
from chemcompact_core.region import Region
from chemcompact_core.region import porosity as region_porosity

from ..simulation import Simulation
from ..state import Material
from ..vtk import write_particles, write_walls
from ..walls import Walls
from .kernels import contact_stats

__all__ = ["PACK_FORMAT", "Pack", "region_walls", "pack_material", "to_simulation"]

# the pack file: the arrays plus the other fields as JSON (no format tag: files of any age load)
PACK_FORMAT = NpzFormat(what="pack", writer="Pack.save", required=("centers", "radii", "lo", "hi", "meta"))


@dataclass
class Pack:
    """A generated pack (SI units, radii in metres).

    ``shape`` is ``"box"`` (2-D or 3-D) or ``"cylinder"`` (3-D, axis z, centred at
    ``center_xy``, radius ``cylinder_radius``, between ``lo[2]`` and ``hi[2]``; ``lo``/``hi``
    then bound the cylinder). ``porosity`` is the exact measured porosity of the region.
    """

    centers: np.ndarray
    radii: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    dim: int
    shape: str = "box"
    cylinder_radius: float = 0.0
    thickness: float = 1.0
    seed: int = 0
    distribution: dict = field(default_factory=dict)
    target_porosity: float = float("nan")
    porosity: float = float("nan")
    porosity_error: float = 0.0
    radius_scale: float = 1.0          # final radii / sampled radii (keep="box")
    mean_overlap: float = 0.0          # mean contact overlap / smaller radius
    max_overlap: float = 0.0
    coordination: float = 0.0          # contacts per grain (overlapping pairs, walls excluded)
    info: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.radii.size)

    @property
    def center_xy(self) -> np.ndarray:
        return 0.5 * (self.lo[:2] + self.hi[:2])

    def contacts(self, skin_factor: float = 0.0):
        """Overlapping pairs (C, 2) and their overlaps / smaller radius."""
        rm = float(self.radii.mean())
        return contact_stats(self.centers / rm, self.radii / rm, skin_factor)

    @property
    def region(self) -> Region:
        """The sample region: the box ``[lo, hi]`` (2-D: disks of ``thickness``) or the cylinder."""
        if self.shape == "cylinder":
            return Region.from_bounds(self.lo, self.hi, shape="cylinder", radius=self.cylinder_radius,
                                      center=self.center_xy)
        return Region.box(self.lo, self.hi, thickness=self.thickness)

    def measure_porosity(self, rel_tol: float = 1e-4) -> tuple[float, float]:
        """Exact porosity of the region (:func:`chemcompact_core.region.porosity`) and its error bound."""
        return region_porosity(self.centers, self.radii, self.region, rel_tol, return_error=True)

    # ----------------------------------------------------------------- persistence
    def save(self, path) -> Path:
        """Write an ``.npz`` (atomically): the arrays and the other fields as JSON ``meta``."""
        meta = {k: v for k, v in asdict(self).items() if k not in ("centers", "radii", "lo", "hi")}
        return write_npz(path, PACK_FORMAT, {"centers": self.centers, "radii": self.radii, "lo": self.lo,
                                             "hi": self.hi, "meta": np.array(json.dumps(meta))})

    @classmethod
    def load(cls, path) -> "Pack":
        """Read a pack written by :meth:`save` (one-line InputError for a missing or unreadable file)."""
        d = read_npz(path, PACK_FORMAT)
        meta = json.loads(str(d["meta"]))
        return cls(centers=d["centers"], radii=d["radii"], lo=d["lo"], hi=d["hi"], **meta)

    def write_vtk(self, path, walls_path=None) -> Path:
        """Grains as a ``.vtu`` (radius, material 0) and, optionally, the region outline."""
        out = write_particles(path, self.centers, self.radii)
        if walls_path is not None:
            write_walls(walls_path, self.lo, self.hi, shape=self.shape,
                        cylinder_radius=self.cylinder_radius or None, center_xy=self.center_xy)
        return out

    # ----------------------------------------------------------------- DEM hand-over
    def to_simulation(self, material=None, **kwargs):
        """Build the DEM engine (:class:`dem.simulation.Simulation`) from this pack.

        Friction is whatever ``material`` says: generation was frictionless, the engine
        restores the real contact law. See :func:`to_simulation`.
        """
        return to_simulation(self, material, **kwargs)


def region_walls(lo, hi, shape, R, cxy):
    if shape == "cylinder":
        return Walls.cylinder(float(R), float(lo[2]), float(hi[2]), center=tuple(map(float, cxy)))
    return Walls.box(lo, hi)


def pack_material(material, thickness, frictionless=False):
    if material is None:
        material = Material(thickness=thickness)
    elif isinstance(material, dict):
        material = Material.from_dict({"thickness": thickness, **material})
    require(isinstance(material, Material),
            f"material is a {type(material).__name__}: give a dem.state.Material or a dict")
    require(abs(material.thickness - thickness) <= 1e-12 * thickness,
            f"material thickness {material.thickness:g} m differs from the pack's {thickness:g} m: give the same")
    if frictionless:
        material = replace(material, friction=0.0, wall_friction=0.0)
    return material


def to_simulation(pack: Pack, material=None, *, relax: bool = False, tol: float = 1e-4,
                  max_steps: int = 200_000, dt: float | None = None, overlaps: str = "elastic", **options):
    """Build a :class:`dem.simulation.Simulation` from ``pack``: its grains, and rigid walls on
    the region boundary (``Walls.box(lo, hi)`` or ``Walls.cylinder``).

    ``material`` (:class:`dem.state.Material` or dict; default ``Material``) carries the
    real contact law and friction -- generation was frictionless, so this restores friction.
    Its ``thickness`` must equal the pack's (2-D). ``relax=True`` then relaxes the pack
    under the DEM contact law (``sim.relax(tol, max_steps, on_fail="return")``).
    ``options`` go to ``Simulation`` (e.g. ``serial``, ``n_contact_state``).

    ``overlaps``: ``"elastic"`` (default) -- the generation overlaps are elastic and, below
    the jamming porosity, prestress the pack (e.g. ~70 MPa for a 16 % 2-D pack at
    E_c = 1e10 Pa); ``"chemical"`` -- every initial grain-grain and grain-wall overlap is
    booked as chemical overlap u_ch (Eq. 19, carries no force), i.e. as interpenetration
    that pressure solution already produced before loading (the paper's reading of its
    16 % starting packs, sec. 4.1), so the pack starts stress-free at the target porosity.
    """
    require(isinstance(pack, Pack), f"pack is a {type(pack).__name__}: give a dem.packing.Pack")
    require(overlaps in ("elastic", "chemical"), f"overlaps={overlaps!r} is not 'elastic' or 'chemical': pick one")
    mat = pack_material(material, pack.thickness)
    walls = region_walls(pack.lo, pack.hi, pack.shape, pack.cylinder_radius, pack.center_xy)
    sim = Simulation((pack.centers.copy(), pack.radii.copy()), walls, mat, dt=dt, **options)
    if overlaps == "chemical":
        # wall contacts have no public setter: write the engine's wall store (u_ch <= delta),
        # then set the grain contacts through the API (which re-evaluates all forces)
        W = sim.wc
        act = W.delta > 0
        W.u_ch[act] = W.delta[act]
        c = sim.contacts
        if len(c):
            sim.set_u_ch(c.overlap)
    if relax:
        sim.relax(tol=tol, max_steps=max_steps, on_fail="return")
    return sim
