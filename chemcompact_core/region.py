"""The sample region of a pack and its exact porosity.

A :class:`Region` is the part of space a porosity, a stress or a pore volume refers to: an
axis-aligned box ``[lo, hi]`` (2-D or 3-D; a 2-D region has a disk ``thickness``, so that its
volume is area x thickness) or a 3-D cylinder of radius ``radius`` whose axis runs along
coordinate ``axis`` between ``lo[axis]`` and ``hi[axis]`` through ``center`` (the two coordinates
on the other axes, in axis order).

:func:`porosity` is the one dispatcher box/cylinder x 2-D/3-D onto the exact union geometry of
:mod:`chemcompact_core.geometry`: 2-D, the exact disk-union area (Green's theorem); 3-D, the
sphere-union volume by slab quadrature of exact cross-sections to ``rel_tol``. Overlaps and
triple overlaps (the interpenetration of the paper's Appendix A) are counted once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from chemcompact_core import geometry
from chemcompact_core.errors import require

__all__ = ["Region", "porosity"]


@dataclass(frozen=True, eq=False)
class Region:
    """A box or a cylinder sample region (see the module docstring).

    ``lo`` / ``hi`` are the axis-aligned bounds (for a cylinder, ``lo[axis]`` / ``hi[axis]`` are
    its end faces; the other entries are its bounding box). Build it with :meth:`box`,
    :meth:`cylinder` or :meth:`from_bounds`.
    """

    shape: str
    lo: np.ndarray
    hi: np.ndarray
    radius: float = 0.0
    center: np.ndarray | None = None
    axis: int = 2
    thickness: float = 1.0

    def __post_init__(self):
        lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)
        require(lo.ndim == 1 and lo.shape == hi.shape and lo.size in (2, 3),
                f"region bounds lo {lo.tolist()} / hi {hi.tolist()} are not two 2- or 3-vectors: give one entry per axis")
        require(self.shape in ("box", "cylinder"), f"region shape {self.shape!r} is not 'box' or 'cylinder': pick one")
        if self.shape == "cylinder":
            require(lo.size == 3 and self.radius is not None and self.radius > 0,
                    f"cylinder region needs dim=3 and radius > 0 (got dim={lo.size}, radius={self.radius}): fix them")
            require(self.axis in (0, 1, 2), f"cylinder axis {self.axis} is not 0, 1 or 2: give the axis index")
            c = np.asarray(self.center, float).reshape(-1)
            require(c.shape == (2,), f"cylinder centre has shape {c.shape}: give its 2 coordinates on the other axes")
            object.__setattr__(self, "center", c)
        require(bool(np.all(hi > lo)), f"region hi {hi.tolist()} is not above lo {lo.tolist()}: give hi > lo on every axis")

    # ------------------------------------------------------------------ constructors
    @classmethod
    def box(cls, lo, hi, thickness: float = 1.0) -> Region:
        """The box ``[lo, hi]`` (2-D: a rectangle of disks of ``thickness``)."""
        return cls("box", lo, hi, thickness=thickness)

    @classmethod
    def cylinder(cls, center, radius: float, zlo: float, zhi: float, axis: int = 2) -> Region:
        """The cylinder of ``radius`` about ``center`` (2 coordinates on the other axes) from
        ``zlo`` to ``zhi`` along ``axis``."""
        c = np.asarray(center, float).reshape(-1)
        perp = [a for a in range(3) if a != axis]
        lo, hi = np.empty(3), np.empty(3)
        lo[axis], hi[axis] = zlo, zhi
        if c.shape == (2,):
            lo[perp], hi[perp] = c - radius, c + radius
        return cls("cylinder", lo, hi, radius=radius, center=c, axis=axis)

    @classmethod
    def from_bounds(cls, lo, hi, *, shape: str = "box", radius: float | None = None, center=None,
                    axis: int = 2, thickness: float = 1.0) -> Region:
        """A region from sample bounds: the box ``[lo, hi]``, or (``shape="cylinder"``) the cylinder of
        ``radius`` along ``axis`` between the bounds' end faces, about ``center`` (default the box
        centre on the other axes)."""
        if shape != "cylinder":
            return cls(shape, lo, hi, thickness=thickness)
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        if center is None and lo.size == 3:
            center = (0.5 * (lo + hi))[[a for a in range(3) if a != axis]]
        return cls("cylinder", lo, hi, radius=radius, center=center, axis=axis)

    # ------------------------------------------------------------------ size
    @property
    def dim(self) -> int:
        return int(self.lo.size)

    @property
    def zlo(self) -> float:
        """Lower end face along the axis (cylinder)."""
        return float(self.lo[self.axis])

    @property
    def zhi(self) -> float:
        """Upper end face along the axis (cylinder)."""
        return float(self.hi[self.axis])

    @property
    def content(self) -> float:
        """Area (2-D) or volume (3-D) of the region, without the 2-D thickness: the denominator of
        the porosity."""
        if self.shape == "cylinder":
            return math.pi * float(self.radius) ** 2 * (self.zhi - self.zlo)
        return float(np.prod(self.hi - self.lo))

    @property
    def volume(self) -> float:
        """Volume [m³]: box ``prod(hi - lo)`` (x thickness in 2-D), cylinder ``pi R**2 H``."""
        v = self.content
        return v * self.thickness if self.dim == 2 else v


def porosity(centers, radii, region: Region, rel_tol: float = 1e-3, return_error: bool = False):
    """Porosity ``1 - union(grains) within region / region`` of ``region``, exact.

    2-D box: :func:`~chemcompact_core.geometry.disk_union_area_in_rect` (exact to rounding). 3-D box /
    cylinder: :func:`~chemcompact_core.geometry.sphere_union_volume_in_box` /
    :func:`~chemcompact_core.geometry.sphere_union_volume_in_cylinder` to ``rel_tol`` (a cylinder
    along another axis than z is turned onto z first). Returns the porosity, or with
    ``return_error`` (porosity, bound on its error; 0 in 2-D). Gives the same digits as
    :func:`~chemcompact_core.geometry.porosity_2d`, ``porosity_3d_box`` and ``porosity_3d_cylinder``.
    """
    if region.shape == "box":
        lo, hi = region.lo, region.hi
        if region.dim == 2:
            solid, err = geometry.disk_union_area_in_rect(centers, radii, lo, hi), 0.0
        else:
            solid, err = geometry.sphere_union_volume_in_box(centers, radii, lo, hi, rel_tol)
    else:
        c = centers
        if region.axis != 2:
            c = np.asarray(centers, float)[:, [a for a in range(3) if a != region.axis] + [region.axis]]
        solid, err = geometry.sphere_union_volume_in_cylinder(c, radii, region.center, float(region.radius),
                                                              region.zlo, region.zhi, rel_tol)
    vol = region.content
    phi = 1.0 - float(solid) / vol
    return (phi, float(err) / vol) if return_error else phi
