"""Step settings of the chemical run that a study uses by default: one table for the
pipeline (``[numerics]`` of a study config) and the library
(:meth:`dem.compaction.CompactionSettings.pipeline_defaults`).

2-D values are the pipeline's long-standing ones (docs/compaction.md, 2-D benchmark); 3-D
values are the validated 3-D step settings: a fresh 3-D linear-spring contact starts at
sigma_a ~ E_c/2 whatever its overlap, so larger creep increments and leaving fast transients
to the limiter pay (docs/compaction.md, "Step settings in 3-D"). Plain data, no imports, so
the config layer can read it without loading the engine.
"""

__all__ = ["STEP_DEFAULTS"]

STEP_DEFAULTS = {
    2: {"frac_overlap": 0.3, "frac_stress": 0.05, "relax_tol": 1e-3, "transient_fraction": 0.0,
        "dt_resolve_fraction": 0.9},
    3: {"frac_overlap": 1.0, "frac_stress": 0.05, "relax_tol": 3e-3, "transient_fraction": 1e-4,
        "dt_resolve_fraction": 0.3},
}
