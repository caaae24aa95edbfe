"""3-D pore meshes whose volumes are meshed by worker processes and merged
(porescale.poremesh.parallel): conforming, the same surface and volume as the in-process mesh of
the same solid, and the same permeability to within the discretisation error."""

import numpy as np
import pytest

from porescale.poremesh import build_pore_mesh, parallel, solid3d
from porescale.poremesh.parallel import MergeError, merge_parts, one_sided_faces
from porescale.synthetic import random_pack


def _pack():
    return random_pack(24, dim=3, phi=0.4, seed=2, hydraulic_factor=1.0)


def _outward_volume(points, cells):
    """Volume enclosed by the one-sided triangles of ``cells``, each oriented away from its tet
    (divergence theorem): equal to the tets' volume only if the surface is closed and shared
    faces pair up, i.e. the mesh is conforming."""
    P = points.T
    total = 0.0
    faces = np.concatenate([cells[[1, 2, 3]].T, cells[[0, 2, 3]].T, cells[[0, 1, 3]].T, cells[[0, 1, 2]].T])
    opposite = np.concatenate([cells[0], cells[1], cells[2], cells[3]])
    _, inv, counts = np.unique(np.sort(faces, axis=1), axis=0, return_inverse=True, return_counts=True)
    one = counts[inv.ravel()] == 1
    f, o = faces[one], opposite[one]
    a, b, c = P[f[:, 0]], P[f[:, 1]], P[f[:, 2]]
    n = np.cross(b - a, c - a)
    sign = np.sign(np.einsum("ij,ij->i", n, a - P[o]))         # +1 when n points away from the tet
    total = float(np.sum(sign * np.einsum("ij,ij->i", a, n)) / 6)
    return total


def _tet_volume(points, cells):
    p = points.T[cells.T]
    return float(np.abs(np.einsum("ij,ij->i", p[:, 1] - p[:, 0],
                                  np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]))).sum() / 6)


def _facet_set(pm):
    """The named boundary facets as sets of coordinate triples (node numbering aside)."""
    P = pm.points.T
    return {k: {tuple(sorted(tuple(P[i]) for i in f)) for f in np.asarray(v)} for k, v in pm.boundaries.items()}


def test_worker_mesh_is_conforming_and_fills_the_same_pore_space(monkeypatch):
    """Two workers (the 24-grain pack cut as 2 x 1 x 1 sub-boxes): no triangle belongs to more than
    two tets, the one-sided triangles are exactly the named boundary facets (no interface face
    left open, no hanging node), the tets fill the volume the surface encloses to round-off, the
    boundary facets are those of the in-process mesh of the same solid triangle for triangle (so
    box minus the meshed solid is the same volume: equal to 1e-12), and the mesh is reproducible."""
    monkeypatch.setattr(parallel, "MESH_WORKERS", 2)
    snap = _pack()
    args = (snap.centers, snap.radii, snap.lo, snap.hi)
    solid3d.drop_solid_cache()
    pm = build_pore_mesh(*args, axis=0, resolution=1.2)
    s = pm.stats
    assert pm.percolates and s["mesh_workers"] == 2 and s["subboxes"] == [2, 1, 1] and s["n_regions"] == 1
    once, most = one_sided_faces(pm.cells.T)
    named = np.unique(np.sort(np.vstack(list(pm.boundaries.values())), axis=1), axis=0)
    assert most == 2 and np.array_equal(once, named)
    v_tets = _tet_volume(pm.points, pm.cells)
    assert abs(_outward_volume(pm.points, pm.cells) / v_tets - 1) < 1e-12
    again = build_pore_mesh(*args, axis=0, resolution=1.2)
    assert np.array_equal(again.points, pm.points) and np.array_equal(again.cells, pm.cells)

    monkeypatch.setattr(parallel, "MESH_WORKERS", 1)
    monkeypatch.setattr(solid3d, "subbox_counts", lambda n, L, min_parts=1: (2, 1, 1))
    solid3d.drop_solid_cache()
    one = build_pore_mesh(*args, axis=0, resolution=1.2)
    assert one.stats["subboxes"] == [2, 1, 1] and "mesh_workers" not in one.stats
    assert _facet_set(one) == _facet_set(pm)
    assert abs(_tet_volume(one.points, one.cells) / v_tets - 1) < 1e-12
    solid3d.drop_solid_cache()


def test_merge_rejects_a_hanging_node():
    """Two parts on either side of the triangle (1, 2, 3): a single tet against a single tet merges
    into two tets sharing that face; against the triangle split at the midpoint of edge 2-3 (a
    hanging node) the merge is not conforming and is refused."""
    xyz = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0], [1, 1, 1], [0, 0.5, 0.5]])   # 5: midpoint of 2-3
    none = (np.zeros(0, np.int64), np.zeros((0, 3)))
    left = (np.array([[0, 1, 2, 3]]), *none)
    outer_left = [[0, 1, 2], [0, 1, 3], [0, 2, 3]]
    right = (np.array([[1, 2, 3, 4]]), *none)
    _, cells, _ = merge_parts(xyz, [left, right], {"walls": np.array(outer_left + [[1, 2, 4], [1, 3, 4], [2, 3, 4]])})
    assert len(cells) == 2 and one_sided_faces(cells)[1] == 2
    split = (np.array([[1, 2, 5, 4], [1, 5, 3, 4]]), *none)
    named = {"walls": np.array(outer_left + [[1, 2, 4], [1, 3, 4], [2, 5, 4], [5, 3, 4]])}
    with pytest.raises(MergeError, match="do not match on their interfaces"):
        merge_parts(xyz, [left, split], named)


def test_worker_mesh_permeability_matches_the_in_process_mesh(monkeypatch):
    """k of the 24-grain pack on the two-worker mesh against the in-process one-piece mesh at the
    same resolution (1.2): the meshes differ inside the volumes only (the sub-box plane is a mesh
    constraint, each sub-box its own Delaunay problem). Measured: -0.20 % (-0.06 % at resolution
    1.0), against a discretisation error of 5.4 % (Richardson, resolutions 1.0 -> 1.2, p = 2).
    Tolerance 1 %."""
    from porescale.stokes import stokes_permeability
    snap = _pack()
    solid3d.drop_solid_cache()
    k_one = stokes_permeability(snap, 0, resolution=1.2, keep_fields=False).k
    monkeypatch.setattr(parallel, "MESH_WORKERS", 2)
    r = stokes_permeability(snap, 0, resolution=1.2, keep_fields=False)
    assert r.mesh_stats["mesh_workers"] == 2
    assert abs(r.k / k_one - 1) < 0.01
    solid3d.drop_solid_cache()
