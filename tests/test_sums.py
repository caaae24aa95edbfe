"""Dot products with the same bits on every machine (chemcompact_core.sums)."""

import os
import subprocess
import sys

import numpy as np

from chemcompact_core.sums import dot

_BUDGET = """
import numpy as np
from dem.chemistry.transport import MassBudget
rng = np.random.default_rng(7)
V, C = rng.random(60_000) * 1e-12, rng.random(60_000)
print(repr(MassBudget(V, C, np.array([1e-9]), np.array([0.5])).initial_solution))
"""


def test_dot_sums_in_index_order():
    """dot is the plain left-to-right sum of the products, to the bit (a Python loop over the same
    60,000 products), and agrees with the exactly rounded sum to round-off."""
    import math
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=60_000), rng.normal(size=60_000)
    s = 0.0
    for x, y in zip(a.tolist(), b.tolist()):
        s += x * y
    assert dot(a, b) == s
    assert abs(dot(a, b) - math.fsum(a * b)) <= 1e-12 * float(np.abs(a * b).sum())


def test_the_mass_in_solution_does_not_depend_on_the_blas_thread_count():
    """The mass in solution (Σ V C over 60,000 films) enters the next step's pore concentration.
    BLAS ddot splits a vector this long over its threads (OpenBLAS above 10,000 entries), so np.dot's
    last bits follow the thread count; with one BLAS thread and with two the mass must be the same
    number to the bit."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = []
    for threads in ("1", "2"):
        env = dict(os.environ, PYTHONPATH=root, OPENBLAS_NUM_THREADS=threads, OMP_NUM_THREADS=threads,
                   MKL_NUM_THREADS=threads)
        r = subprocess.run([sys.executable, "-c", _BUDGET], env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-2000:]
        out.append(r.stdout.strip())
    assert out[0] == out[1]
