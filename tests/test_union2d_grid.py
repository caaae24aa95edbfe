"""The cell-grid neighbour search and the prepared measure of the exact 2-D union area: the same pair
set as the sweep in x and as a brute-force search, the same area to the bit (any region, walls
cutting disks, contained and identical disks, exact tangencies on a lattice), and the area against an
independent scan-line quadrature."""

import math

import numpy as np
import pytest

from chemcompact_core import geometry as G
from chemcompact_core.errors import InputError
from chemcompact_core.geometry import union2d as U
from chemcompact_core.geometry.pairs2d import is_pair, overlap_pairs_grid
from chemcompact_core.geometry.prepared2d import PreparedRectUnion


def _pack(seed, n, spread=0.3):
    """n disks in [-0.1, 1.1]², radii 0.02-0.06 (×(1 ± spread)), with the hard cases added: disks
    cut by the box [0, 1]², one far outside, one identical pair, one disk inside another, a large
    disk spanning many grid cells and a very small one."""
    rng = np.random.default_rng(seed)
    c = rng.random((n, 2)) * 1.2 - 0.1
    r = (0.02 + 0.04 * rng.random(n)) * (1.0 + spread * rng.standard_normal(n)).clip(0.2)
    c[0], r[0] = c[1], r[1]                          # identical circles (the lower index is kept)
    c[2], r[2] = c[3] + 0.2 * r[3], 0.3 * r[3]       # inside disk 3
    c[4], r[4] = (0.5, 0.5), 0.35                    # large: many cells
    c[5], r[5] = c[6] + (r[6], 0.0), 1e-6            # tiny, on a circle
    c[7], r[7] = (3.0, 3.0), 0.05                    # outside every region
    return np.ascontiguousarray(c[:, 0]), np.ascontiguousarray(c[:, 1]), r


def _brute_pairs(x, y, r, alive):
    """All pairs i < j of alive disks that the exact test accepts (numpy, every pair: the same
    floating-point operations as is_pair)."""
    i, j = np.triu_indices(r.size, 1)
    keep = (alive[i] != 0) & (alive[j] != 0)
    i, j = i[keep], j[keep]
    dx, dy, s = x[j] - x[i], y[j] - y[i], r[i] + r[j]
    ok = (dx * dx + dy * dy < s * s) & (np.maximum(x[i] - r[i], x[j] - r[j]) < np.minimum(x[i] + r[i], x[j] + r[j]))
    return set(zip(i[ok].tolist(), j[ok].tolist()))


REGIONS = {
    "box": (np.array([0.0, 1.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0, 1.0]), False, 0.0),
    "triangle": (np.array([0.1, 0.9, 0.3]), np.array([0.05, 0.2, 0.95]), False, 0.0),
    "hexagon": (0.5 + 0.45 * np.cos(np.arange(6) * math.pi / 3), 0.5 + 0.45 * np.sin(np.arange(6) * math.pi / 3),
                False, 0.0),
    "disk": (np.empty(0), np.empty(0), True, 0.42),
}


def _area(x, y, r, region, search):
    px, py, disk_mode, R = REGIONS[region]
    # local coordinates about the region's centre, as the public functions pass them
    return U.union_area_search(x - 0.5, y - 0.5, r, px - 0.5, py - 0.5, disk_mode, 0.0, 0.0, R, search)


@pytest.mark.parametrize("seed, n", [(0, 150), (1, 600), (2, 1500)])
def test_grid_finds_the_pairs_of_a_brute_force_search(seed, n):
    """Every pair the exact test accepts, each once, however unequal the radii."""
    x, y, r = _pack(seed, n)
    alive = np.ones(n, np.int64)
    alive[::7] = 0                                   # dead disks take no part
    pi, pj = overlap_pairs_grid(x, y, r, alive, 0.0)
    got = list(zip(pi.tolist(), pj.tolist()))
    assert len(got) == len(set(got))
    assert set(got) == _brute_pairs(x, y, r, alive)
    assert all(is_pair(x[i], y[i], r[i], x[j], y[j], r[j]) for i, j in got[:200])
    # candidates of disks inflated by g: a superset of the pairs at any radii within g
    g = 0.01
    ci, cj = overlap_pairs_grid(x, y, r, alive, g)
    cand = set(zip(ci.tolist(), cj.tolist()))
    rng = np.random.default_rng(seed)
    for _ in range(3):
        r2 = r + g * rng.uniform(-1.0, 1.0, n)
        r2[r2 <= 0] = r[r2 <= 0]
        assert _brute_pairs(x, y, r2, alive) <= cand


@pytest.mark.parametrize("region", sorted(REGIONS))
@pytest.mark.parametrize("seed, n, scale", [(0, 150, 1.0), (1, 600, 1.0), (2, 1500, 1.0), (3, 1500, 2.0),
                                            (4, 3000, 0.5)])
def test_grid_area_is_the_sweep_area_to_the_bit(region, seed, n, scale):
    x, y, r = _pack(seed, n)
    sweep = _area(x, y, scale * r, region, U.SEARCH_SWEEP)
    assert sweep > 0.0
    assert _area(x, y, scale * r, region, U.SEARCH_GRID) == sweep
    assert _area(x, y, scale * r, region, U.SEARCH_AUTO) == sweep


