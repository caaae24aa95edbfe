"""Parallel bond (Eq. 18): incremental elastic forces and moments, breakage at strength.

ΔF̄_n = k̄_n A Δu_n along n, ΔF̄_s = k̄_s A Δu_s with Δu = v_rel Δt, A the bond
cross-section (per contact, or from the bond radius R̄ = λ min(r_i, r_j)). The paper's
"resistance to bending" is PFC's parallel-bond moment: ΔM̄ = k̄_n I Δθ_b + k̄_s J Δθ_t with
Δθ = (ω_j − ω_i) Δt split into bending (normal to n) and twist (along n, 3-D), I and J the
second moments of a solid cross-section of the same area: 2-D a t × 2R̄ strip, R̄ = A/(2t),
I = (2/3) t R̄³ (no twist); 3-D a disk, R̄ = √(A/π), I = π R̄⁴/4, J = 2I. The stored moment
is not rotated with the contact frame (small rotations). The bond breaks when the largest
tensile stress F̄_n/A + |M̄_b| R̄/I exceeds the tensile strength or the largest shear stress
|F̄_s|/A + |M̄_t| R̄/J the shear strength.
Sign: F̄_n > 0 is tension (pulls i towards j); F̄_s and M̄ act on i (−M̄ on j).
"""

import math

from numba import njit

__all__ = ["STATE_COLUMNS", "broken", "increment", "moment_increment", "section"]

STATE_COLUMNS = 0     # per-contact state columns (dem.contact.layout): bond forces and areas have arrays of their own (``bfn``, ``bfs``, ``barea``)


@njit(cache=True, inline="always")
def increment(bfn, b0, b1, b2, vn, vt0, vt1, vt2, dt, area, kbn, kbs):
    bfn += kbn * area * vn * dt
    b0 += kbs * area * vt0 * dt
    b1 += kbs * area * vt1 * dt
    b2 += kbs * area * vt2 * dt
    return bfn, b0, b1, b2


@njit(cache=True, inline="always")
def section(area, dim, thickness):
    """(R̄, I, J) of a solid cross-section of ``area``: 2-D strip of thickness t, 3-D disk."""
    if dim == 2:
        rb = area / (2.0 * thickness)
        return rb, 2.0 / 3.0 * thickness * rb * rb * rb, 0.0
    rb = math.sqrt(area / math.pi)
    i = 0.25 * math.pi * rb ** 4
    return rb, i, 2.0 * i


@njit(cache=True, inline="always")
def moment_increment(m0, m1, m2, wr0, wr1, wr2, n0, n1, n2, dt, inertia, polar, kbn, kbs):
    """ΔM̄ on i: bending k̄_n I Δθ_b (Δθ normal to n) plus twist k̄_s J Δθ_t (along n)."""
    wn = wr0 * n0 + wr1 * n1 + wr2 * n2
    kb = kbn * inertia * dt
    kt = kbs * polar * dt
    m0 += kb * (wr0 - wn * n0) + kt * wn * n0
    m1 += kb * (wr1 - wn * n1) + kt * wn * n1
    m2 += kb * (wr2 - wn * n2) + kt * wn * n2
    return m0, m1, m2


@njit(cache=True, inline="always")
def broken(bfn, b0, b1, b2, area, sigma_c, tau_c, mb=0.0, mt=0.0, rb=0.0, inertia=1.0, polar=1.0):
    """True when the largest tensile stress F̄_n/A + |M̄_b| R̄/I > σ_c or the largest shear stress
    |F̄_s|/A + |M̄_t| R̄/J > τ_c (mb, mt: bending and twisting moment magnitudes)."""
    sig = bfn / area
    if mb > 0.0:
        sig += mb * rb / inertia
    if sig > sigma_c:
        return True
    tau = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2) / area
    if mt > 0.0 and polar > 0.0:
        tau += mt * rb / polar
    return tau > tau_c
