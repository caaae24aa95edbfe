"""Paper Fig. 12: uniform 120, 150, 180 µm at 30 MPa, 20 °C.

Finding checked, on the seed ensemble (chemcompact.experiments): at equal volumetric strain (half the
smallest final strain of any run), the finer the grain the higher the strain rate.

"Uniform" d µm is a sieve fraction, as in Fig. 11: radii flat on d/2 (1 +- 0.15) (``[pack] size_dispersion =
UNIFORM_DISPERSION``), because equal disks crystallise at these porosities (bond-orientational order psi6 of the
packs in docs/figures.md, Fig. 12). The pack of one seed is the same for every d up to scale, so the sizes are
compared on the same structure.
"""

import numpy as np
from _figure import base, parse, run

from chemcompact.experiments import (
    chain,
    ensemble_plot,
    ensemble_table,
    exit_code,
    judge,
    merge,
)
from chemcompact.references import apparent_law_lines

UNIFORM_DISPERSION = 0.15    # [pack] size_dispersion of every "uniform" pack (Fig. 11's, module docstring)


def rate_at(o, ev_ref: float) -> float:
    ev, rate = o.col("strain_vol"), o.col("strain_rate_vol_per_s")
    ok = np.isfinite(ev) & np.isfinite(rate)
    order = np.argsort(ev[ok], kind="stable")
    return float(np.interp(ev_ref, ev[ok][order], rate[ok][order]))


def main() -> int:
    args = parse(__doc__, "fig12")
    sizes = (120.0, 180.0) if args.quick else (120.0, 150.0, 180.0)
    variants = {f"uniform-{int(d)}": merge(base(args), {
        "pack": {"distribution": "uniform", "d_um": d, "size_dispersion": UNIFORM_DISPERSION},
        "loading": {"stress_MPa": 30.0, "temperature_C": 20.0},
        "stages": {"t_end_years": 1.0e7, "t_first_s": 1.0e8}}) for d in sizes}
    out = run(args, variants)
    # compare rates at a common volumetric strain: half the smallest final strain of any run
    ev_ref = 0.5 * min(np.nanmax(o.col("strain_vol")) for e in out.values() for o in e.runs.values())
    rates = {k: e.values(lambda o: rate_at(o, ev_ref)) for k, e in out.items()}
    ensemble_table(out, args.out / "fig12.csv", {"rate_at_ev_ref_per_s": rates})
    ensemble_plot(out, args.out / "fig12_rate.png", x="strain_vol", y="strain_rate_vol_per_s", logx=False, logy=True,
                  ylabel="volumetric strain rate [1/s]", title="Fig. 12: strain rate vs volumetric strain")
    d = [1e-6 * float(k.split("-")[1]) for k, v in rates.items() for _ in v]
    print("\n".join(apparent_law_lines("grain_size", d, [x for v in rates.values() for x in v],
                                        f"at volumetric strain {ev_ref:.4f}, {args.mode} mode")))
    st = [judge("Fig. 12 finer grains -> higher strain rate at equal strain", f"strain {ev_ref:.4f}", rates,
                chain(out), quantity="rate [1/s]", csv=args.out / "fig12_verdicts.csv")]
    return exit_code(st)


if __name__ == "__main__":  # spawned Dask workers import this module again
    raise SystemExit(main())