@pytest.mark.parametrize("rad", [0.5, 0.5 + 1e-16, 0.5 - 1e-16, 0.7, 1.0])
def test_lattice_ties_and_tangencies_to_the_bit(rad):
    """A square lattice of equal disks: x-extents tie exactly, and radius 0.5 (1.0) makes every row
    (every second) neighbour exactly tangent, the pair tests' edge cases."""
    g = np.arange(30.0)
    X, Y = np.meshgrid(g, g)
    x, y = X.ravel() - 14.5, Y.ravel() - 14.5
    r = np.full(x.size, rad)
    px, py = np.array([-15.0, 15.0, 15.0, -15.0]), np.array([-15.0, -15.0, 15.0, 15.0])
    a = U.union_area_search(x, y, r, px, py, False, 0.0, 0.0, 0.0, U.SEARCH_SWEEP)
    assert U.union_area_search(x, y, r, px, py, False, 0.0, 0.0, 0.0, U.SEARCH_GRID) == a
    if rad <= 0.5:   # tangent or apart: the disks' areas, to round-off
        assert a == pytest.approx(x.size * math.pi * rad * rad, rel=1e-13)


def test_prepared_measure_is_the_fresh_measure_to_the_bit():
    """The porosity and growth measure at fixed centres: radii within the margin reuse the prepared
    search, radii beyond it prepare it again; every value is disk_union_area_in_rect's."""
    x, y, r = _pack(5, 1200, spread=0.1)
    c = np.column_stack([x, y])
    lo, hi = np.array([0.05, 0.1]), np.array([0.95, 0.9])
    fresh = G.union_area_in_rect_at(c, lo, hi)
    prep = PreparedRectUnion(c, lo, hi)
    rng = np.random.default_rng(5)
    for rel in (0.0, 1e-6, 1e-5, 3e-4):              # the growth iteration's changes: within the margin
        rr = r * (1.0 + rel * rng.random(r.size))
        assert prep(rr) == fresh(rr) == G.disk_union_area_in_rect(c, rr, lo, hi)
    assert prep.builds == 1 and prep.calls == 4
    for s in (1.05, 0.7):                            # beyond it: prepared again
        assert prep(s * r) == fresh(s * r)
    assert prep.builds == 3
    assert prep(np.full(r.size, 1e-9)) == fresh(np.full(r.size, 1e-9))
    with pytest.raises(InputError, match="not positive"):
        prep(-r)
    with pytest.raises(InputError, match="one radius per centre"):
        prep(r[:-1])
    far = PreparedRectUnion(c + 10.0, lo, hi)
    assert far(r) == 0.0


def _scanline_area(x, y, r, lo, hi, m):
    """∫ L(y) dy by the midpoint rule on m lines, L(y) the exact length of the union of the chords
    at height y inside [lo, hi] (an interval union, independent of the arc geometry)."""
    ys = lo[1] + (np.arange(m) + 0.5) * (hi[1] - lo[1]) / m
    order = np.argsort(y)
    ysort = y[order]
    rmax = r.max()
    total = 0.0
    for yy in ys:
        k0, k1 = np.searchsorted(ysort, [yy - rmax, yy + rmax])
        idx = order[k0:k1]
        h2 = r[idx] ** 2 - (yy - y[idx]) ** 2
        idx, h = idx[h2 > 0], np.sqrt(h2[h2 > 0])
        a = np.clip(x[idx] - h, lo[0], hi[0])
        b = np.clip(x[idx] + h, lo[0], hi[0])
        if a.size == 0:
            continue
        o = np.argsort(a)
        a, b = a[o], np.maximum.accumulate(b[o])
        # union length: the sum of the segments, minus the overlaps with the running maximum end
        start = np.maximum(a, np.concatenate([[lo[0]], b[:-1]]))
        total += float(np.sum(np.clip(b - start, 0.0, None)))
    return total * (hi[1] - lo[1]) / m


def test_area_matches_an_independent_scanline_quadrature():
    """The union area (grid search) against ∫ L(y) dy by the midpoint rule on 32,000 lines. The rule
    converges as h^1.5, erratically (square-root ends of the chords, kinks where chords meet): its
    error on this pack is -7.6e-7, 9.5e-8, 7.5e-8, 1.2e-8, 3.6e-9 on 4,000 ... 64,000 lines, of an
    area of 0.677; the stated bound, 1e-7 of the area, is 5× the measured 1.2e-8. A missed or extra
    pair would move the area by its lens, ~1e-4 for these overlaps."""
    x, y, r = _pack(6, 400, spread=0.2)
    lo, hi = np.array([0.05, 0.1]), np.array([0.95, 0.9])
    exact = G.disk_union_area_in_rect(np.column_stack([x, y]), r, lo, hi)
    assert exact == pytest.approx(_scanline_area(x, y, r, lo, hi, 32000), rel=1e-7)
