"""The 3-D Stokes blocks on straight-sided (affine) tetrahedra: reference integrals x Jacobians.

On an affine tet the local matrices are ``|J| sum_ab (J^-1 J^-T)_ab S_ab`` (P2 Laplacian),
``|J| sum_a (J^-1)_ac R_a`` (divergence of component ``c``) and ``|J| M`` (P1 mass), with
``S``, ``R``, ``M`` integrals on the reference tetrahedron; they are summed row by row by the
parallel Numba kernels of :mod:`porescale.stokes.assemble`. The same sums as skfem's
quadrature assembly, to round-off (tested).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .assemble import stokes_blocks

__all__ = ["affine_blocks", "reference_blocks"]


@lru_cache(maxsize=1)
def reference_blocks():
    """P2-P1 reference-tetrahedron integrals (quadrature order 2, exact for these products):
    ``S[a, b, i, j] = int d_a phi_i d_b phi_j``, ``R[a, p, i] = int psi_p d_a phi_i``,
    ``M[p, q] = int psi_p psi_q`` (``phi`` P2, ``psi`` P1, skfem's local numbering)."""
    from skfem import ElementTetP1, ElementTetP2
    from skfem.quadrature import get_quadrature
    from skfem.refdom import RefTet
    X, W = get_quadrature(RefTet, 2)
    e2, e1 = ElementTetP2(), ElementTetP1()
    g2 = np.array([e2.lbasis(X, i)[1] for i in range(10)])            # (10, 3, nq)
    v1 = np.array([e1.lbasis(X, i)[0] for i in range(4)])             # (4, nq)
    S = np.einsum("iaq,jbq,q->abij", g2, g2, W)
    R = np.einsum("pq,iaq,q->api", v1, g2, W)
    M = np.einsum("pq,rq,q->pr", v1, v1, W)
    return S.reshape(9, 100), R.reshape(3, 40), M.ravel()


def affine_blocks(mesh, edofs_u, edofs_p, nu, npr):
    """``As``, ``Bs``, ``Mp`` of :func:`porescale.stokes.forms.assemble_blocks` on a
    straight-sided tet mesh (``edofs_u``, ``edofs_p``: the scalar P2 and P1 element DOFs,
    ``nu``, ``npr`` their counts)."""
    S, R, M = reference_blocks()
    return stokes_blocks(mesh.p, mesh.t, edofs_u, edofs_p, nu, npr, S, R, M)
