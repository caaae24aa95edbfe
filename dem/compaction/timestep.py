"""The adaptive chemical time step and the constant-force rate limiter of the fast contacts."""

from __future__ import annotations

import numpy as np

from dem import chemistry as ch
from dem.compaction.settings import CompactionSettings

__all__ = ["limited_rate", "time_step"]


def limited_rate(law: ch.ContactLaw, elastic: np.ndarray, dt: float, frac_overlap: float) -> np.ndarray:
    """Mean approach rate over dt (mirror rate for walls): U̇ (Eq. 6-7) integrated as the
    constant-force relaxation Δ = Δ_cap (1 − exp(−U̇ Δt / Δ_cap)), where Δ_cap = min(ln(σ_a/σ_c) /
    (d ln A/dδ), f · elastic) is the increment that takes σ_a to σ_c at constant force, at most
    f = max(frac_overlap, 1/2) of the elastic overlap. Δ → U̇Δt for U̇Δt ≪ Δ_cap (the contacts that
    set Δt) and → Δ_cap for the fast small contacts, which a forward step would overshoot (stiff
    relaxation). With frac_overlap <= 1/2 the cap is half the elastic overlap."""
    U = law.U_dot_kinetic.copy()
    m = U > 0
    if not np.any(m):
        return U
    dln = law.dlnA_ddelta[m]
    with np.errstate(divide="ignore", invalid="ignore"):
        eq = np.where(np.isfinite(dln) & (dln > 0), np.log(law.sigma_a[m] / law.sigma_c) / dln, np.inf)
    cap = np.minimum(max(float(frac_overlap), 0.5) * elastic[m], eq)
    x = U[m] * dt
    ok = cap > 0
    inc = np.zeros_like(x)
    inc[ok] = -cap[ok] * np.expm1(-x[ok] / cap[ok])
    U[m] = inc / dt
    return U


def _resolved(law: ch.ContactLaw, F: np.ndarray, frac: float, arrest_tol: float, fast=None) -> np.ndarray:
    """Mask of the contacts that carry the compaction: the fewest contacts above the arrest
    tolerance (σ_a > σ_c (1 + arrest_tol)) whose F·U̇ (work rate of the creep) adds up to >= frac
    of their total. Contacts within the tolerance count as arrested: the limiter takes them to σ_c
    without overshoot, and their (excess-independent) stress time constant does not set Δt.
    Contacts in ``fast`` (fast transients, see time_step) are left to the limiter too."""
    w = F * law.U_dot_kinetic
    w = np.where(law.sigma_a > law.sigma_c * (1.0 + arrest_tol), w, 0.0)   # arrested within tolerance
    if fast is not None:
        w = np.where(fast, 0.0, w)
    tot = float(w.sum())
    out = np.zeros(w.size, bool)
    if not tot > 0:
        return out
    order = np.argsort(-w, kind="stable")
    cum = np.cumsum(w[order])
    n = int(np.searchsorted(cum, frac * tot * (1.0 - 1e-12))) + 1
    out[order[: min(n, w.size)]] = True
    return out & (w > 0)


def time_step(law: ch.ContactLaw, elastic: np.ndarray, F: np.ndarray, s: CompactionSettings, t: float) -> float:
    """chemical_time_step (frac_overlap of the elastic overlap, frac_stress of σ_a − σ_c) over the
    contacts that carry the compaction (see :func:`_resolved`); the others follow limited_rate. With
    transient_fraction, contacts whose creep time δ_e/U̇ is below transient_fraction × t (freshly
    formed 3-D contacts after a rearrangement, which start at σ_a ≈ E_c/2) are fast transients:
    the limiter takes them to σ_c or unloads them within a step, and they do not set Δt."""
    U = law.U_dot_kinetic
    fast = None
    if s.transient_fraction > 0 and t > 0:
        with np.errstate(divide="ignore"):
            fast = elastic < s.transient_fraction * t * U
    res = _resolved(law, F, s.dt_resolve_fraction, s.arrest_tol, fast)
    return ch.chemical_time_step(law, elastic, U_dot=np.where(res, U, 0.0), frac_overlap=s.frac_overlap,
                                 frac_stress=s.frac_stress)
