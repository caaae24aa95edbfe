"""Paper Fig. 9: Gaussian packs 160-200, 160-320, 160-480, 160-640 µm at 20 MPa, 300 °C.

Finding checked: the narrowest (finest) gradation compacts fastest and furthest.
"""

from _figure import base, parse

from chemcompact.experiments import compare_plot, merge, run_variants, summary_table, verdict

args = parse(__doc__, "fig09")
his = (200.0, 320.0, 480.0) if args.quick else (200.0, 320.0, 480.0, 640.0)
variants = {f"160-{int(h)}": merge(base(args), {"pack": {"d_hi_um": h}}) for h in his}
out = run_variants(variants, args.out)
summary_table(out, args.out / "fig09.csv")
compare_plot(out, args.out / "fig09_porosity.png", title="Fig. 9: porosity vs time by gradation")
labels = list(out)
losses = [out[k].porosity_loss for k in labels]
# speed: time for each pack to lose the same porosity (half of the smallest final loss)
ref = 0.5 * min(losses)
times = [out[k].time_to_fraction(1.0, of=ref) for k in labels]
ok = verdict("Fig. 9 finest compacts furthest", losses[0] == max(losses), f"porosity loss {dict(zip(labels, losses))}")
ok &= verdict("Fig. 9 finest compacts fastest", times[0] == min(times), f"time to lose {ref:.4f} [s] {dict(zip(labels, times))}")
raise SystemExit(0 if ok else 1)
