"""porescale.stokes.multigrid: the parallel V-cycle on pyamg's hierarchy.

Facts checked: with one smoother block and no renumbering the cycle is pyamg's own V-cycle
to round-off; the cycle is a symmetric linear map (so a fixed preconditioner); its result is
bit-identical on 1 and 2 threads; and, with the rows arriving in a scrambled order, the
hybrid smoother on 8 blocks preconditions CG nearly as well as the sequential sweep once RCM
has renumbered the levels, and much better than without (measured on this 13.8 k-unknown
Laplacian, three scramblings: 1 block 7 CG iterations, 8 blocks 9, 8 blocks without RCM 16;
blocks of ~1.7 k rows here, so the cut is larger than on the ~80 k-row blocks of a Stokes
velocity block, where 1 / 8 blocks gave 79 / 80), and the parallel CSR product equals
SciPy's."""
import numba
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator, cg

pyamg = pytest.importorskip("pyamg")

from porescale.stokes import multigrid as mg  # noqa: E402


def _laplacian(n=24, seed=0):
    """A 3-D 7-point Laplacian (n^3 unknowns), its rows scrambled by a random permutation
    (as a P2 numbering scatters neighbours)."""
    a = pyamg.gallery.poisson((n, n, n), format="csr")
    p = np.random.default_rng(seed).permutation(a.shape[0])
    return sp.csr_matrix(a[p][:, p])


def _sa(a):
    return pyamg.smoothed_aggregation_solver(a, symmetry="hermitian", max_coarse=100)


def _cg_iterations(a, M, b):
    it = [0]

    def cb(_):
        it[0] += 1
    _, info = cg(a, b, rtol=1e-8, maxiter=500, M=LinearOperator(a.shape, matvec=M), callback=cb)
    assert info == 0
    return it[0]


def test_one_block_without_renumbering_is_pyamgs_cycle():
    a = _laplacian(16)
    ml = _sa(a)
    b = np.random.default_rng(1).standard_normal(a.shape[0])
    ref = ml.aspreconditioner(cycle="V").matvec(b)
    x = mg.vcycle_from_pyamg(ml, n_blocks=1, renumber=False)(b)
    assert np.linalg.norm(x - ref) <= 1e-12 * np.linalg.norm(ref)


def test_cycle_is_symmetric_positive_and_thread_independent():
    a = _laplacian(20)
    vc = mg.vcycle_from_pyamg(_sa(a))
    rng = np.random.default_rng(2)
    x, y = rng.standard_normal((2, a.shape[0]))
    mx, my = vc(x), vc(y)
    assert abs(mx @ y - x @ my) <= 1e-12 * np.linalg.norm(mx) * np.linalg.norm(y)
    assert mx @ x > 0 and my @ y > 0
    n0 = numba.get_num_threads()
    try:
        outs = []
        for t in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
            numba.set_num_threads(t)
            outs.append(vc(x))
    finally:
        numba.set_num_threads(n0)
    assert all(np.array_equal(outs[0], o) for o in outs)


def test_blocked_smoother_preconditions_as_well_as_sequential():
    a = _laplacian(24)
    ml = _sa(a)
    b = a @ np.random.default_rng(3).standard_normal(a.shape[0])
    seq = _cg_iterations(a, mg.vcycle_from_pyamg(ml, n_blocks=1), b)
    blk = _cg_iterations(a, mg.vcycle_from_pyamg(ml, n_blocks=8), b)
    scrambled = _cg_iterations(a, mg.vcycle_from_pyamg(ml, n_blocks=8, renumber=False), b)
    assert blk <= seq + 3, (seq, blk)
    assert scrambled >= blk + 4, (scrambled, blk)     # why the levels are renumbered


def test_parallel_csr_product_equals_scipy():
    a = _laplacian(10) + sp.random(1000, 1000, density=0.01, random_state=4, format="csr")
    x = np.random.default_rng(5).standard_normal(1000)
    assert np.allclose(mg.ParallelCSR(a) @ x, a @ x, rtol=0, atol=1e-12 * np.abs(a @ x).max())


def test_setup_is_deterministic_and_leaves_the_global_generator_alone():
    """smoothed_aggregation seeds numpy's global generator during pyamg's set-up (its
    spectral-radius estimates start from random vectors) and restores it: two set-ups of one
    matrix give the same cycle bit for bit, and a user's random sequence is not disturbed.
    (Fresh copies: pyamg caches a spectral radius on the matrix object it was given, and a
    cached value leaves the later estimates other random numbers; the solver always passes
    new matrices.)"""
    a = _laplacian(12)
    b = np.random.default_rng(2).standard_normal(a.shape[0])
    np.random.seed(7)
    ref = np.random.rand(3)
    np.random.seed(7)
    x1 = mg.smoothed_aggregation(a.copy())(b)
    after = np.random.rand(3)
    x2 = mg.smoothed_aggregation(a.copy())(b)
    assert np.array_equal(after, ref)
    assert np.array_equal(x1, x2)
