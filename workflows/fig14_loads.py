"""Paper Fig. 14: Gaussian 160-350 µm at the loads A-E of Table 3 (10, 20, 30, 39, 50 MPa).

Finding checked: strain grows and average permeability (Eq. 31) falls with compaction, and more so under higher load.
"""

from _figure import base, parse

from chemcompact.experiments import compare_plot, merge, run_variants, summary_table, verdict

args = parse(__doc__, "fig14")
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
strain = [out[k].col("strain_axial")[-1] for k in labels]
kdrop = [all(a >= b for a, b in zip(kk, kk[1:])) for kk in (out[k].col("k_avg_eq31_m2", "results") for k in labels)]
ok = verdict("Fig. 14 higher load -> more chemical strain", all(a < b for a, b in zip(strain, strain[1:])),
             f"final axial strain {dict(zip(labels, strain))}")
ok &= verdict("Fig. 14 average permeability falls as strain grows", all(kdrop), f"monotone per load {dict(zip(labels, kdrop))}")
raise SystemExit(0 if ok else 1)
