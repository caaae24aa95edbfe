"""Composition of the contact sub-models into the force kernels.

``contact_rows`` runs in parallel over neighbour-list rows (pairs, then
particle–wall rows) and each row writes only to itself (force on i ``fvec``,
``cvec`` = n × fvec, overlap, history), so it is deterministic. With bonds ``bfs`` holds the
bond shear force (dim columns) and the bond moment on i (nrot columns), and ``cvec`` the bond
moment after n × fvec (``accumulate_row`` adds +M to i and −M to j). ``accumulate_row``
sums the rows of one particle through its CSR list in a fixed order (used by
the per-particle update in :mod:`dem.integrate`); ``wall_sums`` adds up the
wall rows serially.

Geometry: n points from i to j, δ = r_i + r_j − |x_j − x_i|; the contact point
is the middle of the overlap, lever arms l_i = r_i − δ/2, l_j = r_j − δ/2, so
angular momentum is conserved exactly. 2-D is computed as 3-D with z = 0 and
ω = (0, 0, ω_z).

``params``: the vector of :func:`dem.contact.layout.pack_params`, read through its named
slots ``P_*``.
"""

import math

from numba import njit, prange

from . import bond as _bond
from . import damping as _damp
from . import normal as _normal
from . import tangential as _tang
from .layout import (
    P_BOND_KN,
    P_BOND_KS,
    P_BOND_RADIUS_FACTOR,
    P_BOND_SHEAR_STRENGTH,
    P_BOND_TENSILE_STRENGTH,
    P_E_C,
    P_FRICTION,
    P_KAPPA,
    P_KN,
    P_THICKNESS,
    P_VISCOUS_DAMPING,
    P_WALL_FRICTION,
    pack_params,
)
from .stiffness import bond_area, kn_pair, kn_wall

__all__ = ["accumulate_row", "contact_rows", "pack_params", "wall_sums"]


@njit(cache=True, inline="always")
def _load3(a, p, dim):
    if dim == 3:
        return a[p, 0], a[p, 1], a[p, 2]
    return a[p, 0], a[p, 1], 0.0


@njit(cache=True, inline="always")
def _rot3(w, p, dim):
    if dim == 3:
        return w[p, 0], w[p, 1], w[p, 2]
    return 0.0, 0.0, w[p, 0]


@njit(cache=True, inline="always")
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, inline="always")
def _store3(a, k, dim, c0, c1, c2):
    a[k, 0] = c0
    a[k, 1] = c1
    if dim == 3:
        a[k, 2] = c2


@njit(cache=True, inline="always")
def _store_rot(a, k, dim, c0, c1, c2, offset):
    """Store a rotational vector (torque, bond moment) from column `offset`: 3 components in
    3-D, only its z component in 2-D."""
    if dim == 3:
        a[k, offset] = c0
        a[k, offset + 1] = c1
        a[k, offset + 2] = c2
    else:
        a[k, offset] = c2


@njit(cache=True, inline="always")
def _load_rot(a, k, dim, offset):
    """Inverse of `_store_rot`: the rotational vector stored from column `offset` (x, y = 0 in 2-D)."""
    if dim == 3:
        return a[k, offset], a[k, offset + 1], a[k, offset + 2]
    return 0.0, 0.0, a[k, offset]


@njit(cache=True, inline="always")
def _reset_row(k, dim, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec, with_bonds):
    fn[k] = 0.0
    u_ch[k] = 0.0
    bond[k] = 0
    for a in range(dim):
        us[k, a] = 0.0
        fvec[k, a] = 0.0
    for a in range(cvec.shape[1]):
        cvec[k, a] = 0.0
    for a in range(state.shape[1]):
        state[k, a] = 0.0
    if with_bonds:
        bfn[k] = 0.0
        barea[k] = 0.0
        for a in range(bfs.shape[1]):
            bfs[k, a] = 0.0


