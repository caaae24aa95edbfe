"""Command-line frame shared by the figure scripts: ``--quick``/``--smoke``/``--medium``, ``--stiffness``, ``--seeds``,
``--workers``, ``--mechanism``, ``--controls`` (figs. 9, 11: ``on``, ``off``, ``prepared``), ``--out``; exit status 1 when a verdict is FAIL, 3 when
a finding is NOT JUDGED (one seed), else 0 (chemcompact.verdicts explains the ensemble verdicts: a 95 %
interval test per claim, Holm over a figure; UNRESOLVED does not fail).

The paper ran PFC's linear contact model (constant k_n, section 3.2), so ``--stiffness linear`` is the
default of every figure; ``--stiffness deformability`` reruns one with k_n = E_c A / L for comparison.
"""

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def parse(doc: str, name: str, medium: bool = False, controls: bool = False):
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small packs, for a smoke test (minutes)")
    ap.add_argument("--smoke", action="store_true",
                    help="--quick with the coarser chemical step of a 3-D study in 2-D too (chemcompact.config."
                         "NUMERICS_3D): about half the time, other verdicts; for the plumbing tests "
                         "(tests/test_workflows.py), not for results")
    if medium:
        ap.add_argument("--medium", action="store_true", help="between --quick and the full mode (full is long)")
    ap.add_argument("--stiffness", choices=("linear", "deformability"), default="linear",
                    help="contact stiffness (default: PFC's linear model, as the paper)")
    ap.add_argument("--seeds", type=_seeds, default=None,
                    help="pack seeds of every variant: a count N (seeds 1..N) or a list '1,2,5' ('5,' for seed 5 "
                         "alone); default 3 in the full and medium modes, 1 in --quick")
    ap.add_argument("--workers", type=int, default=None,
                    help="parallel worker processes (default: one per (variant, seed) study, at most one per core; "
                         "1 in --quick, where starting the workers costs more than the small runs)")
    ap.add_argument("--mechanism", type=_mechanism, default=None, metavar="NAME[=VALUE]",
                    help="opt-in mechanism switch of every variant (docs/figures.md, Mechanism switches): "
                         "'eq9[=LENGTH_um]' the literal Eq. 9 contact area (force length, default 180 µm; "
                         "with the 3-D step settings), "
                         "'top-force' Table 3's fixed force on the top particles, 'fixed-dt=SECONDS' the "
                         "paper's fixed explicit chemical step")
    if controls:
        ap.add_argument("--controls", choices=("on", "off", "prepared"), default=None,
                        help="also run the control variants (default: on in the full and medium modes, off in --quick); "
                             "'prepared': only the equal starts prepared by the model's own compaction "
                             "([pack] prepare = \"compact\")")
    ap.add_argument("--out", default=None, help=f"output folder (default outputs/{name}[-quick|-smoke|-medium])")
    args = ap.parse_args()
    args.quick = args.quick or args.smoke
    args.medium = bool(getattr(args, "medium", False)) and not args.quick
    args.mode = "quick" if args.quick else ("medium" if args.medium else "full")
    tag = "" if args.mode == "full" else ("-smoke" if args.smoke else f"-{args.mode}")
    tag += "" if args.stiffness == "linear" else f"-{args.stiffness}"
    tag += "" if args.mechanism is None else f"-{args.mechanism[0]}"
    which = getattr(args, "controls", None)
    args.prepared = which in ("on", "prepared") or (which is None and args.mode != "quick" and controls)
    args.controls = (args.mode != "quick") if which is None else which == "on"
    args.seeds = args.seeds or ([1] if args.quick else [1, 2, 3])
    if args.workers is None and args.quick:
        args.workers = 1
    if args.workers is not None and args.workers < 1:
        ap.error(f"--workers {args.workers}: give 1 or more worker processes")
    args.out = Path(args.out or f"outputs/{name}{tag}")
    return args


