"""Pack generation: random placement, then radius expansion to a target porosity.

Procedure (PFC-style "radius expansion", Zheng & Elsworth 2012 sec. 4.2):

1. **Radii** are drawn from a :mod:`dem.psd` distribution, either ``n`` of them or enough
   to fill the region at the target porosity (solid = (1 - porosity) x region).
2. **Placement**: random sequential addition (RSA) without overlap, largest grain first,
   at a low solid fraction (the radii shrunk by a common factor ``s0``), with a cell grid
   so each trial checks only neighbouring cells. Region: a 2-D or 3-D box, or (3-D) a
   cylinder of radius R and height H with its axis along z.
3. **Radius expansion**: all radii grow by a common factor in geometric steps; after each
   step the pack is relaxed to mechanical equilibrium *without friction* (FIRE energy
   minimisation of linear repulsive springs between grains and against the walls; a
   generation-only contact law, the DEM's own law takes over in :meth:`Pack.to_simulation`;
   the neighbour list is the engine's, :func:`dem.neighbors.build_pairs_serial`).
4. **Porosity tuning**: the factor is adjusted (secant on the measured porosity, relaxing
   after each change) until the **exact** porosity of the region (union of grains,
   overlaps counted once, :mod:`chemcompact_core.geometry`) is within ``tol`` of the target.

Targets below the frictionless jamming porosity (about 0.16-0.18 for polydisperse disks,
~0.36 for spheres) are only reached with grain overlap; the paper's 2-D runs at 10-16 %
are such packs. Generation refuses targets whose mean relative overlap would exceed
``max_overlap`` (default 0.1 of the smaller radius). Targets above jamming give a pack at
the right porosity whose grains barely touch (no force network) -- the DEM settles it
under load.

Pack generation keeps the region fixed and scales the radii (``keep="box"``, the default
when a region is given) or keeps the sampled radii and scales the region and positions
(``keep="radii"``, the default when only ``n`` is given); porosity is scale-invariant so
both give the same pack up to units.

Everything is deterministic: the random stream is ``Generator(PCG64(seed))`` and all
kernels are serial.
"""

from __future__ import annotations

import json
import math
import time as _time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from chemcompact_core.atomic import atomic_path
from chemcompact_core.errors import ConvergenceError, InputError, require

from .neighbors import build_pairs_serial as _build_pairs
from .psd import Distribution, distribution_from_config, grain_measure, make_rng, sample_radii


# Generation law: grain-wall springs as stiff as grain pairs (WALL_STIFFNESS), so a wall contact
# carrying a pair's force overlaps the wall twice as much as each grain of the pair overlaps the
# other (the engine's kn_wall is 2 kn_pair for that reason). Packs whose largest wall overlap is
# within ``max_wall_overlap`` are left as they are; one over it is relaxed again with walls
# WALL_STIFFEN x stiffer (at most MAX_WALL_STIFFEN times, re-tuning the porosity each time)
# before generation gives up with an InputError.
WALL_STIFFNESS = 1.0
WALL_STIFFEN = 4.0
MAX_WALL_STIFFEN = 3


# =============================================================================== kernels
@njit(cache=True)
def _cell_of(x, glo, h, ncell):
    c = 0
    for a in range(ncell.size):
        ia = int((x[a] - glo[a]) / h)
        if ia < 0:
            ia = 0
        if ia >= ncell[a]:
            ia = ncell[a] - 1
        c = c * ncell[a] + ia
    return c


