"""Reprecipitation: grain growth from the mass precipitated in the pores (Zheng & Elsworth 2012,
Eq. 15-17)."""

from __future__ import annotations

import math

import numpy as np

from chemcompact_core.errors import require
from dem.chemistry.checks import as_f64, check_dim

__all__ = ["GROWTH_MODES", "precipitation_delta_r", "scale_growth_to_volume"]

GROWTH_MODES = ("union", "sphere", "eq17")   # precipitation_delta_r / CompactionSettings.growth_mode


def precipitation_delta_r(mass_per_pore, radii, rho: float, dim: int, thickness: float = 1.0,
                          wall_grain=None, wall_pore=None, wall_area=None, free_area=None,
                          mode: str = "sphere"):  # the compaction driver passes "union"
    """Isotropic grain growth from the mass precipitated in each pore during Δt (Eq. 15-17).

    Pore p's mass is shared among the grains walling it in proportion to their free wall area
    in that pore (Eq. 15-16): entries (wall_grain[e], wall_pore[e], wall_area[e]). For the single
    shared reservoir give free_area (per grain) instead. Δr solves the exact volume change
    ρ·4/3π((r+Δr)³ − r³) = M (3-D) or ρ·π t((r+Δr)² − r²) = M (2-D), so ρ·ΔV = M to round-off.
    Negative mass (pore-wall dissolution) shrinks grains. Returns (dr, mass_per_grain).

    mode="eq17": Δr = M_i^T / (ρ ΣA_i) (Eq. 17), the deposit thickness on the free surface: it
    conserves the volume of the contact-truncated grains (∂V/∂r = free area) to first order in
    Δr — use it when porosity is computed from the truncated solid, as in dem.twograin.

    mode="union": the Eq. 17 thickness as above (first order); a caller that can measure the solid
    volume the porosity sees then scales it with :func:`scale_growth_to_volume` so that volume
    gains exactly ΣM/ρ (dem.compaction does). "sphere" adds M/ρ to whole-grain volumes, so the
    part of the deposit inside contact lenses is lost to the union (the porosity).
    """
    require(mode in GROWTH_MODES, f"mode {mode!r} is unknown: use one of {', '.join(map(repr, GROWTH_MODES))}")
    rad = as_f64(radii, "radii")
    check_dim(dim)
    Mp = np.atleast_1d(as_f64(mass_per_pore, "mass_per_pore"))
    if free_area is not None:
        require(Mp.size == 1, "free_area implies one shared pore but mass_per_pore has several entries: "
                "give wall_grain/wall_pore/wall_area")
        A = as_f64(free_area, "free_area")
        require(A.shape == rad.shape, "free_area and radii differ in shape")
        wall_grain = np.arange(rad.size)
        wall_pore = np.zeros(rad.size, dtype=np.int64)
        wall_area = A
    require(wall_grain is not None and wall_pore is not None and wall_area is not None,
            "give free_area, or wall_grain, wall_pore and wall_area")
    wg = np.asarray(wall_grain, dtype=np.int64)
    wp = np.asarray(wall_pore, dtype=np.int64)
    wa = as_f64(wall_area, "wall_area")
    require(np.all(wa >= 0), "a wall area is negative: give areas >= 0")
    tot = np.bincount(wp, weights=wa, minlength=Mp.size)
    share = np.zeros_like(wa)
    ok = tot[wp] > 0
    share[ok] = wa[ok] / tot[wp][ok]
    # pores with mass but no wall area cannot deposit
    require(np.all((tot > 0) | (Mp == 0)), "a pore has precipitated mass but no free wall area: "
            "check wall_area")
    mg = np.bincount(wg, weights=Mp[wp] * share, minlength=rad.size)
    if mode in ("eq17", "union"):
        Ag = np.bincount(wg, weights=wa, minlength=rad.size)
        dr = np.zeros_like(rad)
        ok = Ag > 0
        dr[ok] = mg[ok] / (rho * Ag[ok])
        return dr, mg
    if dim == 3:
        V0 = rad ** 3
        V1 = V0 + 3.0 * mg / (4.0 * math.pi * rho)
        require(np.all(V1 > 0), "precipitation would dissolve a grain entirely: reduce the time step")
        r1 = np.cbrt(V1)
        x = 3.0 * mg / (4.0 * math.pi * rho)  # r1³ - r³, stable form of r1 - r
        return x / (r1 * r1 + r1 * rad + rad * rad), mg
    else:
        V0 = rad ** 2
        V1 = V0 + mg / (math.pi * thickness * rho)
        require(np.all(V1 > 0), "precipitation would dissolve a grain entirely: reduce the time step")
        r1 = np.sqrt(V1)
        return (mg / (math.pi * thickness * rho)) / (r1 + rad), mg


