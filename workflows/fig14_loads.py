"""Paper Fig. 14: Gaussian 160-350 µm at the loads A-E of Table 3 (10, 20, 30, 39, 50 MPa).

Finding checked: strain grows and average permeability (Eq. 31) falls with compaction, and more so under higher load.
"""

from _figure import base, parse

from chemcompact.experiments import compare_plot, merge, run_variants, summary_table, verdict

args = parse(__doc__, "fig14", medium=True)
loads = {"A": 10.0, "C": 30.0, "E": 50.0} if args.quick else {"A": 10.0, "B": 20.0, "C": 30.0, "D": 39.0, "E": 50.0}
variants = {f"{k}-{int(s)}MPa": merge(base(args), {"pack": {"d_hi_um": 350.0}, "loading": {"stress_MPa": s},
                                                        "permeability": {"network": True}})
            for k, s in loads.items()}
out = run_variants(variants, args.out)
summary_table(out, args.out / "fig14.csv")
compare_plot(out, args.out / "fig14_strain.png", y="strain_axial", ylabel="vertical strain [-]", title="Fig. 14 (top)")
compare_plot(out, args.out / "fig14_kavg.png", y="k_avg_eq31_m2", table="results", logy=True,
             ylabel="average permeability (Eq. 31) [m²]", title="Fig. 14 (bottom)")
labels = list(out)
strain = [float(out[k].col("strain_axial")[-1]) for k in labels]
kdrop = [all(a >= b for a, b in zip(kk, kk[1:])) for kk in (out[k].col("k_avg_eq31_m2", "results") for k in labels)]
ok = verdict("Fig. 14 higher load -> more chemical strain", all(a < b for a, b in zip(strain, strain[1:])),
             f"final axial strain {dict(zip(labels, strain))}")
ok &= verdict("Fig. 14 average permeability falls as strain grows", all(kdrop), f"monotone per load {dict(zip(labels, kdrop))}")
for k in labels:
    kk, phi = out[k].col("k_avg_eq31_m2", "results"), out[k].col("porosity", "results")
    for s in range(1, kk.size):
        if kk[s] > kk[s - 1]:
            print(f"NOTE: {k}: k_avg rises {kk[s] / kk[s - 1] - 1:+.2%} from stage {s - 1} to {s} while porosity "
                  f"goes {phi[s - 1]:.4f} -> {phi[s]:.4f}. Eq. 31 is a mean over the active flow paths of the "
                  "triangulation, which change as grains rearrange; in a small pack one path is a few per cent "
                  "of the sum (docs/figures.md).")
raise SystemExit(0 if ok else 1)