@njit(cache=True)
def _rsa_kernel(radii, lo, hi, is_cyl, cxy, R, cand, pos, state, head, nxt, glo, h, ncell, max_attempts):
    """Place grains ``state[0]..`` using trial points ``cand[state[1]:]`` (uniform in [0,1)^dim).

    ``state`` = [next grain, next candidate, attempts on this grain]. Returns 0 when the
    candidates ran out (call again with fresh ones), 1 when all grains are placed, 2 when a
    grain failed ``max_attempts`` times.
    """
    n, dim = pos.shape
    k, ic, att = state[0], state[1], state[2]
    x = np.empty(dim)
    cc = np.zeros(3, np.int64)
    while k < n:
        if ic >= cand.shape[0]:
            state[0], state[1], state[2] = k, ic, att
            return 0
        r = radii[k]
        ok = True
        if is_cyl:
            rr = R - r
            x[0] = cxy[0] + rr * (2.0 * cand[ic, 0] - 1.0)
            x[1] = cxy[1] + rr * (2.0 * cand[ic, 1] - 1.0)
            dx0 = x[0] - cxy[0]
            dx1 = x[1] - cxy[1]
            if dx0 * dx0 + dx1 * dx1 > rr * rr:
                ok = False
            x[2] = lo[2] + r + (hi[2] - lo[2] - 2 * r) * cand[ic, 2]
        else:
            for a in range(dim):
                x[a] = lo[a] + r + (hi[a] - lo[a] - 2 * r) * cand[ic, a]
        ic += 1
        if ok:
            # cell coordinates of the trial point
            for a in range(dim):
                ia = int((x[a] - glo[a]) / h)
                if ia < 0:
                    ia = 0
                if ia >= ncell[a]:
                    ia = ncell[a] - 1
                cc[a] = ia
            z0, z1 = 0, 0
            if dim == 3:
                z0, z1 = -1, 1
            for ox in range(-1, 2):
                if not ok:
                    break
                ix = cc[0] + ox
                if ix < 0 or ix >= ncell[0]:
                    continue
                for oy in range(-1, 2):
                    if not ok:
                        break
                    iy = cc[1] + oy
                    if iy < 0 or iy >= ncell[1]:
                        continue
                    for oz in range(z0, z1 + 1):
                        c = ix * ncell[1] + iy
                        if dim == 3:
                            iz = cc[2] + oz
                            if iz < 0 or iz >= ncell[2]:
                                continue
                            c = c * ncell[2] + iz
                        j = head[c]
                        while j >= 0:
                            d2 = 0.0
                            for a in range(dim):
                                t = x[a] - pos[j, a]
                                d2 += t * t
                            s = r + radii[j]
                            if d2 < s * s:
                                ok = False
                                break
                            j = nxt[j]
                        if not ok:
                            break
        if ok:
            for a in range(dim):
                pos[k, a] = x[a]
            c = _cell_of(x, glo, h, ncell)
            nxt[k] = head[c]
            head[c] = k
            k += 1
            att = 0
        else:
            att += 1
            if att >= max_attempts:
                state[0], state[1], state[2] = k, ic, att
                return 2
    state[0], state[1], state[2] = k, ic, att
    return 1


@njit(cache=True)
def _forces(pos, radii, pi, pj, lo, hi, is_cyl, cxy, R, kw, F):
    """Linear repulsive springs: k = 1 grain-grain, ``kw`` grain-wall. Returns
    (number of grain contacts, sum of grain contact forces, max relative overlap)."""
    n, dim = pos.shape
    F[:] = 0.0
    nc = 0
    fsum = 0.0
    omax = 0.0
    for c in range(pi.size):
        i, j = pi[c], pj[c]
        d2 = 0.0
        for a in range(dim):
            t = pos[j, a] - pos[i, a]
            d2 += t * t
        s = radii[i] + radii[j]
        if d2 < s * s:
            d = math.sqrt(d2)
            ov = s - d
            if d > 0:
                for a in range(dim):
                    f = ov * (pos[j, a] - pos[i, a]) / d
                    F[i, a] -= f
                    F[j, a] += f
            nc += 1
            fsum += ov
            rel = ov / min(radii[i], radii[j])
            if rel > omax:
                omax = rel
    for i in range(n):
        r = radii[i]
        if is_cyl:
            dx = pos[i, 0] - cxy[0]
            dy = pos[i, 1] - cxy[1]
            rho = math.sqrt(dx * dx + dy * dy)
            ov = rho + r - R
            if ov > 0 and rho > 0:
                F[i, 0] -= kw * ov * dx / rho
                F[i, 1] -= kw * ov * dy / rho
            a0 = 2
        else:
            a0 = 0
        for a in range(a0, dim):
            ov = r - (pos[i, a] - lo[a])
            if ov > 0:
                F[i, a] += kw * ov
            ov = r - (hi[a] - pos[i, a])
            if ov > 0:
                F[i, a] -= kw * ov
    return nc, fsum, omax


@njit(cache=True)
def _wall_overlap(pos, radii, lo, hi, is_cyl, cxy, R):
    """(largest grain-wall overlap / the grain's radius, that grain); (0, -1) if none touches."""
    n, dim = pos.shape
    worst, k = 0.0, -1
    for i in range(n):
        r = radii[i]
        a0 = 0
        if is_cyl:
            dx = pos[i, 0] - cxy[0]
            dy = pos[i, 1] - cxy[1]
            ov = (math.sqrt(dx * dx + dy * dy) + r - R) / r
            if ov > worst:
                worst, k = ov, i
            a0 = 2
        for a in range(a0, dim):
            ov = max(r - (pos[i, a] - lo[a]), r - (hi[a] - pos[i, a])) / r
            if ov > worst:
                worst, k = ov, i
    return worst, k


