"""Paper Fig. 11: uniform 180 µm vs bimodal 100/180 µm at big:small volume ratios 9:1, 7:3, 5:5, porosity 15 %.

Findings checked: more fines -> faster and greater loss of porosity and of average permeability (Eq. 31).
"Faster": the time to lose the same porosity (half of the smallest final loss).
"""

from _figure import base, parse

from chemcompact.experiments import compare_plot, merge, run_variants, summary_table, verdict

args = parse(__doc__, "fig11")
common = {"pack": {"porosity": 0.18 if args.quick else 0.15}, "permeability": {"network": True, "stokes": False}}
variants = {"uniform-180": merge(base(args), merge(common, {"pack": {"distribution": "uniform", "d_um": 180.0}}))}
ratios = ((9, 1), (5, 5)) if args.quick else ((9, 1), (7, 3), (5, 5))
for big, small in ratios:
    variants[f"bimodal-{big}:{small}"] = merge(base(args), merge(common, {"pack": {
        "distribution": "bimodal", "bimodal_d_um": [100.0, 180.0],
        "bimodal_volume_fractions": [small / 10, big / 10]}}))
out = run_variants(variants, args.out)
summary_table(out, args.out / "fig11.csv")
compare_plot(out, args.out / "fig11_porosity.png", title="Fig. 11 (top): porosity")
compare_plot(out, args.out / "fig11_kavg.png", y="k_avg_eq31_m2", table="results", logy=True,
             ylabel="average permeability (Eq. 31) [m²]", title="Fig. 11 (bottom): average permeability")
labels = list(out)
losses = [out[k].porosity_loss for k in labels]
kloss = [float(out[k].col("k_avg_eq31_m2", "results")[0] / out[k].col("k_avg_eq31_m2", "results")[-1]) for k in labels]
ok = verdict("Fig. 11 more fines -> greater porosity loss", all(a <= b for a, b in zip(losses, losses[1:])),
             f"porosity loss {dict(zip(labels, losses))}")
ok &= verdict("Fig. 11 more fines -> greater permeability loss", all(a <= b for a, b in zip(kloss, kloss[1:])),
              f"k_avg initial/final {dict(zip(labels, kloss))}")
ref = 0.5 * min(losses)
times = [out[k].time_to_fraction(1.0, of=ref) for k in labels]
ok &= verdict("Fig. 11 more fines -> faster porosity loss", all(a > b for a, b in zip(times, times[1:])),
              f"time to lose {ref:.4f} [s] {dict(zip(labels, times))}")
if not ok:
    half = {k: float(out[k].time_to_fraction(0.5)) for k in labels}
    print("NOTE: model differs from the paper: a 2-D pack of disks is scale-free, so how far a pack compacts is "
          "set by its structure, not its grain size (docs/figures.md); time to half of each pack's own loss [s] "
          f"{half}")
raise SystemExit(0 if ok else 1)
