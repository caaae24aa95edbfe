"""Mirror-extended 3-D networks: the faces of a box as exact symmetry planes.

The Stokes solve of a box sample (:mod:`porescale.stokes`) has free-slip side walls and normal-flow
inlet / outlet faces at imposed pressure. Both are symmetry conditions: a free-slip wall is a mirror
plane of the flow (pressure even across it); an inlet / outlet face at pressure ``p_f`` with no
tangential velocity is an antisymmetry plane (``p(x') = 2 p_f - p(x)``). So the box is one cell of its
pack mirrored across all its faces, and its flow is the flow of that mirrored pack.

:func:`porescale.domains.build_domains` closes the box with *wall points*, vertices of radius 0 on the
faces. In 3-D the conduits of the facets that have a wall point as a vertex are not those of any
canonical throat, and they carry most of a small pack's conductance: on a face-centred cubic array,
whose box is a symmetry cell, the wall-point calibrated network gives 1.5-2.9 times the FEM
permeability, the mirrored one 1.01-1.07. Here instead:

1. :func:`ghost_snapshot` adds the mirror images of the grains within ``margin`` of each face (edges
   and corners by double and triple reflection) and widens the box by ``margin``;
2. :func:`mirror_domains` triangulates that pack and keeps the domains of the sample box. A regular
   (power) triangulation of a mirror-symmetric point set has no simplex that crosses the mirror plane
   off it: the orthogonal sphere of a simplex with vertices on both sides would contain the image of
   one of them, unless its centre lies on the plane. So every domain lies inside the box or is a
   mirror-symmetric cell centred on a face plane; no path crosses a face. Cells on a face plane keep
   the part of their volume inside the box (1/2 per plane), paths lying in a face plane the same
   share of their conductance (``Domains.path_weight``), and the cells on the inlet / outlet planes
   are the inlet / outlet domains (their pressure is the face pressure by antisymmetry; ``touch``).

The result is an ordinary :class:`porescale.domains.Domains` of the box: the flow experiment, VTK and
OpenPNM export of :mod:`porescale.network` run on it unchanged, with the pressures imposed exactly on
the faces (``L`` = the box length). Tested: a cubic array with its grains on the faces (whose
wall-point network is exact) gives the same k to 1e-12, and k does not depend on the margin once it
holds every domain that reaches into the box. The ``"calibrated"`` model of 3-D boxes uses it
(:func:`porescale.network.network_permeability`); no-slip side walls are a symmetry of the geometry,
not of the flow: the throats they cut are wetted along the wall (:func:`porescale.throats.mirror_wall_factor`).

Cylinders (:func:`cylinder_mirror_domains`): the grains near the mantle are reflected radially across
it (the mirror of its tangent plane, exact as r / R -> 0) and those near the end faces across them; as
that pack is only nearly symmetric, the domains and paths are cut by the sample itself (the share of
volume and facet area inside, sampled) instead of by the symmetry.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
from scipy.spatial import cKDTree

from chemcompact_core.errors import require
from porescale.domains import Domains, build_domains, face_bits
from porescale.snapshot import Cylinder, Snapshot

__all__ = ["MARGIN_DIAMETERS", "cylinder_mirror_domains", "ghost_cylinder", "ghost_snapshot",
           "mirror_domains", "window_domains"]

#: default margin of mirrored grains around the box, in mean grain diameters (1.0 and 2.5 already give
#: the same k to 1e-13 on the packs tested; 1.5 leaves room for larger pores)
MARGIN_DIAMETERS = 1.5


def ghost_snapshot(snap, margin: float):
    """``snap`` plus the mirror images of its grains within ``margin`` [m] of the box faces.

    Images across two or three faces (edges, corners) are included; an image that coincides with a
    grain (a grain centred on a face) is left out. The box of the result is ``[lo - margin, hi + margin]``;
    ``metadata["ghost_of"]`` gives the grain of ``snap`` each grain of the result is (an image of).
    """

    require(snap.dim == 3 and snap.shape == "box", "mirror networks are for 3-D box samples: give a 3-D box snapshot")
    ext = snap.hi - snap.lo
    require(0 < margin < float(ext.min()),
            f"mirror margin {margin:g} m is not within (0, {float(ext.min()):g}) m (the smallest box side): "
            "give a smaller margin or a larger sample")
    lo, hi = snap.lo, snap.hi
    images = [(snap.centers, np.ones(snap.n, bool))]     # the grains first: a duplicate image is dropped
    for t in np.ndindex(3, 3, 3):
        if t == (1, 1, 1):
            continue
        c = snap.centers.copy()
        for a, ta in enumerate(t):
            if ta == 0:
                c[:, a] = 2.0 * lo[a] - c[:, a]
            elif ta == 2:
                c[:, a] = 2.0 * hi[a] - c[:, a]
        images.append((c, np.all((c > lo - margin) & (c < hi + margin), axis=1)))
    return _with_images(snap, images, lo - margin, hi + margin)


def _with_images(snap, images, lo, hi):
    """Box snapshot ``[lo, hi]`` of the grains ``(centres, keep)`` of each of ``images`` (the grains of ``snap``
    placed elsewhere; the identity among them), an image on another grain left out; ``metadata["ghost_of"]``."""
    c = np.vstack([ci[k] for ci, k in images])
    r = np.concatenate([snap.radii[k] for _, k in images])
    r0 = np.concatenate([snap.initial_radii[k] for _, k in images])
    src = np.concatenate([np.flatnonzero(k) for _, k in images])
    dup = cKDTree(c).query_pairs(1e-9 * float(np.mean(snap.radii)), output_type="ndarray")
    drop = np.zeros(len(c), bool)
    if len(dup):
        drop[dup.max(axis=1)] = True
    return Snapshot(centers=c[~drop], radii=r[~drop], lo=lo, hi=hi, loading_axis=snap.loading_axis,
                    hydraulic_factor=snap.hydraulic_factor, initial_radii=r0[~drop],
                    metadata={"ghost_of": src[~drop]})


def _popcount(bits):
    return sum(((bits >> k) & 1) for k in range(6))


def _orthospheres(full: Domains, simplices: np.ndarray):
    """Power centres ``z`` (S, 3), reach ``rho`` (S,) and ``ok`` (S,) of ``simplices``: a grain that could lie
    power-inside the orthogonal sphere of a simplex is within ``rho = sqrt(R^2 + r_max^2)`` of ``z``;
    flat simplices (``ok`` False) have no centre."""
    P = full.points[simplices]                                   # (S, 4, 3)
    w = full.point_radius[simplices] ** 2                        # the triangulation's weights
    M = 2.0 * (P[:, 1:] - P[:, :1])
    rhs = (np.sum(P[:, 1:] ** 2, axis=2) - np.sum(P[:, :1] ** 2, axis=2)) - (w[:, 1:] - w[:, :1])
    det = np.linalg.det(M)
    ok = np.abs(det) > 1e-12 * np.max(np.abs(M), axis=(1, 2)) ** 3
    z = np.zeros((len(P), 3))
    z[ok] = np.linalg.solve(M[ok], rhs[ok][:, :, None])[:, :, 0]
    R2 = np.sum((P[:, 0] - z) ** 2, axis=1) - w[:, 0]
    rho = np.sqrt(np.maximum(R2, 0.0) + float(np.max(full.point_radius)) ** 2)
    return z, rho, ok, P


def _uncertified(full: Domains, simplices: np.ndarray, lo, hi, margin: float) -> int:
    """Simplices whose orthogonal sphere reaches beyond the mirrored margin (their triangulation may differ
    from that of the infinitely mirrored pack): every image within ``margin`` of the box is present
    (:func:`_orthospheres`). Flat simplices are judged by their vertices' bounding box."""
    z, rho, ok, P = _orthospheres(full, simplices)
    lo_s = np.where(ok[:, None], z - rho[:, None], P.min(axis=1))
    hi_s = np.where(ok[:, None], z + rho[:, None], P.max(axis=1))
    bad = np.any(lo_s < lo - margin, axis=1) | np.any(hi_s > hi + margin, axis=1)
    return int(bad.sum())


