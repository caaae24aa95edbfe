"""Preconditioners for the 3-D Stokes solve, on captured blocks.

Measures, for the saddle system ``[[diag(A_c), -B^T], [-B, 0]]`` that
``porescale.stokes.solvers.solve_blocks`` hands its iterative back end, how many iterations and how much
wall time (AMG setup included) a preconditioner needs under the solver's own stopping rule
(mass balance ``|1^T B u| / |f^T u| < FLUX_TOL``, ``Q_in = f^T u`` settled over 10 iterations,
relative residual < ``RES_TOL``), the process peak RSS, and ``Q_in`` (k is proportional to
it) against a tight solve.

``capture N RES DIR``: mesh the random pack of benchmarks/stokes.py (c)/(n) (``N`` spheres,
phi 0.45, seed 0; ``--phi``/``--seed`` for others) at resolution ``RES``, flow axis 0,
free-slip sides, and save the blocks (A0-A2, B, Mp: ``scipy.sparse.save_npz``; f: ``np.save``)
instead of solving. ``solve DIR --schur S --krylov K``: one solve of the saved blocks; ``S``
approximates the Schur complement ``S = B A^-1 B^T`` (see :func:`solve`), ``K`` is ``minres``
(block-diagonal), ``gmres`` / ``fgmres`` (block upper-triangular, restart ``--restart``),
``--schur code``: the solver of this checkout's porescale.stokes (``code:diagA``, ``code:poiseuille``: with
that Schur approximation, ``porescale.stokes.linalg.SCHURS``). Run one process at a time
(timings), with ``OMP_NUM_THREADS=OPENBLAS_NUM_THREADS=1``. The last line printed is one JSON object.

Results (2-core AMD EPYC, two other jobs running, load 2-3; wall s of the linear
solve incl. setup; dQ: Q_in against FLUX_TOL = RES_TOL = 1e-10; Lsum = Mp^-1 + (B D^-1 B^T)^-1,
D = diag A, one V-cycle; lap = (B D^-1 B^T)^-1 alone)::

    pack (unknowns)           preconditioner                       it    wall   peak MB  dQ
    100 sph, res 1.2 (148 k)  MINRES diag(AMG, Mp) (baseline)      224   8.3    216     +2e-7
                              MINRES diag(AMG, Lsum)               122   5.5    163     +6e-11
                              MINRES diag(AMG, Lsum), weight 0.3   116   5.1    162     -3e-10
                              MINRES diag(AMG, lap)                130   5.8    162     +1e-9
                              FGMRES(50) triangular, Mp            119   5.5    260     +4e-6
                              FGMRES(50) triangular, Lsum           43   2.4    265     +9e-8
                              GMRES(30) triangular, Lsum (code:diagA) 44   2.7    257     -2e-8
                              GMRES(30) triangular, LSC             41   2.8    198     +7e-6
    400 sph, res 1.0 (372 k)  MINRES diag(AMG, Mp) (baseline)      661  59.4    351     -7e-7
                              MINRES diag(AMG, Lsum)               325  37.8    300     +2e-8
                              MINRES diag(AMG, lap)                332  37.3    299     +1e-7
                              FGMRES(50) triangular, Mp            284  32.0    545     +5e-6
                              FGMRES(50) triangular, Lsum           71  10.3    587     +1e-6
                              GMRES(20) triangular, Lsum            80  10.7    359     -1e-5
                              GMRES(30) triangular, Lsum (code:diagA) 75  10.5    426     -6e-6
                              GMRES(50) triangular, Lsum            71   9.8    444     +1e-6
                              GMRES(30) triangular, lap             78  10.4    387     +1e-6
                              GMRES(30) triangular, LSC             75  12.1    387     +5e-6
    1000 sph, res 1.0 (1.01 M) MINRES diag(AMG, Mp) (baseline)      535 161.8    628     +1e-6
                              MINRES diag(AMG, Lsum)               163  62.7    674     -1e-10
                              GMRES(30) triangular, Lsum (code:diagA) 42  21.3    925     +5e-7
                              GMRES(50) triangular, Lsum            49  23.7   1031     -8e-7
    20 sph, phi 0.4, seed 3,  MINRES diag(AMG, Mp)                 258   3.8    118
    res 1.5 (53 k)            MINRES diag(AMG, Lsum)               196   3.3    122
                              GMRES(30) triangular, Lsum (code:diagA) 82   1.8    198
                              GMRES(30) triangular, Mp              69   1.5    132
Lanczos (CG on S with exact inner solves, 100 spheres): eig(Mp^-1 S) 1.2e-3..0.89 (condition
713), eig(Lsum^-1 S) 0.29..14 (49), exact (B D^-1 B^T)^-1 0.46..17 (38); one AMG V-cycle per
velocity block: eig 0.20..1 (condition 5). A two-level additive Mp^-1 + P (P^T L P)^-1 P^T on
the first SA level of L = B D^-1 B^T: condition 1,000-1,750 (worse than Mp alone).
Velocity AMG (``--schur code:poiseuille --velocity V``, resolution 1, seed 0; shared 2-core machine
at load 8-30, so wall times only compare within a row pair run at the same time):
100 / 300 / 1,000 spheres (0.12 / 0.32 / 1.01 M unknowns), GMRES iterations ``symmetric`` 35 / 77 / 40,
``evolution`` 27 / 35 / 36, ``evolution-finest`` 25 / 37 / 34; 1,000 spheres, ``symmetric`` and
``evolution-finest`` side by side: 288 s wall / 38.4 s CPU / 1,158 MB against 331 s / 41.6 s /
1,276 MB (load ~22); ``symmetric`` and ``evolution`` side by side: 102 s / 34.5 s / 1,178 MB against
172 s / 51.9 s / 1,374 MB (load ~11).
``evolution-finest`` with its finest strength shared by the three blocks (the default; ``capture``
saves the free DOFs it needs): 24 / 36 / 34 at 100 / 300 / 1,000 spheres, and 38 at 3,000 spheres
(2.75 M unknowns; ``symmetric`` 198-239 there): 127 s CPU, 512 s wall at load 6-10, peak 3,114 MB.
The 400-sphere pack holds a pressure node with a round-off B row (L_ii 1e-32 of the median):
without the 1e-6 mass shift the AMG of L breaks MINRES down after 4 iterations.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import resource
import sys
import time

import numpy as np
import scipy.sparse as sp

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class _Captured(Exception):
    pass


def capture(n_grains, resolution, out, phi=0.45, seed=0):
    import porescale.stokes as st
    from porescale.stokes import solvers
    from porescale.synthetic import random_pack
    print("porescale from", st.__file__, flush=True)
    snap = random_pack(n_grains, dim=3, phi=phi, seed=seed, polydispersity=0.3, max_overlap=0.1,
                       near_tangent=0.2, hydraulic_factor=1.0)

    def grab(Ab, Bf, Mp, f, free, **kw):
        os.makedirs(out, exist_ok=True)
        for c, a in enumerate(Ab):
            sp.save_npz(os.path.join(out, f"A{c}.npz"), a.tocsr())
        sp.save_npz(os.path.join(out, "B.npz"), Bf.tocsr())
        sp.save_npz(os.path.join(out, "Mp.npz"), Mp.tocsr())
        np.save(os.path.join(out, "f.npy"), f)
        for c, fr in enumerate(free):
            np.save(os.path.join(out, f"free{c}.npy"), fr)
        raise _Captured()

    solvers.BACKENDS["builtin"] = grab          # the iterative back end solve_blocks calls
    t0 = time.perf_counter()
    try:
        r = st.stokes_permeability(snap, 0, resolution=resolution, keep_fields=False)
        raise SystemExit(f"nothing captured: {r.solver or r.message}")
    except _Captured:
        pass
    print(f"captured {n_grains} spheres at resolution {resolution} in {time.perf_counter() - t0:.0f} s, "
          f"peak {peak_mb():.0f} MB -> {out}", flush=True)
    return dict(n_grains=n_grains, resolution=resolution, dir=out, t_s=round(time.perf_counter() - t0, 2),
                peak_mb=round(peak_mb()))


def load(d):
    Ab = [sp.load_npz(os.path.join(d, f"A{c}.npz")).tocsr() for c in range(3)]
    Bf = sp.load_npz(os.path.join(d, "B.npz")).tocsr()
    Mp = sp.load_npz(os.path.join(d, "Mp.npz")).tocsr()
    f = np.load(os.path.join(d, "f.npy"))
    return Ab, Bf, Mp, f


def load_free(d):
    """The free scalar-P2 DOFs of each velocity block (captures that saved them), else None."""
    paths = [os.path.join(d, f"free{c}.npy") for c in range(3)]
    return [np.load(p) for p in paths] if all(os.path.exists(p) for p in paths) else None


FLUX_TOL, RES_TOL = 1e-5, 1e-6        # as porescale.stokes.linalg


class _Stop(Exception):
    def __init__(self, x):
        super().__init__()
        self.x = x


def _amg(a):
    import pyamg
    return pyamg.smoothed_aggregation_solver(a, symmetry="hermitian", max_coarse=1000)


def _vcycles(ml, k):
    """k V-cycles of ``ml`` from a zero guess (a fixed symmetric linear operator)."""
    if k == 1:
        return ml.aspreconditioner(cycle="V").matvec
    return lambda b: ml.solve(b, x0=np.zeros_like(b), tol=1e-300, maxiter=k, cycle="V")


def solve(d, schur="mass", krylov="minres", alpha=1.0, beta=1.0, cycles=1, restart=50, maxiter=3000,
          shift=1e-6, velocity=None):
    """One solve of the saved blocks in ``d``; returns a dict of measurements.

    schur: the pressure block, an approximation of S^-1 (S = B A^-1 B^T):
      mass   alpha Mp^-1 (lumped)
      sum    alpha Mp^-1 + beta L^-1, L = B D^-1 B^T (D = diag A), L^-1 by ``cycles`` V-cycles
      lap    beta L^-1
      lsc    scaled BFBt, L^-1 (B D^-1 A D^-1 B^T) L^-1
      lscm   alpha Mp^-1 + beta * lsc
    krylov: minres (block diagonal), gmres or fgmres (block upper triangular, restart ``restart``:
    porescale.stokes.linalg.gmres_flux, the solver's own GMRES and stopping rule).
    """
    from scipy.sparse.linalg import LinearOperator, minres

    from porescale.stokes import (
        linalg as st,  # this checkout's solver: its operator, GMRES, stopping rule
    )
    Ab, Bf, Mp, f = load(d)
    if schur.split(":")[0] == "code":         # the solver itself
        t0, c0 = time.perf_counter(), time.process_time()
        with st.blas_threads(1):
            x, name = st.solve_gmres(Ab, Bf, Mp, f, schur=schur.partition(":")[2] or None, velocity=velocity,
                                     free=load_free(d))
        t_all, cpu = time.perf_counter() - t0, time.process_time() - c0
        nuf = sum(a.shape[0] for a in Ab)
        w = np.asarray(Bf.sum(axis=0)).ravel()
        q = float(f @ x[:nuf])
        return dict(schur=schur, velocity=velocity or st.VELOCITY_AMG, krylov="code", solver=name, iterations=int(name.split("(")[-1].split()[0]),
                    Q=q, mismatch=float(abs(w @ x[:nuf]) / abs(q)), t_solve=round(t_all, 2), cpu_s=round(cpu, 2),
                    load=round(os.getloadavg()[0], 1),
                    n_unknowns=len(x), peak_mb=round(peak_mb()), file=st.__file__)
    t0 = time.perf_counter()
    kmv, amv, BT, off = st.block_saddle(Ab, Bf)
    nuf, npp = int(off[-1]), Bf.shape[0]
    n = nuf + npp

    vel = [_amg(a).aspreconditioner(cycle="V") for a in Ab]

    def ainv(r):
        y = np.empty_like(r)
        for c, M_ in enumerate(vel):
            y[off[c]:off[c + 1]] = M_ @ r[off[c]:off[c + 1]]
        return y

    mpd = 1.0 / np.asarray(Mp.sum(axis=1)).ravel()
    t_vel = time.perf_counter() - t0
    if schur == "mass":
        sinv = lambda r: alpha * mpd * r
    else:
        dinv = 1.0 / np.concatenate([a.diagonal() for a in Ab])
        L = st.pressure_laplacian(Ab, Bf, 1.0 / mpd, shift)
        lml = _amg(L)
        linv = _vcycles(lml, cycles)
        if schur == "sum":
            sinv = lambda r: alpha * mpd * r + beta * linv(r)
        elif schur == "lap":
            sinv = lambda r: beta * linv(r)
        elif schur in ("lsc", "lscm"):
            def lsc(r):
                y = linv(r)
                y = Bf @ (dinv * amv(dinv * (BT @ y)))
                return linv(y)
            if schur == "lsc":
                sinv = lambda r: beta * lsc(r)
            else:
                sinv = lambda r: alpha * mpd * r + beta * lsc(r)
        else:
            raise ValueError(schur)
    t_setup = time.perf_counter() - t0
    rhs = np.concatenate([f, np.zeros(npp)])
    w = np.asarray(Bf.sum(axis=0)).ravel()
    bn = np.linalg.norm(rhs)
    hist = []

    def flux_ok(q, mis):
        return (len(hist) > 10 and abs(q) > 0 and abs(mis) <= FLUX_TOL * abs(q)
                and abs(q - hist[-11]) <= FLUX_TOL * abs(q))

    if krylov == "minres":
        def prec(x):
            y = np.empty_like(x)
            y[:nuf] = ainv(x[:nuf])
            y[nuf:] = sinv(x[nuf:])
            return y

        def cb(xk):
            u = xk[:nuf]
            q = float(f @ u)
            hist.append(q)
            if flux_ok(q, w @ u) and np.linalg.norm(kmv(xk) - rhs) <= RES_TOL * bn:
                raise _Stop(xk.copy())
        K = LinearOperator((n, n), kmv, dtype=float)
        M = LinearOperator((n, n), prec, dtype=float)
        try:
            x, info = minres(K, rhs, M=M, rtol=1e-14, maxiter=maxiter, callback=cb)
            print(f"MINRES ended without the stopping rule: info {info}", flush=True)
        except _Stop as stop:
            x = stop.x
        iterations = len(hist)
    else:
        def prec(r):                      # [[A, -B^T], [0, -S]]^-1
            y = np.empty_like(r)
            p = -sinv(r[nuf:])
            y[nuf:] = p
            y[:nuf] = ainv(r[:nuf] + BT @ p)
            return y
        G = np.zeros((2, n))
        G[0, :nuf], G[1, :nuf] = f, w
        st.RES_TOL = RES_TOL                  # --res-tol reaches the solver's true-residual test
        out = st.gmres_flux(kmv, prec, rhs, G, FLUX_TOL, maxiter, m=restart, flexible=krylov == "fgmres")
        if out is None:
            raise SystemExit(f"GMRES ended without the stopping rule in {maxiter} iterations")
        x, iterations = out
    t_all = time.perf_counter() - t0
    res = np.linalg.norm(kmv(x) - rhs) / bn
    q = float(f @ x[:nuf])
    return dict(schur=schur, krylov=krylov, alpha=alpha, beta=beta, cycles=cycles, restart=restart,
                iterations=iterations, Q=q, mismatch=float(abs(w @ x[:nuf]) / abs(q)), residual=float(res),
                t_setup=round(t_setup, 2), t_vel_setup=round(t_vel, 2), t_solve=round(t_all, 2),
                n_unknowns=n, peak_mb=round(peak_mb()))


def main(argv=None):
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("n", type=int)
    c.add_argument("resolution", type=float)
    c.add_argument("out")
    c.add_argument("--phi", type=float, default=0.45)
    c.add_argument("--seed", type=int, default=0)
    s = sub.add_parser("solve")
    s.add_argument("dir")
    s.add_argument("--schur", default="mass")
    s.add_argument("--krylov", default="minres")
    s.add_argument("--alpha", type=float, default=1.0)
    s.add_argument("--beta", type=float, default=1.0)
    s.add_argument("--cycles", type=int, default=1)
    s.add_argument("--restart", type=int, default=50)
    s.add_argument("--maxiter", type=int, default=3000)
    s.add_argument("--flux-tol", type=float, default=FLUX_TOL)
    s.add_argument("--res-tol", type=float, default=RES_TOL)
    s.add_argument("--velocity", default=None,
                   help="with --schur code:...: the velocity AMG's strength (porescale.stokes.linalg.VELOCITY_AMGS)")
    a = ap.parse_args(argv)
    if a.cmd == "capture":
        out = capture(a.n, a.resolution, a.out, a.phi, a.seed)
    else:
        globals().update(FLUX_TOL=a.flux_tol, RES_TOL=a.res_tol)
        out = solve(a.dir, a.schur, a.krylov, a.alpha, a.beta, a.cycles, a.restart, a.maxiter, velocity=a.velocity)
        out["dir"] = a.dir
    print(json.dumps({"benchmark": "precond_experiment", a.cmd: out}), flush=True)   # last line: one JSON object


if __name__ == "__main__":
    main()
