"""Bad input gives a one-line InputError naming the value and the fix."""

import numpy as np
import pytest

from chemcompact_core.errors import InputError
from dem.simulation import Simulation
from dem.state import Material
from dem.walls import Walls

X2 = np.array([[1e-3, 1e-3], [2e-3, 1e-3]])
R2 = np.array([1e-4, 1e-4])
BOX2 = Walls.box([0, 0], [3e-3, 3e-3])


def err(fn, *words):
    with pytest.raises(InputError) as e:
        fn()
    msg = str(e.value)
    assert "\n" not in msg and ":" in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


def sim2(**kw):
    return Simulation((X2, R2), Walls.box([0, 0], [3e-3, 3e-3]), **kw)


def test_bad_radius():
    err(lambda: Simulation((X2, [1e-4, -1e-4]), BOX2), "-1.000e-04", "radii > 0")
    err(lambda: Simulation((X2, [0.0, 1e-4]), BOX2), "not positive")
    err(lambda: sim2().set_radii([1e-4, 0.0]), "not positive")
    err(lambda: Simulation((X2, [1e-4]), BOX2), "one radius per particle")


def test_nan_input():
    x = X2.copy()
    x[0, 1] = np.nan
    err(lambda: Simulation((x, R2), BOX2), "NaN")
    err(lambda: Simulation((X2, [np.nan, 1e-4]), BOX2), "NaN")
    err(lambda: Material(E_c=float("nan")), "E_c")
    err(lambda: sim2().set_servo("y+", np.nan), "stress")
    err(lambda: sim2(gravity=[0.0, np.nan]), "gravity")


def test_outside_box_and_bad_walls():
    err(lambda: Simulation((X2 + 2.5e-3, R2), BOX2), "outside the walls")
    err(lambda: Walls.box([0, 0], [0, 1]), "hi > lo")
    err(lambda: Walls.cylinder(-1.0, 0, 1), "radius")
    err(lambda: Simulation((np.zeros((2, 3)) + 0.5, R2), BOX2), "same dimension")


def test_bad_dimension():
    err(lambda: Simulation((np.zeros((2, 4)), R2), BOX2), "(N, 2) or (N, 3)")
    err(lambda: Simulation((np.zeros(2), R2), BOX2), "dim must be 2 or 3")


def test_bad_stress():
    sim = sim2()
    err(lambda: sim.set_servo("y+", 0.0), "not positive")
    err(lambda: sim.set_servo("y+", -1e6), "-1e+06")
    err(lambda: sim.set_loading("oedometric", "lots"), "not a number")
    err(lambda: sim.set_servo("q+", 1e6), "unknown wall")


def test_unknown_options():
    err(lambda: sim2(skinn=1.0), "skinn", "use one of")
    err(lambda: sim2(material={"frcition": 0.3}), "frcition")
    err(lambda: sim2().relax(max_step=10), "max_step")
    err(lambda: sim2().relax(on_fail="ignore"), "on_fail")
    err(lambda: sim2().set_loading("triaxial", 1e6), "triaxial")
    err(lambda: Simulation({"positions": X2, "radius": R2}, BOX2), "radius")


def test_bad_numbers():
    err(lambda: sim2(dt=-1.0), "dt")
    err(lambda: Material(local_damping=1.5), "local_damping")
    err(lambda: Material(density=0.0), "density")
    err(lambda: sim2().step(-3), "step count")
    err(lambda: sim2().relax(tol=0), "tol")
