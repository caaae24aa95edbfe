"""The contact law at the current state of the pack (Eq. 3-7, 10-11, 14): grain-grain contacts
and, with wall dissolution, grain-wall contacts as half of the contact with the mirror grain;
the film and pore compartments of Eq. 13."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dem import chemistry as ch
from dem.compaction.settings import COL_CINT, CompactionSettings
from dem.compaction.state import DriverState

__all__ = ["ContactSnapshot", "evaluate", "film_volumes", "lookup", "wall_rows"]


@dataclass
class ContactSnapshot:
    """The contacts at the current (relaxed) state and their law: grain-grain contacts first
    (``M``), then the dissolving grain-wall contacts as mirror half-contacts."""

    c: object                 # sim.contacts
    widx: np.ndarray          # sim.wall_contacts["index"] of the dissolving wall contacts
    wp: np.ndarray            # their particle
    ww: np.ndarray            # their wall
    wkeys: np.ndarray
    d: np.ndarray             # centre distance of each film (pairs; 2 x centre-to-wall for walls)
    M: int                    # grain-grain contacts
    weight: np.ndarray        # 1 (pair) or 0.5 (wall half-contact)
    law: ch.ContactLaw
    C_int: np.ndarray
    elastic: np.ndarray       # elastic overlap (mirror overlap for walls)
    F: np.ndarray             # normal force
    A_free: np.ndarray
    n_over: int
    sigma_ratio_max: float


def lookup(keys, vals, q, default):
    """vals at q in the sorted ``keys`` (default where missing); returns (values, found)."""
    if keys.size == 0 or q.size == 0:
        return np.full(q.size, float(default)), np.zeros(q.size, bool)
    pos = np.minimum(np.searchsorted(keys, q), keys.size - 1)
    found = keys[pos] == q
    return np.where(found, vals[pos], float(default)), found


def wall_rows(sim, with_walls: bool, wall_contacts: dict | None = None) -> dict:
    """The active grain-wall contacts (``sim.wall_contacts``, or ``wall_contacts`` when given);
    none without wall dissolution."""
    wc = sim.wall_contacts if wall_contacts is None else wall_contacts
    if not with_walls:
        return {k: v[:0] for k, v in wc.items()}
    return wc


def evaluate(sim, P, s: CompactionSettings, st: DriverState, now: tuple | None = None) -> ContactSnapshot:
    """Per-contact law at the current (relaxed) state; pure (does not change sim or st). ``now``:
    (sim.contacts, sim.wall_contacts) of this state when the caller has them (reconcile)."""
    T = s.temperature
    dim, t = sim.dim, sim.mat.thickness
    r = sim.radii
    c, wall_all = (sim.contacts, None) if now is None else now
    M = len(c)
    nw = sim.walls.n
    wc = wall_rows(sim, s.wall_dissolution, wall_all)
    widx, wp, ww = wc["index"], wc["particle"], wc["wall"]
    wkeys = wp * nw + ww
    xw = r[wp] - wc["overlap"]                      # centre-to-wall distance
    ri = np.concatenate([r[c.i], r[wp]])
    rj = np.concatenate([r[c.j], r[wp]])
    d = np.concatenate([r[c.i] + r[c.j] - c.overlap, 2.0 * xw])
    F = np.maximum(np.concatenate([c.fn, wc["fn"]]), 0.0)
    law = ch.contact_law(P, T, F, ri, rj, d, dim, thickness=t, contact_area=s.contact_area,
                         force_length=s.eq9_force_length)
    weight = np.concatenate([np.ones(M), np.full(widx.size, 0.5)])
    elastic = np.concatenate([np.maximum(c.overlap - c.u_ch, 0.0),
                              2.0 * np.maximum(wc["overlap"] - wc["u_ch"], 0.0)])
    # films
    C = np.empty(M + widx.size)
    C[:M] = c.state[:, COL_CINT]
    C[M:], _ = lookup(st.wall_keys, st.wall_C, wkeys, st.C_pore)
    # free surface (wall caps through mirror grains)
    N = sim.n
    rr = np.concatenate([r, r[wp]])
    fi = np.concatenate([c.i, wp])
    fj = np.concatenate([c.j, N + np.arange(widx.size)])
    A_free = ch.free_surface_area(rr, fi, fj, d, dim, t)[:N]
    over = law.sigma_a > law.sigma_c * (1.0 + s.arrest_tol)
    ratio = float(law.sigma_a.max() / law.sigma_c) if law.sigma_a.size else 0.0
    return ContactSnapshot(c=c, widx=widx, wp=wp, ww=ww, wkeys=wkeys, d=d, M=M, weight=weight, law=law, C_int=C, elastic=elastic, F=F,
                 A_free=A_free, n_over=int(over.sum()),
                 sigma_ratio_max=ratio)


def film_volumes(V_p: float, weight: np.ndarray):
    """Paper compartments (Eq. 13): films V_p/4 shared by weight, pore V_p/2."""
    tw = float(weight.sum())
    Vi = weight * (V_p / (4.0 * tw)) if tw > 0 else np.zeros(0)
    return Vi, 0.5 * V_p
