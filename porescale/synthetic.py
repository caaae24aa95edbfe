"""Synthetic grain packs for tests and benchmarks (not DEM packs)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from chemcompact_core.errors import require

from .snapshot import Snapshot

__all__ = ["random_pack"]


def random_pack(n, dim=2, phi=0.5, r0=1e-4, polydispersity=0.3, max_overlap=0.1,
                near_tangent=0.2, hydraulic_factor=1.0, seed=0, max_tries=200_000):
    """A random polydisperse pack for tests and benchmarks (not a DEM pack).

    Random sequential addition in a square/cubic box sized for solid fraction ``phi``
    (nominal, overlaps ignored): radii uniform in ``r0 (1 +- polydispersity)``, pairs may
    overlap by up to ``max_overlap`` of the smaller radius; then a fraction
    ``near_tangent`` of the grains is resized to be within +-1 % of a radius of touching
    a neighbour (the hard case for the boolean). Returns a :class:`Snapshot`.
    """
    rng = np.random.default_rng(seed)
    radii = r0 * (1 + polydispersity * (2 * rng.random(n) - 1))
    radii = np.sort(radii)[::-1]
    vol = np.pi * radii ** 2 if dim == 2 else 4 / 3 * np.pi * radii ** 3
    side = (vol.sum() / phi) ** (1 / dim)
    lo, hi = np.zeros(dim), np.full(dim, side)
    C = np.zeros((n, dim))
    placed = 0
    tries = 0
    while placed < n:
        tries += 1
        require(tries < max_tries, f"random pack of {n} grains at phi={phi} did not fit: lower phi or raise max_overlap")
        x = lo + rng.random(dim) * side
        if placed:
            d = np.linalg.norm(C[:placed] - x, axis=1)
            rmin = np.minimum(radii[:placed], radii[placed])
            if np.any(d < radii[:placed] + radii[placed] - max_overlap * rmin):
                continue
        C[placed] = x
        placed += 1
    if near_tangent > 0 and n > 1:
        tree = cKDTree(C)
        idx = rng.choice(n, int(near_tangent * n), replace=False)
        for i in idx:
            d, j = tree.query(C[i], k=2)
            j, d = j[1], d[1]
            target = d - radii[j] - radii[i] * rng.uniform(-0.01, 0.01)
            if target > 0.3 * radii[i]:
                radii[i] = min(target, radii[i] * 1.3)
    return Snapshot(C, radii, lo, hi, hydraulic_factor=hydraulic_factor)
