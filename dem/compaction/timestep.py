"""The adaptive chemical time step and the constant-force rate limiter of the fast contacts."""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np

from dem import chemistry as ch
from dem.compaction.settings import CompactionSettings

__all__ = ["limited_rate", "power_time_step", "recording_bounds", "step_bounds", "time_step"]

_RECORDERS: list = []   # callbacks of recording_bounds (empty: time_step records nothing)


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
    the limiter takes them to σ_c or unloads them within a step, and they do not set Δt.
    ``step_control`` "power" bounds the creep-power averages instead (:func:`power_time_step`);
    "power-overlap" the overlap bound on the average and the stress bound at the worst contact."""
    U = law.U_dot_kinetic
    fast = None
    if s.transient_fraction > 0 and t > 0:
        with np.errstate(divide="ignore"):
            fast = elastic < s.transient_fraction * t * U
    res = _resolved(law, F, s.dt_resolve_fraction, s.arrest_tol, fast)
    if s.step_control in ("power", "power-overlap"):
        dt = power_time_step(law, elastic, F, res, s.frac_overlap, s.frac_stress)
        if s.step_control == "power-overlap":     # the stress bound at the worst resolved contact
            dt = min(dt, ch.chemical_time_step(law, elastic, U_dot=np.where(res, U, 0.0), frac_overlap=np.inf,
                                               frac_stress=s.frac_stress))
    else:
        dt = ch.chemical_time_step(law, elastic, U_dot=np.where(res, U, 0.0), frac_overlap=s.frac_overlap,
                                   frac_stress=s.frac_stress)
    if _RECORDERS:
        info = step_bounds(law, elastic, res, s, t, fast)
        info["dt"] = dt
        for cb in _RECORDERS:
            cb(info)
    return dt


def power_time_step(law: ch.ContactLaw, elastic: np.ndarray, F: np.ndarray, res: np.ndarray,
                    frac_overlap: float, frac_stress: float) -> float:
    """Δt of ``step_control`` "power": the two bounds of chemical_time_step on the creep-power
    weighted mean over the resolved contacts ``res`` instead of their worst contact. With the
    weights w = F·U̇ (Eq. 6-7; Σw is the creep power, the rate of the compaction work), Δt keeps

    - Σ w (U̇ Δt / δ_e) / Σ w <= frac_overlap: the creep increment of the mean contact of the
      compaction, in units of its elastic overlap, and
    - Σ w (Δt / τ) / Σ w <= frac_stress with τ = (σ_a − σ_c) / (σ_a (d ln A/dδ) U̇): at constant
      force, the relative change of the creep power over the step (each contact's U̇ ∝ σ_a − σ_c
      changes by Δt/τ of itself).

    Both are harmonic means of the per-contact steps, weighted by the work rate: a contact that
    carries little of the compaction (near σ_c, or lightly loaded) does not set Δt on its own,
    and the constant-force limiter (:func:`limited_rate`) integrates the contacts whose own bound
    is exceeded."""
    U = law.U_dot_kinetic
    m = res & (U > 0) & (elastic > 0)
    if not np.any(m):
        return np.inf
    u, de, sa, dln = U[m], elastic[m], law.sigma_a[m], law.dlnA_ddelta[m]
    w = F[m] * u
    W = float(w.sum())
    if not W > 0:
        return np.inf
    dt = frac_overlap * W / float(np.sum(w * u / de))
    inv_tau = np.where(sa > law.sigma_c, sa * np.maximum(dln, 0.0) * u / np.maximum(sa - law.sigma_c, 1e-300), 0.0)
    g = float(np.sum(w * inv_tau))
    if g > 0:
        dt = min(dt, frac_stress * W / g)
    return dt


def step_bounds(law: ch.ContactLaw, elastic: np.ndarray, res: np.ndarray, s: CompactionSettings, t: float,
                fast=None) -> dict:
    """Which bound of chemical_time_step sets Δt over the resolved contacts ``res`` and at which
    contact: ``dt_overlap`` (frac_overlap · δ_e / U̇), ``dt_stress`` (frac_stress (σ_a − σ_c) /
    (σ_a d ln A/dδ U̇)), ``bound`` ("overlap" | "stress" | "none"), and of the binding contact its
    σ_a/σ_c, its creep time δ_e/U̇ over t (fresh transients: small), its contact-area fraction φ
    (Eq. 3) and its elastic overlap over its contact diameter; ``n_resolved``,
    ``n_creeping`` and ``n_fast`` (transients left to the limiter) count the contacts."""
    U = law.U_dot_kinetic
    m = res & (U > 0)
    out = {"t": float(t), "n_resolved": int(m.sum()), "n_creeping": int((U > 0).sum()),
           "n_fast": int(fast.sum()) if fast is not None else 0, "bound": "none",
           "dt_overlap": np.inf, "dt_stress": np.inf}
    if not np.any(m):
        return out
    idx = np.flatnonzero(m)
    d_ov = s.frac_overlap * elastic[idx] / U[idx]
    rate = law.sigma_a[idx] * law.dlnA_ddelta[idx] * U[idx]
    with np.errstate(divide="ignore", invalid="ignore"):
        d_st = np.where(rate > 0, s.frac_stress * (law.sigma_a[idx] - law.sigma_c) / rate, np.inf)
    i_ov, i_st = int(np.argmin(d_ov)), int(np.argmin(d_st))
    out["dt_overlap"], out["dt_stress"] = float(d_ov[i_ov]), float(d_st[i_st])
    k = idx[i_ov] if d_ov[i_ov] <= d_st[i_st] else idx[i_st]
    out["bound"] = "overlap" if d_ov[i_ov] <= d_st[i_st] else "stress"
    out["contact"] = int(k)
    out["sigma_ratio"] = float(law.sigma_a[k] / law.sigma_c)
    out["creep_time_over_t"] = float(elastic[k] / U[k] / t) if t > 0 else np.inf
    out["phi"] = float(law.phi[k])
    out["elastic_over_dc"] = float(elastic[k] / law.d_c[k]) if law.d_c[k] > 0 else np.inf
    return out


@contextmanager
def recording_bounds(callback):
    """Within the block, every :func:`time_step` calls ``callback`` with its :func:`step_bounds`
    dict (and ``dt``): the instrumentation of benchmarks/compaction_accuracy.py ``--bounds``. Costs
    nothing outside the block."""
    _RECORDERS.append(callback)
    try:
        yield
    finally:
        _RECORDERS.remove(callback)
