"""A periodic 2-D cell: the images of the grains across its faces, a shift of the cell that keeps
every grain clear of tangency with its faces, and gmsh's matching of the opposite face meshes."""

from __future__ import annotations

import itertools

import numpy as np

from chemcompact_core.errors import require

from .model import G_MIN

__all__ = ["periodic_images", "periodic_shift", "set_periodic_2d", "tile_images"]


def set_periodic_2d(groups, L, eps):
    """Pair the curves on x=0 with x=Lx and on y=0 with y=Ly (matching by extent) in the
    current gmsh model; ``groups``: boundary name -> curve tags (``lo0``, ``hi0``, ...)."""
    import gmsh
    for a in range(2):
        los, his = groups.get(f"lo{a}", []), groups.get(f"hi{a}", [])
        require(len(los) == len(his),
                f"periodic faces along axis {a} have {len(los)} and {len(his)} curves: image the grains crossing the faces")
        o = 1 - a
        def key(tag):
            bb = gmsh.model.getBoundingBox(1, tag)
            return (bb[o], bb[o + 3])
        lk = sorted(los, key=key)
        hk = sorted(his, key=key)
        for tl, th in zip(lk, hk):
            kl, kh = key(tl), key(th)
            require(abs(kl[0] - kh[0]) < 1e3 * eps and abs(kl[1] - kh[1]) < 1e3 * eps,
                    "periodic face curves do not match: image the grains crossing the faces")
        tr = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
        tr[3 if a == 0 else 7] = L[a]
        gmsh.model.mesh.setPeriodic(1, hk, lk, tr)


def periodic_images(centers, radii, lo, hi):
    """Add periodic images of grains crossing the faces of the 2-D cell ``[lo, hi]``."""
    centers = np.asarray(centers, float)
    radii = np.asarray(radii, float)
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    span = hi - lo
    # wrap centres into the cell first
    c = lo + np.mod(centers - lo, span)
    cs, rs = [c], [radii]
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            if sx == 0 and sy == 0:
                continue
            sh = np.array([sx * span[0], sy * span[1]])
            cc = c + sh
            d = np.linalg.norm(np.maximum(0, np.maximum(lo - cc, cc - hi)), axis=1)
            ok = d < radii
            cs.append(cc[ok])
            rs.append(radii[ok])
    return np.vstack(cs), np.concatenate(rs)


def periodic_shift(centers, radii, lo, hi, g_min=G_MIN, n_try=97):
    """Translation of a periodic cell's grains that keeps every grain (and its images)
    clear of tangency with the cell faces, ``|distance to a face line - r| >= 2 g_min r``,
    and in 2-D of the cell corners, ``|distance to a corner - r| >= 2 g_min r``.

    The faces of a periodic cell are not walls, only where the mesh is cut, so moving the
    cell changes nothing physical (the tensor is the same) but a grain almost tangent to a
    face line would leave slivers and unmatched face curves. Returns the shift (dim,)
    (zeros when none is needed; the least-bad of ``n_try`` trial shifts otherwise)."""
    centers = np.asarray(centers, float)
    radii = np.asarray(radii, float)
    lo = np.asarray(lo, float)
    span = np.asarray(hi, float) - lo
    shift = np.zeros(len(span))
    if len(radii) == 0:
        return shift
    for a in range(len(span)):
        best, best_t = -np.inf, 0.0
        for t in np.concatenate([[0.0], (np.arange(1, n_try) / n_try) * span[a]]):
            u = np.mod(centers[:, a] - lo[a] - t, span[a])
            k = np.arange(-2, 3)[:, None] * span[a]
            # signed distances from the centre to every face line x = lo + k L
            d = np.abs(np.concatenate([u[None] + k, u[None] - span[a] + k]))
            clear = float(np.min(np.abs(d - radii[None]) / radii[None]))
            if len(span) == 2 and a == 1:
                # and clear of the cell corners: a circle through a corner leaves a piece of
                # pore too small to mesh alike on both faces
                uc = np.column_stack([np.mod(centers[:, 0] - lo[0] - shift[0], span[0]), u])
                kc = np.array(list(itertools.product(range(-1, 3), repeat=2)), float) * span
                dc = np.linalg.norm(uc[:, None, :] - kc[None], axis=2)
                clear = min(clear, float(np.min(np.abs(dc - radii[:, None]) / radii[:, None])))
            if clear >= 2 * g_min:
                best_t = t
                break
            if clear > best:
                best, best_t = clear, t
        shift[a] = best_t
    return shift


def tile_images(centers, radii, lo, hi):
    """The cell's grains and all 3^dim - 1 translated copies around it (periodic tiling)."""
    centers = np.asarray(centers, float)
    span = np.asarray(hi, float) - np.asarray(lo, float)
    dim = len(span)
    shifts = np.array(list(itertools.product((-1, 0, 1), repeat=dim)), float) * span
    return (centers[None] + shifts[:, None]).reshape(-1, dim), np.tile(np.asarray(radii, float), len(shifts))
