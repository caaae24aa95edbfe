"""Shared helpers for the DEM tests (no tests here): small lattice packs, a run killed mid-way."""

import numpy as np

from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls


def lattice_pack(dim, n_side, r=1e-4, spread=0.2, gap=1.1, seed=0):
    """Jittered lattice of polydisperse grains (radius r·(1 ± spread)) in a box, loose (spacing 2 r gap)."""
    rng = np.random.default_rng(seed)
    h = 2 * r * (1 + spread) * gap
    axes = [np.arange(n_side) * h + h / 2 for _ in range(dim)]
    x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
    x += rng.uniform(-0.05, 0.05, x.shape) * r
    radii = r * rng.uniform(1 - spread, 1 + spread, len(x))
    lo = np.zeros(dim)
    hi = np.full(dim, n_side * h)
    return x, radii, lo, hi


def servo_sim(dim, n_side, stress=1e6, mode="oedometric", seed=0, opts=None, **mat):
    x, radii, lo, hi = lattice_pack(dim, n_side, seed=seed)
    m = {"E_c": 1e9, "friction": 0.3}
    m.update(mat)
    sim = Simulation((x, radii), Walls.box(lo, hi), Material(**m), **(opts or {}))
    sim.set_loading(mode, stress)
    return sim


class Crash(Exception):
    """Raised by a :func:`crash_at` progress callback: a run killed mid-way (restart tests)."""


def crash_at(step: int):
    """A ``progress`` callback for dem.compaction.compact that raises Crash at chemical step ``step``."""
    def progress(info):
        if info["step"] == step:
            raise Crash
    return progress
