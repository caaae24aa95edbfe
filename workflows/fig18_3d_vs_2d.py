"""Paper Fig. 17-18: the 3-D cylinder (radius 2 mm, height 4 mm, 180-250 µm) vs the 2-D model at 39 MPa.

Finding checked: the 3-D model loses porosity faster than the 2-D model under the same loading.

With the linear contact model a constant k_n [N/m] is not dimensionless across 2-D and 3-D: the 2-D
default 1e10 N/m is E_c t for E_c = 10 GPa, t = 1 m; the 3-D k_n is set to the same E_c's
deformability value for two equal grains of the mean radius, pi E_c r/2 (1.7e6 N/m). A 3-D contact of
1e10 N/m would be ~6000 times stiffer than that (tiny overlaps, an ~80 times smaller time step).
"""

import math

from _figure import base, parse

from chemcompact.experiments import compare_plot, merge, run_variants, summary_table, verdict

args = parse(__doc__, "fig18", medium=True)
common = {"pack": {"d_lo_um": 180.0, "d_hi_um": 250.0}, "loading": {"stress_MPa": 39.0}}
if args.mode != "full":  # the 3-D run takes ~1e5 s chemical steps: compare over the first 10 years only
    common["stages"] = {"t_end_years": 10.0}
r_mean = 0.25 * (180.0 + 250.0) * 1e-6
three = {"pack": {"dim": 3, "porosity": 0.38}}   # [numerics]: the 3-D defaults (chemcompact.config.NUMERICS_3D)
if args.stiffness == "linear":
    three["mechanics"] = {"normal_stiffness_N_per_m": math.pi * 10e9 * r_mean / 2}
if args.mode != "full":
    three["pack"].update({"n_grains": 60 if args.quick else 150})
else:
    three["pack"].update({"shape": "cylinder", "cylinder_radius_mm": 2.0, "cylinder_height_mm": 4.0})
variants = {"2-D": merge(base(args), common), "3-D": merge(base(args), merge(common, three))}
out = run_variants(variants, args.out)
summary_table(out, args.out / "fig18.csv")
compare_plot(out, args.out / "fig18_porosity.png", title="Fig. 18: 2-D vs 3-D")
ref = 0.5 * min(o.porosity_loss for o in out.values())
t2, t3 = out["2-D"].time_to_fraction(1.0, of=ref), out["3-D"].time_to_fraction(1.0, of=ref)
ok = verdict("Fig. 18 3-D loses porosity faster", t3 < t2, f"time to lose {ref:.4f}: 2-D {t2:.3e} s, 3-D {t3:.3e} s")
raise SystemExit(0 if ok else 1)