def mirror_domains(snap, margin: float | None = None, triangulation: str = "regular",
                   tet_rel_tol: float = 1e-3) -> Domains:
    """Fluid domains of the box of ``snap`` from its mirror-extended pack (module docstring).

    The vertices (``points``) are the grains of the extended pack, ``grain_index`` the grain of ``snap``
    each is (an image of). ``margin`` [m]: width of mirrored grains around the box. By default it starts at
    ``MARGIN_DIAMETERS`` mean diameters and grows (x 1.5, up to the smallest box side) until every
    simplex of the box and of its neighbours across the faces is certified by :func:`_uncertified`,
    i.e. triangulated as in the infinitely mirrored pack. ``timings``: ``margin_m``, ``n_uncertified`` (0 unless the box is too small for the
    margin its pores need), ``n_crossing`` (paths that would cross a face: 0 in exact arithmetic; any
    found are dropped), ``n_face_paths``.
    """
    t0 = time.perf_counter()
    lo, hi = snap.lo.astype(float), snap.hi.astype(float)
    tol = 1e-7 * float(np.mean(snap.radii))
    cap = 0.999 * float(np.min(hi - lo))
    grow = margin is None
    margin = float(min(MARGIN_DIAMETERS * 2.0 * float(np.mean(snap.radii)) if grow else margin, cap))
    while True:
        ext = ghost_snapshot(snap, margin)
        full = build_domains(ext, triangulation, tet_rel_tol=tet_rel_tol)
        c = full.centroid
        a, b = full.pair[:, 0], full.pair[:, 1]
        mid = 0.5 * (c[a] + c[b])
        keep = np.all((c >= lo - tol) & (c <= hi + tol), axis=1)
        in_box = np.all((mid >= lo - tol) & (mid <= hi + tol), axis=1)
        # the domains of the box and their neighbours across the faces (the ends of face paths)
        near = keep.copy()
        near[full.pair[in_box].ravel()] = True
        n_unc = _uncertified(full, full.simplices[near[full.simplex_domain]], lo, hi, margin)
        if n_unc == 0 or not grow or margin >= cap:
            break
        margin = min(1.5 * margin, cap)
    on = face_bits(c, lo, hi, tol)
    mid_on = face_bits(mid, lo, hi, tol)
    use = keep[a] & keep[b]
    # a facet lying in a face plane (grains centred on the face) joins a domain to its own image: a *face
    # path*. Across a side wall it carries nothing; across the inlet / outlet it is a conduit of the
    # domain to the face pressure. It is kept as a path to a virtual domain (zero volume) at the image's
    # centroid that touches that face, with weight 2 (its conductance 1 / (R_a + R_a') doubled =
    # 1 / R_a, the half-conduit of the domain to the plane), so the fold stays exact.
    one = (keep[a] ^ keep[b]) & in_box
    k_end, o_end = np.where(keep[a], a, b), np.where(keep[a], b, a)
    img = c[o_end].copy()
    for ax in range(3):
        img[:, ax] = np.where(img[:, ax] < lo[ax] - tol, 2 * lo[ax] - img[:, ax], img[:, ax])
        img[:, ax] = np.where(img[:, ax] > hi[ax] + tol, 2 * hi[ax] - img[:, ax], img[:, ax])
    face = one & (np.linalg.norm(img - c[k_end], axis=1) <= 1e3 * tol)
    beyond = np.zeros(full.n_paths, np.int64)
    for ax in range(3):
        beyond |= np.where(c[o_end, ax] < lo[ax] - tol, 1 << (2 * ax), 0)
        beyond |= np.where(c[o_end, ax] > hi[ax] + tol, 1 << (2 * ax + 1), 0)
    face &= _popcount(beyond) == 1
    n_crossing = int((in_box & ~use & ~face).sum())
    nk, nf = int(keep.sum()), int(face.sum())
    new = -np.ones(full.n_domains, np.int64)
    new[keep] = np.arange(nk)
    take = use | face
    pnew = -np.ones(full.n_paths, np.int64)
    pnew[take] = np.arange(int(take.sum()))
    pair = np.column_stack([new[np.where(take, a, 0)], new[np.where(take, b, 0)]])[take]
    pair[face[take]] = np.column_stack([new[k_end[face]], nk + np.arange(nf)])
    pair = np.sort(pair, axis=1)
    weight = 0.5 ** _popcount(mid_on)
    weight = np.where(face, 4.0 * weight, weight)[take]   # 2 x, and mid_on counted the crossed plane
    share = 0.5 ** _popcount(on[keep])               # part of each cell inside the box
    fk = take[full.facet_path]
    sk = keep[full.simplex_domain]
    zf = np.zeros(nf)
    t = dict(full.timings)
    t.update(mirror_s=time.perf_counter() - t0, n_crossing=n_crossing, n_face_paths=nf, margin_m=margin,
             n_uncertified=n_unc, n_ghost_grains=int(full.n_grains - snap.n))
    return Domains(
        dim=3, thickness=1.0, lo=lo.copy(), hi=hi.copy(), triangulation=triangulation, points=full.points,
        n_grains=full.n_grains, grain_index=ext.metadata["ghost_of"][full.grain_index], simplices=full.simplices[sk],
        simplex_domain=new[full.simplex_domain[sk]], volume=np.concatenate([full.volume[keep] * share, zf]),
        grain_volume=np.concatenate([full.grain_volume[keep] * share, zf]),
        centroid=np.vstack([c[keep], c[o_end[face]]]), touch=np.concatenate([on[keep], beyond[face]]),
        inside=np.ones(nk + nf, bool), vlo=np.vstack([full.vlo[keep], c[o_end[face]]]),
        vhi=np.vstack([full.vhi[keep], c[o_end[face]]]), pair=pair, facet_area=full.facet_area[take],
        open_area=full.open_area[take], hyd_coeff=full.hyd_coeff[take], d0=full.d0[take], length=full.length[take],
        shape="box", loading_axis=snap.loading_axis, timings=t, facet_verts=full.facet_verts[fk],
        facet_path=pnew[full.facet_path[fk]], facet_open=full.facet_open[fk], facet_gap3=full.facet_gap3[fk],
        point_radius=full.point_radius, point_bits=np.zeros_like(full.point_bits), source=snap,
        path_weight=weight)


