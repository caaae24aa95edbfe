"""Hydraulic size factors of the calibrated network (porescale.throats), from FEM Stokes solves.

Solves the canonical throats once with porescale.stokes (Taylor-Hood P2-P1, no near-contact
snapping) at two mesh resolutions, Richardson-extrapolates (order 2) and writes
``C = g_FEM / g_base`` (g_base = 1 / (2 R_base), the Reynolds / hydraulic-radius integral of
the same cell, porescale.throats) with every FEM setting to porescale/data/throat_factors.json.

* ``pair_2d``: two disks r1 = 1, r2 = rho at gap w on the free-slip walls of a channel |x| <= ell;
* ``wall_2d``: a disk r = 1 at gap w from no-slip walls (channel |x| <= ell);
* ``lattice_3d``: mirror cell of a triangular layer of equal spheres (centre distance d), |z| <= ell;
* ``isosceles_3d``: mirror cell of a centred rectangular layer of equal spheres whose throats are
  isosceles triangles (base gap beta, leg gaps lam), |z| <= ell; negative gaps are overlapping
  (compacted) grains, down to the overlaps of compacted stages (beta -0.45: two grains overlapping by
  almost half a radius, one far; lam -0.3: two such legs). Cells too flat to hold one throat (height
  < r) and cells whose throat is closed or nearly so (open x = sqrt(A_v / pi) / r < X_OPEN_MIN, by
  sampling the section) are not solved and take the value of the nearest solved base gap.

    .venv/bin/python benchmarks/throat_factors.py            # all (~15-30 min on 2 cores)
    .venv/bin/python benchmarks/throat_factors.py --only 2d  # the 2-D tables (~5 min)
    .venv/bin/python benchmarks/throat_factors.py --rebase   # C from the stored g_fem and the current
                                                             # base integrals (no FEM; after editing them)
    .venv/bin/python benchmarks/throat_factors.py --only isosceles_3d --extend   # solve only the grid
                        # points the stored table lacks (kept points unchanged; resumable: written after each)

Last line: JSON summary (points, C ranges, extrapolation corrections, wall time).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from functools import cache
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from porescale.throats import (
    TABLE_PATH,
    base_conductance_canonical,
    canonical_isosceles_3d,
    canonical_lattice_3d,
    canonical_pair_2d,
    canonical_wall_2d,
    fem_conductance,
    isosceles_triangle,
    isosceles_valid,
    throat_radius_3d,
    triangle_section,
)

GRID = {
    "pair_2d": {"w": [0.01, 0.02, 0.05, 0.1, 0.2, 0.4, 0.7, 1.2], "rho": [1.0, 2.0, 3.0],
                "ell": [0.2, 0.35, 0.5, 0.7, 1.0, 1.5]},
    "wall_2d": {"w": [0.01, 0.02, 0.05, 0.1, 0.2, 0.4, 0.7, 1.2], "ell": [0.2, 0.35, 0.5, 0.7, 1.0, 1.5]},
    "lattice_3d": {"d": [1.8, 1.9, 2.05, 2.3, 2.7], "ell": [0.2, 0.4, 0.7, 1.0]},
    "isosceles_3d": {"beta": [-0.45, -0.25, -0.12, -0.05, 0.02, 0.1, 0.25, 0.5, 0.9, 1.5],
                     "lam": [-0.3, -0.15, -0.05, 0.02, 0.1, 0.25, 0.5, 0.9, 1.5], "ell": [0.2, 0.4, 0.7, 1.0]},
}
RESOLUTIONS = {"2d": (4.0, 6.0), "3d": (2.5, 3.5)}
#: 3-D: the mesher refines grain-pair necks but not a small three-sphere throat; the resolution is scaled
#: by clip(X_REF / x, 1, F_MAX) (x = sqrt(A_v / pi) / r) so that small throats get as many elements across
X_REF, F_MAX = 0.25, 3.0
#: isosceles cells whose throat is closed or nearly so (x below this) are not solved: at x = 0.04 the
#: resolution rule's cap F_MAX leaves the throat under-resolved, and such throats carry little flow
X_OPEN_MIN = 0.04


#: the grid coordinates of each table, in order (the last is the conduit half-length ell)
AXES = {"pair_2d": ("w", "rho", "ell"), "wall_2d": ("w", "ell"), "lattice_3d": ("d", "ell"),
        "isosceles_3d": ("beta", "lam", "ell")}


def throat_x(kind, a, b=None):
    """Equivalent throat radius sqrt(A_v / pi) / r of a 3-D canonical point."""
    if kind == "lattice_3d":
        return throat_radius_3d(a)
    from porescale.throats import triangle_shape
    side, ang = triangle_shape(isosceles_triangle(a, b))
    return float(np.sqrt(triangle_section(side, ang, np.ones((1, 3)))[0][0] / np.pi))


@cache
def open_x(beta, lam, n=400):
    """Exact open throat radius sqrt(A_v / pi) / r of the isosceles cell (its section sampled on an n x n
    grid of the triangle): 0 where the three disks close it (``throat_x`` counts overlaps pairwise only)."""
    from porescale.throats import isosceles_triangle
    P = isosceles_triangle(beta, lam)[0][:, :2]
    u, v = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n)
    m = u + v < 1.0
    X = P[0] + u[m, None] * (P[1] - P[0]) + v[m, None] * (P[2] - P[0])
    d = np.min(np.linalg.norm(X[:, None, :] - P[None], axis=2), axis=1)
    e1, e2 = P[1] - P[0], P[2] - P[0]
    area = 0.5 * abs(e1[0] * e2[1] - e1[1] * e2[0])
    return float(np.sqrt(np.mean(d > 1.0) * area / np.pi))


def solvable(kind, a, b):
    """Whether a grid point of ``kind`` is solved (isosceles: a cell that holds one open throat)."""
    if kind != "isosceles_3d":
        return True
    return isosceles_valid(a, b) and open_x(a, b) >= X_OPEN_MIN


def priority(beta, lam, ell):
    """Solve order of isosceles points (ascending): first the shapes that carry the flow of compacted stages --
    one overlapping pair and two open edges (beta < 0, lam 0.02-0.5), two overlapping legs and an open base
    (lam < 0, beta 0.1-0.5) -- then their neighbours, then the rest; within each, the half-lengths of most
    throats (0.4, 0.2) before 0.7 and 1.0 (measured on a 60-grain window of a compacted stage at phi 0.18:
    edge gaps from -0.5 r, half-lengths 0.15-0.57 r)."""
    if (beta < 0 and 0.0 < lam <= 0.5) or (lam < 0 and 0.0 < beta <= 0.5):
        tier = 0
    elif (beta < 0 and lam <= 0.9) or (lam < 0 and beta <= 0.9):
        tier = 1
    else:
        tier = 2
    rank = {0.4: 0, 0.2: 1, 0.7: 2}.get(ell, 3)
    return (rank >= 2, tier, rank, -open_x(beta, lam))


def resolutions(kind, a, b=None):
    """The two mesh resolutions of one canonical point."""
    if not kind.endswith("3d"):
        return RESOLUTIONS["2d"]
    f = float(np.clip(X_REF / throat_x(kind, a, b), 1.0, F_MAX))
    return tuple(f * r for r in RESOLUTIONS["3d"])


def richardson(g1, g2, r1, r2, order=2.0):
    """Extrapolated value from resolutions r1 < r2 (error ~ h^order)."""
    f = (r2 / r1) ** order
    return g2 + (g2 - g1) / (f - 1.0)


def _cell(kind, a, b, ell):
    if kind == "pair_2d":
        return canonical_pair_2d(a, b, ell), "free-slip"
    if kind == "wall_2d":
        return canonical_wall_2d(a, ell), "no-slip"
    if kind == "lattice_3d":
        return canonical_lattice_3d(a, ell), "free-slip"
    return canonical_isosceles_3d(a, b, ell), "free-slip"


def solve_point(kind, a, b, ell):
    """FEM conductance of one canonical point (Richardson-extrapolated) and its base conductance."""
    snap, bc = _cell(kind, a, b, ell)
    res = resolutions(kind, a, b)
    (g1, _), (g2, n2) = (fem_conductance(snap, r, bc) for r in res)
    g = richardson(g1, g2, *res)
    base = base_conductance_canonical(kind, a, 1.0 if b is None else b, ell)
    return g, g1, g2, n2, base, res


def _points(kind, spec):
    """(index, a, b, ell) of every grid point; b is None for two-coordinate tables."""
    ax = AXES[kind]
    bs = spec[ax[1]] if len(ax) == 3 else [None]
    for i, a in enumerate(spec[ax[0]]):
        for j, b in enumerate(bs):
            for k, ell in enumerate(spec["ell"]):
                yield ((i, j, k) if len(ax) == 3 else (i, k)), a, b, ell


def _fill_unsolved(C, G, solved):
    """Isosceles points not solved take the value of the same cell at the nearest solved half-length, or,
    for cells not solved at all, of the nearest solved base gap (same lam, ell)."""
    done = solved.copy()
    for i in range(C.shape[0]):
        for j in range(C.shape[1]):
            ok = np.flatnonzero(solved[i, j])
            for k in (np.flatnonzero(~solved[i, j]) if len(ok) else []):
                C[i, j, k], G[i, j, k], done[i, j, k] = C[i, j, ok[np.argmin(np.abs(ok - k))]], np.nan, True
    solved = done
    for j in range(C.shape[1]):
        for k in range(C.shape[2]):
            ok = np.flatnonzero(solved[:, j, k])
            if not len(ok):
                continue
            for i in np.flatnonzero(~solved[:, j, k]):
                n = ok[np.argmin(np.abs(ok - i))]
                C[i, j, k], G[i, j, k] = C[n, j, k], np.nan


def _kept_points(kind, tab):
    """{(a, b, ell): (C, g_fem, correction)} of the solved points of a stored table ``tab``."""
    if not tab:
        return {}
    solved = np.asarray(tab.get("solved", np.ones(np.shape(tab["C"]), bool)), bool)
    C, G, corr = (np.asarray(tab[k], float) for k in ("C", "g_fem", "richardson_correction"))
    return {(a, b, ell): (C[idx], G[idx], corr[idx]) for idx, a, b, ell in _points(kind, tab)
            if solved[idx] and G[idx] > 0}


def _stored(kind, spec, C, G, corr, solved, wall_s):
    """The stored form of one table: grid, C (unsolved points filled), g_fem, corrections, FEM settings."""
    C = C.copy()
    if not solved.all():
        _fill_unsolved(C, G, solved)
    out = {k: v for k, v in spec.items()}
    if kind.endswith("3d"):
        out["x"] = ([throat_x(kind, d) for d in spec["d"]] if kind == "lattice_3d" else
                    [[throat_x(kind, a, b) if solvable(kind, a, b) else None for b in spec["lam"]]
                     for a in spec["beta"]])
    if not solved.all():
        out["solved"] = solved.tolist()
    out["C"] = C.tolist()
    out["g_fem"] = np.where(solved & np.isfinite(G), G, -1.0).tolist()    # -1: not solved (filled from a neighbour)
    out["richardson_correction"] = np.where(solved, corr, 0.0).tolist()
    out["fem"] = {"solver": "porescale.stokes.stokes_permeability", "elements": "Taylor-Hood P2-P1",
                  "resolutions": [list(resolutions(kind, a, b)) for _, a, b, _ in _points(kind, spec)
                                  if solvable(kind, a, b)][::len(spec["ell"])],
                  "resolution_rule": ("2-D: fixed" if kind.endswith("2d") else
                                      f"3-D: {list(RESOLUTIONS['3d'])} x clip({X_REF} / x, 1, {F_MAX})"),
                  "extrapolation": "Richardson, order 2", "g_min": 0.0,
                  "side_bc": "no-slip" if kind == "wall_2d" else "free-slip", "io_bc": "normal-flow"}
    if kind == "isosceles_3d":
        out["fem"]["open_x_min"] = X_OPEN_MIN
    out["wall_s"] = wall_s
    return out


def build(kind, verbose=True, keep=None, write=None):
    """Solve the grid of ``kind``. ``keep``: a stored table whose solved points at grid coordinates are kept as
    they are (no FEM); ``write``: called with the stored table after every solved point (a killed run resumes
    from it with ``keep``). Isosceles points are solved in the order of :func:`priority`."""
    spec = GRID[kind]
    ax = AXES[kind]
    shape = [len(spec[a]) for a in ax]
    C, corr, G = np.zeros(shape), np.zeros(shape), np.full(shape, np.nan)
    solved = np.zeros(shape, bool)
    kept = _kept_points(kind, keep)
    wall0 = float(keep.get("wall_s", 0.0)) if keep else 0.0
    todo = []
    for idx, a, b, ell in _points(kind, spec):
        if (a, b, ell) in kept:
            C[idx], G[idx], corr[idx] = kept[(a, b, ell)]
            solved[idx] = True
        elif solvable(kind, a, b):
            todo.append((idx, a, b, ell))
    if kind == "isosceles_3d":
        todo.sort(key=lambda p: priority(p[1], p[2], p[3]))
    t0 = time.perf_counter()
    for idx, a, b, ell in todo:
        try:
            g, g1, g2, nu, base, res = solve_point(kind, a, b, ell)
        except Exception as e:    # an OCC boolean that fails on this cell (gmsh raises a bare Exception):
            if kind != "isosceles_3d":    # filled from a neighbour
                raise
            print(f"{kind} {a:g} {b:g} {ell:g}: not solved ({e})", flush=True)
            continue
        C[idx], G[idx], corr[idx], solved[idx] = g / base, g, abs(g - g2) / g, True
        if verbose:
            coords = f"{ax[0]}={a:g}" + ("" if b is None else f" {ax[1]}={b:g}") + f" ell={ell:g}"
            print(f"{kind} {coords}: g_fem={g:.5e} (res {res[0]:g}: {g1:.5e}, {res[1]:g}: {g2:.5e}, {nu} unknowns) "
                  f"g_base={base:.5e} C={g / base:.4f}", flush=True)
        if write is not None:
            write(_stored(kind, spec, C, G, corr, solved, wall0 + time.perf_counter() - t0))
    return _stored(kind, spec, C, G, corr, solved, wall0 + time.perf_counter() - t0)


def rebase(kind, tab):
    """Recompute C = g_fem / g_base of a stored table with the current base integrals (no FEM)."""
    G = np.asarray(tab["g_fem"], float)
    C = np.asarray(tab["C"], float).copy()
    solved = np.asarray(tab.get("solved", np.ones(G.shape, bool)), bool)
    for idx, a, b, ell in _points(kind, tab):
        if solved[idx]:
            C[idx] = G[idx] / base_conductance_canonical(kind, a, 1.0 if b is None else b, ell)
    if not solved.all():
        _fill_unsolved(C, np.where(solved, G, np.nan), solved)
    tab["C"] = C.tolist()
    return tab


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=None, help="2d, 3d or one table name (e.g. isosceles_3d)")
    ap.add_argument("--out", default=str(TABLE_PATH))
    ap.add_argument("--rebase", action="store_true", help="recompute C from the stored g_fem (no FEM)")
    ap.add_argument("--extend", action="store_true",
                    help="keep the stored points, solve only the grid points the table lacks (written after each)")
    a = ap.parse_args(argv)
    path = Path(a.out)
    table = json.loads(path.read_text()) if path.exists() else {}
    kinds = [k for k in GRID if a.only is None or k.endswith(a.only) or k == a.only]

    def write(kind, tab):
        table[kind] = tab
        table["about"] = ("Hydraulic size factors C = g_FEM / g_base of canonical throats (porescale.throats); "
                          "made by benchmarks/throat_factors.py; see each table's 'fem' for the settings")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(table, indent=1))
        tmp.replace(path)

    for kind in kinds:
        if a.rebase:
            write(kind, rebase(kind, table[kind]))
        else:
            write(kind, build(kind, keep=table.get(kind) if a.extend else None,
                              write=(lambda t, kind=kind: write(kind, t)) if a.extend else None))
    summary = {k: {"points": int(np.size(table[k]["C"])), "C_min": float(np.min(table[k]["C"])),
                   "C_max": float(np.max(table[k]["C"])),
                   "max_richardson_correction": float(np.max(table[k]["richardson_correction"])),
                   "wall_s": table[k]["wall_s"]} for k in kinds}
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