def scale_growth_to_volume(radii, dr, volume: float, solid_volume, rel_tol: float = 1e-10,
                           max_iter: int = 12, floor_rel: float = 1e-14, start: float = 1.0,
                           solid_volume0: float | None = None, accept: float = 0.1):
    """Scale the growth shape ``dr`` (e.g. the Eq. 17 thickness, Σ A_free,i dr_i = volume to first
    order) by λ so that the solid volume the porosity sees gains exactly ``volume`` (m³):
    solid_volume(radii + λ dr) − solid_volume(radii) = volume to ``rel_tol`` of |volume|.

    ``solid_volume(r)`` is the caller's measure at fixed centres (exact union area × t in 2-D;
    the pairwise volume in 3-D). The deposit that falls inside contact lenses (Eq. 17 to second
    order: the curvature of the free surface and the growth of the lenses) is so made up by a
    common factor λ = 1 + O(Δr/r), found by a secant iteration on λ that starts from the first-order
    slope ``volume`` (λ kept in [0.5, 2]; from λ = 1, 4.8 evaluations of the measure per call, the
    start included, on the 2,000-disk compaction benchmark; as the compaction driver calls it,
    from the last step's λ, with the start value given and accept = 1, 2.2).
    The miss is counted beyond floor_rel × solid_volume(radii), the round-off of the measure (for
    the exact 2-D union about 3e-15 of the solid on 36 disks, 3-5e-14 on 300; 1e-16 for the 3-D
    pairwise volume), which a tiny step cannot resolve: iteration stops at
    |miss| <= rel_tol |volume| + accept × floor (accept 1/10: a little below the floor, the best of
    a few tries), or within rel_tol |volume| + floor once an iteration no longer halves the miss (f
    is then round-off: iterating on would chase it through all max_iter iterations), or after
    max_iter, keeping the best λ; the returned error is max(|miss| − floor, 0)/|volume|. With
    accept = 1 a miss within the round-off ends the iteration at once (the evaluations beyond it
    only sample the round-off).

    ``start`` is the first λ tried and sets the first slope to volume/start (the chord slope of a
    measure that gains ``volume`` at λ = start): the λ of the previous chemical step, which moves
    by ~5e-6 per step where λ − 1 is ~1e-4 (2,000-disk benchmark), so that the first secant step
    lands within the measure's round-off and the call costs two evaluations instead of four.
    ``solid_volume0`` is solid_volume(radii) when the caller has it already (the porosity measure
    of the same state), saving one evaluation; it must be that value to the bit.
    Returns (λ dr, that error, solid_volume(radii + λ dr) − solid_volume(radii))."""
    r0 = np.asarray(radii, dtype=float)
    g = np.asarray(dr, dtype=float)
    require(g.shape == r0.shape, "dr and radii differ in shape")
    require(math.isfinite(volume), f"growth volume {volume!r} m3 is not finite")
    if volume == 0.0 or not np.any(g != 0.0):
        return np.zeros_like(g), 0.0, 0.0
    require(math.isfinite(start) and 0.5 <= start <= 2.0, f"growth start λ {start!r} is outside [0.5, 2]: give 1.0 "
            "or the last step's λ")
    V0 = float(solid_volume(r0)) if solid_volume0 is None else float(solid_volume0)
    floor = floor_rel * abs(V0)

    def f(lam):
        r1 = r0 + lam * g
        require(np.all(r1 > 0), "growth would dissolve a grain entirely: reduce the time step")
        dv = float(solid_volume(r1)) - V0
        return dv - volume, dv

    lam = float(start)
    f0, dv = f(lam)
    best = (abs(f0), lam, dv)
    slope = volume / lam
    for _ in range(max_iter):
        if best[0] <= rel_tol * abs(volume) + accept * floor:   # 0.1: a little below the floor, best of a few tries
            break
        # first step with the chord slope d(solid)/dλ = volume/start (off by O(Δr/r)); then the secant
        # slope, taken only where the change of f stands well above the measure's round-off and the
        # slope stays within [0.5, 2] × volume, so that round-off in f cannot throw it off
        lam1 = min(max(lam - f0 / slope, 0.5), 2.0)
        f1, dv = f(lam1)
        if lam1 != lam and abs(f1 - f0) > 100.0 * floor:
            s = (f1 - f0) / (lam1 - lam)
            if 0.5 <= s / volume <= 2.0:
                slope = s
        lam, f0 = lam1, f1
        stalled = abs(f0) > 0.5 * best[0]
        if abs(f0) < best[0]:
            best = (abs(f0), lam, dv)
        if stalled and best[0] <= rel_tol * abs(volume) + floor:   # at the round-off: f is noise
            break
    err, lam, dv = best
    return lam * g, max(err - floor, 0.0) / abs(volume), dv

