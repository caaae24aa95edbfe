"""Paper Fig. 9: Gaussian packs 160-200, 160-320, 160-480, 160-640 µm at 20 MPa, 300 °C.

Finding checked: the narrowest (finest) gradation compacts fastest and furthest.
"""

from _figure import base, parse

from chemcompact.experiments import compare_plot, merge, run_variants, summary_table, verdict

args = parse(__doc__, "fig09", medium=True)
his = (200.0, 320.0, 480.0) if args.quick else (200.0, 320.0, 480.0, 640.0)
variants = {f"160-{int(h)}": merge(base(args), {"pack": {"d_hi_um": h}}) for h in his}
# the finest pack scaled x2 (same seed, same shape of the distribution): tests whether the model is scale-free
variants["320-400 (x2)"] = merge(base(args), {"pack": {"d_lo_um": 320.0, "d_hi_um": 400.0}})
out = run_variants(variants, args.out)
scaled = out.pop("320-400 (x2)")
summary_table(out, args.out / "fig09.csv")
compare_plot({**out, "320-400 (x2)": scaled}, args.out / "fig09_porosity.png",
             title="Fig. 9: porosity vs time by gradation")
labels = list(out)
losses = [out[k].porosity_loss for k in labels]
# speed: time for each pack to lose the same porosity (half of the smallest final loss)
ref = 0.5 * min(losses)
times = [out[k].time_to_fraction(1.0, of=ref) for k in labels]
ok = verdict("Fig. 9 finest compacts furthest", losses[0] == max(losses), f"porosity loss {dict(zip(labels, losses))}")
ok &= verdict("Fig. 9 finest compacts fastest", times[0] == min(times), f"time to lose {ref:.4f} [s] {dict(zip(labels, times))}")
fine = out[labels[0]]
phi_f, phi_s = fine.col("porosity")[-1], scaled.col("porosity")[-1]
t_f, t_s = fine.time_to_fraction(0.5), scaled.time_to_fraction(0.5)
print(f"NOTE: model property: the 160-200 pack scaled x2 arrests at porosity {phi_s:.5f} against {phi_f:.5f}, "
      f"and takes {t_s / t_f:.2f} times as long to lose half its porosity loss. In 2-D (disks of fixed thickness) "
      "the force per contact grows with the grain size as fast as the contact width, for the linear model "
      "(constant k_n) and for the deformability method alike, so the contact stresses of a pack do not depend on "
      "grain size and the arrest porosity only weakly (through the precipitation and flushing time scales): finer "
      "grains compact faster, not further. Differences in loss between gradations are effects of the width of the "
      "distribution. The paper's argument (same force, same overlap, smaller contact for small grains) holds for a "
      "fixed force per contact, not for a fixed stress applied to a 2-D pack.")
raise SystemExit(0 if ok else 1)