@njit(cache=True)
def _fire(pos, radii, mass, lo, hi, is_cyl, cxy, R, kw, skin, ftol_abs, ftol_rel, max_iter):
    """FIRE minimisation (Bitzek et al. 2006) of the overlap energy. Returns
    (iterations, converged, contacts, sum of contact forces, max relative overlap)."""
    n, dim = pos.shape
    F = np.zeros((n, dim))
    v = np.zeros((n, dim))
    ref = pos.copy()
    pi, pj = _build_pairs(pos, radii, skin)
    nc, fsum, omax = _forces(pos, radii, pi, pj, lo, hi, is_cyl, cxy, R, kw, F)
    dt, dtmax = 0.05, 0.25
    alpha, alpha0 = 0.1, 0.1
    npos = 0
    it = 0
    conv = False
    half2 = 0.25 * skin * skin
    while it < max_iter:
        fmax2 = 0.0
        for i in range(n):
            f2 = 0.0
            for a in range(dim):
                f2 += F[i, a] * F[i, a]
            if f2 > fmax2:
                fmax2 = f2
        tol = ftol_abs
        if nc > 0:
            tol = max(tol, ftol_rel * fsum / nc)
        if fmax2 <= tol * tol:
            conv = True
            break
        P = 0.0
        for i in range(n):
            for a in range(dim):
                P += F[i, a] * v[i, a]
        if P > 0:
            npos += 1
            if npos > 5:
                dt = min(dt * 1.1, dtmax)
                alpha *= 0.99
        else:
            npos = 0
            dt *= 0.5
            alpha = alpha0
            for i in range(n):
                for a in range(dim):
                    pos[i, a] -= 0.5 * dt * v[i, a]
                    v[i, a] = 0.0
        vn2 = 0.0
        fn2 = 0.0
        for i in range(n):
            for a in range(dim):
                v[i, a] += dt * F[i, a] / mass[i]
                vn2 += v[i, a] * v[i, a]
                fn2 += F[i, a] * F[i, a]
        if fn2 > 0:
            sc = alpha * math.sqrt(vn2 / fn2)
            for i in range(n):
                for a in range(dim):
                    v[i, a] = (1 - alpha) * v[i, a] + sc * F[i, a]
        dmax2 = 0.0
        for i in range(n):
            d2 = 0.0
            for a in range(dim):
                pos[i, a] += dt * v[i, a]
                t = pos[i, a] - ref[i, a]
                d2 += t * t
            if d2 > dmax2:
                dmax2 = d2
        if dmax2 > half2:
            pi, pj = _build_pairs(pos, radii, skin)
            ref[:, :] = pos
        nc, fsum, omax = _forces(pos, radii, pi, pj, lo, hi, is_cyl, cxy, R, kw, F)
        it += 1
    return it, conv, nc, fsum, omax


@njit(cache=True)
def _contact_stats(pos, radii, skin):
    """(contact pairs (C, 2), relative overlaps) of grains that overlap."""
    pi, pj = _build_pairs(pos, radii, skin)
    n, dim = pos.shape
    keep = np.zeros(pi.size, np.bool_)
    rel = np.zeros(pi.size)
    for c in range(pi.size):
        i, j = pi[c], pj[c]
        d2 = 0.0
        for a in range(dim):
            t = pos[j, a] - pos[i, a]
            d2 += t * t
        s = radii[i] + radii[j]
        if d2 < s * s:
            keep[c] = True
            rel[c] = (s - math.sqrt(d2)) / min(radii[i], radii[j])
    out = np.empty((keep.sum(), 2), np.int64)
    ov = np.empty(keep.sum())
    m = 0
    for c in range(pi.size):
        if keep[c]:
            out[m, 0] = pi[c]
            out[m, 1] = pj[c]
            ov[m] = rel[c]
            m += 1
    return out, ov


