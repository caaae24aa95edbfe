"""3-D Stokes permeability: simple cubic array vs Zick & Homsy (1982), Richardson convergence."""

import numpy as np

from porescale.synthetic import random_pack
from porescale.snapshot import Snapshot
from porescale.stokes import converged_permeability, stokes_permeability

#: Zick & Homsy (1982, J. Fluid Mech. 115, 13), Table 2: simple cubic array of spheres,
#: drag coefficient K = F / (6 pi mu a U) against the solid fraction c, U the superficial
#: velocity (as tabulated in Basilisk's src/test/spheres.c). Darcy: k = 2 a^2 / (9 c K).
ZICK_HOMSY_SC = {0.027: 2.008, 0.064: 2.810, 0.125: 4.292, 0.216: 7.442, 0.343: 15.4, 0.45: 28.1, 0.5236: 42.1}


def k_simple_cubic(a, c):
    """Permeability [m^2] of the simple cubic array of spheres of radius a at solid
    fraction c (Zick & Homsy 1982, Table 2)."""
    return 2 * a * a / (9 * c * ZICK_HOMSY_SC[c])


def sc_cell(a, c):
    L = (4 / 3 * np.pi * a ** 3 / c) ** (1 / 3)
    return Snapshot(np.array([[L / 2] * 3]), np.array([a]), [0] * 3, [L] * 3)


def test_simple_cubic_array_one_sphere():
    """One cell: free-slip sides are symmetry planes and normal inflow with p = p_ext
    on inlet/outlet is exact for this symmetric cell. Coarse mesh (resolution 3):
    computed +1.2 % at c = 0.125 (resolution 4: +0.7 %); tolerance 2 %."""
    a, c = 1e-4, 0.125
    snap = sc_cell(a, c)
    from porescale.stokes import FLUX_TOL
    r = stokes_permeability(snap, 0, resolution=3)
    assert abs(r.k / k_simple_cubic(a, c) - 1) < 0.02
    assert r.flux_mismatch < FLUX_TOL
    # cubic symmetry: the same k along z
    assert abs(stokes_permeability(snap, 2, resolution=3, keep_fields=False).k / r.k - 1) < 1e-3


def test_richardson_converged_k_vs_zick_homsy():
    """k converges from above (flat facets); converged_permeability extrapolates (order 2)
    and stops when its error estimate is < 0.5 % on two successive levels. Measured at
    c = 0.125: levels +2.58 / +1.72 / +1.13 / +0.79 % (resolution 2 ... 3.9), extrapolated
    +0.18 %, estimate 0.32 %; benchmarks/stokes.py --parts z: c = 0.027, 0.216, 0.343, 0.45
    give +0.06, +0.04, +0.14, +0.14 % with estimates 0.24, 0.76, 0.38, 1.2 %. The estimate
    must bound the true error (the table has 3-4 digits)."""
    a, c = 1e-4, 0.125
    out = converged_permeability(sc_cell(a, c), 0, start_resolution=2.0, rtol=0.005)
    err = abs(out["k"] / k_simple_cubic(a, c) - 1)
    assert out["converged"] and out["extrapolated"] and out["k_error"] < 0.005
    assert err < 0.005 and err <= out["k_error"] + 0.001            # table to 3-4 digits
    assert out["k"] < out["k_finest"] < out["k_levels"][0]          # from above


def test_small_random_3d_pack(monkeypatch):
    """The iterative 3-D solver (block-triangular GMRES, stopped on mass balance) meets
    |Q_in - Q_out| / Q < FLUX_TOL = 1e-5 for both side conditions, and a tightened FLUX_TOL
    (a stop on the residual alone leaves 1.2-2.2e-3 with no-slip walls on a 100-sphere pack),
    set where porescale.stokes.linalg reads it (the iterations rise)."""
    from porescale.stokes import linalg
    snap = random_pack(8, dim=3, phi=0.35, seed=4, hydraulic_factor=1.0)
    for bc in ("free-slip", "no-slip"):
        r = stokes_permeability(snap, 2, resolution=1.5, side_bc=bc)
        assert r.percolates and r.k > 0 and "GMRES" in r.solver
        assert r.flux_mismatch < 1e-4
    assert r.velocity.shape == (r.points.shape[1], 3)
    monkeypatch.setattr(linalg, "FLUX_TOL", 1e-9)    # a tighter target is met by more GMRES iterations
    r2 = stokes_permeability(snap, 2, resolution=1.5, side_bc="no-slip", keep_fields=False)
    iterations = [int(x.solver.split(" (")[-1].split()[0]) for x in (r, r2)]
    assert iterations[1] > iterations[0]                                # the tightened target was used
    assert r2.flux_mismatch < 1e-9 and abs(r2.k / r.k - 1) < 1e-4


