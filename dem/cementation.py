"""Cementation: the solid reprecipitated near a contact forms a parallel bond (Eq. 15-18).

Zheng & Elsworth (2012) grow the grains by the mass that precipitates on their pore walls
(Eq. 15-17) and represent the cement between grains by PFC parallel bonds (section 3.1, Eq. 18:
ΔF̄_n = k̄_n A Δu_n, ΔF̄_s = k̄_s A Δu_s, A the bond cross-section). They do not say how the bond
follows the precipitate; this module states one rule:

1. **Apportioning** (Eq. 15-16 read per contact). Eq. 15 shares a pore's deposit among its
   grains by tributary pore-wall area, the wall area "present at the contact of particles i and
   j". Here the deposit on grain i in one chemical step, M_i (kg, what the grain growth of
   Eq. 15-17 books), is shared equally among the n_i contacts of grain i (grain-grain and
   grain-wall): each contact's tributary wall is taken the same. Contact k = (i, j) receives the
   cement volume ΔV_k = f (M_i/n_i + M_j/n_j)/ρ, f = ``cement_fraction`` (default 1: the whole
   tributary deposit counts as the contact's cement). Shares that go to wall contacts and the
   deposit on grains without contacts form no bond, so Σ_k ΔV_k = f Σ_{n_i>0} M_i/ρ − (wall shares)
   exactly (:func:`apportion`). The cement is not extra solid: it is the deposit the grain growth
   already adds to the porosity, seen as the neck around the contact, so the solid budget of
   dem.compaction is unchanged.
2. **Neck geometry**. Near a contact of half-width h (the contact chord/2) the gap between the two
   grain surfaces is, to second order in y/r, g(y) = κ (y² − h²) for |y| > h, κ = (1/r_i + 1/r_j)/2.
   Cement of volume V fills this gap from the contact edge h out to the neck radius b:
   2-D (thickness t): V = 2 t κ ∫_h^b (y² − h²) dy = (2/3) t κ s² (s + 3h), s = b − h;
   3-D: V = ∫_h^b 2π y κ (y² − h²) dy = (π κ / 2)(b² − h²)².
   The bond cross-section is the cement annulus, the part of the neck outside the contact (the
   dissolving, water-filmed contact itself carries no tension): A = 2 s t (2-D),
   A = π (b² − h²) = √(2π V / κ) (3-D). b is capped at λ·min(r_i, r_j) (λ the material's
   ``bond_radius_factor``), where the parabolic gap stops being a fair approximation
   (:func:`neck_area`).
3. **Stiffness and strength** follow A through Eq. 18 with the material's per-area values: normal
   and shear stiffness k̄_n A, k̄_s A; the bond breaks at F̄_n > σ̄_t A or |F̄_s| > τ̄ A
   (dem.contact.bond). The bond is installed stress-free on the state in which it is installed
   (:func:`install_bonds`): dem.compaction does so when the chemical run ends, so the cement
   carries no load during compaction (it precipitates in the creeping configuration; its creep is
   not modelled) and the compaction path does not depend on it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from chemcompact_core.errors import require
from dem import chemistry as ch

__all__ = ["QUARTZ_CEMENT_STRENGTH", "apportion", "cement_material", "contact_half_width", "install_bonds",
           "neck_area"]

#: Pa, tensile strength of the quartz cement: the design tensile strength of fused quartz, 4.8e7 Pa
#: (7000 psi; manufacturers' data, e.g. Momentive/GE and Heraeus fused-quartz property tables).
#: Assumption: the cement is as strong as bulk silica glass (crystalline overgrowths are stronger,
#: flawed cement weaker); the shear strength is taken equal. dem/data/quartz.toml has no value.
QUARTZ_CEMENT_STRENGTH = 4.8e7


def cement_material(mat, radii, dim: int, tensile_strength: float = QUARTZ_CEMENT_STRENGTH,
                    shear_strength: float = QUARTZ_CEMENT_STRENGTH):
    """``mat`` with the parallel-bond constants of a cement as stiff as the grains (Eq. 18):
    k̄_n = E / d̄ (PFC's choice k̄_n = Ē/(r_i + r_j), at the mean grain diameter d̄), k̄_s = k̄_n / κ,
    E the contact modulus: E_c (deformability), or the E that gives the linear model's k_n for two
    mean grains (k_n = E A / L: E = k_n / t in 2-D, 2 k_n / (π r̄) in 3-D)."""
    r = np.asarray(radii, dtype=float)
    require(r.size > 0 and bool(np.all(r > 0)), "radii are empty or not positive: give the pack's grain radii")
    require(dim in (2, 3), f"dim {dim!r} is not 2 or 3")
    for name, v in (("tensile_strength", tensile_strength), ("shear_strength", shear_strength)):
        require(math.isfinite(v) and v > 0, f"cement {name} {v!r} Pa is not positive: give a strength > 0 Pa")
    rb = float(r.mean())
    E = mat.E_c
    if mat.kn > 0:
        E = mat.kn / mat.thickness if dim == 2 else 2.0 * mat.kn / (math.pi * rb)
    kbn = E / (2.0 * rb)
    return dataclasses.replace(mat, bond_kn=kbn, bond_ks=kbn / mat.kappa, bond_tensile_strength=float(tensile_strength),
                               bond_shear_strength=float(shear_strength))


def apportion(mass_per_grain, pair_i, pair_j, wall_particle, rho: float, fraction: float = 1.0):
    """Cement volume [m³] each grain-grain contact receives from the deposit ``mass_per_grain``
    [kg] (rule 1 of the module docstring): ΔV_k = f (M_i/n_i + M_j/n_j)/ρ, n_i the number of
    contacts of grain i, grain-grain (``pair_i``, ``pair_j``) and grain-wall (``wall_particle``).
    Returns (ΔV per pair, volume of the wall-contact shares)."""
    M = np.asarray(mass_per_grain, dtype=float)
    pi = np.asarray(pair_i, dtype=np.int64)
    pj = np.asarray(pair_j, dtype=np.int64)
    wp = np.asarray(wall_particle, dtype=np.int64)
    require(pi.shape == pj.shape, "pair_i and pair_j differ in shape: give one entry per contact")
    require(rho > 0 and math.isfinite(rho), f"density {rho!r} kg/m3 is not positive: give rho > 0")
    require(0 <= fraction <= 1, f"cement_fraction {fraction!r} is outside [0, 1]: give a fraction of the deposit")
    n = M.size
    deg = np.bincount(pi, minlength=n) + np.bincount(pj, minlength=n) + np.bincount(wp, minlength=n)
    share = np.zeros(n)
    ok = deg > 0
    share[ok] = fraction * M[ok] / (rho * deg[ok])
    return share[pi] + share[pj], float(share[wp].sum())


def neck_area(volume, r_i, r_j, h, dim: int, thickness: float = 1.0, radius_factor: float = 1.0):
    """Bond cross-section A [m²] of cement of ``volume`` [m³] in the neck of a contact of half-width
    ``h`` between grains r_i, r_j (rule 2 of the module docstring; 0 where volume is 0).
    Returns (A, capped) with ``capped`` True where b reached radius_factor·min(r_i, r_j)."""
    V = np.maximum(np.asarray(volume, dtype=float), 0.0)
    ri, rj, hh = (np.asarray(a, dtype=float) for a in (r_i, r_j, h))
    require(V.shape == ri.shape == rj.shape == hh.shape, "volume, r_i, r_j and h differ in shape")
    kap = 0.5 * (1.0 / ri + 1.0 / rj)
    bmax = radius_factor * np.minimum(ri, rj)
    smax = np.maximum(bmax - hh, 0.0)
    if dim == 3:
        s2 = np.sqrt(2.0 * V / (math.pi * kap))          # b² − h²
        cap = hh * hh + s2 > bmax * bmax
        s2 = np.where(cap, np.maximum(bmax * bmax - hh * hh, 0.0), s2)
        return math.pi * s2, cap & (V > 0)
    Q = 1.5 * V / (thickness * kap)                       # s² (s + 3h) = Q, increasing in s >= 0
    s = np.cbrt(Q)                                        # the root for h = 0, an upper bound
    for _ in range(60):                                   # Newton from above: monotone, converges
        f = s * s * (s + 3.0 * hh) - Q
        fp = 3.0 * s * s + 6.0 * hh * s
        step = np.where(fp > 0, f / np.where(fp > 0, fp, 1.0), 0.0)
        s = np.maximum(s - step, 0.0)
        if np.all(np.abs(step) <= 1e-14 * np.maximum(s, 1e-300)):
            break
    cap = s > smax
    s = np.where(cap, smax, s)
    return 2.0 * s * thickness, cap & (V > 0)


def contact_half_width(sim, c=None):
    """Half-width h (chord/2 in 2-D, radius in 3-D) of each contact of ``sim.contacts``."""
    c = sim.contacts if c is None else c
    r = sim.radii
    if len(c) == 0:
        return np.zeros(0)
    d = r[c.i] + r[c.j] - c.overlap
    dc, _, _, _ = ch.contact_geometry(r[c.i], r[c.j], np.maximum(d, 1e-300), sim.dim, sim.mat.thickness)
    return 0.5 * dc


def install_bonds(sim, cement_volume, c=None) -> dict:
    """Parallel bonds from the cement volume of each contact of ``sim.contacts`` (same order):
    A from :func:`neck_area` on the current geometry, set stress-free (``sim.set_bond_areas``).
    Returns {"n_bonds", "n_capped", "cement_volume", "bond_area"} (sums over contacts)."""
    c = sim.contacts if c is None else c
    V = np.asarray(cement_volume, dtype=float)
    require(V.shape == (len(c),), f"cement_volume has shape {V.shape}: give one entry per contact of sim.contacts")
    r = sim.radii
    h = contact_half_width(sim, c)
    A, capped = neck_area(V, r[c.i], r[c.j], h, sim.dim, sim.mat.thickness, sim.mat.bond_radius_factor)
    n_new = sim.set_bond_areas(A, c.index) if len(c) else 0
    return {"n_bonds": int(sim.n_bonds), "n_new": int(n_new), "n_capped": int(capped.sum()),
            "cement_volume": float(V.sum()), "bond_area": float(A.sum())}