# ----------------------------------------------------------------------------- cylinders
def ghost_cylinder(snap, margin: float):
    """``snap`` (a 3-D cylinder) plus the images of its grains within ``margin`` [m] of the mantle, reflected
    radially across it (``rho' = 2 R - rho``, same angle and height), and of the end faces (and both), as a
    box snapshot around the mirrored annulus; ``metadata["ghost_of"]`` as :func:`ghost_snapshot`.

    The radial reflection is the mirror of the tangent plane: exact as ``r / R -> 0``; between two grains near
    the mantle their images are ``(2 R - rho) / rho`` times farther apart sideways (+3 % for a grain of radius
    R / 30 at the wall), so the image pack is symmetric to that order only.
    """

    require(snap.dim == 3 and snap.shape == "cylinder", "ghost_cylinder needs a 3-D cylinder snapshot")
    cyl = Cylinder.of(snap)
    la, t, c0, R = cyl.axis, cyl.perp, np.asarray(cyl.center), cyl.radius
    H = float(snap.hi[la] - snap.lo[la])
    require(0 < margin < min(R, H), f"mirror margin {margin:g} m is not within (0, {min(R, H):g}) m (the cylinder "
                                    "radius and height): give a smaller margin or a larger sample")
    lo, hi = snap.lo, snap.hi
    rho, u = cyl.radial(snap.centers)
    images = []
    for radial in (False, True):
        for tz in (None, 0, 1):
            c = snap.centers.copy()
            if radial:
                c[:, t] = c0 + (2 * R - rho)[:, None] * u
            if tz == 0:
                c[:, la] = 2 * lo[la] - c[:, la]
            elif tz == 1:
                c[:, la] = 2 * hi[la] - c[:, la]
            keep = (cyl.radial(c)[0] < R + margin) & (c[:, la] > lo[la] - margin) & (c[:, la] < hi[la] + margin)
            if radial:
                keep &= rho > 0
            images.append((c, keep))
    blo, bhi = lo.copy().astype(float), hi.copy().astype(float)
    blo[t], bhi[t] = c0 - (R + margin), c0 + (R + margin)
    blo[la], bhi[la] = lo[la] - margin, hi[la] + margin
    return _with_images(snap, images, blo, bhi)


