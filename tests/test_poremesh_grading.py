"""The graded 3-D size rules of porescale.poremesh.sizing (``grading``): fewer tets at the same
throat resolution, and the same Stokes k as the uniform rule within the graded k's error estimate."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from chemcompact_core.errors import InputError
from porescale.poremesh import build_pore_mesh, sizing
from porescale.stokes import level_permeability, stokes_permeability
from porescale.synthetic import random_pack

RES = 1.4          # the mesh comparison
RES_K = 1.15       # the k comparison (levels 0.92 / 1.15)


def tiny_pack():
    """8 spheres, 40 % of them within 1 % of a radius of touching a neighbour: near contacts that
    the uniform rule refines to w / n_gap (19 necks at resolution 1.4)."""
    return random_pack(8, dim=3, phi=0.5, seed=1, near_tangent=0.4, hydraulic_factor=1.0)


def throat_edge(pm):
    """Median edge [m] of the tets whose centroid lies within THROAT_REACH r_t of a pore throat
    (sizing.find_throats of the meshed grains) and farther than 0.3 r_med from every near contact."""
    r_med = float(np.median(pm.grains[1]))
    P = pm.points.T[pm.cells.T]
    cen = P.mean(axis=1)
    vol = np.abs(np.einsum("ij,ij->i", P[:, 1] - P[:, 0], np.cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 0]))) / 6
    tp, rt = sizing.find_throats(pm.grains[0], pm.grains[1], pm.lo, pm.hi)
    dt, it = cKDTree(tp).query(cen)
    C, R = pm.grains
    pairs = cKDTree(C).query_pairs(2.2 * R.max(), output_type="ndarray")
    d = np.linalg.norm(C[pairs[:, 1]] - C[pairs[:, 0]], axis=1)
    gap = d - R[pairs[:, 0]] - R[pairs[:, 1]]
    near = gap < 0.1 * np.minimum(R[pairs[:, 0]], R[pairs[:, 1]])
    mid = 0.5 * (C[pairs[near, 0]] + C[pairs[near, 1]])
    d_contact = cKDTree(mid).query(cen)[0] if len(mid) else np.full(len(cen), np.inf)
    sel = (dt < sizing.THROAT_REACH * rt[it]) & (d_contact > 0.3 * r_med)
    assert sel.sum() > 100
    return float(np.median(np.cbrt(6 * np.sqrt(2) * vol[sel])))


def test_film_grading_fewer_tets_same_throat_resolution():
    """"film" leaves the throats' size field as it is and coarsens only the near-contact films:
    measured here 5,123 -> 3,910 tets (-24 %) with the median throat tet edge +0.3 % (other random
    packs of 10 spheres: -48 % and -82 % of the tets, edge +1 % and +7 %; on DEM windows of 60-150
    grains -19 % to -48 % of the unknowns, benchmarks/stokes_grading.py)."""
    snap = tiny_pack()
    pms = {g: build_pore_mesh(snap.centers, snap.hydraulic_radii, snap.lo, snap.hi, axis=0, resolution=RES,
                              grading=g) for g in ("uniform", "film")}
    n_u, n_f = pms["uniform"].stats["n_cells"], pms["film"].stats["n_cells"]
    assert pms["film"].stats["grading"] == "film" and pms["film"].stats["n_necks"] > 0
    assert n_f < 0.9 * n_u
    e_u, e_f = throat_edge(pms["uniform"]), throat_edge(pms["film"])
    assert abs(e_f / e_u - 1) < 0.05


def test_film_grading_k_within_its_error(monkeypatch):
    """The graded k with its two-level error estimate (level_permeability, sizing.GRADING set
    where build_pore_mesh reads it) against the uniform rule's k at the same finest resolution:
    they agree within the graded estimate. Measured: k +0.23 %, estimate 7.0 % (8,518 unknowns
    against the uniform 11,426; at 1.12 / 1.4: -0.035 %, estimate 4.7 %); on a 60-grain DEM window
    +0.7 % at resolution 1.4 and -0.2 % at 1.75, so the rules agree within 1 % as well."""
    snap = tiny_pack()
    k_u = stokes_permeability(snap, 0, resolution=RES_K, keep_fields=False).k
    monkeypatch.setattr(sizing, "GRADING", "film")
    lev = level_permeability(snap, 0, RES_K, levels=2, keep_fields=False)
    assert lev["result"].mesh_stats["grading"] == "film"
    assert np.isfinite(lev["k_error"]) and 0 < lev["k_error"] < 0.2
    assert abs(lev["k"] / k_u - 1) <= lev["k_error"]
    assert abs(lev["k"] / k_u - 1) < 0.01


def test_grading_checked():
    """An unknown grading is one line naming the choices; "throat" needs a box."""
    snap = tiny_pack()
    with pytest.raises(InputError, match="grading 'coarse' is unknown"):
        build_pore_mesh(snap.centers, snap.hydraulic_radii, snap.lo, snap.hi, axis=0, resolution=1.0,
                        grading="coarse")


def test_throats_of_a_simple_cubic_cell():
    """find_throats on eight equal spheres at the corners of a cube of side 2a + 2g: the face
    throats sit at the face centres with r_t = sqrt(2) (a + g) - a (Apollonius, exact)."""
    a, g = 1.0, 0.1
    s = 2 * a + 2 * g
    c = np.array([[i, j, k] for i in (0, s) for j in (0, s) for k in (0, s)], float) + 1.0
    lo, hi = np.zeros(3), np.full(3, s + 2.0)
    tp, rt = sizing.find_throats(c, np.full(8, a), lo, hi)
    face = np.isclose(rt, np.sqrt(2) * (a + g) - a, rtol=1e-6)
    assert face.sum() >= 6
    centre = 1.0 + s / 2
    on_face = np.isclose(np.sort(np.abs(tp[face] - centre), axis=1), [[0, 0, s / 2]] * int(face.sum()))
    assert np.all(on_face)
