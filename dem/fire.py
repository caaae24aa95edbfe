"""FIRE relaxation (Bitzek et al. 2006, as LAMMPS ``min_style fire``) of the DEM, inside the kernels.

FIRE is a dynamic path: velocity-Verlet steps of the same contact rows (tangential springs and
Coulomb slip advance with the displacement of each step), with two changes to the dynamics:

* mixing: with the power P = F·v + T·ω (all particle dofs) positive, v ← (1 − a) v + a |v| F̂
  and ω ← (1 − a) ω + a |ω| T̂ (norms over all particles); after more than N_MIN = 5 positive
  steps in a row the step grows, dt ← min(1.1 dt, dt_max), and a ← 0.99 a;
* stop: with P ≤ 0 every particle stops (v = ω = 0), dt ← max(0.5 dt, dt_min), a ← a_start = 0.1.

The power and the norms are sums over the fixed chunks of the per-particle pass, added in chunk
order, so results do not depend on the number of threads. The servoed walls keep their velocity
law (:func:`dem.walls.servo`), evaluated with the step they move by. The convergence criterion of
:meth:`dem.simulation.Simulation.relax` (unbalanced-force ratio, servo stress error) is evaluated
in the kernel every ``check`` steps, so the loop stops at the step it converges. The state of the
scheme (dt, a, positive-step count) is part of the engine state (:mod:`dem.state_io`). FIRE steps
are a pseudo-time: ``sim.time`` counts them as steps of the simulation's dt, ``sim.nsteps`` counts them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .contact.kernel import accumulate_row, contact_rows, wall_sums
from .contact.layout import P_THICKNESS
from .integrate import drift_row, kick_row
from .stepping import wall_drift
from .walls import servo, wall_area

__all__ = ["A_START", "FIRE_DAMPING", "FIRE_DT_MAX", "FIRE_DT_MIN", "N_MIN", "FireSteps", "advance_fire", "fire_state", "unbalanced_stress"]

N_MIN = 5            # positive-power steps before dt grows
F_INC = 1.1          # dt growth factor
F_DEC = 0.5          # dt cut on P <= 0
A_START = 0.1        # mixing parameter after a stop
F_ALPHA = 0.99       # mixing decay per growth step
FIRE_DT_MAX = 2.0    # dt_max / dt of the simulation (its dt is dt_safety 0.2 of sqrt(m/k); Verlet is stable to ~0.5)
FIRE_DT_MIN = 0.5    # dt_min / dt of the simulation
FIRE_DAMPING = 0.0   # local damping α during FIRE steps (0: plain FIRE, the mixing is the only dissipation)
_NRED = 6            # reduction columns: P, |v|², |F|², |ω|², |T|², Σ|F_p|


def fire_state(dt: float) -> np.ndarray:
    """A fresh FIRE state: [dt, a, positive-step count]."""
    return np.array([float(dt), A_START, 0.0])


@njit(cache=True, inline="always")
def _chunk_a(c, nc, v, w, f, t, r, m, inertia, delta, fvec, cvec, offs, entries, wdelta, wfvec, wcvec, woffs,
             gravity, fext, alpha, hdt, red):
    """Gather the forces of particles of chunk c, closing half kick, the chunk's power and norms."""
    n = v.shape[0]
    lo = c * n // nc
    hi = (c + 1) * n // nc
    pw = vv = ff = ww = tt = fnet = 0.0
    for p in range(lo, hi):
        accumulate_row(p, r, delta, fvec, cvec, offs, entries, wdelta, wfvec, wcvec, woffs, f, t, gravity, m, fext)
        kick_row(p, v, w, f, t, m, inertia, alpha, hdt)
        f2 = 0.0
        for a in range(v.shape[1]):
            pw += f[p, a] * v[p, a]
            vv += v[p, a] * v[p, a]
            f2 += f[p, a] * f[p, a]
        ff += f2
        fnet += math.sqrt(f2)
        for a in range(w.shape[1]):
            pw += t[p, a] * w[p, a]
            ww += w[p, a] * w[p, a]
            tt += t[p, a] * t[p, a]
    red[c, 0] = pw
    red[c, 1] = vv
    red[c, 2] = ff
    red[c, 3] = ww
    red[c, 4] = tt
    red[c, 5] = fnet


