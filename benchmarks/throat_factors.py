"""Hydraulic size factors of the calibrated network (porescale.throats), from FEM Stokes solves.

Solves the canonical throats once with porescale.stokes (Taylor-Hood P2-P1, no near-contact
snapping) at two mesh resolutions, Richardson-extrapolates (order 2) and writes
``C = g_FEM / g_base`` (g_base = 1 / (2 R_base), the Reynolds / hydraulic-radius integral of
the same cell, porescale.throats) with every FEM setting to porescale/data/throat_factors.json.

* ``pair_2d``: two disks r1 = 1, r2 = rho at gap w on the free-slip walls of a channel |x| <= ell;
* ``wall_2d``: a disk r = 1 at gap w from no-slip walls (channel |x| <= ell);
* ``lattice_3d``: mirror cell of a triangular layer of equal spheres (centre distance d), |z| <= ell.

    .venv/bin/python benchmarks/throat_factors.py            # all (~15-30 min on 2 cores)
    .venv/bin/python benchmarks/throat_factors.py --only 2d  # the 2-D tables (~5 min)
    .venv/bin/python benchmarks/throat_factors.py --rebase   # C from the stored g_fem and the current
                                                             # base integrals (no FEM; after editing them)

Last line: JSON summary (points, C ranges, extrapolation corrections, wall time).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from porescale.throats import (
    TABLE_PATH,
    base_conductance_canonical,
    canonical_lattice_3d,
    canonical_pair_2d,
    canonical_wall_2d,
    fem_conductance,
    throat_radius_3d,
)

GRID = {
    "pair_2d": {"w": [0.01, 0.02, 0.05, 0.1, 0.2, 0.4, 0.7, 1.2], "rho": [1.0, 2.0, 3.0],
                "ell": [0.2, 0.35, 0.5, 0.7, 1.0, 1.5]},
    "wall_2d": {"w": [0.01, 0.02, 0.05, 0.1, 0.2, 0.4, 0.7, 1.2], "ell": [0.2, 0.35, 0.5, 0.7, 1.0, 1.5]},
    "lattice_3d": {"d": [1.8, 1.9, 2.05, 2.3, 2.7], "ell": [0.2, 0.4, 0.7, 1.0]},
}
RESOLUTIONS = {"2d": (4.0, 6.0), "3d": (2.5, 3.5)}
#: 3-D: the mesher refines grain-pair necks but not a small three-sphere throat; the resolution is scaled
#: by clip(X_REF / x, 1, F_MAX) (x = sqrt(A_v / pi) / r) so that small throats get as many elements across
X_REF, F_MAX = 0.25, 3.0


def resolutions(kind, a):
    """The two mesh resolutions of one canonical point."""
    if not kind.endswith("3d"):
        return RESOLUTIONS["2d"]
    f = float(np.clip(X_REF / throat_radius_3d(a), 1.0, F_MAX))
    return tuple(f * r for r in RESOLUTIONS["3d"])


def richardson(g1, g2, r1, r2, order=2.0):
    """Extrapolated value from resolutions r1 < r2 (error ~ h^order)."""
    f = (r2 / r1) ** order
    return g2 + (g2 - g1) / (f - 1.0)


def solve_point(kind, a, rho, ell):
    if kind == "pair_2d":
        snap, bc = canonical_pair_2d(a, rho, ell), "free-slip"
    elif kind == "wall_2d":
        snap, bc = canonical_wall_2d(a, ell), "no-slip"
    else:
        snap, bc = canonical_lattice_3d(a, ell), "free-slip"
    res = resolutions(kind, a)
    (g1, _), (g2, n2) = (fem_conductance(snap, r, bc) for r in res)
    g = richardson(g1, g2, *res)
    base = base_conductance_canonical(kind, a, rho, ell)
    return g, g1, g2, n2, base, res


def build(kind, verbose=True):
    spec = GRID[kind]
    first = "d" if kind == "lattice_3d" else "w"
    rhos = spec.get("rho", [1.0])
    shape = [len(spec[first])] + ([len(rhos)] if "rho" in spec else []) + [len(spec["ell"])]
    C = np.zeros(shape)
    corr = np.zeros(shape)
    G = np.zeros(shape)
    t0 = time.perf_counter()
    for i, a in enumerate(spec[first]):
        for j, rho in enumerate(rhos):
            for k, ell in enumerate(spec["ell"]):
                g, g1, g2, nu, base, res = solve_point(kind, a, rho, ell)
                idx = (i, j, k) if "rho" in spec else (i, k)
                C[idx] = g / base
                G[idx] = g
                corr[idx] = abs(g - g2) / g
                if verbose:
                    print(f"{kind} {first}={a:g} rho={rho:g} ell={ell:g}: g_fem={g:.5e} (res {res[0]:g}: {g1:.5e}, "
                          f"{res[1]:g}: {g2:.5e}, {nu} unknowns) g_base={base:.5e} C={g / base:.4f}", flush=True)
    out = {k: v for k, v in spec.items()}
    if kind == "lattice_3d":
        out["x"] = [throat_radius_3d(d) for d in spec["d"]]
    out["C"] = C.tolist()
    out["g_fem"] = G.tolist()
    out["richardson_correction"] = corr.tolist()
    out["fem"] = {"solver": "porescale.stokes.stokes_permeability", "elements": "Taylor-Hood P2-P1",
                  "resolutions": [list(resolutions(kind, a)) for a in spec[first]],
                  "resolution_rule": ("2-D: fixed" if kind.endswith("2d") else
                                      f"3-D: {list(RESOLUTIONS['3d'])} x clip({X_REF} / x, 1, {F_MAX})"), "extrapolation": "Richardson, order 2", "g_min": 0.0,
                  "side_bc": "no-slip" if kind == "wall_2d" else "free-slip", "io_bc": "normal-flow"}
    out["wall_s"] = time.perf_counter() - t0
    return out


def rebase(kind, tab):
    """Recompute C = g_fem / g_base of a stored table with the current base integrals (no FEM)."""
    first = "d" if kind == "lattice_3d" else "w"
    G = np.asarray(tab["g_fem"], float)
    C = np.zeros_like(G)
    rhos = tab.get("rho", [1.0])
    for i, a in enumerate(tab[first]):
        for j, rho in enumerate(rhos):
            for k, ell in enumerate(tab["ell"]):
                idx = (i, j, k) if "rho" in tab else (i, k)
                C[idx] = G[idx] / base_conductance_canonical(kind, a, rho, ell)
    tab["C"] = C.tolist()
    return tab


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("2d", "3d"), default=None)
    ap.add_argument("--out", default=str(TABLE_PATH))
    ap.add_argument("--rebase", action="store_true", help="recompute C from the stored g_fem (no FEM)")
    a = ap.parse_args(argv)
    path = Path(a.out)
    table = json.loads(path.read_text()) if path.exists() else {}
    kinds = [k for k in GRID if a.only is None or k.endswith(a.only)]
    for kind in kinds:
        table[kind] = rebase(kind, table[kind]) if a.rebase else build(kind)
        table["about"] = ("Hydraulic size factors C = g_FEM / g_base of canonical throats (porescale.throats); "
                          "made by benchmarks/throat_factors.py; see each table's 'fem' for the settings")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(table, indent=1))
    summary = {k: {"points": int(np.size(table[k]["C"])), "C_min": float(np.min(table[k]["C"])),
                   "C_max": float(np.max(table[k]["C"])),
                   "max_richardson_correction": float(np.max(table[k]["richardson_correction"])),
                   "wall_s": table[k]["wall_s"]} for k in kinds}
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
