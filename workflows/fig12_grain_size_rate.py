"""Paper Fig. 12: uniform 120, 150, 180 µm at 30 MPa, 20 °C.

Finding checked: at equal volumetric strain, the finer the grain the higher the strain rate.
"""

import numpy as np
from _figure import base, parse

from chemcompact.experiments import compare_plot, merge, run_variants, summary_table, verdict

args = parse(__doc__, "fig12")
sizes = (120.0, 180.0) if args.quick else (120.0, 150.0, 180.0)
variants = {f"uniform-{int(d)}": merge(base(args), {
    "pack": {"distribution": "uniform", "d_um": d},
    "loading": {"stress_MPa": 30.0, "temperature_C": 20.0},
    "stages": {"t_end_years": 1.0e7, "t_first_s": 1.0e8}}) for d in sizes}
out = run_variants(variants, args.out)
summary_table(out, args.out / "fig12.csv")
compare_plot(out, args.out / "fig12_rate.png", x="strain_vol", y="strain_rate_vol_per_s", logx=False, logy=True,
             ylabel="volumetric strain rate [1/s]", title="Fig. 12: strain rate vs volumetric strain")
labels = list(out)
# compare rates at a common volumetric strain: half the smallest final strain
ev_ref = 0.5 * min(np.nanmax(out[k].col("strain_vol")) for k in labels)
rates = []
for k in labels:
    ev, rate = out[k].col("strain_vol"), out[k].col("strain_rate_vol_per_s")
    ok_ = np.isfinite(ev) & np.isfinite(rate)
    rates.append(float(np.interp(ev_ref, ev[ok_], rate[ok_])))
ok = verdict("Fig. 12 finer grains -> higher strain rate at equal strain",
             all(a > b for a, b in zip(rates, rates[1:])), f"rate at strain {ev_ref:.4f}: {dict(zip(labels, rates))}")
raise SystemExit(0 if ok else 1)
