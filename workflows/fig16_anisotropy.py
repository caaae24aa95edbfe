"""Paper Fig. 16: at 39 MPa, permeability parallel to loading > average (Eq. 31) > perpendicular.

Checked for the network (Darcy experiment, Eq. 30) and for Stokes, at the last stage.
"""

from _figure import base, parse

from chemcompact.experiments import merge, run_variants, verdict
from chemcompact.plots import plot_stages

args = parse(__doc__, "fig16")
variants = {"39MPa": merge(base(args), {"pack": {"d_hi_um": 350.0}, "loading": {"stress_MPa": 39.0},
                                              "permeability": {"network": True, "stokes": True,
                                                               "stokes_resolution": 2.5 if args.quick else 4.0}})}
out = run_variants(variants, args.out)
o = out["39MPa"]
plot_stages(o.results, args.out, dim=2)  # k vs time and vs porosity, every method and direction
last = o.results[-1]
ok = True
for m in ("eq28", "stokes"):
    par, perp, avg = last[f"k_{m}_y_m2"], last[f"k_{m}_x_m2"], last["k_avg_eq31_m2"]
    ok &= verdict(f"Fig. 16 {m}: parallel > perpendicular", par > perp, f"k_par={par:.3e} k_perp={perp:.3e} m2")
    if m == "eq28":
        ok &= verdict("Fig. 16 eq28: parallel > average > perpendicular", par > avg > perp,
                      f"k_par={par:.3e} k_avg={avg:.3e} k_perp={perp:.3e} m2")
raise SystemExit(0 if ok else 1)
