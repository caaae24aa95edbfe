"""The Numba driver of the DEM: velocity-Verlet steps of contact rows, particles, walls and servo.

:func:`advance` runs many steps in one compiled call and returns to Python only when the Verlet
list must be rebuilt (some particle moved > skin/2 since the last build, or a wall moved
> skin/2); the rebuild check sits at a fixed point of the step, so the schedule is part of the
state and restarts are bit-identical. :func:`forces_now` evaluates the forces of the current
configuration without advancing any history.
"""

from numba import njit

from .contact.kernel import contact_rows, wall_sums
from .contact.layout import P_THICKNESS
from .integrate import update_particles
from .walls import servo

__all__ = ["advance", "forces_now", "wall_drift"]


@njit(cache=True)
def forces_now(x, v, w, f, t, r, m, inertia, xref, chunk,
               pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec, offs, entries,
               wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, woffs,
               wkind, waxis, wside, wpos, wvel, wcen, params, gravity, fext, wforce, wstiff, wcount, serial):
    """Forces of the current configuration without advancing history (dt = 0)."""
    contact_rows(x, v, w, r, m, pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec,
                 wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, wkind, waxis, wside, wpos, wvel, wcen,
                 params, 0.0, serial)
    update_particles(x, v, w, f, t, r, m, inertia, xref, chunk, delta, fvec, cvec, offs, entries,
                     wdelta, wfvec, wcvec, woffs, gravity, fext, 0.0, 0.0, bool(True), bool(False), bool(False), serial)
    wall_sums(r, wp, ww, wdelta, wfn, params, x.shape[1], wforce, wstiff, wcount)


@njit(cache=True)
def advance(nsteps, resume, dt, alpha, skin, x, v, w, f, t, r, m, inertia, xref, chunk,
            pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec, offs, entries,
            wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, woffs,
            wkind, waxis, wside, wpos, wvel, wcen, wref, target, vmax, gain, kref, lo_idx, hi_idx, cyl,
            params, gravity, fext, wforce, wstiff, wcount, serial):
    """Run up to ``nsteps`` velocity-Verlet steps; stop early (mid-step) when a rebuild is due.

    Two passes per step: all contact rows (parallel), then one per-particle pass
    (gather forces, closing half kick, opening half kick and drift of the next
    step); walls and servo in between, serially. Returns (completed steps,
    rebuild needed). With ``resume`` the first step starts at the force
    evaluation (its opening kick and drift were done before the rebuild).
    """
    lim2 = 0.25 * skin * skin
    dim = x.shape[1]
    thick = params[P_THICKNESS]
    if nsteps == 0:
        return 0, False
    s = 0
    if not resume:
        d2 = update_particles(x, v, w, f, t, r, m, inertia, xref, chunk, delta, fvec, cvec, offs, entries,
                              wdelta, wfvec, wcvec, woffs, gravity, fext, alpha, dt, bool(False), bool(False), bool(True), serial)
        wd = wall_drift(wpos, wvel, wref, dt)
        if d2 > lim2 or wd > 0.5 * skin:
            return 0, True
    while True:
        contact_rows(x, v, w, r, m, pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec,
                     wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, wkind, waxis, wside, wpos, wvel, wcen,
                     params, dt, serial)
        last = s + 1 == nsteps
        d2 = update_particles(x, v, w, f, t, r, m, inertia, xref, chunk, delta, fvec, cvec, offs, entries,
                              wdelta, wfvec, wcvec, woffs, gravity, fext, alpha, dt, bool(True), bool(True), not last, serial)
        wall_sums(r, wp, ww, wdelta, wfn, params, dim, wforce, wstiff, wcount)
        servo(wkind, waxis, wside, wpos, wvel, target, vmax, gain, kref, wforce, wstiff,
              lo_idx, hi_idx, cyl, dim, thick, dt)
        s += 1
        if last:
            return s, False
        wd = wall_drift(wpos, wvel, wref, dt)
        if d2 > lim2 or wd > 0.5 * skin:
            return s, True


@njit(cache=True)
def wall_drift(wpos, wvel, wref, dt):
    wd = 0.0
    for k in range(wpos.size):
        wpos[k] += wvel[k] * dt
        dd = abs(wpos[k] - wref[k])
        wd = max(wd, dd)
    return wd