# =============================================================================== the pack
@dataclass
class Pack:
    """A generated pack (SI units, radii in metres).

    ``shape`` is ``"box"`` (2-D or 3-D) or ``"cylinder"`` (3-D, axis z, centred at
    ``center_xy``, radius ``cylinder_radius``, between ``lo[2]`` and ``hi[2]``; ``lo``/``hi``
    then bound the cylinder). ``porosity`` is the exact measured porosity of the region.
    """

    centers: np.ndarray
    radii: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    dim: int
    shape: str = "box"
    cylinder_radius: float = 0.0
    thickness: float = 1.0
    seed: int = 0
    distribution: dict = field(default_factory=dict)
    target_porosity: float = float("nan")
    porosity: float = float("nan")
    porosity_error: float = 0.0
    radius_scale: float = 1.0          # final radii / sampled radii (keep="box")
    mean_overlap: float = 0.0          # mean contact overlap / smaller radius
    max_overlap: float = 0.0
    coordination: float = 0.0          # contacts per grain (overlapping pairs, walls excluded)
    info: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.radii.size)

    @property
    def center_xy(self) -> np.ndarray:
        return 0.5 * (self.lo[:2] + self.hi[:2])

    def contacts(self, skin_factor: float = 0.0):
        """Overlapping pairs (C, 2) and their overlaps / smaller radius."""
        rm = float(self.radii.mean())
        return _contact_stats(self.centers / rm, self.radii / rm, skin_factor)

    def measure_porosity(self, rel_tol: float = 1e-4) -> tuple[float, float]:
        """Exact porosity of the region (via :func:`dem.measure.porosity`) and its error bound."""
        from .measure import porosity

        return porosity(self.centers, self.radii, self.lo, self.hi, shape=self.shape,
                        cylinder_radius=self.cylinder_radius or None, center_xy=self.center_xy,
                        rel_tol=rel_tol, return_error=True)

    # ----------------------------------------------------------------- persistence
    def save(self, path) -> Path:
        """Write an ``.npz`` (atomically)."""
        path = Path(path)
        meta = {k: v for k, v in asdict(self).items() if k not in ("centers", "radii", "lo", "hi")}
        with atomic_path(path) as tmp:
            np.savez(tmp, centers=self.centers, radii=self.radii, lo=self.lo, hi=self.hi,
                     meta=np.array(json.dumps(meta)))
        return path

    @classmethod
    def load(cls, path) -> "Pack":
        path = Path(path)
        require(path.exists(), f"pack file {path} does not exist: give the path of a saved pack (.npz)")
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            return cls(centers=z["centers"].copy(), radii=z["radii"].copy(), lo=z["lo"].copy(),
                       hi=z["hi"].copy(), **meta)

    def write_vtk(self, path, walls_path=None) -> Path:
        """Grains as a ``.vtu`` (radius, material 0) and, optionally, the region outline."""
        from .vtk import write_particles, write_walls

        out = write_particles(path, self.centers, self.radii)
        if walls_path is not None:
            write_walls(walls_path, self.lo, self.hi, shape=self.shape,
                        cylinder_radius=self.cylinder_radius or None, center_xy=self.center_xy)
        return out

    # ----------------------------------------------------------------- DEM hand-over
    def to_simulation(self, material=None, **kwargs):
        """Build the DEM engine (:class:`dem.simulation.Simulation`) from this pack.

        Friction is whatever ``material`` says: generation was frictionless, the engine
        restores the real contact law. See :func:`to_simulation`.
        """
        return to_simulation(self, material, **kwargs)


# =============================================================================== helpers
def _check_porosity(porosity):
    require(isinstance(porosity, (int, float, np.floating)) and not isinstance(porosity, bool)
            and 0.0 < float(porosity) < 1.0,
            f"porosity {porosity!r} is not in (0, 1): give e.g. porosity=0.2")


def _region(dim, shape, lo, hi, cylinder_radius, cylinder_height):
    require(shape in ("box", "cylinder"), f"pack shape {shape!r} is not 'box' or 'cylinder': pick one")
    if shape == "cylinder":
        require(dim == 3, f"a cylinder pack needs dim=3 (got dim={dim}): use shape='box' in 2-D")
        require(cylinder_radius is not None and cylinder_height is not None
                and cylinder_radius > 0 and cylinder_height > 0,
                f"cylinder radius {cylinder_radius!r} / height {cylinder_height!r} are not positive: give both > 0")
        lo = np.array([-cylinder_radius, -cylinder_radius, 0.0])
        hi = np.array([cylinder_radius, cylinder_radius, float(cylinder_height)])
        return lo, hi, math.pi * cylinder_radius**2 * cylinder_height
    lo = np.zeros(dim) if lo is None else np.asarray(lo, float)
    hi = np.asarray(hi, float)
    require(lo.shape == (dim,) and hi.shape == (dim,),
            f"box corners {lo.tolist()} / {hi.tolist()} are not {dim}-vectors: give lo and hi with {dim} entries")
    require(np.all(hi > lo), f"box hi {hi.tolist()} is not above lo {lo.tolist()}: give hi > lo on every axis")
    return lo, hi, float(np.prod(hi - lo))


def _relax(pos, radii, mass, lo, hi, is_cyl, cxy, R, kw, ftol_rel, max_iter):
    skin = 0.3 * float(radii.min())
    return _fire(pos, radii, mass, lo, hi, is_cyl, cxy, R, kw, skin, 1e-6, ftol_rel, max_iter)


def _measure(pos, radii, lo, hi, shape, R, cxy, rel_tol):
    """Exact porosity of the region (and error bound) via dem.measure / chemcompact_core.geometry."""
    from .measure import porosity

    return porosity(pos, radii, lo, hi, shape=shape, cylinder_radius=R if shape == "cylinder" else None,
                    center_xy=cxy, rel_tol=rel_tol, return_error=True)


