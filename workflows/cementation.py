"""Cementation (paper section 3.1, Eq. 15-18): does the solid that reprecipitates at the
contacts during pressure solution give the compacted pack strength?

Per seed, one 2-D pack (the figure base: Gaussian 160-320 µm, 20 MPa, 300 °C, open system) is loaded
mechanically and then compacted chemically twice, without and with cementation
(``[mechanics] cementation``: the deposit apportioned to the contacts, Eq. 15-16, becomes each
contact's cement; a stress-free parallel bond, Eq. 18, of the neck's cross-section is installed when
the run ends; dem/cementation.py). The unconfined compressive strength (dem/strength.py: free
sides, platen at a slow strain rate) is measured on the loaded pack before compaction and on both
compacted packs. Before compaction nothing has precipitated, so there is no cement and no bond: the
"with cementation" value before compaction is the same pack as "without" (measured once).

Findings checked on the seed ensemble (chemcompact.verdicts.judge: PASS where the 95 % interval of the
difference lies on the claimed side):
* a cemented compacted pack is stronger than the uncemented one (UCS > 0 against ≈ 0), judged on
  the UCS and on log10 UCS (the claim is about a ratio: the cemented strength varies by a factor of
  a few between seeds, which on the linear scale can exceed the difference to ≈ 0);
* cementation does not change the compaction itself (final porosity equal; the bonds are installed
  after the run) -- a deterministic check per seed.

Writes cementation.csv (one row per seed), cementation.json and cementation.png (UCS before/after,
with and without bonds, mean ± spread over the seeds, and the stress-strain curves of the first seed).
"""

import copy
import json
import time

import numpy as np
from _figure import base, parse

from chemcompact.adapters import (
    compaction_settings,
    material_from_config,
    stage_times,
    study_params,
)
from chemcompact.config import SECONDS_PER_YEAR, validate
from chemcompact.experiments import exit_code, judge, mean, merge, spread, verdict
from chemcompact_core import atomic_path, write_text
from dem import compact, pack_from_config, unconfined_compression

args = parse(__doc__, "cementation")
args.out.mkdir(parents=True, exist_ok=True)
MAX_STRAIN = 0.01


def config(seed: int, cemented: bool):
    raw = merge(base(args), {"pack": {"seed": seed}, "mechanics": {"cementation": cemented}})
    return validate(raw, f"cementation seed {seed}")


def loaded(cfg):
    """The pack, mechanically loaded to the study stress (t = 0 of the chemical run)."""
    pack = pack_from_config(cfg["pack"], max_overlap=cfg["pack"]["max_overlap"])
    sim = pack.to_simulation(material_from_config(cfg, pack), overlaps=cfg["pack"]["initial_overlap"],
                             contact_state=("cementation",))
    sim.set_loading(cfg["loading"]["mode"], cfg["loading"]["stress"])
    sim.relax(tol=cfg["mechanics"]["relax_tol"], on_fail="raise")
    sim.set_strain_reference()
    return sim


def ucs(sim) -> dict:
    u = unconfined_compression(sim, max_strain=MAX_STRAIN)
    return {"peak_MPa": u.peak_stress / 1e6, "strain_at_peak": u.strain_at_peak, "bonds_initial": u.n_bonds_initial,
            "bonds_start": u.n_bonds_start, "bonds_end": u.n_bonds_end, "inertial_number": u.inertial_number,
            "residual_MPa": u.residual_stress / 1e6, "curve": (u.strain.tolist(), (u.stress / 1e6).tolist())}