@njit(cache=True, inline="always")
def _pair_row(k, x, v, w, r, m, pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec, params, dt):
    dim = x.shape[1]
    E_c = params[P_E_C]
    thick = params[P_THICKNESS]
    kappa = params[P_KAPPA]
    mu = params[P_FRICTION]
    beta = params[P_VISCOUS_DAMPING]
    lam = params[P_BOND_RADIUS_FACTOR]
    kbn = params[P_BOND_KN]
    kbs = params[P_BOND_KS]
    sig_c = params[P_BOND_TENSILE_STRENGTH]
    tau_c = params[P_BOND_SHEAR_STRENGTH]
    with_bonds = bfn.size > 0
    i = pi[k]
    j = pj[k]
    xi0, xi1, xi2 = _load3(x, i, dim)
    xj0, xj1, xj2 = _load3(x, j, dim)
    d0 = xj0 - xi0
    d1 = xj1 - xi1
    d2 = xj2 - xi2
    dist2 = d0 * d0 + d1 * d1 + d2 * d2
    ri = r[i]
    rj = r[j]
    sr = ri + rj
    bonded = bond[k] == 1
    if dist2 >= sr * sr and not bonded:
        delta[k] = sr - math.sqrt(dist2)
        _reset_row(k, dim, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec, with_bonds)
        return
    dist = math.sqrt(dist2)
    n0 = d0 / dist
    n1 = d1 / dist
    n2 = d2 / dist
    dl = sr - dist
    delta[k] = dl
    li = ri - 0.5 * dl
    lj = rj - 0.5 * dl
    # relative velocity of j's contact point w.r.t. i's
    vi0, vi1, vi2 = _load3(v, i, dim)
    vj0, vj1, vj2 = _load3(v, j, dim)
    wi0, wi1, wi2 = _rot3(w, i, dim)
    wj0, wj1, wj2 = _rot3(w, j, dim)
    ci0, ci1, ci2 = _cross(wi0, wi1, wi2, n0, n1, n2)
    cj0, cj1, cj2 = _cross(wj0, wj1, wj2, n0, n1, n2)
    vr0 = (vj0 - lj * cj0) - (vi0 + li * ci0)
    vr1 = (vj1 - lj * cj1) - (vi1 + li * ci1)
    vr2 = (vj2 - lj * cj2) - (vi2 + li * ci2)
    vn = vr0 * n0 + vr1 * n1 + vr2 * n2
    vt0 = vr0 - vn * n0
    vt1 = vr1 - vn * n1
    vt2 = vr2 - vn * n2
    kn = kn_pair(ri, rj, dim, E_c, thick, params[P_KN])
    ks = kn / kappa
    meff = m[i] * m[j] / (m[i] + m[j])
    # normal: Hooke on δ − u_ch, plus dashpot, no tension
    fs0 = 0.0
    fs1 = 0.0
    fs2 = 0.0
    if dl > 0.0:
        fspring = _normal.hooke(kn, dl, u_ch[k])
        fnt = fspring - _damp.dashpot(beta, kn, meff, vn)
        fnt = max(fnt, 0.0)
        # tangential: spring with Coulomb slip, dashpot while sticking
        u0, u1, u2 = _load3(us, k, dim)
        u0, u1, u2 = _tang.rotate_into_plane(u0, u1, u2, n0, n1, n2)
        u0, u1, u2, fs0, fs1, fs2, sliding = _tang.coulomb_spring(
            u0, u1, u2, vt0, vt1, vt2, dt, ks, mu, fspring)
        _store3(us, k, dim, u0, u1, u2)
        if not sliding and beta > 0.0:
            fs0 += _damp.dashpot(beta, ks, meff, vt0)
            fs1 += _damp.dashpot(beta, ks, meff, vt1)
            fs2 += _damp.dashpot(beta, ks, meff, vt2)
    else:
        fnt = 0.0
        for a in range(dim):
            us[k, a] = 0.0
    fn[k] = fnt
    # force on i: normal pushes i away from j (−n)
    f0 = -fnt * n0 + fs0
    f1 = -fnt * n1 + fs1
    f2 = -fnt * n2 + fs2
    nrot = 1 if dim == 2 else 3
    moments = bfs.shape[1] > dim and cvec.shape[1] > nrot   # bond moments (none in a checkpoint without them)
    q0 = 0.0
    q1 = 0.0
    q2 = 0.0
    if bonded:
        area = barea[k] if barea[k] > 0.0 else bond_area(lam * min(ri, rj), dim, thick)
        b0, b1, b2 = _load3(bfs, k, dim)
        b0, b1, b2 = _tang.rotate_into_plane(b0, b1, b2, n0, n1, n2)
        bn, b0, b1, b2 = _bond.increment(bfn[k], b0, b1, b2, vn, vt0, vt1, vt2, dt, area, kbn, kbs)
        mb = 0.0
        mt = 0.0
        rb, inert, polar = _bond.section(area, dim, thick)
        if moments:
            q0, q1, q2 = _load_rot(bfs, k, dim, dim)
            q0, q1, q2 = _bond.moment_increment(q0, q1, q2, wj0 - wi0, wj1 - wi1, wj2 - wi2, n0, n1, n2, dt,
                                                inert, polar, kbn, kbs)
            qn = q0 * n0 + q1 * n1 + q2 * n2
            mt = abs(qn)
            mb = math.sqrt(max(q0 * q0 + q1 * q1 + q2 * q2 - qn * qn, 0.0))
        if _bond.broken(bn, b0, b1, b2, area, sig_c, tau_c, mb, mt, rb, inert, polar):
            bond[k] = 2
            bfn[k] = 0.0
            for a in range(bfs.shape[1]):
                bfs[k, a] = 0.0
            q0 = 0.0
            q1 = 0.0
            q2 = 0.0
        else:
            bfn[k] = bn
            _store3(bfs, k, dim, b0, b1, b2)
            if moments:
                _store_rot(bfs, k, dim, q0, q1, q2, dim)
            f0 += bn * n0 + b0
            f1 += bn * n1 + b1
            f2 += bn * n2 + b2
    _store3(fvec, k, dim, f0, f1, f2)
    c0, c1, c2 = _cross(n0, n1, n2, f0, f1, f2)
    _store_rot(cvec, k, dim, c0, c1, c2, 0)
    if cvec.shape[1] > nrot:            # bond moment on i (−M on j), added by accumulate_row without lever
        _store_rot(cvec, k, dim, q0, q1, q2, nrot)