# =============================================================================== main entry
def generate_pack(dist: Distribution, porosity: float, *, dim: int = 2, n: int | None = None,
                  lo=None, hi=None, aspect: float = 1.0, shape: str = "box",
                  cylinder_radius: float | None = None, cylinder_height: float | None = None,
                  seed: int = 0, thickness: float = 1.0, tol: float = 0.002, keep: str | None = None,
                  max_overlap: float = 0.1, max_wall_overlap: float = 0.1, initial_solid_fraction: float | None = None,
                  n_growth_steps: int = 12, relax_tol: float = 1e-3, max_relax_iter: int = 20000,
                  max_tune: int = 12, rel_tol: float | None = None, method: str = "fire", material=None,
                  dem_options: dict | None = None, verbose: bool = False) -> Pack:
    """Generate a pack at ``porosity`` (exact, within ``tol``); see the module docstring.

    Region: give ``hi`` (and optionally ``lo``) for a box, or ``shape="cylinder"`` with
    ``cylinder_radius`` and ``cylinder_height`` (3-D), and the grains are drawn to fill it;
    or give only ``n`` and the box is sized for n grains with ``aspect`` = height / width
    (height along the last axis). ``relax_tol``: equilibrium when the largest net force on
    a grain is below ``relax_tol`` x the mean contact force.

    Guarantee: no grain overlaps a wall (or the cylinder) by more than ``max_wall_overlap`` x
    its radius (default 0.1); a pack over it is relaxed again with stiffer walls (and re-tuned),
    and if that does not help generation stops with an InputError -- never a silent bad pack.

    ``method="fire"`` (default) relaxes with the built-in frictionless energy minimiser;
    ``method="dem"`` relaxes every expansion step with the DEM engine itself
    (:class:`dem.simulation.Simulation`, ``material`` with friction set to 0 during
    generation, ``sim.scale_radii`` + ``sim.relax``), then restores the friction of
    ``material`` and relaxes once more; ``dem_options`` go to ``Simulation``. The final
    DEM state is ``pack.simulation`` (keep="box" only).
    """
    t0 = _time.perf_counter()
    require(dim in (2, 3), f"dim {dim!r} is not 2 or 3: give dim=2 (disks) or dim=3 (spheres)")
    _check_porosity(porosity)
    require(isinstance(dist, Distribution),
            f"distribution {dist!r} is not a dem.psd.Distribution: build one with dem.psd.make_distribution")
    require(tol > 0, f"porosity tolerance {tol!r} is not positive: give e.g. tol=0.002")
    require(max_wall_overlap > 0, f"max_wall_overlap {max_wall_overlap!r} is not positive: give e.g. 0.1 (of the radius)")
    require(thickness > 0, f"thickness {thickness!r} m is not positive: give thickness > 0")
    rng = make_rng(seed)
    seed_int = int(seed) if not isinstance(seed, np.random.Generator) else -1
    porosity = float(porosity)

    # ---- radii and region
    if hi is None and shape == "box":
        require(n is not None, "give the box (hi=...) or the number of grains n: one of them is needed")
        require(aspect > 0, f"aspect {aspect!r} is not positive: give height / width > 0")
        radii = sample_radii(dist, n, dim=dim, rng=rng)
        vol = float(grain_measure(radii, dim).sum()) / (1.0 - porosity)
        w = (vol / aspect) ** (1.0 / dim)
        hi = np.full(dim, w)
        hi[-1] = aspect * w
        lo, hi, vol = _region(dim, "box", None, hi, None, None)
        keep = keep or "radii"
    else:
        lo, hi, vol = _region(dim, shape, lo, hi, cylinder_radius, cylinder_height)
        if n is not None:
            radii = sample_radii(dist, n, dim=dim, rng=rng)
        else:
            radii = sample_radii(dist, target_solid=(1.0 - porosity) * vol, dim=dim, rng=rng)
        keep = keep or "box"
    require(keep in ("box", "radii"), f"keep={keep!r} is not 'box' or 'radii': pick one")
    require(method in ("fire", "dem"), f"method={method!r} is not 'fire' or 'dem': pick one")
    is_cyl = shape == "cylinder"
    R = float(cylinder_radius) if is_cyl else 0.0
    cxy = 0.5 * (lo[:2] + hi[:2])
    ext = (hi - lo) if not is_cyl else np.array([2 * R, 2 * R, hi[2] - lo[2]])
    require(2 * radii.max() < ext.min(),
            f"the largest grain (diameter {2 * radii.max():.3g} m) does not fit the region "
            f"(smallest extent {ext.min():.3g} m): enlarge the region or use smaller grains")
    order = np.argsort(-radii, kind="stable")  # largest first
    radii = radii[order]

    # ---- work in units of the mean radius
    L = float(radii.mean())
    r1 = radii / L
    lo_n, hi_n, R_n, cxy_n = lo / L, hi / L, R / L, cxy / L
    vol_n = vol / (L**dim)
    solid_n = float(grain_measure(r1, dim).sum())
    phi0 = initial_solid_fraction or (0.35 if dim == 2 else 0.22)
    s = min(1.0, (phi0 * vol_n / solid_n) ** (1.0 / dim))
    mass = r1**dim

    # ---- RSA placement, shrinking the start if it jams
    pos = np.zeros((len(r1), dim))
    for attempt in range(8):
        rs = s * r1
        h = 2.0 * rs.max()
        ncell = np.maximum(1, ((hi_n - lo_n) / h).astype(np.int64))
        hh = float(((hi_n - lo_n) / ncell).max())
        ncell = np.maximum(1, np.ceil((hi_n - lo_n) / hh).astype(np.int64))
        head = -np.ones(int(np.prod(ncell)), np.int64)
        nxt = -np.ones(len(rs), np.int64)
        state = np.zeros(3, np.int64)
        while True:
            cand = rng.random((8192, dim))
            state[1] = 0
            st = _rsa_kernel(rs, lo_n, hi_n, is_cyl, cxy_n, R_n, cand, pos, state, head, nxt, lo_n.copy(),
                             hh, ncell, 5000)
            if st != 0:
                break
        if st == 1:
            break
        s *= 0.9
    else:
        raise InputError(f"{len(r1)} grains do not fit the region even at {s:.2f} x their size: "
                         f"enlarge the region or use fewer grains")
    t_place = _time.perf_counter() - t0

    # ---- radius expansion with frictionless relaxation
    kw = [WALL_STIFFNESS]
    if method == "fire":
        def relax(rs):
            it, conv, _, _, _ = _relax(pos, rs, mass, lo_n, hi_n, is_cyl, cxy_n, R_n, kw[0], relax_tol,
                                       max_relax_iter)
            return it, conv
        sim_box = None
    else:
        sim_box = _DemRelaxer(pos, order, L, lo, hi, is_cyl, R, cxy, s * r1, material, dem_options, relax_tol,
                              max_relax_iter, thickness)
        relax = sim_box
    s_goal = 1.0
    steps = max(1, int(n_growth_steps))
    total_iter = 0
    factors = np.geomspace(s, s_goal, steps + 1)[1:] if s < s_goal else np.array([s_goal])
    for f in factors:
        it, conv = relax(f * r1)
        total_iter += it
        s = f
    t_grow = _time.perf_counter() - t0 - t_place
    _, rel = _contact_stats(pos, s * r1, 0.0)
    if rel.size and rel.mean() > 2 * max_overlap:
        phi_est = _measure(pos * L, s * r1 * L, lo, hi, shape, R, cxy, 1e-3)[0]
        raise InputError(f"porosity {porosity:g} is unreachable by radius expansion: at porosity {phi_est:.3f} "
                         f"the mean grain overlap is already {rel.mean():.2f} of the radius (limit "
                         f"max_overlap={max_overlap:g}): raise the porosity or max_overlap")

    # ---- porosity tuning on the exact measure
    rtol = rel_tol if rel_tol is not None else min(1e-4, tol / 10)
    history = []
    phi, perr = _measure(pos * L, s * r1 * L, lo, hi, shape, R, cxy, rtol)
    history.append((s, phi))
    secant_from = 0          # the secant uses only points of the current wall stiffness
    n_stiffen = 0
    k = 0
    while True:
        if abs(phi - porosity) <= tol:
            wov, _ = _wall_overlap(pos, s * r1, lo_n, hi_n, is_cyl, cxy_n, R_n)
            if wov <= max_wall_overlap or method != "fire" or n_stiffen >= MAX_WALL_STIFFEN:
                break
            # guarantee: a grain pressed through a wall -> stiffer walls, relax, re-tune
            n_stiffen += 1
            kw[0] *= WALL_STIFFEN
            it, conv = relax(s * r1)
            total_iter += it
            phi, perr = _measure(pos * L, s * r1 * L, lo, hi, shape, R, cxy, rtol)
            history.append((s, phi))
            secant_from = len(history) - 1
            continue
        if k >= max_tune:
            break
        k += 1
        if len(history) - secant_from >= 2 and abs(history[-1][1] - history[-2][1]) > 1e-12:
            (sa, pa), (sb, pb) = history[-2], history[-1]
            s_new = sb + (porosity - pb) * (sb - sa) / (pb - pa)
            s_new = min(max(s_new, 0.8 * sb), 1.25 * sb)
        else:
            s_new = s * ((1.0 - porosity) / max(1e-6, 1.0 - phi)) ** (1.0 / dim)
        s = s_new
        rs = s * r1
        it, conv = relax(rs)
        total_iter += it
        pairs, rel = _contact_stats(pos, rs, 0.0)
        mean_ov = float(rel.mean()) if rel.size else 0.0
        if mean_ov > max_overlap:
            raise InputError(f"porosity {porosity:g} is unreachable by radius expansion: at porosity {phi:.3f} "
                             f"the mean grain overlap is already {mean_ov:.2f} of the radius (limit "
                             f"max_overlap={max_overlap:g}): raise the porosity or max_overlap")
        phi, perr = _measure(pos * L, rs * L, lo, hi, shape, R, cxy, rtol)
        history.append((s, phi))
    if abs(phi - porosity) > tol:
        raise ConvergenceError(f"porosity {phi:.4f} after {max_tune} radius adjustments is not within {tol:g} "
                               f"of the target {porosity:g}: raise max_tune or tol")
    rs = s * r1
    sim = None
    if sim_box is not None:
        sim, it = sim_box.restore_friction()
        total_iter += it
        phi, perr = _measure(pos * L, rs * L, lo, hi, shape, R, cxy, rtol)
        history.append((s, phi))
    pairs, rel = _contact_stats(pos, rs, 0.0)
    mean_ov = float(rel.mean()) if rel.size else 0.0
    wov, wk = _wall_overlap(pos, rs, lo_n, hi_n, is_cyl, cxy_n, R_n)
    require(wov <= max_wall_overlap,
            f"at porosity {porosity:g} grain {int(order[wk]) if wk >= 0 else -1} overlaps a wall by {wov:.3f} of its "
            f"radius (limit max_wall_overlap={max_wall_overlap:g}, walls {kw[0] / WALL_STIFFNESS:g} x stiffened): "
            f"raise the porosity or max_wall_overlap")
    require(mean_ov <= max_overlap,
            f"porosity {porosity:g} needs a mean grain overlap of {mean_ov:.2f} of the radius (limit "
            f"max_overlap={max_overlap:g}): raise the porosity or max_overlap")

    # ---- back to SI (and to the sampled radii if keep="radii"), original grain order
    inv = np.empty_like(order)
    inv[order] = np.arange(order.size)
    centers = pos[inv] * L
    radii_out = rs[inv] * L
    if keep == "radii":
        centers = lo + (centers - lo) / s
        radii_out = radii_out / s
        hi = lo + (hi - lo) / s
        R = R / s
        scale = 1.0
    else:
        scale = s
    if is_cyl and keep == "radii":
        lo = np.array([-R, -R, lo[2]])
        hi = np.array([R, R, hi[2]])
    t_total = _time.perf_counter() - t0
    info = {"time_place_s": t_place, "time_grow_s": t_grow, "time_total_s": t_total,
            "relax_iterations": int(total_iter), "tuning": [list(map(float, h)) for h in history],
            "keep": keep, "method": method, "relax_converged": bool(conv), "max_wall_overlap": float(wov),
            "wall_stiffness": float(kw[0]), "initial_scale": float(factors[0] if factors.size else s)}
    if verbose:
        print(f"pack: {len(r1)} grains, porosity {phi:.4f} (target {porosity}), {t_total:.2f} s, "
              f"{total_iter} relax iterations")
    pairs_o = np.sort(inv[pairs], axis=1) if pairs.size else pairs
    pk = Pack(centers=np.ascontiguousarray(centers), radii=radii_out, lo=np.asarray(lo, float),
                hi=np.asarray(hi, float), dim=dim, shape=shape, cylinder_radius=R, thickness=float(thickness),
                seed=seed_int, distribution=dist.describe(), target_porosity=porosity, porosity=float(phi),
                porosity_error=float(perr), radius_scale=float(scale), mean_overlap=mean_ov,
                max_overlap=float(rel.max()) if rel.size else 0.0,
                coordination=2.0 * len(pairs_o) / len(r1), info=info)
    # method="dem": the relaxed engine state (None for keep="radii", which rescales the pack;
    # rebuild it with to_simulation). Not a dataclass field, so not saved with the pack.
    pk.simulation = sim if keep == "box" else None
    return pk


