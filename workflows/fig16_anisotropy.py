"""Paper Fig. 16: at 39 MPa, permeability parallel to loading > average (Eq. 31) > perpendicular.

Checked for the network (Darcy experiment, Eq. 30) and for Stokes, at the last stage at which the
pore space still percolates along some axis for that method: a 2-D pack of disks seals near the
end of compaction, and k = 0 both ways says nothing about anisotropy. The paper itself also says
(sec. 4.4) that the average is always above the global (Darcy) permeability; the model follows
that statement, which contradicts parallel > average, so the printout names it.
"""

from _figure import base, parse

from chemcompact.experiments import merge, run_variants, verdict
from chemcompact.plots import plot_stages

args = parse(__doc__, "fig16", medium=True)
# quick: 5 stages, not 3: with the mass-consistent growth (issue 11) the 40-disk pack no longer
# percolates at 5.6e8 s (porosity 0.065), so the last flowing stage must come between 1e6 s and then
variants = {"39MPa": merge(base(args), {"pack": {"d_hi_um": 350.0}, "loading": {"stress_MPa": 39.0},
                                        "stages": {"n_stages": 5 if args.quick else 8},
                                        "permeability": {"network": True, "stokes": True,
                                                         "stokes_resolution": 2.5 if args.quick else 4.0}})}
out = run_variants(variants, args.out)
o = out["39MPa"]
plot_stages(o.results, args.out, dim=2)  # k vs time and vs porosity, every method and direction
for row in o.results:
    print(f"stage {int(row['stage'])}: porosity {row['porosity']:.4f}  " + "  ".join(
        f"{m} k_par={row[f'k_{m}_y_m2']:.3e} k_perp={row[f'k_{m}_x_m2']:.3e}" for m in ("eq28", "stokes"))
        + f"  k_avg={row['k_avg_eq31_m2']:.3e} m2")
ok = True
for m in ("eq28", "stokes"):
    flowing = [r for r in o.results if r[f"k_{m}_y_m2"] > 0 or r[f"k_{m}_x_m2"] > 0]
    if not flowing:
        ok &= verdict(f"Fig. 16 {m}: parallel > perpendicular", False, "the pore space percolates at no stage")
        continue
    last = flowing[-1]
    par, perp, avg = last[f"k_{m}_y_m2"], last[f"k_{m}_x_m2"], last["k_avg_eq31_m2"]
    at = f"stage {int(last['stage'])}, porosity {last['porosity']:.4f}"
    ok &= verdict(f"Fig. 16 {m}: parallel > perpendicular", par > perp,
                  f"{at}: k_par={par:.3e} k_perp={perp:.3e} m2")
    if m == "eq28":
        ok &= verdict("Fig. 16 eq28: parallel > average > perpendicular", par > avg > perp,
                      f"{at}: k_par={par:.3e} k_avg={avg:.3e} k_perp={perp:.3e} m2"
                      + ("" if par > avg else "; model: average > global k, as the paper's sec. 4.4 also states"))
raise SystemExit(0 if ok else 1)