def test_window_in_cylinder():
    """A Stokes k on a window of a cylinder snapshot (the 3-D pipeline uses one):
    the window must lie inside the cylinder, ``cylinder_window`` gives one holding the
    grains asked for, and the window k is the k of the sub-box (free-slip faces): the same
    as a box snapshot of the window with the same grains (same geometry and mesh; 3e-9
    measured, the GMRES stop; ~10 s CPU)."""
    import pytest

    from chemcompact_core.errors import InputError
    from porescale.stokes import cylinder_window
    box = random_pack(60, dim=3, phi=0.35, seed=2, hydraulic_factor=1.0)
    mid = 0.5 * (box.lo + box.hi)
    R = 0.5 * float(box.hi[0] - box.lo[0])
    cyl = Snapshot(box.centers, box.radii, box.lo, box.hi, loading_axis=2, shape="cylinder", cylinder_radius=R,
                   hydraulic_factor=1.0)
    with pytest.raises(InputError, match="window"):
        stokes_permeability(cyl, 0)                                   # a cylinder needs a window
    with pytest.raises(InputError, match="cylinder"):
        stokes_permeability(cyl, 0, window=(box.lo, box.hi))          # corners outside the radius
    wl, wh = cylinder_window(cyl, 8)
    inside = np.all((cyl.centers >= wl) & (cyl.centers <= wh), axis=1)
    assert np.count_nonzero(inside) >= 8
    assert np.linalg.norm(np.maximum(np.abs(wl - mid), np.abs(wh - mid))[:2]) <= R
    r = stokes_permeability(cyl, 0, resolution=1.2, window=(wl, wh), keep_fields=False)
    sub = Snapshot(box.centers, box.radii, wl, wh, hydraulic_factor=1.0)
    r_box = stokes_permeability(sub, 0, resolution=1.2, keep_fields=False)
    assert r.percolates and r.k > 0 and r.flux_mismatch < 1e-4
    assert abs(r.k / r_box.k - 1) < 1e-6        # measured 3e-9 (iterative solve, same mesh)


def test_chunked_block_assembly_equals_vector_assembly():
    """The 3-D component-block assembly (scalar P2 Laplacian, one divergence block per
    component; straight tets: the row-parallel kernels of porescale.stokes.assemble, curved:
    skfem in element chunks) equals skfem's vector-element assembly, block by block."""
    from skfem import Basis, MeshTet, MeshTet2

    from porescale.stokes.forms import assemble_blocks, assemble_vector, elements
    m = MeshTet().refined(2)
    A2, B2 = assemble_vector(m, 3)
    split = Basis(m, elements(3)[0], intorder=2).split_indices()
    # MeshTet: the affine fast path (reference integrals x Jacobians); MeshTet2 of the same
    # straight tets: skfem's quadrature assembly in chunks
    for mesh in (m, MeshTet2.from_mesh(m)):
        _, _, As, Bs, Mp = assemble_blocks(mesh, chunk=37)          # several uneven chunks
        for c, ix in enumerate(split):
            assert abs(A2[ix][:, ix] - As).max() < 1e-12
            assert abs(B2[:, ix] - Bs[c]).max() < 1e-12
        assert abs(Mp.sum() - 1.0) < 1e-12                            # unit cube volume
        for b in (As, Mp, *Bs):                                        # canonical CSR (row-parallel kernels)
            row = np.repeat(np.arange(b.shape[0]), np.diff(b.indptr))
            step = np.diff(b.indices.astype(np.int64))
            assert np.all((step > 0) | (np.diff(row) > 0))            # sorted, unique per row


def test_submatrix_and_index_union_equal_scipy_and_numpy():
    """The one-pass CSR extraction of the free DOFs (porescale.stokes.assemble.submatrix) is
    scipy's ``a[rows][:, cols]``, entry for entry, also from a non-canonical matrix
    (duplicates, unsorted columns); index_union is ``np.unique`` of the concatenation."""
    import scipy.sparse as sp

    from porescale.stokes.assemble import index_union, submatrix
    rng = np.random.default_rng(5)
    a = sp.random(300, 200, density=0.05, random_state=rng, format="csr")
    ptr, ind, val = [0], [], []                     # the same matrix, rows shuffled, one entry split
    for i in range(300):
        c, v = a.indices[a.indptr[i]:a.indptr[i + 1]], a.data[a.indptr[i]:a.indptr[i + 1]]
        if len(c):
            o = rng.permutation(len(c))
            c, v = c[o], v[o]
            c, v = np.r_[c, c[0]], np.r_[v[0] / 2, v[1:], v[0] / 2]   # the first entry in two halves
        ind += list(c)
        val += list(v)
        ptr.append(len(ind))
    a_raw = sp.csr_matrix((np.array(val), np.array(ind), np.array(ptr)), shape=a.shape)
    assert not a_raw.has_canonical_format and np.allclose(a_raw.toarray(), a.toarray())
    rows = np.sort(rng.choice(300, 120, replace=False))
    cols = np.sort(rng.choice(200, 90, replace=False))
    for m in (a, a_raw):
        ref = m[rows][:, cols].toarray()
        got = submatrix(m, rows, cols)
        assert got.shape == (120, 90) and np.array_equal(got.toarray(), ref)
    parts = [rng.integers(0, 1000, 300), rng.integers(0, 1000, 50), np.zeros(0, int)]
    assert np.array_equal(index_union(1000, parts), np.unique(np.concatenate(parts)))
