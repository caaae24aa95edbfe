"""The Taylor-Hood (P2-P1) elements, the Stokes weak forms and their assembly with scikit-fem.

Weak form (gradient form, "do-nothing" traction ``-p_ext n`` on inlet/outlet)::

    mu (grad u, grad v) - (p, div v) - (div u, q) = -p_ext (v.n)_inlet,outlet

The bilinear forms are scikit-fem's own (``skfem.models``: ``laplace``, ``mass``,
``vector_laplace``, ``divergence``); the vector Laplacian of the gradient form is
block-diagonal by component, so the solver assembles the scalar P2 Laplacian once and one
divergence block per velocity component (:func:`divergence_component`).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.sparse as sp
from skfem import (Basis, BilinearForm, ElementTetP1, ElementTetP2, ElementTriP1, ElementTriP2, ElementVector,
                   Functional, LinearForm, MeshTet, asm)
from skfem.assembly import Dofs
from skfem.helpers import dot
from skfem.models import laplace, mass, vector_laplace
from skfem.models.general import divergence

from .affine import affine_blocks

__all__ = ["ASM_CHUNK", "ChunkSum", "assemble_2d", "assemble_blocks", "assemble_vector", "component_load",
           "divergence", "divergence_component", "elements", "laplace", "mass", "normal_flux", "normal_load",
           "traction_load", "vector_laplace"]

ASM_CHUNK = 100_000  # 3-D curved-tet assembly: elements per chunk (bounds the quadrature/COO transient)


def elements(dim):
    """``(vector P2, scalar P1)``: the Taylor-Hood pair of a ``dim``-D simplex mesh."""
    if dim == 2:
        return ElementVector(ElementTriP2()), ElementTriP1()
    return ElementVector(ElementTetP2()), ElementTetP1()


@lru_cache(maxsize=None)
def divergence_component(c):
    """``(d u / d x_c, q)``: the divergence block of velocity component ``c`` (scalar P2 x P1)."""
    @BilinearForm
    def form(u, q, w):
        return u.grad[c] * q
    return form


@lru_cache(maxsize=None)
def component_load(j):
    """``(e_j, v)``: the load of a unit body force along ``j`` (and the mean of component ``j``)."""
    @LinearForm
    def form(v, w):
        return v[j]
    return form


@lru_cache(maxsize=None)
def normal_load(c, sign):
    """``sign (v, n_c)`` on facets: component ``c`` of the traction ``sign n`` on a scalar basis."""
    @LinearForm
    def form(v, w):
        return sign * v * w.n[c]
    return form


@LinearForm
def traction_load(v, w):
    """``-(v . n)``: the traction of a unit pressure on a facet (vector basis)."""
    return -dot(v, w.n)


@Functional
def normal_flux(w):
    """``u . n`` integrated over facets: the flux of the field ``u``."""
    return dot(w["u"], w.n)


def assemble_2d(mesh, dim):
    """Return (basis_u, basis_p, A (vector Laplacian), B (divergence), Mp).

    The vector Laplacian is block-diagonal by component, so A and B are assembled from
    the scalar P2 basis (10x10 instead of 30x30 local pairs in 3-D, ~5x faster) and
    scattered into the vector numbering given by ``basis_u.split_indices()``.
    """
    eu, ep = elements(dim)
    bu = Basis(mesh, eu, intorder=2)
    bs = bu.with_element(eu.elem)
    bp = bu.with_element(ep)
    As = asm(laplace, bs).tocoo()
    split = bu.split_indices()
    rows, cols, vals = [], [], []
    brows, bcols, bvals = [], [], []
    for c, ix in enumerate(split):
        rows.append(ix[As.row])
        cols.append(ix[As.col])
        vals.append(As.data)
        Bc = asm(divergence_component(c), bs, bp).tocoo()
        brows.append(Bc.row)
        bcols.append(ix[Bc.col])
        bvals.append(Bc.data)
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(bu.N, bu.N))
    B = sp.csr_matrix((np.concatenate(bvals), (np.concatenate(brows), np.concatenate(bcols))), shape=(bp.N, bu.N))
    Mp = asm(mass, bp)
    return bu, bp, A, B, Mp.tocsr()


def assemble_vector(mesh, dim):
    """Reference assembly with the vector element: ``(A, B)`` (used by the tests)."""
    eu, ep = elements(dim)
    bu = Basis(mesh, eu, intorder=2)
    bp = bu.with_element(ep)
    return asm(vector_laplace, bu).tocsr(), asm(divergence, bu, bp).tocsr()


def assemble_blocks(mesh, chunk=ASM_CHUNK):
    """3-D: scalar P2 Laplacian ``As``, divergence blocks ``B_c`` (P1 x P2, one per
    component), P1 mass ``Mp`` and the scalar P2 / P1 ``Dofs``.

    The vector Laplacian of Stokes in gradient form is ``diag(As, As, As)``, so only the
    scalar matrix is built, and each velocity component is a block of its own. Straight tets
    (the 3-D default) take :func:`porescale.stokes.affine.affine_blocks`; curved ones are
    assembled by skfem in element chunks of ``chunk`` with only the scalar bases: the vector
    P2 basis that :func:`assemble_2d` evaluates holds 30 functions x 12 values per quadrature
    point (1.7 GB at 0.5 M unknowns, kept through the solve); here the transient is bounded by
    the chunk and what stays is the matrices.
    """
    eu, ep = elements(3)
    es = eu.elem
    ds, dp_ = Dofs(mesh, es), Dofs(mesh, ep)
    if type(mesh) is MeshTet:                   # straight-sided tets: the affine fast path
        As, Bs, Mp = affine_blocks(mesh, ds.element_dofs, dp_.element_dofs, ds.N, dp_.N)
        return ds, dp_, As, Bs, Mp
    As, Mp, Bs = ChunkSum(), ChunkSum(), [ChunkSum() for _ in range(3)]
    for start in range(0, mesh.nelements, chunk):
        el = np.arange(start, min(start + chunk, mesh.nelements))
        bs = Basis(mesh, es, intorder=2, elements=el, dofs=ds, disable_doflocs=True)
        bp = Basis(mesh, ep, quadrature=bs.quadrature, elements=el, dofs=dp_, disable_doflocs=True)
        As.add(asm(laplace, bs).tocsr())
        Mp.add(asm(mass, bp).tocsr())
        for c in range(3):
            Bs[c].add(asm(divergence_component(c), bs, bp).tocsr())
        del bs, bp
    return ds, dp_, As.total(), [b.total() for b in Bs], Mp.total()


class ChunkSum:
    """Sum of per-chunk sparse matrices, merged like a binary counter (a partial sum is
    added to one of equal weight only): O(nnz log chunks) work instead of the O(nnz chunks)
    of adding each chunk to the running total, whose every ``+`` copies the whole sum."""

    def __init__(self):
        self.stack = []

    def add(self, m):
        w = 1
        while self.stack and self.stack[-1][1] <= w:
            prev, pw = self.stack.pop()
            m, w = prev + m, w + pw
        self.stack.append((m, w))

    def total(self):
        out = None
        while self.stack:
            m = self.stack.pop()[0]
            out = m if out is None else out + m
        return out
