"""Pore-space geometry and meshing for the Stokes permeability (gmsh OCC, in-process).

The pore space is the sample box (or a window of it) minus the union of the grains,
with the grains at their *hydraulic* radii (``Snapshot.hydraulic_radii``: shrunk by
0.9 in 2-D, where touching disks would otherwise seal every pore; 1.0 in 3-D) -- the
same geometry the capillary network sees (Zheng & Elsworth 2012, sec. 3.3, 4.4).

Robustness rules, applied in :func:`prepare_grains` before any boolean:

* grains not intersecting the box are dropped;
* near contacts (``|gap| < g_min * min(r_i, r_j)``, default ``g_min = 0.02``; at a
  symmetry face the gap to the mirror image) are decided once: the narrow half of the band
  and shallow overlaps are bridged by a filler grain at the contact, the rest opened by a
  joint least change of the radii; every change is reported;
* after the boolean, fragments smaller than ``(0.05 r_min)^d`` are dropped, and pore
  regions that do not touch *both* the inlet and the outlet face are dropped
  (they carry no flow and make the Stokes matrix singular).

Mesh size: one parameter, ``resolution`` (:mod:`porescale.poremesh.sizing`).
Physical groups: ``inlet`` (face ``lo[axis]``), ``outlet`` (face ``hi[axis]``),
``walls`` (other box faces), ``grains`` (grain surfaces) and ``pore``.

Modules: :mod:`~porescale.poremesh.model` (:class:`PoreMesh`, its scikit-fem form),
:mod:`~porescale.poremesh.grains` (selection and near-contact snapping),
:mod:`~porescale.poremesh.sizing` (size functions and fields),
:mod:`~porescale.poremesh.solid3d` (the 3-D OCC boolean, sub-boxes, its BREP cache),
:mod:`~porescale.poremesh.parallel` (3-D volumes meshed by worker processes and merged),
:mod:`~porescale.poremesh.periodic` (periodic cells), :mod:`~porescale.poremesh.ordering`
(Z-order numbering) and :mod:`~porescale.poremesh.build` (:func:`build_pore_mesh`).

Settings are module globals, read where they are used, so set them on that module:
``porescale.poremesh.build.MESH_THREADS`` (gmsh threads in 3-D), ``.LC_INTEGRATION_PRECISION``,
``.ALGORITHM_3D``; ``porescale.poremesh.solid3d.SUBBOX_MIN_GRAINS``, ``.SUBBOX_GRAINS`` and ``.OCC_PARALLEL``;
``porescale.poremesh.parallel.MESH_WORKERS`` (worker processes for the 3-D volume mesh);
``porescale.poremesh.sizing.SURFACE_REFINE``; ``porescale.poremesh.model.CURVED``.
"""

from .build import build_pore_mesh, mesh_threads
from .grains import prepare_grains, snap_message
from .model import G_MIN, PoreMesh, match_facets
from .ordering import morton_keys, spatial_order
from .periodic import periodic_images, periodic_shift, tile_images
from .sizing import channel_size_2d, find_necks, size_background_2d
from .solid3d import CUT_STRATEGIES, drop_solid_cache, split_planes, subbox_counts
from ..synthetic import random_pack         # re-exported for one release (porescale.synthetic is its home)


__all__ = ["CUT_STRATEGIES", "G_MIN", "PoreMesh", "build_pore_mesh", "channel_size_2d", "drop_solid_cache",
           "find_necks", "match_facets", "mesh_threads", "morton_keys", "periodic_images", "periodic_shift",
           "prepare_grains", "random_pack", "size_background_2d", "snap_message", "spatial_order",
           "split_planes", "subbox_counts", "tile_images"]
