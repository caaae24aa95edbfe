"""Paper Fig. 9: Gaussian packs 160-200, 160-320, 160-480, 160-640 µm at 20 MPa, 300 °C.

Finding checked: the narrowest (finest) gradation compacts fastest and furthest, judged on the seed
ensemble (chemcompact.experiments: PASS/FAIL only where the difference exceeds the seed spread):
furthest at arrest (the final porosity loss) and, since the paper's claim is about the time history,
also on the porosity lost by fixed times up to the first arrest; fastest as the time to lose the same
porosity (half of the smallest mean final loss).
"""

from _figure import base, parse, run

from chemcompact.experiments import (ensemble_plot, ensemble_table, exit_code, first_vs_rest, judge,
                                     judge_history, merge, mean)


def main() -> int:
    args = parse(__doc__, "fig09", medium=True)
    his = (200.0, 320.0, 480.0) if args.quick else (200.0, 320.0, 480.0, 640.0)
    variants = {f"160-{int(h)}": merge(base(args), {"pack": {"d_hi_um": h}}) for h in his}
    # the finest pack scaled x2 (same seed, same shape of the distribution): tests whether the model is scale-free
    variants["320-400 (x2)"] = merge(base(args), {"pack": {"d_lo_um": 320.0, "d_hi_um": 400.0}})
    out = run(args, variants)
    scaled = out.pop("320-400 (x2)")
    labels = list(out)
    pairs = first_vs_rest(labels)
    losses = {k: e.values(lambda o: o.porosity_loss) for k, e in out.items()}
    # speed: time for each pack to lose the same porosity (half of the smallest mean final loss)
    ref = 0.5 * min(mean(v) for v in losses.values())
    times = {k: e.values(lambda o: o.time_to_fraction(1.0, of=ref)) for k, e in out.items()}
    ensemble_plot({**out, "320-400 (x2)": scaled}, args.out / "fig09_porosity.png",
                  title="Fig. 9: porosity vs time by gradation")
    st = [judge("Fig. 9 finest compacts furthest", "at arrest", losses, pairs, quantity="porosity loss")]
    st += [judge("Fig. 9 finest compacts fastest", f"time to lose {ref:.4f}", times, pairs, sense="<",
                 quantity="time [s]")]
    judged = {"loss_at_arrest": losses, "time_to_lose_ref_s": times}
    st += judge_history("Fig. 9 finest has lost the most porosity", out,
                        lambda o, t: o.col("porosity")[0] - o.at("porosity", t), pairs, quantity="porosity loss",
                        record=judged, key="porosity_loss")
    ensemble_table(out, args.out / "fig09.csv", judged)
    fine = out[labels[0]]
    phi_f, phi_s = (mean(e.values(lambda o: o.col("porosity")[-1])) for e in (fine, scaled))
    t_f, t_s = (mean(e.values(lambda o: o.time_to_fraction(0.5))) for e in (fine, scaled))
    print(f"NOTE: model property: the 160-200 pack scaled x2 arrests at porosity {phi_s:.5f} against {phi_f:.5f}, "
          f"and takes {t_s / t_f:.2f} times as long to lose half its porosity loss (means over {len(args.seeds)} "
          "seed(s)). In 2-D (disks of fixed thickness) "
          "the force per contact grows with the grain size as fast as the contact width, for the linear model "
          "(constant k_n) and for the deformability method alike, so the contact stresses of a pack do not depend on "
          "grain size and the arrest porosity only weakly (through the precipitation and flushing time scales): finer "
          "grains compact faster, not further. Differences in loss between gradations are effects of the width of the "
          "distribution. The paper's argument (same force, same overlap, smaller contact for small grains) holds for a "
          "fixed force per contact, not for a fixed stress applied to a 2-D pack.")
    return exit_code(st)


if __name__ == "__main__":  # spawned Dask workers import this module again
    raise SystemExit(main())