def _seeds(text: str) -> list[int]:
    """``--seeds``: ``"3"`` -> [1, 2, 3]; ``"1,2,5"`` -> [1, 2, 5]; ``"5,"`` -> [5]."""
    try:
        if "," not in text:
            n = int(text)
            if n < 1:
                raise ValueError
            return list(range(1, n + 1))
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: give a count >= 1 (e.g. 3) or a list (e.g. 1,2,3)")
    if not seeds or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: give distinct seeds, e.g. 1,2,3")
    return seeds


MECHANISMS = {   # --mechanism NAME: (config keys, the key its =VALUE sets, default value or None = required)
    "eq9": ({"chemistry": {"contact_area": "eq9"}}, ("chemistry", "eq9_force_length_um"), 180.0),
    "top-force": ({"loading": {"load_by": "top-particles"}}, None, None),
    "fixed-dt": ({}, ("numerics", "chem_fixed_dt_s"), None),
}


def _mechanism(text: str):
    """``--mechanism``: ``"eq9"``, ``"eq9=100"``, ``"top-force"``, ``"fixed-dt=1e5"`` -> (tag, config keys)."""
    name, _, value = text.partition("=")
    if name not in MECHANISMS:
        raise argparse.ArgumentTypeError(f"--mechanism {text!r}: use one of {', '.join(MECHANISMS)}")
    keys, slot, default = MECHANISMS[name]
    if slot is None and value:
        raise argparse.ArgumentTypeError(f"--mechanism {name} takes no value: drop '={value}'")
    over = {sec: dict(kv) for sec, kv in keys.items()}
    if name == "eq9":
        # the step settings of a 3-D study: with the Eq. 9 area a fresh contact starts at a high sigma_a whatever
        # its overlap, as a 3-D one does; the 2-D settings took ~2 s a chemical step on 40 grains
        from chemcompact.config import NUMERICS_3D

        over["numerics"] = dict(NUMERICS_3D)
    if slot is not None:
        try:
            v = float(value) if value else default
        except ValueError:
            v = None
        if v is None or not v > 0:
            raise argparse.ArgumentTypeError(f"--mechanism {text!r}: give {name}=VALUE with a number > 0 "
                                             f"({slot[1]}), e.g. {name}={default or '1e5'}")
        over.setdefault(slot[0], {})[slot[1]] = v
        name = f"{name}{value}" if value else name
    return name, over


def run(args, variants: dict) -> dict:
    """Every variant over ``args.seeds``, in parallel (chemcompact.experiments.run_ensembles)."""
    from chemcompact.experiments import run_ensembles

    return run_ensembles(variants, args.out, args.seeds, n_workers=args.workers)


def base(args, **over) -> dict:
    """The common base study: 2-D Gaussian pack, 20 MPa, 300 °C, open system, no Stokes, and the
    stiffness of ``args.stiffness``."""
    from chemcompact.config import NUMERICS_3D
    from chemcompact.experiments import merge

    quick = args.quick
    n = 40 if quick else (150 if getattr(args, "medium", False) else 400)
    raw = {"pack": {"dim": 2, "distribution": "gaussian", "d_lo_um": 160.0, "d_hi_um": 320.0,
                    "n_grains": n, "porosity": 0.16 if not quick else 0.18, "seed": args.seeds[0]},
           "mechanics": {"stiffness": args.stiffness},
           "loading": {"stress_MPa": 20.0, "temperature_C": 300.0, "system": "open"},
           "stages": {"t_end_years": 1.0e4, "n_stages": 3 if quick else 8, "t_first_s": 1.0e6},
           "permeability": {"stokes": False},
           "output": {"vtk": not quick, "plots": False}}
    if getattr(args, "smoke", False):   # plumbing only: the coarser chemical step of a 3-D study
        raw["numerics"] = dict(NUMERICS_3D)
    if getattr(args, "mechanism", None) is not None:
        raw = merge(raw, args.mechanism[1])
    return merge(raw, over)


