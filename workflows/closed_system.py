"""Open against closed pore fluid at 20 °C and 300 °C (paper abstract and Fig. 2:
compaction is halted by the growth of the contact area or by the saturation of the pore fluid).

Variants per temperature: the open system (flushed at 1e-5 1/s toward C_eq^h), the closed system,
and the closed system with coated grains (surface_roughness 1e-6: the pore walls take up almost no
silica, so the fluid saturates). 2-D Gaussian 160-320 µm pack at 20 MPa (the figure base study).

Findings checked:
* the closed system with coated grains stops with stop_reason "saturated", above σ_c, at both
  temperatures;
* at 300 °C the open system reprecipitates almost all it dissolves (precipitated / dissolved ≥ 0.98),
  so it follows the closed system; at 20 °C it exports most of it instead.

Every variant runs over ``--seeds`` (1 in ``--quick``). Writes closed_system.csv (one row per
variant: means, spreads and per-seed values) and closed_system.png (porosity and volumetric strain
vs time, first seed). Reprecipitation fills pore space, so the closed system can end at a lower
porosity with less strain than the open one (20 °C).
"""

import numpy as np
from _figure import base, parse, run

from chemcompact.config import SECONDS_PER_YEAR
from chemcompact.experiments import ensemble_table, exit_code, merge, verdict
from chemcompact_core import atomic_path, write_text

args = parse(__doc__, "closed_system")
args.out.mkdir(parents=True, exist_ok=True)
coated = args.out / "coated_grains.toml"
write_text(coated, "# pore walls that take up almost no silica (coated grains): precipitation suppressed\n"
                   "surface_roughness = 1e-6\n")
T_END_YEARS = {20.0: 1.0e7, 300.0: 1.0e4}
variants = {}
for T, years in T_END_YEARS.items():
    for name, system, chem in (("open", "open", "quartz"), ("closed", "closed", "quartz"),
                               ("closed_coated", "closed", str(coated))):
        variants[f"T{int(T)}C_{name}"] = merge(base(args), {"loading": {"temperature_C": T, "system": system},
                                                           "chemistry": {"parameters": chem},
                                                           "stages": {"t_end_years": years}})
ensembles = run(args, variants)


def _frac(o, key):
    d = o.summary.get("mass_dissolved", 0.0)
    return float(o.summary.get(key, float("nan"))) / d if d else float("nan")


QUANTITIES = {"precipitated_over_dissolved": lambda o: _frac(o, "mass_precipitated"),
              "exported_over_dissolved": lambda o: _frac(o, "mass_exported"),
              "strain_vol": lambda o: float(o.summary.get("strain_vol", float("nan"))),
              "sigma_a_max_over_sigma_c": lambda o: float(o.summary.get("sigma_a_max_ratio", float("nan")))}
judged = {q: {k: e.values(f) for k, e in ensembles.items()} for q, f in QUANTITIES.items()}
ensemble_table(ensembles, args.out / "closed_system.csv", judged=judged)
out = {k: next(iter(e.runs.values())) for k, e in ensembles.items()}   # first seed, for the plot
extra = {k: {q: float(v[0]) for q, v in ((q, judged[q][k]) for q in QUANTITIES)} for k in out}

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex="col", sharey="row")
for col, T in enumerate(T_END_YEARS):
    for k, o in out.items():
        if not k.startswith(f"T{int(T)}C_"):
            continue
        t = o.col("time_s") / SECONDS_PER_YEAR
        m = t > 0
        lab = f"{k.split('_', 1)[1]} ({o.summary.get('stop_reason', '?')}, prec/diss {extra[k]['precipitated_over_dissolved']:.3f})"
        axes[0, col].plot(t[m], o.col("porosity")[m], label=lab)
        axes[1, col].plot(t[m], 100 * o.col("strain_vol")[m], label=lab)
    axes[0, col].set(xscale="log", title=f"{T:g} °C, 20 MPa")
    axes[1, col].set(xscale="log", xlabel="time [years]")
    axes[0, col].legend(fontsize=7)
axes[0, 0].set_ylabel("porosity")
axes[1, 0].set_ylabel("chemical volumetric strain [%]")
fig.suptitle("Open vs closed pore fluid (coated: surface_roughness 1e-6)")
with atomic_path(args.out / "closed_system.png") as tmp:
    fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
plt.close(fig)

statuses = []
for T in T_END_YEARS:
    label = f"T{int(T)}C_closed_coated"
    e = ensembles[label]
    reasons = [o.summary.get("stop_reason") for o in e.runs.values()]
    ratio = judged["sigma_a_max_over_sigma_c"][label]
    statuses.append(verdict(f"closed, coated grains, {T:g} °C: halted by saturation",
                            all(r == "saturated" for r in reasons) and bool(np.all(ratio > 1.0)),
                            f"stop_reason {', '.join(map(str, reasons))} over {len(reasons)} seed(s), sigma_a/sigma_c up to "
                            f"{np.nanmin(ratio):.2f}-{np.nanmax(ratio):.2f}, porosity loss "
                            f"{np.nanmean(e.values(lambda o: o.porosity_loss)):.4f}"))
hot, cold = judged["precipitated_over_dissolved"]["T300C_open"], judged["precipitated_over_dissolved"]["T20C_open"]
statuses.append(verdict("open at 300 °C reprecipitates what dissolves (behaves as closed)",
                        bool(np.all(hot >= 0.98)) and float(np.max(cold)) < float(np.min(hot)),
                        f"precipitated/dissolved {np.min(hot):.4f}-{np.max(hot):.4f} at 300 °C, {np.min(cold):.4f}-"
                        f"{np.max(cold):.4f} at 20 °C over {hot.size} seed(s)"))
raise SystemExit(exit_code(statuses))
