"""Linked-cell neighbour search with a Verlet skin (O(N), polydisperse-safe).

The cell size is ``2 r_max + skin`` so that every pair with gap < skin lies in
adjacent cells, whatever the radius ratio. A candidate pair (i < j) is kept when
``|x_j − x_i| < r_i + r_j + skin``. The list stays valid until some particle has
moved more than ``skin/2`` since the build (or a wall has moved more than
``skin/2``, or radii changed); the Simulation checks this every step, so the
rebuild schedule is a deterministic function of the state.

Output pairs are sorted by (i, j). Every pass of a rebuild runs in parallel over
particles (``prange``): count and fill of the candidates j > i, then a per-particle
merge of the new and the old j-lists (both sorted) that gives each kept pair its
old row, so contact history is carried exactly; the history columns are then
gathered row by row in parallel. Wall contacts are carried by key p*nwall + w
(:func:`carry_history`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from chemcompact_core.cells import bin_points, sort_segment

from .state import PairStore, WallStore

__all__ = ["MAX_CELLS_PER_PARTICLE", "SERIAL_BELOW", "grid", "pair_lists", "build_pairs", "build_pairs_serial",
           "carry_history", "rebuild_pairs", "build_csr", "rebuild_walls", "wall_offsets", "spatial_order"]

MAX_CELLS_PER_PARTICLE = 4
#: packs smaller than this run the kernels serially: below ~1,000 grains a pass is too short for the
#: threads to pay (2-core machine, compaction benchmark: 2-D 500 disks and 3-D 359 spheres the same
#: or slower on 2 threads; 2-D 2,000 disks 1.7x and 3-D 701 spheres 1.3x faster in the mechanics)
SERIAL_BELOW = 1000


@njit(parallel=True, cache=True)
def _scan(x, r, xs, rs, skin, ncell, start, order, cell, cnt, offs, out_j, fill):
    """Count (fill=False) or write (fill=True) the candidates j > i of every particle i, on threads.

    ``xs``, ``rs`` are the positions and radii in cell order (contiguous reads per cell).
    """
    for i in prange(x.shape[0]):
        _scan_row(i, x, r, xs, rs, skin, ncell, start, order, cell, cnt, offs, out_j, fill)


@njit(cache=True)
def _scan_serial(x, r, xs, rs, skin, ncell, start, order, cell, cnt, offs, out_j, fill):
    """:func:`_scan` on one thread (the same rows)."""
    for i in range(x.shape[0]):
        _scan_row(i, x, r, xs, rs, skin, ncell, start, order, cell, cnt, offs, out_j, fill)


@njit(cache=True, inline="always")
def _scan_row(i, x, r, xs, rs, skin, ncell, start, order, cell, cnt, offs, out_j, fill):
    dim = x.shape[1]
    # cell coordinates of i (last axis fastest, as in chemcompact_core.cells)
    c = cell[i]
    if dim == 3:
        c2 = c % ncell[2]
        c //= ncell[2]
    else:
        c2 = 0
    c1 = c % ncell[1]
    c0 = c // ncell[1]
    k = 0
    base = offs[i] if fill else 0
    lo0 = max(c0 - 1, 0)
    hi0 = min(c0 + 1, ncell[0] - 1)
    lo1 = max(c1 - 1, 0)
    hi1 = min(c1 + 1, ncell[1] - 1)
    if dim == 3:
        lo2 = max(c2 - 1, 0)
        hi2 = min(c2 + 1, ncell[2] - 1)
    else:
        lo2 = 0
        hi2 = 0
    xi0 = x[i, 0]
    xi1 = x[i, 1]
    xi2 = x[i, 2] if dim == 3 else 0.0
    ri = r[i]
    for a0 in range(lo0, hi0 + 1):
        for a1 in range(lo1, hi1 + 1):
            for a2 in range(lo2, hi2 + 1):
                if dim == 3:
                    cc = (a0 * ncell[1] + a1) * ncell[2] + a2
                else:
                    cc = a0 * ncell[1] + a1
                for q in range(start[cc], start[cc + 1]):
                    j = order[q]
                    if j <= i:
                        continue
                    d0 = xs[q, 0] - xi0
                    d1 = xs[q, 1] - xi1
                    d2 = (xs[q, 2] - xi2) if dim == 3 else 0.0
                    cut = ri + rs[q] + skin
                    if d0 * d0 + d1 * d1 + d2 * d2 < cut * cut:
                        if fill:
                            out_j[base + k] = j
                        k += 1
    if fill:
        sort_segment(out_j, base, base + k)   # this particle's segment by j (deterministic order)
    else:
        cnt[i] = k


@njit(parallel=True, cache=True)
def _expand_rows(offs, out_i, serial):
    """out_i[k] = i for every row k of particle i (rows of i are offs[i]:offs[i+1])."""
    if serial:
        _row_owners(offs, out_i)
    else:
        for i in prange(offs.size - 1):
            for k in range(offs[i], offs[i + 1]):
                out_i[k] = i


@njit(cache=True)
def _row_owners(offs, out_i):
    """:func:`_expand_rows` on one thread."""
    for i in range(offs.size - 1):
        for k in range(offs[i], offs[i + 1]):
            out_i[k] = i


@njit(cache=True)
def _grid(x, r, skin):
    n, dim = x.shape
    h = 2.0 * r.max() + skin
    lo = np.empty(dim)
    span = np.empty(dim)
    for a in range(dim):
        lo[a] = x[:, a].min() - 1e-12
        span[a] = x[:, a].max() - lo[a]
    ncell = np.empty(dim, np.int64)
    while True:
        tot = 1
        for a in range(dim):
            ncell[a] = max(int(span[a] / h) + 1, 1)
            tot *= ncell[a]
        if tot <= MAX_CELLS_PER_PARTICLE * n + 27:
            return h, lo, ncell
        h *= 1.25


def grid(x: np.ndarray, r: np.ndarray, skin: float):
    """Cell size and grid dims for a pack: h = 2 r_max + skin, cells capped at 4 per particle."""
    h, lo, ncell = _grid(np.asarray(x, dtype=float), np.asarray(r, dtype=float), float(skin))
    return float(h), lo, ncell


@njit(cache=True)
def _binned(x, r, skin):
    """The cell grid of the candidate scan and the positions and radii in cell order."""
    n = x.shape[0]
    h, lo, ncell = _grid(x, r, skin)
    start, order, cell = bin_points(x, lo, h, ncell)
    xs = np.empty((n, x.shape[1]))
    rs = np.empty(n)
    for q in range(n):
        xs[q, :] = x[order[q]]
        rs[q] = r[order[q]]
    return ncell, start, order, cell, xs, rs


@njit(cache=True)
def _row_starts(cnt):
    """offs[i]:offs[i+1], the rows of particle i, from the per-particle counts."""
    n = cnt.size
    offs = np.zeros(n + 1, np.int64)
    for i in range(n):
        offs[i + 1] = offs[i] + cnt[i]
    return offs


def _pair_lists(x, r, skin, serial):
    """(offs, pj) of :func:`pair_lists`. The threaded scan is called from Python: a cached Numba
    function that calls a ``parallel=True`` one through a third cached function can be saved
    without the parallel part's code, and a later process that loads it crashes (Numba 0.68, seen
    with the pack generator's FIRE loop); the serial path and the Numba callers use
    :func:`_pair_lists_serial`."""
    if serial:
        return _pair_lists_serial(x, r, skin)
    ncell, start, order, cell, xs, rs = _binned(x, r, skin)
    cnt = np.zeros(x.shape[0], np.int64)
    dummy = np.zeros(1, np.int64)
    _scan(x, r, xs, rs, skin, ncell, start, order, cell, cnt, dummy, dummy, False)
    offs = _row_starts(cnt)
    pj = np.empty(int(offs[-1]), np.int64)
    _scan(x, r, xs, rs, skin, ncell, start, order, cell, cnt, offs, pj, True)
    return offs, pj


@njit(cache=True)
def _pair_lists_serial(x, r, skin):
    """:func:`_pair_lists` on one thread, callable from Numba (the same pairs, no ``parallel=True``
    function below it)."""
    ncell, start, order, cell, xs, rs = _binned(x, r, skin)
    cnt = np.zeros(x.shape[0], np.int64)
    dummy = np.zeros(1, np.int64)
    _scan_serial(x, r, xs, rs, skin, ncell, start, order, cell, cnt, dummy, dummy, False)
    offs = _row_starts(cnt)
    pj = np.empty(offs[-1], np.int64)
    _scan_serial(x, r, xs, rs, skin, ncell, start, order, cell, cnt, offs, pj, True)
    return offs, pj


def pair_lists(x: np.ndarray, r: np.ndarray, skin: float, serial: bool | None = None):
    """Candidates j > i of each particle: (offs, pj) with the j of particle i in pj[offs[i]:offs[i+1]], sorted."""
    x = np.ascontiguousarray(x, dtype=float)
    r = np.ascontiguousarray(r, dtype=float)
    if serial is None:
        serial = len(r) < SERIAL_BELOW
    return _pair_lists(x, r, float(skin), bool(serial))


def build_pairs(x: np.ndarray, r: np.ndarray, skin: float, serial: bool | None = None):
    """All pairs i < j with centre distance < r_i + r_j + skin, sorted by (i, j)."""
    offs, pj = pair_lists(x, r, skin, serial)
    pi = np.empty(pj.size, np.int64)
    _expand_rows(offs, pi, len(r) < SERIAL_BELOW if serial is None else serial)
    return pi, pj


@njit(cache=True)
def build_pairs_serial(x, r, skin):
    """:func:`build_pairs` for Numba callers (the pack generator's FIRE loop): serial, same pairs,
    and no ``parallel=True`` kernel below it (see :func:`_pair_lists`)."""
    offs, pj = _pair_lists_serial(x, r, skin)
    pi = np.empty(pj.size, np.int64)
    _row_owners(offs, pi)
    return pi, pj


@njit(cache=True)
def _row_offsets(pi, n):
    """Rows of particle i in a (i, j)-sorted pair list: offs[i]:offs[i+1]."""
    offs = np.empty(n + 1, np.int64)
    k = 0
    for i in range(n + 1):
        while k < pi.size and pi[k] < i:
            k += 1
        offs[i] = k
    return offs


@njit(cache=True, inline="always")
def _merge_row(i, noffs, nj, ooffs, oj, obond, keep_bonded, out_offs, out_j, src, fill):
    """Merge particle i's new candidates with its old pairs (both sorted by j).

    Returns the number of rows of i in the merged list: every new candidate plus,
    with ``keep_bonded``, old pairs with an intact bond that left the cutoff.
    With ``fill`` writes j and the old row (or −1) of each merged row.
    """
    a = noffs[i]
    ae = noffs[i + 1]
    b = ooffs[i]
    be = ooffs[i + 1]
    k = out_offs[i] if fill else 0
    k0 = k
    while a < ae or b < be:
        if b >= be or (a < ae and nj[a] < oj[b]):
            if fill:
                out_j[k] = nj[a]
                src[k] = -1
            a += 1
            k += 1
        elif a >= ae or oj[b] < nj[a]:
            if keep_bonded and obond[b] == 1:
                if fill:
                    out_j[k] = oj[b]
                    src[k] = b
                k += 1
            b += 1
        else:
            if fill:
                out_j[k] = nj[a]
                src[k] = b
            a += 1
            b += 1
            k += 1
    return k - k0


@njit(parallel=True, cache=True)
def _merge(noffs, nj, ooffs, oj, obond, keep_bonded, out_offs, out_j, src, cnt, fill, serial):
    n = noffs.size - 1
    if serial:
        for i in range(n):
            c = _merge_row(i, noffs, nj, ooffs, oj, obond, keep_bonded, out_offs, out_j, src, fill)
            if not fill:
                cnt[i] = c
    else:
        for i in prange(n):
            c = _merge_row(i, noffs, nj, ooffs, oj, obond, keep_bonded, out_offs, out_j, src, fill)
            if not fill:
                cnt[i] = c


@njit(parallel=True, cache=True)
def _gather(dst, srcarr, src, serial):
    """dst[k] = srcarr[src[k]] where src[k] >= 0 (rows of an (m, c) array), else 0."""
    m = src.size
    c = dst.shape[1]
    if serial:
        for k in range(m):
            s = src[k]
            for a in range(c):
                dst[k, a] = srcarr[s, a] if s >= 0 else 0
    else:
        for k in prange(m):
            s = src[k]
            for a in range(c):
                dst[k, a] = srcarr[s, a] if s >= 0 else 0


def carry_history(new_keys: np.ndarray, old_keys: np.ndarray):
    """Index of each new key in the sorted ``old_keys`` (−1 if absent)."""
    idx = np.searchsorted(old_keys, new_keys) if old_keys.size else np.zeros(new_keys.size, np.int64)
    idx = np.minimum(idx, max(old_keys.size - 1, 0))
    ok = old_keys[idx] == new_keys if old_keys.size else np.zeros(new_keys.size, bool)
    return np.where(ok, idx, -1).astype(np.int64)


def rebuild_pairs(x, r, skin, old: PairStore, n_state: int, with_bonds: bool, serial: bool | None = None) -> PairStore:
    """New neighbour list with contact history carried over, all passes parallel over particles.

    Per particle the new candidates and the old pairs (both sorted by j) are
    merged, so every kept pair gets its old row (exact carry of u_s, u_ch, bond
    state and forces, per-contact state). Old pairs with an intact bond are kept
    even if they left the cutoff (a bond holds its pair until it breaks).
    """
    n, dim = x.shape
    if serial is None:
        serial = n < SERIAL_BELOW
    noffs, nj = pair_lists(x, r, skin, serial)
    ooffs = _row_offsets(old.i, n)
    cnt = np.zeros(n, np.int64)
    ob = old.bond if old.bond is not None and old.bond.size else np.zeros(0, np.int8)
    keep = bool(with_bonds and ob.size and np.any(ob == 1))
    dummy = np.zeros(1, np.int64)
    _merge(noffs, nj, ooffs, old.j, ob, keep, noffs, dummy, dummy, cnt, False, serial)
    offs = np.zeros(n + 1, np.int64)
    np.cumsum(cnt, out=offs[1:])
    m = int(offs[-1])
    pj = np.empty(m, np.int64)
    src = np.empty(m, np.int64)
    _merge(noffs, nj, ooffs, old.j, ob, keep, offs, pj, src, cnt, True, serial)
    del nj, noffs, ooffs
    pi = np.empty(m, np.int64)
    _expand_rows(offs, pi, serial)
    old.i = old.j = None
    nrot = 1 if dim == 2 else 3
    old.delta = old.fn = old.fvec = old.cvec = None
    new = PairStore(i=pi, j=pj, delta=np.zeros(m), fn=np.zeros(m), us=None, u_ch=None, bond=None,
                    bfn=None, bfs=None, state=None, fvec=np.zeros((m, dim)),
                    cvec=np.zeros((m, nrot * (2 if with_bonds else 1))), barea=None)
    # history is carried field by field, freeing each old field at once (keeps the peak memory low);
    # delta, fn, fvec and cvec are recomputed by the force pass that always follows a rebuild
    mb = m if with_bonds else 0
    for name, shape, dtype in (("us", (m, dim), float), ("u_ch", (m,), float), ("bond", (m,), np.int8),
                               ("state", (m, n_state), float), ("bfn", (mb,), float), ("bfs", (mb, dim + nrot), float),
                               ("barea", (mb,), float)):
        oa = getattr(old, name)
        if oa is not None and oa.ndim == 2 and len(shape) == 2 and oa.shape[1] < shape[1]:
            oa = np.pad(oa, ((0, 0), (0, shape[1] - oa.shape[1])))   # older checkpoint: no bond moment yet
        if (mb or name not in ("bfn", "bfs", "barea")) and oa is not None and len(oa) and shape[-1:] != (0,):
            arr = np.empty(shape, dtype)
            cols = shape[1] if len(shape) > 1 else 1
            _gather(arr.reshape(m, cols), oa.reshape(len(oa), cols), src, serial)
        else:
            arr = np.zeros(shape, dtype)
        setattr(new, name, arr)
        setattr(old, name, None)
    return new


@njit(cache=True)
def _csr(pi, pj, n, offs, entries):
    deg = np.zeros(n + 1, np.int64)
    for k in range(pi.size):
        deg[pi[k] + 1] += 1
        deg[pj[k] + 1] += 1
    for p in range(n):
        deg[p + 1] += deg[p]
    offs[:] = deg
    fill = deg[:-1].copy()
    for k in range(pi.size):
        a = pi[k]
        entries[fill[a]] = k
        fill[a] += 1
        b = pj[k]
        entries[fill[b]] = -k - 1
        fill[b] += 1


def build_csr(pi: np.ndarray, pj: np.ndarray, n: int):
    """Per-particle lists of pair rows (k for the i side, −k−1 for the j side), in pair order.

    Summing forces per particle through these lists in parallel is deterministic.
    """
    offs = np.zeros(n + 1, np.int64)
    dtype = np.int32 if pi.size < 2 ** 31 - 1 else np.int64
    entries = np.zeros(2 * pi.size, dtype)
    _csr(pi, pj, n, offs, entries)
    return offs, entries


@njit(cache=True, inline="always")
def _wall_row(p, x, r, skin, wkind, waxis, wside, wpos, wcen, base, out_p, out_w, fill):
    """Walls within ``skin`` of particle p, in wall order; returns their number."""
    k = 0
    for w in range(wkind.size):
        if wkind[w] == 0:
            a = waxis[w]
            if wside[w] < 0:
                gap = x[p, a] - wpos[w] - r[p]
            else:
                gap = wpos[w] - x[p, a] - r[p]
        else:
            d0 = x[p, 0] - wcen[w, 0]
            d1 = x[p, 1] - wcen[w, 1]
            gap = wpos[w] - np.sqrt(d0 * d0 + d1 * d1) - r[p]
        if gap < skin:
            if fill:
                out_p[base + k] = p
                out_w[base + k] = w
            k += 1
    return k


@njit(parallel=True, cache=True)
def _wall_candidates(x, r, skin, wkind, waxis, wside, wpos, wcen, offs, cnt, out_p, out_w, fill, serial):
    """Count (fill=False, into cnt) or write (rows offs[p]:offs[p+1]) the particle–wall candidates."""
    n = x.shape[0]
    if serial:
        for p in range(n):
            c = _wall_row(p, x, r, skin, wkind, waxis, wside, wpos, wcen, offs[p], out_p, out_w, fill)
            if not fill:
                cnt[p] = c
    else:
        for p in prange(n):
            c = _wall_row(p, x, r, skin, wkind, waxis, wside, wpos, wcen, offs[p], out_p, out_w, fill)
            if not fill:
                cnt[p] = c


def rebuild_walls(x, r, skin, walls, old: WallStore, serial: bool | None = None) -> WallStore:
    """Particle–wall candidate pairs (gap < skin), sorted by (particle, wall); history carried by key p*nwall + w."""
    n, dim = x.shape
    if serial is None:
        serial = n < SERIAL_BELOW
    nw = walls.n
    cnt = np.zeros(n, np.int64)
    offs = np.zeros(n + 1, np.int64)
    dummy = np.zeros(1, np.int64)
    _wall_candidates(x, r, skin, walls.kind, walls.axis, walls.side, walls.pos, walls.center,
                     offs, cnt, dummy, dummy, False, serial)
    np.cumsum(cnt, out=offs[1:])
    m = int(offs[-1])
    new = WallStore.empty(m, dim)
    if m:
        _wall_candidates(x, r, skin, walls.kind, walls.axis, walls.side, walls.pos, walls.center,
                         offs, cnt, new.p, new.w, True, serial)
    idx = carry_history(new.p * nw + new.w, old.p * nw + old.w)
    hit = idx >= 0
    for name in ("delta", "fn", "us", "u_ch", "fvec", "cvec"):
        getattr(new, name)[hit] = getattr(old, name)[idx[hit]]
    return new


def wall_offsets(wp: np.ndarray, n: int) -> np.ndarray:
    """Rows of particle p's wall contacts are woffs[p]:woffs[p+1] (rows are sorted by particle)."""
    return np.searchsorted(wp, np.arange(n + 1)).astype(np.int64)


def spatial_order(x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """A permutation that sorts particles by cell (cell size 2·mean radius, last axis slowest).

    ``Simulation(..., sort=True)`` applies it at construction (``sim.ids`` = this
    permutation); giving particles in this order keeps neighbours close in memory
    and speeds up large packs severalfold. Stable, so equal cells keep their input order.
    """
    x = np.asarray(x, dtype=float)
    h = 2.0 * float(np.mean(r))
    c = np.floor((x - x.min(axis=0)) / h).astype(np.int64)
    return np.lexsort(tuple(c[:, a] for a in range(x.shape[1])))
