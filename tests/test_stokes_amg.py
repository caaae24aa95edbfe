"""The velocity blocks' AMG of the built-in 3-D Stokes solver (porescale.stokes.linalg.VELOCITY_AMG).

Facts checked, on a 12-sphere random pack at resolution 1.5 (35.8 k unknowns, small enough for
the direct solver when it is allowed, GMRES when it is not): the evolution-strength hierarchies
(on every level; on the finest level only with its strength shared by the three blocks, the
default) give the direct solve's k to the solver's tolerance (GMRES stops on |Q_in - Q_out| / Q <
FLUX_TOL = 1e-5 with Q_in settled to 1e-5; measured 7e-8 and 2e-7); they need fewer GMRES
iterations than ``ITERATION_BOUND`` = 40 (measured 35 and 34, 44 with pyamg's symmetric strength
on the same pack: the bound is the measured count plus ~15 %, below the symmetric count); the
shared-strength cycles are symmetric positive maps; and an unknown name is a one-line error."""
import numpy as np
import pytest
import scipy.sparse as sp

pytest.importorskip("pyamg")

from chemcompact_core.errors import InputError
from porescale.stokes import linalg, multigrid, solvers, stokes_permeability
from porescale.synthetic import random_pack

ITERATION_BOUND = 40


def _iterations(solver):
    return int(solver.rsplit("(", 1)[-1].split()[0])


@pytest.fixture(scope="module")
def direct_blocks():
    """One mesh: the solve hands its blocks to the direct back end (kept here, with the free DOFs
    of each velocity block and the direct solution)."""
    snap = random_pack(12, dim=3, phi=0.4, seed=3, hydraulic_factor=1.0)
    kept = {}

    def direct(Ab, Bf, Mp, f, free, **kw):
        x, name = solvers.solve_direct(Ab, Bf, Mp, f, free)
        kept.update(Ab=Ab, Bf=Bf, Mp=Mp, f=f, free=free, x=x)
        return x, name

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(solvers, "DIRECT_MAX_3D", 0)
        mp.setitem(solvers.BACKENDS, "builtin", direct)
        ref = stokes_permeability(snap, 0, resolution=1.5, keep_fields=False)
    assert "GMRES" not in ref.solver and ref.n_unknowns > 30_000
    return kept


@pytest.mark.parametrize("velocity, free", [("evolution", False), ("evolution-finest", True)])
def test_evolution_amg_gives_the_direct_k_in_fewer_iterations(direct_blocks, velocity, free):
    """GMRES with the evolution-strength velocity AMG (on every level; on the finest level only,
    its strength shared by the three blocks through their free DOFs) solves the direct solve's
    blocks; k is proportional to the inlet flux ``Q_in = f^T u``, compared between the two."""
    kept = direct_blocks
    f, nuf = kept["f"], len(kept["f"])
    x, name = linalg.solve_gmres(kept["Ab"], kept["Bf"], kept["Mp"], f, velocity=velocity,
                                 free=kept["free"] if free else None)
    assert "GMRES" in name and f"{velocity} strength" in name
    q, q_ref = f @ x[:nuf], f @ kept["x"][:nuf]
    assert abs(q / q_ref - 1) < 5e-5, (q, q_ref)
    assert _iterations(name) < ITERATION_BOUND, name


def test_shared_strength_cycles_are_symmetric_positive_maps(direct_blocks):
    """The blocks' free DOFs are nested (the largest block holds the others'), so every block takes
    the shared finest-level strength; each cycle is still a symmetric positive map (a valid
    preconditioner for the symmetric block)."""
    kept = direct_blocks
    big = max(kept["free"], key=len)
    assert all(np.isin(fr, big).all() for fr in kept["free"])
    cycles = linalg.velocity_cycles(kept["Ab"], "evolution-finest", kept["free"], share=True)
    rng = np.random.default_rng(1)
    for vc, a in zip(cycles, kept["Ab"]):
        x, y = rng.standard_normal((2, a.shape[0]))
        mx, my = vc(x), vc(y)
        assert abs(mx @ y - x @ my) <= 1e-10 * np.linalg.norm(mx) * np.linalg.norm(y)
        assert mx @ x > 0


def test_evolution_cycle_is_a_symmetric_positive_map():
    a = sp.diags([-np.ones(4999), 2.0 * np.ones(5000), -np.ones(4999)], [-1, 0, 1], format="csr")
    vc = multigrid.smoothed_aggregation(a, max_coarse=50, strength="evolution")
    x, y = np.random.default_rng(0).standard_normal((2, 5000))
    mx, my = vc(x), vc(y)
    assert abs(mx @ y - x @ my) <= 1e-10 * np.linalg.norm(mx) * np.linalg.norm(y)
    assert mx @ x > 0


def test_unknown_velocity_amg_is_a_one_line_error():
    a = sp.identity(3, format="csr")
    with pytest.raises(InputError, match="unknown"):
        linalg.solve_gmres([a, a, a], sp.csr_matrix((1, 9)), sp.identity(1, format="csr"), np.ones(9),
                           velocity="classical")
