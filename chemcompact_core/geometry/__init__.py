"""Exact geometry of overlapping grain packs: solid area / volume inside a region.

Grains overlap in the DEM (the pressure-solution interpenetration of Zheng &
Elsworth 2012, Appendix A), so the solid is the *union* of the disks / spheres;
every overlap, triple overlaps included, is counted once.

2-D (exact to rounding)
    The area of (union of disks) ∩ (convex region) is obtained with Green's
    theorem, A = ∮ (x dy − y dx)/2 over the boundary of the clipped union. That
    boundary consists of

    * the arcs of every circle that lie outside all other disks and inside the
      region (their integral is analytic), and
    * the pieces of the region's boundary (polygon edges, or the clip circle of
      a cylinder cross-section) that lie inside the union.

    Disks inside other disks, disks containing the whole region, tangencies and
    identical circles (only the lowest index is kept) are handled explicitly.

3-D (quadrature of exact slices)
    V = ∫ A(z) dz where the cross-section A(z) is a union of disks of radius
    sqrt(r² − (z − z_c)²) clipped to the cross-section of the region, computed
    exactly by the 2-D kernel. A(z) is piecewise analytic; its breakpoints
    (sphere poles, the z-extremes of every sphere–sphere intersection circle,
    of every sphere–face circle and sphere–edge crossings, region vertices)
    are collected and each piece is integrated with a 3-point Gauss rule and
    its 7-point Kronrod extension; |K7 − G3| is the (pessimistic) error
    estimate and pieces are bisected until it meets the tolerance. Box and
    cylinder start from uniform ~r/4 slabs (``breakpoints="events"`` adds the
    breakpoints, reference mode); tetrahedra always split at their breakpoints.

All inputs are SI and numpy arrays; bad input raises :class:`InputError`.

Modules: :mod:`.arcs` (angular intervals on circles), :mod:`.union2d` (the 2-D Green kernel),
:mod:`.checks` (input validation), :mod:`.lens` (the pair overlap lens, area and volume),
:mod:`.area2d` (2-D areas), :mod:`.volume3d` (box / cylinder volumes) and :mod:`.tetrahedra`
(per-tetrahedron volumes).
"""

from .area2d import (disk_intersection_area, disk_union_area_in_disk, disk_union_area_in_polygon,
                     disk_union_area_in_rect, disk_union_area_in_triangles, porosity_2d,
                     three_circle_overlap_area, union_area_in_rect_at)
from .lens import lens_area, lens_area_open, lens_measure, lens_volume
from .tetrahedra import sphere_union_volume_in_tetrahedra
from .volume3d import (porosity_3d_box, porosity_3d_cylinder, sphere_union_volume_in_box,
                       sphere_union_volume_in_cylinder)

__all__ = [
    "disk_intersection_area",
    "disk_union_area_in_disk",
    "disk_union_area_in_polygon",
    "disk_union_area_in_rect",
    "union_area_in_rect_at",
    "disk_union_area_in_triangles",
    "lens_area",
    "lens_area_open",
    "lens_measure",
    "lens_volume",
    "porosity_2d",
    "porosity_3d_box",
    "porosity_3d_cylinder",
    "sphere_union_volume_in_box",
    "sphere_union_volume_in_cylinder",
    "sphere_union_volume_in_tetrahedra",
    "three_circle_overlap_area",
]