@njit(cache=True, inline="always")
def _chunk_b(c, nc, x, v, w, f, t, m, inertia, xref, chunk_max, alpha, hdt, dt, mode, cv, sv, sw):
    """Mixing (mode 1) or stop (mode 2) of chunk c, opening half kick and drift; max squared
    displacement since the neighbour build into chunk_max[c]."""
    n, dim = x.shape
    lo = c * n // nc
    hi = (c + 1) * n // nc
    mx = 0.0
    for p in range(lo, hi):
        if mode == 1:
            for a in range(dim):
                v[p, a] = cv * v[p, a] + sv * f[p, a]
            for a in range(w.shape[1]):
                w[p, a] = cv * w[p, a] + sw * t[p, a]
        elif mode == 2:
            for a in range(dim):
                v[p, a] = 0.0
            for a in range(w.shape[1]):
                w[p, a] = 0.0
        kick_row(p, v, w, f, t, m, inertia, alpha, hdt)
        mx = max(mx, drift_row(p, x, v, xref, dt))
    chunk_max[c] = mx


@njit(parallel=True, cache=True)
def _pass_a(v, w, f, t, r, m, inertia, delta, fvec, cvec, offs, entries, wdelta, wfvec, wcvec, woffs,
            gravity, fext, alpha, hdt, red, serial):
    nc = red.shape[0]
    if serial:
        for c in range(nc):
            _chunk_a(c, nc, v, w, f, t, r, m, inertia, delta, fvec, cvec, offs, entries, wdelta, wfvec, wcvec,
                     woffs, gravity, fext, alpha, hdt, red)
    else:
        for c in prange(nc):
            _chunk_a(c, nc, v, w, f, t, r, m, inertia, delta, fvec, cvec, offs, entries, wdelta, wfvec, wcvec,
                     woffs, gravity, fext, alpha, hdt, red)


@njit(parallel=True, cache=True)
def _pass_b(x, v, w, f, t, m, inertia, xref, chunk_max, alpha, hdt, dt, mode, cv, sv, sw, serial):
    nc = chunk_max.size
    if serial:
        for c in range(nc):
            _chunk_b(c, nc, x, v, w, f, t, m, inertia, xref, chunk_max, alpha, hdt, dt, mode, cv, sv, sw)
    else:
        for c in prange(nc):
            _chunk_b(c, nc, x, v, w, f, t, m, inertia, xref, chunk_max, alpha, hdt, dt, mode, cv, sv, sw)
    mx = 0.0
    for c in range(nc):
        mx = max(mx, chunk_max[c])
    return mx


@njit(parallel=True, cache=True)
def _contact_force_sums(delta, bond, fvec, wdelta, wfn, red, serial):
    """Σ |contact force| and count over active pair rows (overlap or intact bond) and wall rows with
    overlap, nonzero forces only (the denominator of the unbalanced ratio), in fixed chunks."""
    nc = red.shape[0]
    mp = delta.size
    tot = mp + wdelta.size
    if serial:
        for c in range(nc):
            _force_chunk(c, nc, mp, tot, delta, bond, fvec, wdelta, wfn, red)
    else:
        for c in prange(nc):
            _force_chunk(c, nc, mp, tot, delta, bond, fvec, wdelta, wfn, red)
    s = 0.0
    cnt = 0.0
    for c in range(nc):
        s += red[c, 0]
        cnt += red[c, 1]
    return s, cnt


@njit(cache=True, inline="always")
def _force_chunk(c, nc, mp, tot, delta, bond, fvec, wdelta, wfn, red):
    lo = c * tot // nc
    hi = (c + 1) * tot // nc
    s = 0.0
    cnt = 0.0
    for k in range(lo, hi):
        if k < mp:
            if delta[k] > 0.0 or bond[k] == 1:
                q = 0.0
                for a in range(fvec.shape[1]):
                    q += fvec[k, a] * fvec[k, a]
                if q > 0.0:
                    s += math.sqrt(q)
                    cnt += 1.0
        else:
            kw = k - mp
            if wdelta[kw] > 0.0 and wfn[kw] > 0.0:
                s += wfn[kw]
                cnt += 1.0
    red[c, 0] = s
    red[c, 1] = cnt