def _lattice(n_vertices: int, n: int) -> np.ndarray:
    """Barycentric sample points (Q, n_vertices) strictly inside a simplex: a lattice of ``n`` steps, shifted."""
    idx = [c for c in itertools.product(range(n + 1), repeat=n_vertices - 1) if sum(c) <= n]
    b = np.array([list(c) + [n - sum(c)] for c in idx], float)
    return (b + 1.0 / n_vertices) / (n + 1.0)


def _simplex_share(full: Domains, inside) -> np.ndarray:
    """(S,) share of each simplex of ``full`` inside a convex sample (``inside(X)``: bool per point), sampled on
    120 lattice points where a vertex lies outside."""
    P = full.points[full.simplices]                                      # (S, 4, 3)
    vin = inside(P)
    frac = np.where(vin.all(axis=1), 1.0, 0.0)                           # the sample is convex
    part = np.flatnonzero(~vin.all(axis=1))
    if len(part):
        frac[part] = inside(np.einsum("qk,skj->sqj", _lattice(4, 7), P[part])).mean(axis=1)
    return frac


def _cut_domains(full: Domains, frac, inside, snap, lo, hi, ghost_of, flow_axes, t0, **extra) -> Domains:
    """The domains of ``full`` cut by a convex sample: each keeps its volume share inside (``frac`` per simplex),
    each path its facets' area share (``path_weight``, 45 lattice points per triangle); what lies wholly outside
    is dropped. A kept domain reaching across the sample's face normal to an axis of ``flow_axes`` touches it."""
    P = full.points[full.simplices]
    vol = np.abs(np.einsum("ij,ij->i", np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), P[:, 3] - P[:, 0])) / 6
    D = full.n_domains
    share = np.bincount(full.simplex_domain, vol * frac, D) / np.maximum(np.bincount(full.simplex_domain, vol, D),
                                                                       1e-300)
    keep = share > 1e-9
    sk = keep[full.simplex_domain]
    Fv = full.points[full.facet_verts]                                   # (F, 3, 3)
    fin = inside(Fv)
    ffrac = np.where(fin.all(axis=1), 1.0, 0.0)
    fpart = np.flatnonzero(~fin.all(axis=1))
    if len(fpart):
        ffrac[fpart] = inside(np.einsum("qk,fkj->fqj", _lattice(3, 8), Fv[fpart])).mean(axis=1)
    farea = 0.5 * np.linalg.norm(np.cross(Fv[:, 1] - Fv[:, 0], Fv[:, 2] - Fv[:, 0]), axis=1)
    NP = full.n_paths
    weight = np.bincount(full.facet_path, farea * ffrac, NP) / np.maximum(np.bincount(full.facet_path, farea, NP),
                                                                         1e-300)
    a, b = full.pair[:, 0], full.pair[:, 1]
    use = keep[a] & keep[b] & (weight > 1e-9)
    nk = int(keep.sum())
    new = -np.ones(D, np.int64)
    new[keep] = np.arange(nk)
    pnew = -np.ones(NP, np.int64)
    pnew[use] = np.arange(int(use.sum()))
    tol = 1e-7 * float(np.mean(snap.radii))
    touch = np.zeros(D, np.int64)
    for ax in flow_axes:
        touch |= np.where(full.vlo[:, ax] < lo[ax] - tol, 1 << (2 * ax), 0)
        touch |= np.where(full.vhi[:, ax] > hi[ax] + tol, 1 << (2 * ax + 1), 0)
    fk = use[full.facet_path]
    tm = dict(full.timings)
    tm.update(mirror_s=time.perf_counter() - t0, n_cut_domains=int(np.count_nonzero(keep & (share < 1 - 1e-9))),
              n_cut_paths=int(np.count_nonzero(use & (weight < 1 - 1e-9))), n_face_paths=0)
    tm.update(extra.pop("timings", {}))
    return Domains(
        dim=3, thickness=1.0, lo=np.asarray(lo, float).copy(), hi=np.asarray(hi, float).copy(),
        triangulation=full.triangulation, points=full.points, n_grains=full.n_grains,
        grain_index=ghost_of[full.grain_index], simplices=full.simplices[sk],
        simplex_domain=new[full.simplex_domain[sk]], volume=full.volume[keep] * share[keep],
        grain_volume=full.grain_volume[keep] * share[keep], centroid=full.centroid[keep], touch=touch[keep],
        inside=np.ones(nk, bool), vlo=full.vlo[keep], vhi=full.vhi[keep], pair=np.sort(new[full.pair[use]], axis=1),
        facet_area=full.facet_area[use], open_area=full.open_area[use], hyd_coeff=full.hyd_coeff[use],
        d0=full.d0[use], length=full.length[use], timings=tm, facet_verts=full.facet_verts[fk],
        facet_path=pnew[full.facet_path[fk]], facet_open=full.facet_open[fk], facet_gap3=full.facet_gap3[fk],
        point_radius=full.point_radius, point_bits=np.zeros_like(full.point_bits), source=snap,
        path_weight=weight[use], **extra)


