"""Paper Fig. 13: Gaussian 160-480 µm at 20 MPa over 20-300 °C.

Finding checked: hotter -> faster compaction and lower final porosity.
"""

from _figure import base, parse

from chemcompact.experiments import compare_plot, merge, run_variants, summary_table, verdict

args = parse(__doc__, "fig13")
temps = (150.0, 300.0) if args.quick else (20.0, 100.0, 200.0, 300.0)
variants = {f"T{int(t)}C": merge(base(args), {"pack": {"d_hi_um": 480.0},
                                                   "loading": {"temperature_C": t},
                                                   "stages": {"t_end_years": 1.0e7}}) for t in temps}
out = run_variants(variants, args.out)
summary_table(out, args.out / "fig13.csv")
compare_plot(out, args.out / "fig13_porosity.png", title="Fig. 13: porosity vs time by temperature")
labels = list(out)
final = [float(out[k].col("porosity")[-1]) for k in labels]
ref = 0.5 * min(out[k].porosity_loss for k in labels)
times = [out[k].time_to_fraction(1.0, of=ref) for k in labels]
ok = verdict("Fig. 13 hotter -> lower final porosity", all(a > b for a, b in zip(final, final[1:])),
             f"final porosity {dict(zip(labels, final))}")
ok &= verdict("Fig. 13 hotter -> faster", all(a > b for a, b in zip(times, times[1:])),
              f"time to lose {ref:.4f} [s] {dict(zip(labels, times))}")
raise SystemExit(0 if ok else 1)