@njit(cache=True, inline="always")
def accumulate_row(p, r, delta, fvec, cvec, offs, entries, wdelta, wfvec, wcvec, woffs, f, t, gravity, m, fext):
    dim = f.shape[1]
    a0 = m[p] * gravity[0] + fext[p, 0]      # body force + applied external force (top-particle loading)
    a1 = m[p] * gravity[1] + fext[p, 1]
    a2 = m[p] * gravity[2] + fext[p, 2] if dim == 3 else 0.0
    t0 = 0.0
    t1 = 0.0
    t2 = 0.0
    rp = r[p]
    for q in range(offs[p], offs[p + 1]):
        e = entries[q]
        if e >= 0:
            k = e
            s = 1.0
        else:
            k = -e - 1
            s = -1.0
        a0 += s * fvec[k, 0]
        a1 += s * fvec[k, 1]
        lev = rp - 0.5 * delta[k]
        if dim == 3:
            a2 += s * fvec[k, 2]
            t0 += lev * cvec[k, 0]
            t1 += lev * cvec[k, 1]
            t2 += lev * cvec[k, 2]
            if cvec.shape[1] > 3:           # parallel-bond moment: +M on i, −M on j
                t0 += s * cvec[k, 3]
                t1 += s * cvec[k, 4]
                t2 += s * cvec[k, 5]
        else:
            t0 += lev * cvec[k, 0]
            if cvec.shape[1] > 1:
                t0 += s * cvec[k, 1]
    for k in range(woffs[p], woffs[p + 1]):
        a0 += wfvec[k, 0]
        a1 += wfvec[k, 1]
        lev = rp - 0.5 * wdelta[k]
        if dim == 3:
            a2 += wfvec[k, 2]
            t0 += lev * wcvec[k, 0]
            t1 += lev * wcvec[k, 1]
            t2 += lev * wcvec[k, 2]
        else:
            t0 += lev * wcvec[k, 0]
    f[p, 0] = a0
    f[p, 1] = a1
    if dim == 3:
        f[p, 2] = a2
        t[p, 0] = t0
        t[p, 1] = t1
        t[p, 2] = t2
    else:
        t[p, 0] = t0