@njit(cache=True)
def unbalanced_stress(n, fnet, delta, bond, fvec, wdelta, wfn, wkind, waxis, wpos, wforce, target,
                      lo_idx, hi_idx, cyl, dim, thick, red, serial):
    """(unbalanced ratio, servo stress error) of the current forces: mean |net force| (fnet is
    Σ_p |F_p|) over mean |contact force|, and max |σ − σ_t|/σ_t over servoed walls
    (:meth:`dem.relax.Relaxation.unbalanced_ratio`, :meth:`~dem.relax.Relaxation.stress_error`)."""
    s, cnt = _contact_force_sums(delta, bond, fvec, wdelta, wfn, red, serial)
    net = fnet / n
    if cnt == 0.0:
        ratio = 0.0 if net == 0.0 else np.inf
    else:
        ratio = net / (s / cnt)
    err = 0.0
    for wi in range(wkind.size):
        if target[wi] > 0.0:
            area = wall_area(wi, wkind, waxis, wpos, lo_idx, hi_idx, cyl, dim, thick)
            err = max(err, abs(wforce[wi] / area - target[wi]) / target[wi])
    return ratio, err


@njit(cache=True)
def advance_fire(nsteps, resume, check, tol, stol, dt_max, dt_min, fst, mixing, alpha, skin,
                 x, v, w, f, t, r, m, inertia, xref, chunk,
                 pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec, offs, entries,
                 wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, woffs,
                 wkind, waxis, wside, wpos, wvel, wcen, wref, target, vmax, gain, kref, lo_idx, hi_idx, cyl,
                 params, gravity, fext, wforce, wstiff, wcount, serial, out):
    """Up to ``nsteps`` FIRE steps (``mixing`` False: fixed-dt damped steps, same checks); stop
    when converged (ratio < tol and stress error < stol, checked every ``check`` steps and at the
    last), or mid-step when a neighbour rebuild is due (continue with ``resume``).

    ``fst`` = [dt, a, positive-step count] is updated in place; ``out`` receives the last checked
    (ratio, stress error). Returns (completed steps, rebuild needed, converged).
    """
    lim2 = 0.25 * skin * skin
    dim = x.shape[1]
    n = x.shape[0]
    thick = params[P_THICKNESS]
    nc = chunk.size
    red = np.zeros((nc, _NRED))
    if nsteps == 0:
        return 0, False, False
    s = 0
    if not resume:
        dtc = fst[0]
        d2 = _pass_b(x, v, w, f, t, m, inertia, xref, chunk, alpha, 0.5 * dtc, dtc, 0, 1.0, 0.0, 0.0, serial)
        wd = wall_drift(wpos, wvel, wref, dtc)
        if d2 > lim2 or wd > 0.5 * skin:
            return 0, True, False
    while True:
        dtc = fst[0]
        contact_rows(x, v, w, r, m, pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec,
                     wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, wkind, waxis, wside, wpos, wvel, wcen,
                     params, dtc, serial)
        _pass_a(v, w, f, t, r, m, inertia, delta, fvec, cvec, offs, entries, wdelta, wfvec, wcvec, woffs,
                gravity, fext, alpha, 0.5 * dtc, red, serial)
        wall_sums(r, wp, ww, wdelta, wfn, params, dim, wforce, wstiff, wcount)
        s += 1
        last = s == nsteps
        pw = vv = ff = wsq = tt = fnet = 0.0
        for c in range(nc):
            pw += red[c, 0]
            vv += red[c, 1]
            ff += red[c, 2]
            wsq += red[c, 3]
            tt += red[c, 4]
            fnet += red[c, 5]
        if last or s % check == 0:
            ratio, err = unbalanced_stress(n, fnet, delta, bond, fvec, wdelta, wfn, wkind, waxis, wpos, wforce,
                                           target, lo_idx, hi_idx, cyl, dim, thick, red, serial)
            out[0] = ratio
            out[1] = err
            if (ratio < tol and err < stol) or last:
                servo(wkind, waxis, wside, wpos, wvel, target, vmax, gain, kref, wforce, wstiff,
                      lo_idx, hi_idx, cyl, dim, thick, dtc)
                return s, False, ratio < tol and err < stol
        mode = 0
        cv = 1.0
        sv = 0.0
        sw = 0.0
        if mixing:
            a = fst[1]
            if pw > 0.0:
                mode = 1
                cv = 1.0 - a
                sv = a * math.sqrt(vv / ff) if ff > 0.0 else 0.0
                sw = a * math.sqrt(wsq / tt) if tt > 0.0 else 0.0
                if fst[2] >= N_MIN:
                    fst[0] = min(fst[0] * F_INC, dt_max)
                    fst[1] = a * F_ALPHA
                fst[2] += 1.0
            else:
                mode = 2
                fst[0] = max(fst[0] * F_DEC, dt_min)
                fst[1] = A_START
                fst[2] = 0.0
        dtn = fst[0]
        servo(wkind, waxis, wside, wpos, wvel, target, vmax, gain, kref, wforce, wstiff,
              lo_idx, hi_idx, cyl, dim, thick, dtn)
        d2 = _pass_b(x, v, w, f, t, m, inertia, xref, chunk, alpha, 0.5 * dtn, dtn, mode, cv, sv, sw, serial)
        wd = wall_drift(wpos, wvel, wref, dtn)
        if d2 > lim2 or wd > 0.5 * skin:
            return s, True, False