def pack_from_config(pack_cfg: dict, **kwargs) -> Pack:
    """Pack from the SI ``[pack]`` section of :func:`chemcompact.config.load_config`.

    Box: ``n_grains`` grains in a box of ``aspect`` = height/width. Cylinder (3-D):
    ``cylinder_radius`` x ``cylinder_height`` filled with grains at the target porosity.
    """
    dist = distribution_from_config(pack_cfg)
    dim = int(pack_cfg.get("dim", 2))
    common = dict(dim=dim, seed=int(pack_cfg.get("seed", 0)), thickness=float(pack_cfg.get("thickness", 1.0)))
    common.update(kwargs)
    if pack_cfg.get("shape", "box") == "cylinder":
        return generate_pack(dist, pack_cfg["porosity"], shape="cylinder",
                             cylinder_radius=pack_cfg["cylinder_radius"],
                             cylinder_height=pack_cfg["cylinder_height"], **common)
    return generate_pack(dist, pack_cfg["porosity"], n=int(pack_cfg.get("n_grains", 300)),
                         aspect=float(pack_cfg.get("aspect", 1.0)), **common)


def _walls_for(lo, hi, shape, R, cxy):
    from .walls import Walls

    if shape == "cylinder":
        return Walls.cylinder(float(R), float(lo[2]), float(hi[2]), center=tuple(map(float, cxy)))
    return Walls.box(lo, hi)


