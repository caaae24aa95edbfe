"""Paper Fig. 9: Gaussian packs 160-200, 160-320, 160-480, 160-640 µm at 20 MPa, 300 °C.

Finding checked: the narrowest (finest) gradation compacts fastest and furthest, judged on the seed
ensemble (chemcompact.verdicts: PASS/FAIL only where the 95 % interval of the difference, paired by
seed and Holm-corrected over the setting's claims, lies on one side):
furthest at arrest (the final porosity loss) and, since the paper's claim is about the time history,
also on the porosity lost by fixed times up to the first arrest; fastest as the time to lose the same
porosity (half of the smallest mean final loss).

Controls (``--controls``, on in the full and medium modes; written to fig09_controls.csv/.png):
* the finest pack scaled x2 (320-400 µm, same seeds): is the model scale-free?
* every gradation at the same stress-free initial overlap: the packs at the base porosity (0.16) lie
  below jamming, so generation overlaps their grains, and that overlap, booked as stress-free
  (chemical) overlap, differs between gradations (1.4-2.6 % of the smaller radius at 400 grains).
  The control generates every pack above jamming (_figure.no_overlap_porosity: no overlap) and lets the
  20 MPa load compact it mechanically before the chemistry starts; the same findings are judged;
* every gradation at the same booked overlap (fig09_equal_overlap.csv/.png): each pack generated to the mean
  grain overlap chemcompact.pack_stats.EQUAL_OVERLAP = 0.015 of the smaller radius (``[pack] target_overlap``),
  booked as stress-free chemical overlap, the porosity following the gradation (160-200 0.157-0.161, 160-480
  0.154-0.160 at 400 grains, seeds 1-3); the same findings are judged;
* every gradation from a start prepared by the model's own compaction (``--controls prepared``, or ``on``;
  fig09_prepared.csv/.png, variants ``... prepared``): generated at jamming with nothing booked, loaded to
  20 MPa, and crept by the chemistry itself to the base porosity before t = 0 (``[pack] prepare = "compact"``,
  chemcompact.prepare); the same findings are judged, with the chemical overlap creep made and the starting
  contact stress as covariates;
* a pair that separates the two things a gradation changes at once: mean size at fixed width
  (160-320 against 320-480 µm, width 160 µm) and width at fixed mean (320-480 against 160-640 µm,
  mean 400 µm), judged in both settings.

Every CSV carries each run's starting state (pack_* columns, chemcompact.pack_stats: booked overlap,
coordination, sigma_a/sigma_c at t = 0, psi6), and where the starts still differ the loss at arrest is regressed
on the booked overlap and on the starting contact stress across the runs (COVARIATE lines: slope with its 95 %
interval, variant means adjusted to a common start).
"""

from _figure import (
    PREPARE,
    PREPARED,
    base,
    control_block,
    no_overlap_porosity,
    overlap_note,
    parse,
    prepared_block,
    run,
)

from chemcompact.experiments import (
    FigureVerdicts,
    ensemble_plot,
    ensemble_table,
    exit_code,
    first_vs_rest,
    judge,
    judge_history,
    mean,
    merge,
)
from chemcompact.pack_stats import EQUAL_OVERLAP, start_covariates

NO_OV = " above-jamming"     # label suffix of the control variants
EQ_OV = " equal-overlap"     # label suffix of the equal-booked-overlap variants


def gradation_findings(name: str, out: dict, judged: dict, csv=None) -> list[str]:
    """Furthest at arrest, fastest (time to lose half of the smallest mean loss), lost most at fixed times; one
    Holm family (chemcompact.verdicts), its claims written to ``csv``."""
    fv = FigureVerdicts(name)
    pairs = first_vs_rest(list(out))
    losses = {k: e.values(lambda o: o.porosity_loss) for k, e in out.items()}
    ref = 0.5 * min(mean(v) for v in losses.values())
    times = {k: e.values(lambda o: o.time_to_fraction(1.0, of=ref)) for k, e in out.items()}
    judge(f"{name} finest compacts furthest", "at arrest", losses, pairs, quantity="porosity loss", family=fv)
    judge(f"{name} finest compacts fastest", f"time to lose {ref:.4f}", times, pairs, sense="<",
          quantity="time [s]", family=fv)
    judged.update({"loss_at_arrest": losses, "time_to_lose_ref_s": times})
    judge_history(f"{name} finest has lost the most porosity", out,
                  lambda o, t: o.col("porosity")[0] - o.at("porosity", t), pairs, quantity="porosity loss",
                  record=judged, key="porosity_loss", family=fv)
    return fv.finish(csv)


