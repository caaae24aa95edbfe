"""The exact 2-D union area at fixed centres with the neighbour search done once: for a measure
evaluated several times at the same centres with nearby radii (the porosity of a relaxed pack, then
the growth iteration of the next chemical step, which scales the radii to the precipitated volume).

The candidate pairs of the disks inflated by a margin (:func:`.pairs2d.overlap_pairs_grid`) are kept
with their centre distances and directions; each evaluation filters them with the exact pair test at
its radii and integrates as :func:`.union2d.union_area` does. The pair set, the distances and the
directions are the same numbers as a fresh evaluation's, so the area is the same to the bit; radii
that leave the margin prepare the candidates again at the new radii.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from chemcompact_core.errors import require

from .checks import bbox_mask, checked_radii, rect_frame
from .pairs2d import is_pair, overlap_pairs_grid, pairs_to_rows
from .union2d import clip_region, union_from_rows

__all__ = ["PREPARED_MARGIN", "PreparedRectUnion", "prepare_pairs", "prepared_union_area"]

#: radius margin of the candidate pairs, relative to the largest radius: the growth of one chemical
#: step moves the radii by ~1e-5 of themselves, so the candidates of a set of centres serve all the
#: step's measures; a larger margin adds candidates (pairs with a gap below 2 × margin), not error
PREPARED_MARGIN = 1e-3


@njit(cache=True)
def prepare_pairs(x, y, r, grow):
    """Candidate pairs of the disks (x, y, r) inflated by ``grow`` as compressed rows (both directions,
    increasing index): ``(deg, nbr, dist, direction)``, with ``dist[p] = hypot(x_j − x_i, y_j − y_i)``
    and ``direction[p] = atan2(y_j − y_i, x_j − x_i)`` for the entry p = (i, j) of row i."""
    n = r.shape[0]
    alive = np.ones(n, np.int64)
    pi, pj = overlap_pairs_grid(x, y, r, alive, grow)
    deg = np.empty(n + 1, np.int64)
    nbr = pairs_to_rows(n, pi, pj, deg)
    dist = np.empty(nbr.shape[0])
    direction = np.empty(nbr.shape[0])
    for i in range(n):
        for p in range(deg[i], deg[i + 1]):
            j = nbr[p]
            dist[p] = math.hypot(x[j] - x[i], y[j] - y[i])
            direction[p] = math.atan2(y[j] - y[i], x[j] - x[i])
    return deg, nbr, dist, direction


@njit(cache=True)
def prepared_union_area(x, y, r, alive, cdeg, cnbr, cdist, cdir, px, py, disk_mode, Cx, Cy, R):
    """Exact area of (∪ disks) ∩ region, as :func:`.union2d.union_area`, from the candidate rows of
    :func:`prepare_pairs` (a superset of the pairs at radii ``r``). ``alive`` (n,) int: 1 for the disks
    taken into account (the others are left out as if absent; it is overwritten)."""
    n = r.shape[0]
    K = px.shape[0]
    nx = np.empty(K)
    ny = np.empty(K)
    off = np.empty(K)
    poly_area, done = clip_region(x, y, r, px, py, disk_mode, Cx, Cy, R, nx, ny, off, alive)
    if done >= 0.0:
        return done
    # the exact pairs among the candidates, with their kept distances and directions
    deg = np.empty(n + 1, np.int64)
    nbr = np.empty(cnbr.shape[0], np.int64)
    dnb = np.empty(cnbr.shape[0])
    anb = np.empty(cnbr.shape[0])
    m = 0
    deg[0] = 0
    for i in range(n):
        if alive[i]:
            for p in range(cdeg[i], cdeg[i + 1]):
                j = cnbr[p]
                if alive[j] and is_pair(x[i], y[i], r[i], x[j], y[j], r[j]):
                    nbr[m] = j
                    dnb[m] = cdist[p]
                    anb[m] = cdir[p]
                    m += 1
        deg[i + 1] = m
    L1 = 2 * (n + K + 2)
    return union_from_rows(x, y, r, alive, deg, nbr, dnb, anb, px, py, nx, ny, off, poly_area, disk_mode,
                           Cx, Cy, R, np.empty(L1), np.empty(L1), np.empty(n), np.empty(n),
                           np.empty(2 * n + 2), np.empty(2 * n + 2))


class PreparedRectUnion:
    """``r -> disk_union_area_in_rect(centers, r, lo, hi)`` at fixed centres, to the bit, with the
    neighbour search done once for radii within ``margin`` × max radius of the radii it was prepared
    at (the first call's; radii beyond it prepare again). The measure of the porosity and the growth
    of a 2-D compaction step (dem.compaction.sample). ``builds`` / ``calls`` count the preparations
    and the evaluations."""

    def __init__(self, centers, lo, hi, margin: float = PREPARED_MARGIN):
        self._loc, self._lo, self._hi, self._qx, self._qy = rect_frame(centers, lo, hi)
        require(math.isfinite(margin) and margin > 0, f"margin {margin} is not positive: give a margin > 0 (e.g. 1e-3)")
        self._x = np.ascontiguousarray(self._loc[:, 0])
        self._y = np.ascontiguousarray(self._loc[:, 1])
        self.margin = float(margin)
        self._r0 = None
        self._grow = 0.0
        self._rows = None
        self.builds = 0
        self.calls = 0

    def _prepare(self, r) -> None:
        self._r0 = r.copy()
        self._grow = self.margin * float(r.max())
        self._rows = prepare_pairs(self._x, self._y, r, self._grow)
        self.builds += 1

    def __call__(self, radii) -> float:
        r = checked_radii(radii, self._x.shape[0])
        self.calls += 1
        sel = bbox_mask(self._loc, r, self._lo, self._hi)   # the selection of union_area_in_rect_at
        if not sel.any():
            return 0.0
        if self._rows is None or float(np.max(np.abs(r - self._r0))) > self._grow:
            self._prepare(r)
        deg, nbr, dist, direction = self._rows
        return float(prepared_union_area(self._x, self._y, r, sel.astype(np.int64), deg, nbr, dist, direction,
                                         self._qx, self._qy, False, 0.0, 0.0, 0.0))
