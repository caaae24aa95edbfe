"""Judge the recorded figure tables of docs/results/ by the verdict rule of chemcompact.verdicts.

The CSVs hold every seed's value of every judged quantity (``<q>_per_seed``), so the findings of the
figure scripts are judged again here from the tables alone, with the scripts' pairs and senses (paired by
seed where the variants ran the same seeds; fig18's 2-D and 3-D packs unpaired; Fig. 14's k_avg claim by
the sign test over every run), one Holm family per table. Two findings take a printed number besides the
tables: Fig. 7 its two-grain value (deterministic, in fig07.txt), Fig. 18's 3-D anisotropy its three seeds'
contrasts, which follow from the mean, min and max in fig18[-medium].txt (to their 4 digits). Fig. 9's pair
at fixed width / fixed mean (a Holm family of its own, as in the script) is judged on the recorded claims:
with the packer's overlap the tables hold the losses at arrest (160-320 and 160-640 in fig09.csv, 320-480 in
fig09_controls.csv) but not the times at the pair's reference loss, so that family has 2 claims, not the
script's 4 (a claim unresolved over 2 stays unresolved over 4). Run from the repository root:
``.venv/bin/python docs/results/rejudge.py > docs/results/verdicts.txt`` (seconds, no DEM).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from chemcompact.verdicts import FigureVerdicts, SeedValues

HERE = Path(__file__).resolve().parent


def table(name: str) -> dict:
    """variant -> {quantity: SeedValues}, from ``name``.csv."""
    import csv

    with open(HERE / f"{name}.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    out = {}
    for r in rows:
        seeds = [int(s) for s in str(r["seeds"]).split(";")]
        q = {}
        for k, v in r.items():
            if k.endswith("_per_seed") and v not in ("", None):
                vals = [float(x) for x in str(v).split(";")]
                q[k[: -len("_per_seed")]] = SeedValues(vals, seeds) if len(vals) == len(seeds) else np.array(vals)
        out[r["variant"]] = q
    return out


def at_times(t: dict, prefix: str) -> list[str]:
    first = next(iter(t.values()))
    return sorted((k for k in first if k.startswith(prefix + "_at_")),
                  key=lambda k: float(k[len(prefix) + 4:-2]))


def values(t: dict, q: str, labels=None) -> dict:
    return {k: t[k][q] for k in (labels or t) if q in t[k]}


def first_vs_rest(labels):
    return [(labels[0], o) for o in labels[1:]]


def more(labels):
    """The next variant > the previous one."""
    return [(b, a) for a, b in zip(labels, labels[1:])]


def chain(labels):
    return list(zip(labels, labels[1:]))


def gradation(fv, name, t, labels):
    pairs = first_vs_rest(labels)
    fv.judge(f"{name} finest compacts furthest", "at arrest", values(t, "loss_at_arrest", labels), pairs)
    fv.judge(f"{name} finest compacts fastest", "time to lose ref", values(t, "time_to_lose_ref_s", labels), pairs, "<")
    for q in at_times(t, "porosity_loss"):
        fv.judge(f"{name} finest has lost the most porosity", q.split("_at_")[1], values(t, q, labels), pairs)


def fines(fv, name, t, labels):
    m = more(labels)
    fv.judge(f"{name} more fines -> greater porosity loss", "at arrest", values(t, "loss_at_arrest", labels), m)
    for q in at_times(t, "porosity_loss"):
        fv.judge(f"{name} more fines -> greater porosity loss", q.split("_at_")[1], values(t, q, labels), m)
    fv.judge(f"{name} more fines -> greater permeability loss", "at arrest",
             values(t, "k_avg_initial_over_final", labels), m)
    fv.judge(f"{name} more fines -> faster porosity loss", "time to lose ref", values(t, "time_to_lose_ref_s", labels),
             m, "<")


def pair(name: str, t: dict, ctrl: dict) -> None:
    """Fig. 9's pair (160-320 > 320-480: smaller mean at fixed width; 320-480 > 160-640: narrower at fixed mean),
    with the packer's overlap (losses at arrest) and without it (losses and times), one Holm family each."""
    claims = [("smaller mean size at fixed width 160 um", ("160-320", "320-480")),
              ("narrower at fixed mean size 400 um", ("320-480", "160-640"))]
    fv = FigureVerdicts(f"{name}_pair")
    loss = {"160-320": t["160-320"]["loss_at_arrest"], "160-640": t["160-640"]["loss_at_arrest"],
            "320-480": ctrl["320-480"]["pair_loss_at_arrest"]}
    for what, pr in claims:
        fv.judge(f"Fig. 9 pair {what} compacts further", "at arrest", loss, [pr])
    print(f"## {name}_pair (at arrest; the times at the pair's reference are not in the tables)")
    fv.finish()
    fv = FigureVerdicts(f"{name}_pair_no_overlap")
    sub = {k: ctrl[k + " above-jamming"] for k in ("160-320", "320-480", "160-640")}
    for what, pr in claims:
        fv.judge(f"Fig. 9 pair, no initial overlap, {what} compacts further", "at arrest",
                 values(sub, "pair_above-jamming_loss_at_arrest"), [pr])
        fv.judge(f"Fig. 9 pair, no initial overlap, {what} compacts faster", "time to lose ref",
                 values(sub, "pair_above-jamming_time_to_lose_ref_s"), [pr], "<")
    print(f"## {name}_pair_no_overlap")
    fv.finish()