def cylinder_mirror_domains(snap, margin: float | None = None, triangulation: str = "regular",
                            tet_rel_tol: float = 1e-3) -> Domains:
    """Fluid domains of a cylinder from its pack mirrored across the mantle and the end faces.

    As :func:`mirror_domains`, with :func:`ghost_cylinder` for the images. The radial reflection is not an
    exact symmetry of a curved wall, so domains and paths are cut by the sample itself instead of by the
    symmetry (:func:`_cut_domains`): a domain keeps the part of its volume inside the cylinder (sampled on a
    lattice of 120 points per tetrahedron that leaves it), a path the part of its facets' area inside (45
    points per triangle), as ``Domains.path_weight``; what lies wholly outside is dropped. On a planar mirror
    this is the symmetric split (1/2 on a face). The cells on the end faces are the inlet / outlet of flow
    along the axis; across it, the inscribed prism of :func:`porescale.network.flow_faces` selects as for the
    wall-point domains. ``timings``: ``margin_m``, ``n_uncertified``, ``n_cut_domains``, ``n_cut_paths``.
    """
    t0 = time.perf_counter()
    cyl = Cylinder.of(snap)
    la, t, c0, R = cyl.axis, cyl.perp, np.asarray(cyl.center), cyl.radius
    lo, hi = snap.lo.astype(float), snap.hi.astype(float)
    H = float(hi[la] - lo[la])
    cap = 0.999 * min(R, H)
    grow = margin is None
    margin = float(min(MARGIN_DIAMETERS * 2.0 * float(np.mean(snap.radii)) if grow else margin, cap))
    tol = 1e-7 * float(np.mean(snap.radii))

    def inside(X):
        return (cyl.radial(X)[0] <= R + tol) & (X[..., la] >= lo[la] - tol) & (X[..., la] <= hi[la] + tol)

    while True:
        ext = ghost_cylinder(snap, margin)
        full = build_domains(ext, triangulation, tet_rel_tol=tet_rel_tol)
        frac = _simplex_share(full, inside)
        keep_s = np.bincount(full.simplex_domain, frac, full.n_domains)[full.simplex_domain] > 0
        z, rho, ok, Ps = _orthospheres(full, full.simplices[keep_s])
        # flat simplices (no centre) are judged by their vertices
        rr = np.where(ok, np.linalg.norm(z[:, t] - c0, axis=1) + rho,
                      np.linalg.norm(Ps[:, :, t] - c0, axis=2).max(axis=1))
        zl = np.where(ok, z[:, la] - rho, Ps[:, :, la].min(axis=1))
        zh = np.where(ok, z[:, la] + rho, Ps[:, :, la].max(axis=1))
        n_unc = int(np.count_nonzero((rr > R + margin) | (zl < lo[la] - margin) | (zh > hi[la] + margin)))
        if n_unc == 0 or not grow or margin >= cap:
            break
        margin = min(1.5 * margin, cap)
    return _cut_domains(full, frac, inside, snap, lo, hi, ext.metadata["ghost_of"], [la], t0, shape="cylinder",
                        cylinder_radius=R, loading_axis=la,
                        timings=dict(margin_m=margin, n_uncertified=n_unc, n_ghost_grains=int(full.n_grains - snap.n)))


def window_domains(snap, lo, hi, triangulation: str = "regular", tet_rel_tol: float = 1e-3) -> Domains:
    """Fluid domains of the window ``[lo, hi]`` of a 3-D pack: the pack's own domains cut by the window
    (:func:`_cut_domains`), the grains outside it as they are. The network of the sample a windowed Stokes
    solve meshes (``stokes_permeability(window=...)``), for the cross-check beside it: not exact, since the
    solve mirrors the window's contents across its faces while these domains see the pack beyond them, and
    the cut cells hold the face pressure at their centroids; measured in docs/crosscheck.md."""
    t0 = time.perf_counter()
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    require(snap.dim == 3, "window networks are 3-D: give a 3-D snapshot")
    tol = 1e-7 * float(np.mean(snap.radii))

    def inside(X):
        return np.all((X >= lo - tol) & (X <= hi + tol), axis=-1)

    full = build_domains(snap, triangulation, tet_rel_tol=tet_rel_tol)
    frac = _simplex_share(full, inside)
    return _cut_domains(full, frac, inside, snap, lo, hi, np.arange(snap.n), [0, 1, 2], t0, shape="box",
                        loading_axis=snap.loading_axis)