@njit(cache=True, inline="always")
def _wall_row(k, x, v, w, r, m, wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, wkind, waxis, wside, wpos, wvel,
              wcen, params, dt):
    """One particle–wall row: normal spring (with u_ch) + dashpot + Coulomb friction."""
    dim = x.shape[1]
    E_c = params[P_E_C]
    thick = params[P_THICKNESS]
    kappa = params[P_KAPPA]
    beta = params[P_VISCOUS_DAMPING]
    mu = params[P_WALL_FRICTION]
    p = wp[k]
    wi = ww[k]
    x0, x1, x2 = _load3(x, p, dim)
    rp = r[p]
    # n: unit normal from the particle towards the wall
    wv0 = 0.0
    wv1 = 0.0
    wv2 = 0.0
    if wkind[wi] == 0:
        a = waxis[wi]
        xa = x0 if a == 0 else (x1 if a == 1 else x2)
        n0 = 0.0
        n1 = 0.0
        n2 = 0.0
        if wside[wi] < 0:
            dl = rp - (xa - wpos[wi])
            s = -1.0
        else:
            dl = rp - (wpos[wi] - xa)
            s = 1.0
        if a == 0:
            n0 = s
            wv0 = wvel[wi]
        elif a == 1:
            n1 = s
            wv1 = wvel[wi]
        else:
            n2 = s
            wv2 = wvel[wi]
    else:
        e0 = x0 - wcen[wi, 0]
        e1 = x1 - wcen[wi, 1]
        rho = math.sqrt(e0 * e0 + e1 * e1)
        dl = rp - (wpos[wi] - rho)
        if rho > 0.0:
            n0 = e0 / rho
            n1 = e1 / rho
        else:
            n0 = 1.0
            n1 = 0.0
        n2 = 0.0
    wdelta[k] = dl
    if dl <= 0.0:
        wfn[k] = 0.0
        wuch[k] = 0.0
        for a in range(dim):
            wus[k, a] = 0.0
            wfvec[k, a] = 0.0
        for a in range(wcvec.shape[1]):
            wcvec[k, a] = 0.0
        return
    lev = rp - 0.5 * dl
    vi0, vi1, vi2 = _load3(v, p, dim)
    wi0, wi1, wi2 = _rot3(w, p, dim)
    c0, c1, c2 = _cross(wi0, wi1, wi2, n0, n1, n2)
    vr0 = wv0 - (vi0 + lev * c0)
    vr1 = wv1 - (vi1 + lev * c1)
    vr2 = wv2 - (vi2 + lev * c2)
    vn = vr0 * n0 + vr1 * n1 + vr2 * n2
    vt0 = vr0 - vn * n0
    vt1 = vr1 - vn * n1
    vt2 = vr2 - vn * n2
    kn = kn_wall(rp, dim, E_c, thick, params[P_KN])
    ks = kn / kappa
    fspring = _normal.hooke(kn, dl, wuch[k])
    fnt = fspring - _damp.dashpot(beta, kn, m[p], vn)
    fnt = max(fnt, 0.0)
    fs0 = 0.0
    fs1 = 0.0
    fs2 = 0.0
    if mu > 0.0:
        u0, u1, u2 = _load3(wus, k, dim)
        u0, u1, u2 = _tang.rotate_into_plane(u0, u1, u2, n0, n1, n2)
        u0, u1, u2, fs0, fs1, fs2, _ = _tang.coulomb_spring(
            u0, u1, u2, vt0, vt1, vt2, dt, ks, mu, fspring)
        _store3(wus, k, dim, u0, u1, u2)
    wfn[k] = fnt
    f0 = -fnt * n0 + fs0
    f1 = -fnt * n1 + fs1
    f2 = -fnt * n2 + fs2
    _store3(wfvec, k, dim, f0, f1, f2)
    q0, q1, q2 = _cross(n0, n1, n2, f0, f1, f2)
    _store_rot(wcvec, k, dim, q0, q1, q2, 0)


@njit(parallel=True, cache=True)
def contact_rows(x, v, w, r, m, pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec,
                 wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, wkind, waxis, wside, wpos, wvel, wcen,
                 params, dt, serial):
    """All contact rows, particle pairs then particle–wall, in one (parallel) loop.

    Each row writes only to itself: deterministic for any thread count.
    ``serial`` runs the same rows in a plain loop (small packs).
    """
    mp = pi.size
    tot = mp + wp.size
    if serial:
        for k in range(tot):
            if k < mp:
                _pair_row(k, x, v, w, r, m, pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec, params, dt)
            else:
                _wall_row(k - mp, x, v, w, r, m, wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, wkind, waxis, wside,
                          wpos, wvel, wcen, params, dt)
    else:
        for k in prange(tot):
            if k < mp:
                _pair_row(k, x, v, w, r, m, pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec, params, dt)
            else:
                _wall_row(k - mp, x, v, w, r, m, wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, wkind, waxis, wside,
                          wpos, wvel, wcen, params, dt)


@njit(cache=True)
def wall_sums(r, wp, ww, wdelta, wfn, params, dim, wforce, wstiff, wcount):
    """Per wall: compressive normal force, contact stiffness sum and contact count (serial, fixed order)."""
    for a in range(wforce.size):
        wforce[a] = 0.0
        wstiff[a] = 0.0
        wcount[a] = 0
    for k in range(ww.size):
        if wdelta[k] > 0.0:
            a = ww[k]
            wforce[a] += wfn[k]
            wstiff[a] += kn_wall(r[wp[k]], dim, params[P_E_C], params[P_THICKNESS], params[P_KN])
            wcount[a] += 1
