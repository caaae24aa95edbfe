"""What the mass-consistent growth changes. Runs one study (the demo config, or the small
Fig. 16-like study: Gaussian 160-350 µm, 39 MPa, 300 °C) with growth_mode "sphere" (the older
whole-sphere growth, kept as an option) and "union" (the default), permeability off, and prints final porosity, volumetric
strain, the share of the precipitated solid the porosity misses, and the reprecipitated share of
the dissolved mass. Last line: one JSON object.

    python benchmarks/growth_mode.py --study fig16 --n 150
    python benchmarks/growth_mode.py --study demo
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from chemcompact.config import validate
from chemcompact.experiments import merge
from chemcompact.pipeline import run_study


def study(name: str, n: int | None) -> dict:
    if name == "demo":
        raw = tomllib.loads((ROOT / "workflows" / "configs" / "demo.toml").read_text())
    else:   # workflows/fig16_anisotropy.py on the figure base (workflows/_figure.py)
        raw = {"pack": {"dim": 2, "distribution": "gaussian", "d_lo_um": 160.0, "d_hi_um": 350.0, "n_grains": 150,
                        "porosity": 0.16, "seed": 1},
               "loading": {"stress_MPa": 39.0, "temperature_C": 300.0, "system": "open"},
               "stages": {"t_end_years": 1.0e4, "n_stages": 3, "t_first_s": 1.0e6}}
    over = {"permeability": {"stokes": False, "network": False}, "output": {"vtk": False, "plots": False}}
    if n:
        over["pack"] = {"n_grains": n}
    return merge(raw, over)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--study", choices=("demo", "fig16"), default="fig16")
    ap.add_argument("--n", type=int, default=None, help="grains (default: the study's)")
    ap.add_argument("--modes", default="sphere,union")
    a = ap.parse_args()
    out = {"study": a.study}
    with tempfile.TemporaryDirectory() as tmp:
        for mode in a.modes.split(","):
            raw = merge(study(a.study, a.n), {"numerics": {"growth_mode": mode}})
            t0 = time.perf_counter()
            paths = run_study(validate(raw, f"{a.study}/{mode}"), Path(tmp) / mode, log=lambda *_: None)
            s = json.loads(paths.compaction_done.read_text())
            row = {"porosity_initial": s["porosity_initial"], "porosity_final": s["porosity_final"],
                   "strain_vol": s["strain_vol"], "stop_reason": s["stop_reason"], "n_chem_steps": s["n_chem_steps"],
                   "time_years": s["time"] / 3.15576e7,
                   "solid_missing": s["precipitated_solid_rel_error"],   # |rho dV_seen - precipitated| / precipitated
                   "precipitated_over_dissolved": s["mass_precipitated"] / s["mass_dissolved"],
                   "wall_s": time.perf_counter() - t0}
            print(f"{a.study} {mode}: porosity {row['porosity_initial']:.4f} -> {row['porosity_final']:.4f}, "
                  f"strain_vol {row['strain_vol']:.4f}, precipitated solid missing from the porosity "
                  f"{100 * row['solid_missing']:.2f} %, reprecipitated {100 * row['precipitated_over_dissolved']:.2f} % "
                  f"of the dissolved mass, {row['stop_reason']} after {row['n_chem_steps']} steps "
                  f"({row['time_years']:.3g} years), {row['wall_s']:.0f} s wall")
            out[mode] = row
    print(json.dumps(out))


if __name__ == "__main__":
    main()
