"""Compile the Numba kernels once, in two halves at the same time, before the test workers start.

On a cold cache every process compiles every kernel it calls: the two xdist workers would each
compile the whole DEM (minutes of CPU each), and a subprocess test (workflow script, CLI, Dask
worker) that starts before a worker has written the cache compiles it a third time. tests/conftest.py
runs ``engine`` and ``geometry`` in parallel (disjoint kernel families: the DEM engine on hand-built
lattices; the packer, exact porosity and pore networks), then ``study2`` and ``study3`` in parallel (what
is left: the chemistry, through a small 2-D and a small 3-D study; only the kernels both dimensions
share are compiled twice, at the same moment: safe only with the lock of chemcompact_core.numba_cache.guard_saves, without which two such saves can give one kernel's two signatures one cache file). Each part only calls the library; what it compiles lands in the
on-disk cache (``cache=True``) that every later process loads. A part that fails changes nothing but
the time: the tests compile what they need themselves.

Usage: ``python tests/warm_numba.py engine|geometry|study2|study3``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path


def _lattice(dim: int):
    """A small square / simple-cubic lattice of slightly overlapping grains in a box (no packer)."""
    import numpy as np

    r = 1e-4
    n = 4
    g = np.stack(np.meshgrid(*[np.arange(n)] * dim, indexing="ij"), -1).reshape(-1, dim)
    centers = (g + 0.5) * 1.98 * r
    lo, hi = np.zeros(dim), np.full(dim, n * 1.98 * r)
    return centers, np.full(len(centers), r), lo, hi


def engine() -> None:
    from dem.simulation import Simulation
    from dem.state import Material
    from dem.walls import Walls

    for dim in (2, 3):
        c, r, lo, hi = _lattice(dim)
        sim = Simulation((c, r), Walls.box(lo, hi), Material(friction=0.5), contact_state=("chemistry",))
        sim.set_loading("oedometric", 1e7)
        sim.relax(tol=1e-3, on_fail="return")


def geometry() -> None:
    from dem.packing import generate_pack
    from dem.psd import Gaussian
    from porescale.crosscheck import box_snapshot
    from porescale.network import network_permeabilities

    for dim, n, phi in ((2, 30, 0.2), (3, 40, 0.42)):
        pk = generate_pack(Gaussian.from_diameters(160e-6, 320e-6), porosity=phi, dim=dim, n=n, seed=1)
        network_permeabilities(box_snapshot(pk.centers, pk.radii, pk.lo, pk.hi))


def study(dim: int) -> None:
    from chemcompact.config import validate
    from chemcompact.pipeline import run_study

    n, phi = (20, 0.2) if dim == 2 else (30, 0.42)
    with tempfile.TemporaryDirectory() as tmp:
        raw = {"pack": {"dim": dim, "n_grains": n, "porosity": phi, "seed": 1},
               "loading": {"stress_MPa": 20.0, "temperature_C": 300.0},
               "stages": {"t_end_years": 0.2, "n_stages": 1, "t_first_s": 1e6},
               "permeability": {"stokes": False}, "output": {"vtk": False, "plots": False}}
        run_study(validate(raw, "warm"), Path(tmp) / f"d{dim}", log=lambda *a, **k: None)


PARTS = {"engine": engine, "geometry": geometry, "study2": lambda: study(2), "study3": lambda: study(3)}

if __name__ == "__main__":
    PARTS[sys.argv[1]]()