rows, curves = [], {}
for seed in args.seeds:
    t0 = time.perf_counter()
    cfg_c = config(seed, True)
    sim0 = loaded(cfg_c)         # the cement material (bond constants) has no effect without bonds
    before = ucs(sim0)
    out = {}
    for name, cemented in (("without", False), ("with", True)):
        cfg = config(seed, cemented)
        res = compact(copy.deepcopy(sim0), compaction_settings(cfg, stage_times(cfg)), params=study_params(cfg))
        out[name] = (res, ucs(res.sim))
    rn, un = out["without"]
    rc, uc = out["with"]
    row = {"seed": seed, "ucs_before_MPa": before["peak_MPa"], "ucs_after_without_MPa": un["peak_MPa"],
           "ucs_after_with_MPa": uc["peak_MPa"], "strain_at_peak_before": before["strain_at_peak"],
           "strain_at_peak_after_without": un["strain_at_peak"], "strain_at_peak_after_with": uc["strain_at_peak"],
           "bonds_installed": rc.n_bonds, "bonds_at_loading_start": uc["bonds_start"], "bonds_at_end": uc["bonds_end"],
           "inertial_number_with": uc["inertial_number"], "residual_stress_with_MPa": uc["residual_MPa"],
           "cement_volume_m3": rc.cement_volume, "cement_deposit_m3": rc.cement_deposit_volume,
           "precipitated_volume_m3": rc.mass_precipitated / study_params(cfg_c).rho_g,
           "porosity_initial": rc.porosity_initial, "porosity_final_without": rn.porosity_final,
           "porosity_final_with": rc.porosity_final, "stop_reason": rc.stop_reason,
           "t_end_years": rc.time / SECONDS_PER_YEAR, "n_chem_steps": rc.n_chem_steps,
           "budget_rel_error": rc.budget_rel_error, "wall_s": time.perf_counter() - t0}
    rows.append(row)
    curves[seed] = {"before": before["curve"], "after, without": un["curve"], "after, with bonds": uc["curve"]}
    print(f"seed {seed}: UCS before {row['ucs_before_MPa']:.4g} MPa, after without {row['ucs_after_without_MPa']:.4g} MPa, "
          f"after with bonds {row['ucs_after_with_MPa']:.4g} MPa ({rc.n_bonds} bonds, {uc['bonds_start']} intact at the "
          f"start of loading); porosity {rc.porosity_initial:.4f} -> {rc.porosity_final:.4f} ({rc.stop_reason}); "
          f"{row['wall_s']:.0f} s", flush=True)

cols = list(rows[0])
text = ",".join(cols) + "\n" + "".join(",".join(str(r[c]) for c in cols) + "\n" for r in rows)
write_text(args.out / "cementation.csv", text)
col = lambda k: np.array([r[k] for r in rows], float)
summary = {k: {"mean": mean(col(k)), "spread": spread(col(k)), "min": float(col(k).min()), "max": float(col(k).max())}
           for k in cols if k not in ("seed", "stop_reason")}
summary["mode"], summary["seeds"] = args.mode, list(args.seeds)
write_text(args.out / "cementation.json", json.dumps(summary, indent=1))

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
bars = (("before\n(no cement yet)", "ucs_before_MPa", "0.6"), ("after,\nwithout bonds", "ucs_after_without_MPa", "C0"),
        ("after,\nwith bonds", "ucs_after_with_MPa", "C3"))
for k, (lab, key, colr) in enumerate(bars):
    v = col(key)
    a1.bar(k, mean(v), color=colr, alpha=0.7)
    a1.errorbar(k, mean(v), yerr=[[mean(v) - v.min()], [v.max() - mean(v)]], color="k", capsize=5)
    a1.plot(np.full(v.size, k) + np.linspace(-0.15, 0.15, v.size), v, "k.", ms=5)
a1.set(xticks=range(len(bars)), xticklabels=[b[0] for b in bars], ylabel="unconfined compressive strength [MPa]",
       title=f"UCS, mean and min-max over {len(rows)} seed{'s' if len(rows) > 1 else ''} ({args.mode})")
first = args.seeds[0]
for lab, (e, s) in curves[first].items():
    a2.plot(100 * np.array(e), s, label=lab)
a2.set(xlabel="axial strain [%]", ylabel="axial stress [MPa]", title=f"stress-strain, seed {first}")
a2.legend(fontsize=8)
fig.suptitle("Cementation (Eq. 18): 2-D pack, 20 MPa, 300 °C, compacted chemically")
with atomic_path(args.out / "cementation.png") as tmp:
    fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
plt.close(fig)

statuses = [judge("cemented compacted pack is stronger than the uncemented one", "after compaction",
                  {"with bonds": col("ucs_after_with_MPa"), "without": col("ucs_after_without_MPa")},
                  [("with bonds", "without")], quantity="UCS [MPa]"),
            judge("cemented compacted pack is stronger than the uncemented one, by orders of magnitude",
                  "after compaction", {"with bonds": np.log10(col("ucs_after_with_MPa")),
                                       "without": np.log10(np.maximum(col("ucs_after_without_MPa"), 1e-9))},
                  [("with bonds", "without")], quantity="log10 UCS [MPa]"),
            verdict("cementation leaves the compaction unchanged (bonds installed after the run)",
                    bool(np.all(col("porosity_final_with") == col("porosity_final_without"))),
                    f"final porosity with - without: max |difference| "
                    f"{np.abs(col('porosity_final_with') - col('porosity_final_without')).max():.3g}")]
raise SystemExit(exit_code(statuses))