def _material(material, thickness, frictionless=False):
    import dataclasses

    from .state import Material

    if material is None:
        material = Material(thickness=thickness)
    elif isinstance(material, dict):
        material = Material.from_dict({"thickness": thickness, **material})
    require(isinstance(material, Material),
            f"material is a {type(material).__name__}: give a dem.state.Material or a dict")
    require(abs(material.thickness - thickness) <= 1e-12 * thickness,
            f"material thickness {material.thickness:g} m differs from the pack's {thickness:g} m: give the same")
    if frictionless:
        material = dataclasses.replace(material, friction=0.0, wall_friction=0.0)
    return material


class _DemRelaxer:
    """Radius-expansion relaxation with the DEM engine (friction off during generation)."""

    def __init__(self, pos, order, L, lo, hi, is_cyl, R, cxy, r_start, material, options, tol, max_steps,
                 thickness):
        from .simulation import Simulation

        # the engine holds the grains in the caller's (original) order; pos is largest-first
        self.pos, self.L, self.order = pos, L, order
        self.inv = np.empty_like(order)
        self.inv[order] = np.arange(order.size)
        self.material = _material(material, thickness)
        self.options = dict(options or {})
        self.tol, self.max_steps = max(float(tol), 1e-4), int(max(max_steps, 1000))
        self.walls = _walls_for(lo, hi, "cylinder" if is_cyl else "box", R, cxy)
        self.sim = Simulation(((pos * L)[self.inv], (r_start * L)[self.inv]), self.walls, _material(self.material, thickness, True),
                              **self.options)
        self.thickness = thickness

    def __call__(self, rs):
        self.sim.set_radii((rs * self.L)[self.inv], compensate=False)
        res = self.sim.relax(tol=self.tol, max_steps=self.max_steps, on_fail="return")
        self.pos[:] = self.sim.positions[self.order] / self.L
        return res.steps, res.converged

    def restore_friction(self):
        from .simulation import Simulation

        sim = Simulation((self.sim.positions, self.sim.radii), self.walls, self.material, **self.options)
        res = sim.relax(tol=self.tol, max_steps=self.max_steps, on_fail="return")
        self.pos[:] = sim.positions[self.order] / self.L
        return sim, res.steps