def no_overlap_porosity(args) -> float:
    """Porosity at which the control packs of figs. 9 and 11 are generated: above jamming, so generation
    needs no grain overlap (none booked as stress-free creep) and the load compacts them mechanically.
    Small packs jam looser (walls): the largest mean overlap / radius over seeds 1-3 of uniform 180, bimodal
    5:5 and Gaussian 160-200 ... 160-640 µm packs was 0.0194 at 0.22 and 0.0019 at 0.24 with 40 grains,
    0.0041 at 0.20 and 0 at 0.22 with 150 grains, 0 at 0.20 with 400 grains (seed 1)."""
    return 0.24 if args.mode == "quick" else 0.22 if args.mode == "medium" else 0.20


PREPARED = " prepared"   # label suffix of the variants whose start the model's own compaction prepares
PREPARE = {"pack": {"prepare": "compact"}}   # their config: generated at jamming, loaded, crept to [pack] porosity


def overlap_note(name: str, out: dict) -> None:
    """Print each variant's mean initial grain overlap / smaller radius booked as stress-free creep (0 for a pack
    generated above jamming or prepared by compaction) and its porosity at t = 0, means over the seeds: the
    confound the controls of figs. 9 and 11 remove. Variants prepared by compaction add the creep it took."""
    from chemcompact.config import SECONDS_PER_YEAR
    from chemcompact.experiments import mean
    from chemcompact.pack_stats import pack_columns

    cols = pack_columns(out, ("booked_overlap", "prepare", "prepare_time_s", "porosity_loaded"))
    phi0 = {k: mean(e.values(lambda o: o.col("porosity")[0])) for k, e in out.items()}

    def one(k):
        text = f"{k} {mean(cols['pack_booked_overlap'][k]):.4f}, phi0 {phi0[k]:.4f}"
        if mean(cols["pack_prepare"][k]) > 0:
            text += (f" (crept from {mean(cols['pack_porosity_loaded'][k]):.4f} in "
                     f"{mean(cols['pack_prepare_time_s'][k]) / SECONDS_PER_YEAR:.3g} years)")
        return text

    print(f"NOTE: {name}: mean initial grain overlap / smaller radius of the generated packs (booked as stress-free "
          "chemical overlap) and porosity after loading, means over seeds: " + "; ".join(one(k) for k in out))


def control_block(args, ens: dict, findings, *, verdicts: str, stem: str, title: str, note: str, covariates: str,
                  stats=("booked_overlap", "sigma_ratio_fw"), table: dict | None = None, plot: dict | None = None,
                  extra=None) -> list[str]:
    """One equal-start control of figs. 9 and 11: the figure's ``findings(verdicts, ens, judged, csv)`` (one Holm
    family, ``<stem>_verdicts.csv``), then ``extra(judged)`` (more families, their statuses), the table
    ``<stem>.csv`` (of ``table``, default ``ens``), the plot ``<stem>.png`` (of ``plot``, default ``ens``), the overlap note and the starting-state
    covariates of the loss at arrest (``stats``). Returns the verdict statuses."""
    from chemcompact.experiments import ensemble_plot, ensemble_table
    from chemcompact.pack_stats import start_covariates

    judged: dict = {}
    st = findings(verdicts, ens, judged, args.out / f"{stem}_verdicts.csv")
    if extra is not None:
        st += extra(judged)
    ensemble_table(table or ens, args.out / f"{stem}.csv", judged)
    ensemble_plot(plot or ens, args.out / f"{stem}.png", title=title)
    overlap_note(note, table or ens)
    start_covariates(f"{covariates} loss at arrest", ens, judged["loss_at_arrest"], stats=stats)
    return st


def prepared_block(args, name: str, stem: str, ens: dict, findings, porosity: float) -> list[str]:
    """The equal-start control whose packs the model's own compaction prepares (:func:`control_block`): every pack
    generated at jamming with nothing booked, loaded, and crept to the figure's ``porosity`` before t = 0; the
    covariates are the chemical overlap creep made and the starting contact stress."""
    return control_block(args, ens, findings, stem=f"{stem}_prepared",
                         verdicts=f"{name} equal starts prepared by compaction (jamming, crept to porosity {porosity:g})",
                         title=f"{name}: packs crept from jamming to porosity {porosity:g} before t = 0",
                         note=f"{name} prepared", covariates=f"{name} prepared",
                         stats=("chemical_overlap", "sigma_ratio_fw"))