def pair_findings(name: str, out: dict, sfx: str, judged: dict, csv=None) -> list[str]:
    """Mean size at fixed width (160-320 > 320-480) and width at fixed mean (320-480 > 160-640): the
    paper's reading (finer, narrower -> further and faster), at arrest; one Holm family."""
    fv = FigureVerdicts(name)
    sub = {k: out[k + sfx] for k in ("160-320", "320-480", "160-640")}
    losses = {k: e.values(lambda o: o.porosity_loss) for k, e in sub.items()}
    ref = 0.5 * min(mean(v) for v in losses.values())
    times = {k: e.values(lambda o: o.time_to_fraction(1.0, of=ref)) for k, e in sub.items()}
    judged.update({f"pair{sfx.replace(' ', '_')}_loss_at_arrest": {k + sfx: v for k, v in losses.items()},
                   f"pair{sfx.replace(' ', '_')}_time_to_lose_ref_s": {k + sfx: v for k, v in times.items()}})
    for what, pair in (("smaller mean size at fixed width 160 um", ("160-320", "320-480")),
                       ("narrower at fixed mean size 400 um", ("320-480", "160-640"))):
        judge(f"{name} {what} compacts further", "at arrest", losses, [pair], quantity="porosity loss", family=fv)
        judge(f"{name} {what} compacts faster", f"time to lose {ref:.4f}", times, [pair], sense="<",
              quantity="time [s]", family=fv)
    return fv.finish(csv)


def main() -> int:
    args = parse(__doc__, "fig09", medium=True, controls=True)
    his = (200.0, 320.0, 480.0) if args.quick else (200.0, 320.0, 480.0, 640.0)
    grad = {f"160-{int(h)}": {"pack": {"d_hi_um": h}} for h in his}
    variants = {k: merge(base(args), v) for k, v in grad.items()}
    pair = args.controls and "160-640" in grad
    phi_c = no_overlap_porosity(args)
    if args.controls:   # (the order is the run order of a single worker: controls before the pair)
        variants.update({k + NO_OV: merge(base(args), merge(v, {"pack": {"porosity": phi_c}})) for k, v in grad.items()})
        variants.update({k + EQ_OV: merge(base(args), merge(v, {"pack": {"target_overlap": EQUAL_OVERLAP}}))
                         for k, v in grad.items()})
        if pair:
            grad["320-480"] = {"pack": {"d_lo_um": 320.0, "d_hi_um": 480.0}}
            variants["320-480"] = merge(base(args), grad["320-480"])
            variants["320-480" + NO_OV] = merge(variants["320-480"], {"pack": {"porosity": phi_c}})
    his_labels = [k for k in grad if k != "320-480"]
    if args.prepared:   # equal starts by the model's own compaction: jamming, loaded, crept to the base porosity
        variants.update({k + PREPARED: merge(base(args), merge(grad[k], PREPARE)) for k in his_labels})
    # the finest pack scaled x2 (same seed, same shape of the distribution): tests whether the model is scale-free
    variants["320-400 (x2)"] = merge(base(args), {"pack": {"d_lo_um": 320.0, "d_hi_um": 400.0}})
    res = run(args, variants)
    scaled = res["320-400 (x2)"]
    out = {k: res[k] for k in grad if k != "320-480"}
    ensemble_plot({**out, "320-400 (x2)": scaled}, args.out / "fig09_porosity.png",
                  title="Fig. 9: porosity vs time by gradation")
    judged = {}
    st = gradation_findings("Fig. 9", out, judged, args.out / "fig09_verdicts.csv")
    ensemble_table(out, args.out / "fig09.csv", judged)
    overlap_note("Fig. 9", out)
    start_covariates("Fig. 9 loss at arrest", out, judged["loss_at_arrest"])
    if args.controls:
        ctrl = {k + NO_OV: res[k + NO_OV] for k in grad if k != "320-480"}

        def pairs(cj):
            if not pair:
                return []
            return (pair_findings("Fig. 9 pair", res, "", cj, args.out / "fig09_pair_verdicts.csv")
                    + pair_findings("Fig. 9 pair, no initial overlap,", res, NO_OV, cj,
                                    args.out / "fig09_pair_no_overlap_verdicts.csv"))

        st += control_block(args, ctrl, gradation_findings, extra=pairs, stem="fig09_controls",
                            verdicts=f"Fig. 9 control (no initial overlap: packs generated at porosity {phi_c:g}, loaded)",
                            table={k: res[k] for k in res if k.endswith(NO_OV) or k == "320-480"},
                            plot={k: res[k] for k in res if k.endswith(NO_OV)},
                            title=f"Fig. 9 control: packs from porosity {phi_c:g} (no initial overlap)",
                            note="Fig. 9 controls", covariates="Fig. 9 control", stats=("sigma_ratio_fw",))
        eq = {k + EQ_OV: res[k + EQ_OV] for k in grad if k != "320-480"}
        st += control_block(args, eq, gradation_findings, stem="fig09_equal_overlap",
                            verdicts=f"Fig. 9 equal booked overlap ({EQUAL_OVERLAP:g} of the smaller radius)",
                            title=f"Fig. 9: packs at equal booked overlap {EQUAL_OVERLAP:g}",
                            note="Fig. 9 equal overlap", covariates="Fig. 9 equal-overlap")
    if args.prepared:
        st += prepared_block(args, "Fig. 9", "fig09", {k + PREPARED: res[k + PREPARED] for k in his_labels},
                             gradation_findings, base(args)["pack"]["porosity"])
    fine = out[list(out)[0]]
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
