"""Servo walls reach and hold a target stress; relax reports (non-)convergence."""

import numpy as np
import pytest
from test_dem_util import lattice_pack, servo_sim

from chemcompact.errors import ConvergenceError
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls

TARGET = 1e6
# holding the target after convergence: worst stress error over the next steps. Measured over lattice
# seeds 0, 1000, .., 4000 (perturbation variants p0-p4): oedometric 2-D 6.1e-4 .. 1.8e-3, 3-D 1.3e-4 ..
# 1.7e-3, isotropic 3-D 9.5e-5 .. 2.5e-3: 4x the largest
HOLD_TOL = 1e-2


def _hold(sim, walls, steps=3000, every=100):
    worst = 0.0
    for _ in range(steps // every):
        sim.step(every)
        s = sim.wall_stress()
        worst = max(worst, max(abs(s[w] - TARGET) / TARGET for w in walls))
    return worst


@pytest.mark.trajectory
@pytest.mark.parametrize("dim,n_side", [(2, 14), (3, 6)])
def test_oedometric_servo_reaches_and_holds_target(dim, n_side, perturbation):
    """Measured over lattice seeds 0-4000 (p0-p4): hold error see HOLD_TOL; bottom and top wall
    stresses differ by 2.3e-9 .. 7.2e-4 relative (tolerance 5e-3, 7x)."""
    sim = servo_sim(dim, n_side, stress=TARGET, mode="oedometric", seed=perturbation.seed(0))
    top = "y+" if dim == 2 else "z+"
    lo0, hi0 = sim.box()
    res = sim.relax(tol=1e-3, stress_tol=5e-3, max_steps=100_000)
    assert res.converged and res.stress_error < 5e-3 and res.ratio < 1e-3
    assert abs(sim.wall_stress()[top] - TARGET) / TARGET < 5e-3
    lo, hi = sim.box()
    # lateral walls and the bottom did not move; the top moved in
    np.testing.assert_array_equal(lo, lo0)
    np.testing.assert_array_equal(hi[:-1], hi0[:-1])
    assert hi[-1] < hi0[-1] and sim.strain()[-1] > 0
    assert perturbation.measure("hold_error", _hold(sim, [top])) < HOLD_TOL
    # the bottom wall carries the same load (+/- gravity-free dynamics)
    s = sim.wall_stress()
    bottom = "y-" if dim == 2 else "z-"
    assert perturbation.measure("bottom/top-1", abs(s[bottom] / s[top] - 1)) < 5e-3
    # force balance on the top wall: stress * area equals the summed wall force
    f = sim.wall_forces()[top]
    area = np.prod((hi - lo)[:-1]) * (sim.mat.thickness if dim == 2 else 1.0)
    assert f[-1] == pytest.approx(s[top] * area, rel=1e-9)


@pytest.mark.trajectory
def test_isotropic_servo_3d(perturbation):
    """Hold error over lattice seeds 0-4000 (p0-p4): see HOLD_TOL."""
    sim = servo_sim(3, 6, stress=TARGET, mode="isotropic", seed=perturbation.seed(0))
    res = sim.relax(tol=1e-3, max_steps=100_000)
    assert res.converged
    assert perturbation.measure("hold_error", _hold(sim, sim.walls.names, steps=1000)) < HOLD_TOL


@pytest.mark.trajectory
def test_cylinder_with_servoed_platen(perturbation):
    """Fig. 17 geometry scaled down: spheres in a cylinder, top platen servoed.

    Measured over lattice seeds 0-4000 (p0-p4): platen stress error 1.7e-4 .. 1.2e-3 (tolerance
    5e-3, 4x); grains reach 5.9e-4 .. 8.2e-4 R past the mantle (their elastic overlap with it at
    1 MPa, E_c 1 GPa; tolerance 2.5e-3 R, 3x)."""
    x, r, lo, hi = lattice_pack(3, 6, seed=perturbation.seed(0))
    R = (hi[0] - lo[0]) / 2
    c = (lo[:2] + hi[:2]) / 2
    keep = np.hypot(x[:, 0] - c[0], x[:, 1] - c[1]) < R - 1.2e-4
    sim = Simulation((x[keep], r[keep]), Walls.cylinder(R, lo[2], hi[2], center=c), Material(E_c=1e9, friction=0.3))
    sim.set_loading("oedometric", TARGET)
    res = sim.relax(tol=1e-3, max_steps=100_000)
    assert res.converged
    s = sim.wall_stress()
    assert perturbation.measure("stress_error", abs(s["z+"] - TARGET) / TARGET) < 5e-3 and s["cyl"] > 0
    rho = np.hypot(sim.positions[:, 0] - c[0], sim.positions[:, 1] - c[1]) + sim.radii
    assert perturbation.measure("max_rho/R", rho.max() / R) < 1.0025


@pytest.mark.trajectory
def test_relax_reports_non_convergence(perturbation):
    sim = servo_sim(2, 8, stress=TARGET, seed=perturbation.seed(0))
    res = sim.relax(max_steps=50, on_fail="return")
    assert not res.converged and res.steps == 50 and not res
    with pytest.raises(ConvergenceError) as e:
        sim.relax(max_steps=50)
    assert "\n" not in str(e.value) and "max_steps" in str(e.value)