class FireSteps:
    """The FIRE stepping of :class:`dem.simulation.Simulation` (used by ``relax(scheme="fire")``)."""

    def fire_relax(self, tol: float, stress_tol: float, max_steps: int, check: int):
        """:meth:`fire_steps` from a fresh FIRE state (dt of the simulation, a = a_start) until the
        criterion of :meth:`relax` holds (at least one step), or ``max_steps`` are done. The kernel
        measures it (:func:`unbalanced_stress`: the sums of :meth:`unbalanced_ratio` and
        :meth:`stress_error`, in a fixed chunk order). Returns (steps, converged, unbalanced ratio,
        stress error) as last measured."""
        self.fire = fire_state(self._dt)
        done = 0
        while done < max_steps:
            k, conv, ratio, err = self.fire_steps(max_steps - done, tol, stress_tol, check)
            done += k
            if conv:
                return done, True, ratio, err
        if done == 0:           # no step taken: nothing measured in the kernel
            ratio, err = self.unbalanced_ratio(), self.stress_error()
        return done, False, ratio, err

    def fire_steps(self, n: int, tol: float, stress_tol: float, check: int, mixing: bool = True):
        """Up to ``n`` FIRE steps from the current state (its FIRE state ``self.fire`` continues),
        stopping at the first check (every ``check`` steps) where the unbalanced ratio < ``tol``
        and the servo stress error < ``stress_tol``. Returns (steps, converged, ratio, stress error)
        as the kernel measured them."""
        from .walls import area_tables

        wl = self.walls
        lo_idx, hi_idx, cyl = area_tables(wl)
        out = np.zeros(2)
        done = 0
        resume = False
        conv = False
        dt0 = self._dt
        while done < n and not conv:
            a = self._kernel_args()
            k, need, conv = advance_fire(n - done, resume, int(check), float(tol), float(stress_tol),
                                         FIRE_DT_MAX * dt0, FIRE_DT_MIN * dt0, self.fire, bool(mixing),
                                         FIRE_DAMPING, self.skin - 2.0 * self._grown, *a,
                                         self.wref, wl.target, wl.vmax, wl.gain, self.kref, lo_idx, hi_idx, cyl,
                                         self.params, self.gravity, self.fext, self.wforce, self.wstiff, self.wcount,
                                         self.serial, out)
            done += k
            self.nsteps += k
            resume = False
            del a
            if need:
                self._rebuild()
                resume = True
        if not np.all(np.isfinite(self.p.x)):
            from chemcompact_core.errors import ConvergenceError

            raise ConvergenceError(f"positions became non-finite at step {self.nsteps}: reduce dt (now {self._dt:.3e} s)")
        return done, bool(conv), float(out[0]), float(out[1])
