"""Paper Fig. 11: uniform 180 µm vs bimodal 100/180 µm at big:small volume ratios 9:1, 7:3, 5:5, porosity 15 %.

Findings checked, on the seed ensemble (chemcompact.experiments): more fines -> greater loss of
porosity (at arrest and, the paper's curves being a time history, at fixed times up to the first
arrest), greater loss of average permeability (Eq. 31, initial/final), and faster loss ("faster":
the time to lose the same porosity, half of the smallest mean final loss).

"Uniform" 180 µm is a sieve fraction: radii flat on 90 µm (1 +- 0.15) (``[pack] size_dispersion = 0.15``, about
the 150-212 µm sieve fraction), because equal disks crystallise. Bond-orientational order psi6 (dem.structure,
neighbours within 2 % of contact, grains with >= 3) of the generated packs, 400 grains, porosity 0.15, seeds 1-3:
strictly uniform 0.836 / 0.892 / 0.939, +-3 % 0.935 / 0.908 / 0.923, +-5 % 0.879 / 0.861 / 0.839, +-10 % 0.817 /
0.803 / 0.796, +-15 % 0.727 / 0.700 / 0.708, +-30 % 0.579 / 0.586 / 0.573; bimodal 9:1 0.582 / 0.596 / 0.568,
Gaussian 160-320 0.599 / 0.575 / 0.597. A few per cent does not stop the crystallisation: at 15 % porosity,
below the random jamming porosity of disks, equal disks reach the target only by ordering.

Controls (``--controls``, on in the full and medium modes), the same findings from equal starts:
* above jamming (fig11_controls.csv/.png): at 15 % the packs lie below jamming, so generation overlaps their
  grains, and that overlap (booked as stress-free chemical overlap) depends on the packer, not on the fines:
  1.35 % of the smaller radius (uniform), 2.57 % (9:1), 2.09 % (5:5) at 400 grains, seed 1. The control
  generates every pack above jamming (_figure.no_overlap_porosity: no overlap) and lets the 20 MPa load compact
  it mechanically before the chemistry starts;
* equal booked overlap (fig11_equal_overlap.csv/.png): every pack generated to the same mean grain overlap,
  chemcompact.pack_stats.EQUAL_OVERLAP = 0.015 of the smaller radius (``[pack] target_overlap``), booked as
  stress-free chemical overlap; the porosity follows the gradation (bimodal 9:1 0.160-0.163, 5:5 0.151-0.153 at
  400 grains, seeds 1-3);
* prepared by the model's own compaction (``--controls prepared``, or ``on``; fig11_prepared.csv/.png, variants
  ``... prepared``): every pack generated at jamming with nothing booked, loaded to 20 MPa and crept by the
  chemistry itself to the figure's porosity before t = 0 (``[pack] prepare = "compact"``, chemcompact.prepare).
Every CSV carries each run's starting state (pack_* columns: booked overlap, coordination, sigma_a/sigma_c at
t = 0, psi6), and where the starts still differ the loss at arrest is regressed on the booked overlap and on the
starting contact stress across the runs (COVARIATE lines: slope with its 95 % interval, variant means adjusted
to a common start).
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
    chain,
    ensemble_plot,
    ensemble_table,
    exit_code,
    judge,
    judge_history,
    mean,
    merge,
)
from chemcompact.pack_stats import EQUAL_OVERLAP, start_covariates

NO_OV = " above-jamming"     # label suffix of the control variants
EQ_OV = " equal-overlap"     # label suffix of the equal-booked-overlap variants
UNIFORM_DISPERSION = 0.15    # [pack] size_dispersion of "uniform 180 µm" (module docstring)


def fines_findings(name: str, out: dict, judged: dict, csv=None) -> list[str]:
    """More fines -> greater porosity loss (at arrest, at fixed times), greater k_avg loss, faster loss; one Holm
    family (chemcompact.verdicts), its claims written to ``csv``."""
    fv = FigureVerdicts(name)
    labels = list(out)
    more = [(b, a) for a, b in chain(labels)]   # the next variant (more fines) > the previous one
    losses = {k: e.values(lambda o: o.porosity_loss) for k, e in out.items()}
    kloss = {k: e.values(lambda o: o.col("k_avg_eq31_m2", "results")[0] / o.col("k_avg_eq31_m2", "results")[-1])
             for k, e in out.items()}
    ref = 0.5 * min(mean(v) for v in losses.values())
    times = {k: e.values(lambda o: o.time_to_fraction(1.0, of=ref)) for k, e in out.items()}
    judged.update({"loss_at_arrest": losses, "k_avg_initial_over_final": kloss, "time_to_lose_ref_s": times})
    judge(f"{name} more fines -> greater porosity loss", "at arrest", losses, more, quantity="porosity loss", family=fv)
    judge_history(f"{name} more fines -> greater porosity loss", out,
                  lambda o, t: o.col("porosity")[0] - o.at("porosity", t), more, quantity="porosity loss",
                  record=judged, key="porosity_loss", family=fv)
    judge(f"{name} more fines -> greater permeability loss", "at arrest", kloss, more,
          quantity="k_avg initial/final", family=fv)
    judge(f"{name} more fines -> faster porosity loss", f"time to lose {ref:.4f}", times, more, sense="<",
          quantity="time [s]", family=fv)
    return fv.finish(csv)


def main() -> int:
    args = parse(__doc__, "fig11", medium=True, controls=True)
    common = {"pack": {"porosity": 0.18 if args.quick else 0.15}, "permeability": {"network": True, "stokes": False}}
    packs = {"uniform-180": {"pack": {"distribution": "uniform", "d_um": 180.0, "size_dispersion": UNIFORM_DISPERSION}}}
    ratios = ((9, 1), (5, 5)) if args.quick else ((9, 1), (7, 3), (5, 5))
    for big, small in ratios:
        packs[f"bimodal-{big}:{small}"] = {"pack": {"distribution": "bimodal", "bimodal_d_um": [100.0, 180.0],
                                                    "bimodal_volume_fractions": [small / 10, big / 10]}}
    variants = {k: merge(base(args), merge(common, v)) for k, v in packs.items()}
    phi_c = no_overlap_porosity(args)
    if args.controls:
        for k, v in packs.items():
            variants[k + NO_OV] = merge(variants[k], {"pack": {"porosity": phi_c}})
        for k in packs:
            variants[k + EQ_OV] = merge(variants[k], {"pack": {"target_overlap": EQUAL_OVERLAP}})
    if args.prepared:   # equal starts by the model's own compaction: jamming, loaded, crept to the figure's porosity
        for k in packs:
            variants[k + PREPARED] = merge(variants[k], PREPARE)
    res = run(args, variants)
    out = {k: res[k] for k in packs}
    ensemble_plot(out, args.out / "fig11_porosity.png", title="Fig. 11 (top): porosity")
    ensemble_plot(out, args.out / "fig11_kavg.png", y="k_avg_eq31_m2", table="results", logy=True,
                  ylabel="average permeability (Eq. 31) [m²]", title="Fig. 11 (bottom): average permeability")
    judged = {}
    st = fines_findings("Fig. 11", out, judged, args.out / "fig11_verdicts.csv")
    ensemble_table(out, args.out / "fig11.csv", judged)
    overlap_note("Fig. 11", out)
    start_covariates("Fig. 11 loss at arrest", out, judged["loss_at_arrest"])
    if any(s != "PASS" for s in st):
        half = {k: mean(e.values(lambda o: o.time_to_fraction(0.5))) for k, e in out.items()}
        print("NOTE: model differs from the paper: a 2-D pack of disks is scale-free, so how far a pack compacts is "
              "set by its structure, not its grain size (docs/figures.md); time to half of each pack's own loss [s], "
              f"mean over seeds: {half}")
    if args.controls:
        ctrl = {k + NO_OV: res[k + NO_OV] for k in packs}
        st += control_block(args, ctrl, fines_findings, stem="fig11_controls",
                            verdicts=f"Fig. 11 control (no initial overlap: packs generated at porosity {phi_c:g}, loaded)",
                            title=f"Fig. 11 control: packs from porosity {phi_c:g} (no initial overlap)",
                            note="Fig. 11 control", covariates="Fig. 11 control", stats=("sigma_ratio_fw",))
        eq = {k + EQ_OV: res[k + EQ_OV] for k in packs}
        st += control_block(args, eq, fines_findings, stem="fig11_equal_overlap",
                            verdicts=f"Fig. 11 equal booked overlap ({EQUAL_OVERLAP:g} of the smaller radius)",
                            title=f"Fig. 11: packs at equal booked overlap {EQUAL_OVERLAP:g}",
                            note="Fig. 11 equal overlap", covariates="Fig. 11 equal-overlap")
    if args.prepared:
        st += prepared_block(args, "Fig. 11", "fig11", {k + PREPARED: res[k + PREPARED] for k in packs},
                             fines_findings, common["pack"]["porosity"])
    return exit_code(st)


if __name__ == "__main__":  # spawned Dask workers import this module again
    raise SystemExit(main())