def to_simulation(pack: Pack, material=None, *, relax: bool = False, tol: float = 1e-4,
                  max_steps: int = 200_000, dt: float | None = None, overlaps: str = "elastic", **options):
    """Build a :class:`dem.simulation.Simulation` from ``pack``: its grains, and rigid walls on
    the region boundary (``Walls.box(lo, hi)`` or ``Walls.cylinder``).

    ``material`` (:class:`dem.state.Material` or dict; default ``Material``) carries the
    real contact law and friction -- generation was frictionless, so this restores friction.
    Its ``thickness`` must equal the pack's (2-D). ``relax=True`` then relaxes the pack
    under the DEM contact law (``sim.relax(tol, max_steps, on_fail="return")``).
    ``options`` go to ``Simulation`` (e.g. ``serial``, ``n_contact_state``).

    ``overlaps``: ``"elastic"`` (default) -- the generation overlaps are elastic and, below
    the jamming porosity, prestress the pack (e.g. ~70 MPa for a 16 % 2-D pack at
    E_c = 1e10 Pa); ``"chemical"`` -- every initial grain-grain and grain-wall overlap is
    booked as chemical overlap u_ch (Eq. 19, carries no force), i.e. as interpenetration
    that pressure solution already produced before loading (the paper's reading of its
    16 % starting packs, sec. 4.1), so the pack starts stress-free at the target porosity.
    """
    from .simulation import Simulation

    require(isinstance(pack, Pack), f"pack is a {type(pack).__name__}: give a dem.packing.Pack")
    require(overlaps in ("elastic", "chemical"), f"overlaps={overlaps!r} is not 'elastic' or 'chemical': pick one")
    mat = _material(material, pack.thickness)
    walls = _walls_for(pack.lo, pack.hi, pack.shape, pack.cylinder_radius, pack.center_xy)
    sim = Simulation((pack.centers.copy(), pack.radii.copy()), walls, mat, dt=dt, **options)
    if overlaps == "chemical":
        # wall contacts have no public setter: write the engine's wall store (u_ch <= delta),
        # then set the grain contacts through the API (which re-evaluates all forces)
        W = sim.wc
        act = W.delta > 0
        W.u_ch[act] = W.delta[act]
        c = sim.contacts
        if len(c):
            sim.set_u_ch(c.overlap)
    if relax:
        sim.relax(tol=tol, max_steps=max_steps, on_fail="return")
    return sim


__all__ = ["Pack", "generate_pack", "pack_from_config", "to_simulation"]
