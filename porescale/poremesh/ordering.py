"""Z-order (Morton) numbering of mesh nodes and cells, so that mesh neighbours lie close in
memory."""

from __future__ import annotations

import numpy as np

__all__ = ["morton_keys", "spatial_order"]


def morton_keys(X, lo, hi, bits=21):
    """Z-order (Morton) keys of the points ``X`` (n, 3) in the box ``[lo, hi]``: ``bits`` per
    axis, interleaved into one uint64."""
    span = np.maximum(np.asarray(hi, float) - np.asarray(lo, float), 1e-300)
    top = (1 << bits) - 1
    q = np.clip((np.asarray(X, float) - lo) / span * top, 0, top).astype(np.uint64)

    def spread(v):                       # bit i of v -> bit 3 i
        v = v & np.uint64(0x1FFFFF)
        for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                            (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
            v = (v | (v << np.uint64(shift))) & np.uint64(mask)
        return v

    return spread(q[:, 0]) | (spread(q[:, 1]) << np.uint64(1)) | (spread(q[:, 2]) << np.uint64(2))


def spatial_order(X, lo, hi):
    """A permutation that puts the points ``X`` (n, 3) in Z-order.

    Why: gmsh numbers nodes in Delaunay insertion order, so neighbours in the mesh lie far
    apart in memory; every row-wise kernel of the 3-D solve (assembly, sparse products,
    pyamg's set-up) then misses the cache on nearly every access. With nodes and cells in
    Z-order the same mesh assembles and solves in 160 s instead of 220 s (1,000 spheres,
    4.45 M unknowns; assembly 37 -> 23 s, linear solve 172 -> 131 s).
    The mesh is the same one, numbered otherwise: k changes at round-off."""
    return np.argsort(morton_keys(X, lo, hi), kind="stable")
