"""Reference drag of a square array of cylinders, independent of the mesher and the FE solver.

Transverse Stokes flow through a square array of circular cylinders (radius a, solid
fraction c) by the method of fundamental solutions: the stream function is a sum of
2-D Stokeslets and potential dipoles placed inside the central cylinder and inside its
neighbours (outside the fluid), each made even in x and odd in y by its four mirror
images, fitted by least squares to the boundary conditions of the quarter cell -- no
slip on the cylinder, a symmetry line (psi = const, psi_yy = 0) midway between rows and
a periodic plane of the fore-aft symmetric flow (psi_x = psi_xxx = 0) midway between
columns. The drag per unit length is the sum of the Stokeslet strengths inside the
central cylinder, F = -4 pi mu sum(s_x).

Why: Sangani & Acrivos (1982, Int. J. Multiphase Flow 8, 343) Table 1 is the usual
reference, but its value at c = 0.75 (F / mu U = 1.263e5) comes from a truncated
multipole series that converges slowly near contact; this solution gives 1.27532e5
there (converged to 7 digits over the source/collocation counts) and reproduces the
table to 3e-6 at c = 0.5 and 6e-5 at c = 0.7 (docs/stokes.md, "Validation").
"""

from __future__ import annotations

import numpy as np

from chemcompact_core.errors import require
from porescale.stokes import blas_threads

__all__ = ["square_array_drag"]


def _kernel(z, kind, der):
    """Derivative ``der = (p, q)`` (x^p y^q) of the stream function of one singularity at
    z = 0, from its Goursat pair psi = Im(conj(z) F(z) + G(z)).
    kind 0: x-Stokeslet  psi = y ln r;  1: y-Stokeslet  -x ln r;  2: x-dipole  y / r^2;  3: y-dipole  x / r^2."""
    iz = 1 / z
    if kind < 2:
        lz = np.log(z)
        w = 1.0 if kind == 0 else -1j
        F, F1, F2, F3 = w * -lz / 2, w * -iz / 2, w * iz ** 2 / 2, w * -iz ** 3
        G, G1, G2, G3 = w * z * lz / 2, w * (lz + 1) / 2, w * iz / 2, w * -iz ** 2 / 2
    else:
        w = -1.0 if kind == 2 else 1j
        F = F1 = F2 = F3 = 0.0
        G, G1, G2, G3 = w * iz, w * -iz ** 2, w * 2 * iz ** 3, w * -6 * iz ** 4
    zb = np.conj(z)
    if der == (0, 0):
        return np.imag(zb * F + G)
    if der == (1, 0):
        return np.imag(F + zb * F1 + G1)
    if der == (0, 1):
        return np.imag(-1j * F + 1j * zb * F1 + 1j * G1)
    if der == (0, 2):
        return np.imag(2 * F1 - zb * F2 - G2)
    if der == (3, 0):
        return np.imag(3 * F2 + zb * F3 + G3)
    raise ValueError(der)


def _columns(x, y, s, der):
    """Collocation block: derivative ``der`` at (x, y) of every symmetrised singularity at s."""
    p, q = der
    out = []
    for kind in range(4):
        col = 0.0
        for sx, sy, sg in ((1, 1, 1), (1, -1, -1), (-1, 1, 1), (-1, -1, -1)):
            z = (sx * x + 1j * sy * y)[:, None] - s[None, :]
            col = col + sg * sx ** p * sy ** q * _kernel(z, kind, der)
        out.append(col)
    return np.hstack(out)


def square_array_drag(c, n_src=24, rho=(0.6, 0.9), n_col=160):
    """Dimensionless drag per unit length F / (mu U) of the square array at solid fraction
    ``c`` (U the superficial velocity), with the fit's rms residual. Darcy: k / a^2 =
    (pi / c) / (F / mu U). ``n_src`` singularities per circle of radius ``rho`` (x a) in
    the central cylinder and its three neighbours of the quarter cell, ``n_col`` collocation
    points per boundary piece (clustered to the necks)."""
    require(0 < c < np.pi / 4, f"solid fraction {c} is outside (0, pi/4): give a non-touching square array")
    h = np.sqrt(np.pi / c) / 2          # half cell, a = 1
    t = (np.arange(n_src) + 0.5) / n_src * np.pi / 2
    src = [rr * np.exp(1j * t) for rr in rho]
    n_in = len(src) * n_src
    for cen, t0, t1, m in ((2 * h, np.pi / 2, 3 * np.pi / 2, n_src), (2j * h, np.pi, 2 * np.pi, n_src),
                           (2 * h + 2j * h, np.pi, 1.5 * np.pi, n_src // 2)):
        tt = t0 + (np.arange(m) + 0.5) / m * (t1 - t0)
        src += [cen + rr * np.exp(1j * tt) for rr in rho]
    s = np.concatenate(src)
    u = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, n_col))
    arc, top, side = (np.cos(u * np.pi / 2), np.sin(u * np.pi / 2)), (h * u, np.full(n_col, h)), (np.full(n_col, h), h * u)
    conds = [(arc, (0, 0), 0.0), (arc, (1, 0), 0.0), (arc, (0, 1), 0.0),     # no slip, psi = 0
             (top, (0, 0), 1.0), (top, (0, 2), 0.0),                          # symmetry line, Q = 2
             (side, (1, 0), 0.0), (side, (3, 0), 0.0)]                        # periodic plane
    A = np.vstack([_columns(*xy, s, der) for xy, der, _ in conds])
    b = np.concatenate([np.full(n_col, val) for _, _, val in conds])
    sc = np.linalg.norm(A, axis=0)
    with blas_threads(1):              # a small dense solve: threads only thrash on a loaded machine
        coef = np.linalg.lstsq(A / sc, b, rcond=1e-15)[0] / sc
    res = float(np.linalg.norm(A @ coef - b) / np.sqrt(len(b)))
    F = -4 * np.pi * 4 * np.sum(coef[:n_in])      # 4 mirror images, each a Stokeslet of the same sign
    return abs(F) * h, res                          # U = Q / (2 h) = 1 / h, mu = 1