def three_seeds(text: str, label: str) -> np.ndarray:
    """The three seeds' values of ``label`` from a printed ``label mean [min, max] ...`` (3 seeds: the third is
    3 mean - min - max)."""
    m = re.search(re.escape(label) + r" ([-0-9.e+]+) \[([-0-9.e+]+), ([-0-9.e+]+)\]", text)
    mu, lo, hi = (float(x) for x in m.groups())
    return np.array([lo, 3 * mu - lo - hi, hi])


def main() -> None:
    t = table("fig07")["gaussian"]
    two_grain = float(re.search(r"two-grain ([0-9.e+-]+) \|", (HERE / "fig07.txt").read_text()).group(1))
    fv = FigureVerdicts("fig07")
    fv.judge("Fig. 7 heterogeneous DEM loses porosity faster early on", "after 10 days",
             {"DEM Gaussian": t["loss_over_phi_pre_10d"], "two-grain": two_grain}, [("DEM Gaussian", "two-grain")])
    print("## fig07")
    fv.finish()
    for name in ("fig09", "fig09-medium"):
        t = table(name)
        fv = FigureVerdicts(name)
        gradation(fv, "Fig. 9", t, list(t))
        print(f"## {name}")
        fv.finish()
    for name in ("fig09_controls", "fig09-medium_controls"):
        t = table(name)
        fv = FigureVerdicts(name)
        gradation(fv, "Fig. 9 control", t, [k for k in t if k.endswith("above-jamming") and not k.startswith("320-")])
        print(f"## {name}")
        fv.finish()
    for name, ctrl in (("fig09", "fig09_controls"), ("fig09-medium", "fig09-medium_controls")):
        pair(name, table(name), table(ctrl))
    for name in ("fig11", "fig11-medium", "fig11_controls", "fig11-medium_controls"):
        t = table(name)
        fv = FigureVerdicts(name)
        fines(fv, "Fig. 11", t, list(t))
        print(f"## {name}")
        fv.finish()
    t = table("fig12")
    fv = FigureVerdicts("fig12")
    fv.judge("Fig. 12 finer grains -> higher strain rate at equal strain", "strain ref",
             values(t, "rate_at_ev_ref_per_s"), chain(list(t)))
    print("## fig12")
    fv.finish()
    t = table("fig13")
    fv = FigureVerdicts("fig13")
    pairs = chain(list(t))
    fv.judge("Fig. 13 hotter -> lower final porosity", "at the end", values(t, "porosity_final"), pairs)
    for q in at_times(t, "porosity"):
        fv.judge("Fig. 13 hotter -> lower porosity", q.split("_at_")[1], values(t, q), pairs)
    fv.judge("Fig. 13 hotter -> faster", "time to lose ref", values(t, "time_to_lose_ref_s"), pairs)
    print("## fig13")
    fv.finish()
    t = table("fig14")
    fv = FigureVerdicts("fig14")
    m = more(list(t))
    fv.judge("Fig. 14 higher load -> more chemical strain", "at the end", values(t, "strain_axial_final"), m)
    for q in at_times(t, "strain_axial"):
        fv.judge("Fig. 14 higher load -> more chemical strain", q.split("_at_")[1], values(t, q), m)
    every = np.concatenate([np.asarray(v, float) for v in values(t, "k_avg_largest_stage_rise").values()])
    fv.judge("Fig. 14 average permeability falls as strain grows", "every stage, every run of every load",
             {"largest rise": every, "no rise": 0.0}, [("largest rise", "no rise")], "<", test="sign")
    print("## fig14")
    fv.finish()
    t = table("fig16")["39MPa"]
    fv = FigureVerdicts("fig16")
    for q in ("eq28_contrast_par_perp", "stokes_contrast_par_perp", "eq28_contrast_par_avg"):
        fv.judge(f"Fig. 16 {q}", "last percolating stage", {q: t[q], "zero": 0.0}, [(q, "zero")])
    print("## fig16")
    fv.finish()
    for name in ("fig18", "fig18-medium", "fig18-quick"):
        t = table(name)
        fv = FigureVerdicts(name, paired=False)
        fv.judge("Fig. 18 3-D loses porosity faster", "time to lose ref", values(t, "time_to_lose_ref_s"),
                 [("3-D", "2-D")], "<")
        fv.judge("Fig. 18 3-D loses porosity faster on phi/phi0", "time to lose ref of phi0",
                 values(t, "time_to_lose_ref_of_phi0_s"), [("3-D", "2-D")], "<")
        print(f"## {name}")
        fv.finish()
    for name in ("fig18", "fig18-medium"):
        text = (HERE / f"{name}.txt").read_text()
        c = {f"(k_z-k_{a})/(k_z+k_{a})": three_seeds(text, f"(k_z-k_{a})/(k_z+k_{a})") for a in "xy"}
        fv = FigureVerdicts(f"{name} anisotropy")
        fv.judge("Fig. 16 in 3-D: k_z (parallel to loading) > k_x, k_y (calibrated network)",
                 "last percolating stage", {**c, "zero": 0.0}, [(k, "zero") for k in c])
        print(f"## {name} anisotropy (the three seeds from the mean, min and max of {name}.txt)")
        fv.finish()


if __name__ == "__main__":
    main()
