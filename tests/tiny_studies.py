"""Config texts of the tiny studies several test modules run (one copy of each)."""

__all__ = ["tiny_cylinder"]

_CYLINDER = """
[pack]
dim = 3
shape = "cylinder"
cylinder_radius_mm = 0.55
cylinder_height_mm = 1.0
seed = {seed}
[loading]
stress_MPa = 30.0
temperature_C = 300.0
[stages]
t_end_years = 0.01
n_stages = 1
t_first_s = 1.0e5
[permeability]
stokes_resolution = 1.0
stokes_window_grains = {window_grains}
{permeability_extra}stokes_stages = [0]
[output]
plots = false
{output_extra}"""


def tiny_cylinder(seed: int, window_grains: int = 8, permeability_extra: str = "", output_extra: str = "") -> str:
    """The Fig. 17 geometry, tiny: ~75 spheres in a 0.55 mm x 1 mm cylinder at 30 MPa, 300 °C, one
    stage of 0.01 years, Stokes at stage 0 on a window of ``window_grains`` centres (0: the whole
    sample). ``*_extra``: further lines of those sections, each ending in a newline."""
    return _CYLINDER.format(seed=seed, window_grains=window_grains,
                            permeability_extra=permeability_extra, output_extra=output_extra)
