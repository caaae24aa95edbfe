"""The DEM simulation: particles + walls + contact model, stepped by Numba kernels.

Typical use (2-D or 3-D, same API)::

    from dem.simulation import Simulation
    from dem.walls import Walls
    from dem.state import Material
    sim = Simulation((positions, radii), Walls.box(lo, hi), Material(E_c=1e10))
    sim.set_loading("oedometric", 10e6)     # top wall (last axis) servoed to 10 MPa
    res = sim.relax(tol=1e-4)                # quasi-static equilibrium
    c = sim.contacts                         # active contacts (copies)
    sim.add_u_ch(du)                         # pressure-solution hook (Eq. 19)
    sim.set_radii(r_new)                     # grain growth, forces kept (u_ch compensation)
    sim.save("state.npz"); sim2 = Simulation.load("state.npz")   # bit-identical restart

Everything hot runs in one Numba driver (:func:`_advance`) that only returns to
Python when the Verlet list must be rebuilt (some particle moved > skin/2 since
the last build, or a wall moved > skin/2); the rebuild check sits at a fixed
point of the step, so the schedule is part of the state and restarts are
bit-identical.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from chemcompact_core.errors import ConvergenceError, InputError, require

from . import checkpoint
from . import integrate as _int
from . import neighbors as _nb
from .contact.kernel import contact_rows, pack_params, wall_sums
from .state import (
    BOND_INTACT,
    Contacts,
    Material,
    PairStore,
    Particles,
    WallStore,
    kn_pair,
    kn_wall,
    mass_inertia,
)
from .walls import KIND_PLANE, Walls, area_tables, check_servo_target, servo, wall_area

OPTIONS = ("serial", "sort", "skin", "dt_safety", "n_contact_state", "gravity", "mass_scaling", "servo_gain", "servo_vmax")
RELAX_OPTIONS = ("check_every", "on_fail", "rearrange")
GROWTH_SKIN = 0.1   # set_radii(compensate=True) rebuilds once grain growth since the last build exceeds this × skin
# Servo targets whose contact strain (overlap / radius, ~σ/E_c) is below REARRANGE_STRAIN relax by way of
# a higher stress when a direct relaxation stalls (see Simulation.relax).
REARRANGE_STRAIN = 1e-3
# keys every engine state dict has (states of older files may lack fext, top_loaded, top_weight, ids, grown)
STATE_KEYS = ("material", "params", "gravity", "csr_offs", "csr_entries", "woffs", "xref", "wref", "wforce",
              "wstiff", "wcount", "ref_lo", "ref_hi", "scalars", "counters", "servo_vmax", "vmax_user",
              "w_kind", "w_names", "p_x", "c_i", "wc_p")


@dataclass
class RelaxResult:
    """Outcome of :meth:`Simulation.relax`."""

    converged: bool
    steps: int
    ratio: float
    stress_error: float
    message: str = ""
    via_stress: float = 0.0     # > 0: the stress [Pa] the servo targets went through (low-stress relax)

    def __bool__(self) -> bool:
        return self.converged


@njit(cache=True)
def _forces(x, v, w, f, t, r, m, inertia, xref, chunk,
            pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec, offs, entries,
            wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, woffs,
            wkind, waxis, wside, wpos, wvel, wcen, params, gravity, fext, wforce, wstiff, wcount, serial):
    """Forces of the current configuration without advancing history (dt = 0)."""
    contact_rows(x, v, w, r, m, pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec,
                 wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, wkind, waxis, wside, wpos, wvel, wcen,
                 params, 0.0, serial)
    _int.update_particles(x, v, w, f, t, r, m, inertia, xref, chunk, delta, fvec, cvec, offs, entries,
                          wdelta, wfvec, wcvec, woffs, gravity, fext, 0.0, 0.0, bool(True), bool(False), bool(False), serial)
    wall_sums(r, wp, ww, wdelta, wfn, params, x.shape[1], wforce, wstiff, wcount)


@njit(cache=True)
def _advance(nsteps, resume, dt, alpha, skin, x, v, w, f, t, r, m, inertia, xref, chunk,
             pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec, offs, entries,
             wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, woffs,
             wkind, waxis, wside, wpos, wvel, wcen, wref, target, vmax, gain, kref, lo_idx, hi_idx, cyl,
             params, gravity, fext, wforce, wstiff, wcount, serial):
    """Run up to ``nsteps`` velocity-Verlet steps; stop early (mid-step) when a rebuild is due.

    Two passes per step: all contact rows (parallel), then one per-particle pass
    (gather forces, closing half kick, opening half kick and drift of the next
    step); walls and servo in between, serially. Returns (completed steps,
    rebuild needed). With ``resume`` the first step starts at the force
    evaluation (its opening kick and drift were done before the rebuild).
    """
    lim2 = 0.25 * skin * skin
    dim = x.shape[1]
    thick = params[1]
    if nsteps == 0:
        return 0, False
    s = 0
    if not resume:
        d2 = _int.update_particles(x, v, w, f, t, r, m, inertia, xref, chunk, delta, fvec, cvec, offs, entries,
                                   wdelta, wfvec, wcvec, woffs, gravity, fext, alpha, dt, bool(False), bool(False), bool(True), serial)
        wd = _wall_drift(wpos, wvel, wref, dt)
        if d2 > lim2 or wd > 0.5 * skin:
            return 0, True
    while True:
        contact_rows(x, v, w, r, m, pi, pj, delta, fn, us, u_ch, bond, bfn, bfs, barea, state, fvec, cvec,
                     wp, ww, wdelta, wfn, wus, wuch, wfvec, wcvec, wkind, waxis, wside, wpos, wvel, wcen,
                     params, dt, serial)
        last = s + 1 == nsteps
        d2 = _int.update_particles(x, v, w, f, t, r, m, inertia, xref, chunk, delta, fvec, cvec, offs, entries,
                                   wdelta, wfvec, wcvec, woffs, gravity, fext, alpha, dt, bool(True), bool(True), not last, serial)
        wall_sums(r, wp, ww, wdelta, wfn, params, dim, wforce, wstiff, wcount)
        servo(wkind, waxis, wside, wpos, wvel, target, vmax, gain, kref, wforce, wstiff,
              lo_idx, hi_idx, cyl, dim, thick, dt)
        s += 1
        if last:
            return s, False
        wd = _wall_drift(wpos, wvel, wref, dt)
        if d2 > lim2 or wd > 0.5 * skin:
            return s, True


@njit(cache=True)
def _wall_drift(wpos, wvel, wref, dt):
    wd = 0.0
    for k in range(wpos.size):
        wpos[k] += wvel[k] * dt
        dd = abs(wpos[k] - wref[k])
        wd = max(wd, dd)
    return wd


def top_layer(x, r, walls: Walls, n_samples: int = 4000):
    """The grains of the top layer and their share of the top face: at ``n_samples`` points of
    the face (2-D: evenly along x; 3-D: a grid, inside the cylinder if any) the grain whose surface
    is highest there; each grain's share is its fraction of the points. Returns (indices, shares)."""
    lo, hi = walls.bounds()
    dim = x.shape[1]
    zt = x[:, -1] + r
    cand = np.flatnonzero(zt >= zt.max() - 4.0 * float(r.max()))   # only grains near the top can be topmost
    if dim == 2:
        pts = lo[0] + (np.arange(n_samples) + 0.5) / n_samples * (hi[0] - lo[0])
        rho2 = (pts[None, :] - x[cand, 0][:, None]) ** 2
    else:
        m = int(math.ceil(math.sqrt(n_samples)))
        g = (np.arange(m) + 0.5) / m
        px, py = np.meshgrid(lo[0] + g * (hi[0] - lo[0]), lo[1] + g * (hi[1] - lo[1]))
        px, py = px.ravel(), py.ravel()
        cyl = np.flatnonzero(walls.kind == 1)
        if cyl.size:
            c, R = walls.center[cyl[0]], walls.pos[cyl[0]]
            keep = (px - c[0]) ** 2 + (py - c[1]) ** 2 < R * R
            px, py = px[keep], py[keep]
        rho2 = (px[None, :] - x[cand, 0][:, None]) ** 2 + (py[None, :] - x[cand, 1][:, None]) ** 2
    h2 = r[cand][:, None] ** 2 - rho2
    surf = np.where(h2 >= 0, x[cand, -1][:, None] + np.sqrt(np.maximum(h2, 0.0)), -np.inf)
    hit = np.isfinite(surf.max(axis=0))
    owner = cand[np.argmax(surf[:, hit], axis=0)]
    p, count = np.unique(owner, return_counts=True)
    return p.astype(np.int64), count / count.sum()


def _as_particles(particles) -> Particles:
    if isinstance(particles, Particles):
        return Particles.create(particles.x, particles.r, particles.v, particles.material)
    if isinstance(particles, dict):
        known = ("positions", "radii", "velocities", "material_ids")
        for k in particles:
            require(k in known, f"unknown particle field {k!r}: use {', '.join(known)}")
        return Particles.create(**particles)
    require(isinstance(particles, (tuple, list)) and len(particles) == 2,
            "particles must be a Particles object, a dict or a (positions, radii) pair: give one of these")
    return Particles.create(particles[0], particles[1])


class Simulation:
    """DEM of disks (2-D) or spheres (3-D) between rigid walls.

    Parameters: ``particles`` (:class:`~dem.state.Particles`, ``(positions, radii)``
    or a dict), ``walls`` (:class:`~dem.walls.Walls`), ``material``
    (:class:`~dem.state.Material` or dict), ``dt`` (None: automatic critical step).
    Options: ``serial`` (plain loops instead of threads; default: N < 20000; results
    are identical), ``sort`` (hold the particles in cell order for memory locality,
    default False; then particle k of every array is input particle ``ids[k]``), ``skin`` (Verlet skin, default 0.25 r_min), ``dt_safety`` (0.2),
    ``n_contact_state`` (columns of the per-contact float state, 0),
    ``gravity`` (vector, default 0), ``mass_scaling`` (density scaling so every
    particle is stable at ``dt``, default False), ``servo_gain`` (α_s = 0.5),
    ``servo_vmax`` (servo velocity cap, default 0.005 r_min / dt).
    """

    def __init__(self, particles, walls: Walls, material: Material | dict | None = None, dt: float | None = None,
                 **options):
        for k in options:
            require(k in OPTIONS, f"unknown Simulation option {k!r}: use one of {', '.join(OPTIONS)}")
        self.p = _as_particles(particles)
        require(isinstance(walls, Walls), f"walls is a {type(walls).__name__}: give a dem.walls.Walls (Walls.box or Walls.cylinder)")
        require(walls.dim == self.p.dim,
                f"walls are {walls.dim}-D but particles are {self.p.dim}-D: give walls and particles of the same dimension")
        self.walls = copy.deepcopy(walls)       # the Simulation moves its walls: never share them
        walls = self.walls
        if material is None:
            material = Material()
        elif isinstance(material, dict):
            material = Material.from_dict(material)
        require(isinstance(material, Material), f"material is a {type(material).__name__}: give a dem.state.Material or a dict")
        self.mat = material
        outside = np.flatnonzero(~walls.inside(self.p.x))
        require(outside.size == 0,
                f"particle {outside[0] if outside.size else 0} at {self.p.x[outside[0]] if outside.size else ''} is outside the walls: "
                "place every centre inside the box/cylinder")
        # spatial sort: the engine holds particles in cell order, ids[k] = input index of particle k
        if options.get("sort", False):
            order = _nb.spatial_order(self.p.x, self.p.r)
            q = self.p
            self.p = Particles.create(q.x[order], q.r[order], q.v[order], q.material[order])
            self.ids = order.astype(np.int64)
        else:
            self.ids = np.arange(self.n, dtype=np.int64)
        rmin = float(self.p.r.min())
        self.skin = float(options.get("skin", 0.25 * rmin))
        require(math.isfinite(self.skin) and self.skin > 0, f"skin {self.skin:g} m is not positive: give skin > 0")
        self.dt_safety = float(options.get("dt_safety", 0.2))
        require(0 < self.dt_safety <= 1, f"dt_safety {self.dt_safety:g} is outside (0, 1]: give a safety factor in (0, 1]")
        self.n_state = int(options.get("n_contact_state", 0))
        require(self.n_state >= 0, f"n_contact_state {self.n_state} is negative: give >= 0")
        g = np.zeros(3)
        if options.get("gravity") is not None:
            gg = np.asarray(options["gravity"], dtype=float)
            require(gg.shape == (self.dim,) and bool(np.all(np.isfinite(gg))),
                    f"gravity {options['gravity']!r} is invalid: give a finite vector of length {self.dim}")
            g[: self.dim] = gg
        self.gravity = g
        self.fext = np.zeros((self.n, 3))            # applied external force per particle (set_top_force)
        self.top_loaded = np.zeros(0, np.int64)      # particles carrying it; they set the sample top (box)
        self.top_weight = np.zeros(0)                # their shares of the force
        self.mass_scaling = bool(options.get("mass_scaling", False))
        ser = options.get("serial")
        self.serial = bool(self.n < _nb.SERIAL_BELOW if ser is None else ser)
        self.walls.gain = float(options.get("servo_gain", self.walls.gain))
        require(0 < self.walls.gain <= 1, f"servo_gain {self.walls.gain:g} is outside (0, 1]: give 0 < gain <= 1")
        self._servo_vmax = options.get("servo_vmax")
        self._vmax_user = None                          # per-wall servo velocity caps given to set_servo
        self.params = pack_params(self.mat)
        self.with_bonds = False
        self._update_mass()
        if dt is None:
            dt = self.critical_dt()
        else:
            dt = float(dt)
            require(math.isfinite(dt) and dt > 0, f"dt {dt:g} s is not positive: give dt > 0 or None for the critical step")
        self._dt = dt
        if self.mass_scaling:
            self._update_mass()
        self._time_base = 0.0
        self._steps_base = 0
        self.nsteps = 0
        self.n_rebuilds = 0
        nw = self.walls.n
        self.wforce = np.zeros(nw)
        self.wstiff = np.zeros(nw)
        self.wcount = np.zeros(nw, np.int64)
        self._chunk = np.zeros(min(_int.NCHUNK, self.n))
        self.pairs = PairStore.empty(0, self.dim, self.n_state, False)
        self.wc = WallStore.empty(0, self.dim)
        self._vmax_auto()
        self._rebuild()
        self._eval_forces()
        lo, hi = self.box()
        self._ref_lo, self._ref_hi = lo.copy(), hi.copy()

    # ------------------------------------------------------------------ basics
    @property
    def dim(self) -> int:
        return self.p.dim

    @property
    def n(self) -> int:
        return self.p.n

    @property
    def positions(self) -> np.ndarray:
        return self.p.x

    @property
    def velocities(self) -> np.ndarray:
        return self.p.v

    @property
    def radii(self) -> np.ndarray:
        return self.p.r

    @property
    def dt(self) -> float:
        return self._dt

    @dt.setter
    def dt(self, value: float):
        value = float(value)
        require(math.isfinite(value) and value > 0, f"dt {value:g} s is not positive: give dt > 0")
        self._time_base = self.time
        self._steps_base = self.nsteps
        self._dt = value
        self._vmax_auto()

    @property
    def time(self) -> float:
        """Simulated mechanical time [s] (time_base + steps since the last dt change × dt)."""
        return self._time_base + (self.nsteps - self._steps_base) * self._dt

    def critical_dt(self) -> float:
        """Critical step of the current radii and (unscaled) masses."""
        m, inertia = mass_inertia(self.p.r, self.dim, self.mat.density, self.mat.thickness)
        return _int.critical_dt(self.p.r, m, inertia, self.dim, self.mat, self.dt_safety)

    def _update_mass(self):
        m, inertia = mass_inertia(self.p.r, self.dim, self.mat.density, self.mat.thickness)
        if self.mass_scaling and hasattr(self, "_dt"):
            m, inertia = _int.scaled_masses(self.p.r, m, inertia, self.dim, self.mat, self._dt, self.dt_safety)
        self.p.m[:] = m
        self.p.inertia[:] = inertia

    def _vmax_auto(self):
        rmin = float(self.p.r.min())
        vm = self._servo_vmax if self._servo_vmax is not None else 0.005 * rmin / self._dt
        user = self._vmax_user
        self.walls.vmax[:] = float(vm) if user is None else np.where(np.isnan(user), float(vm), user)
        self.kref = float(kn_wall(np.mean(self.p.r), self.dim, self.mat.E_c, self.mat.thickness, self.mat.kn))

    # ------------------------------------------------------------ neighbours
    def _rebuild(self):
        x, r = self.p.x, self.p.r
        self.csr_offs = self.csr_entries = None          # free before building the new lists (peak memory)
        self.pairs = _nb.rebuild_pairs(x, r, self.skin, self.pairs, self.n_state, self.with_bonds, self.serial)
        self.csr_offs, self.csr_entries = _nb.build_csr(self.pairs.i, self.pairs.j, self.n)
        self.wc = _nb.rebuild_walls(x, r, self.skin, self.walls, self.wc, self.serial)
        self.woffs = _nb.wall_offsets(self.wc.p, self.n)
        self.xref = x.copy()
        self.wref = self.walls.pos.copy()
        self._grown = 0.0
        self.n_rebuilds += 1

    def _kernel_args(self):
        p, P, W, wl = self.p, self.pairs, self.wc, self.walls
        return (p.x, p.v, p.w, p.f, p.t, p.r, p.m, p.inertia, self.xref, self._chunk,
                P.i, P.j, P.delta, P.fn, P.us, P.u_ch, P.bond, P.bfn, P.bfs, P.barea, P.state, P.fvec, P.cvec,
                self.csr_offs, self.csr_entries, W.p, W.w, W.delta, W.fn, W.us, W.u_ch, W.fvec, W.cvec, self.woffs,
                wl.kind, wl.axis, wl.side, wl.pos, wl.vel, wl.center)

    def _eval_forces(self):
        """Forces of the current configuration without advancing history (dt = 0)."""
        _forces(*self._kernel_args(), self.params, self.gravity, self.fext, self.wforce, self.wstiff, self.wcount,
                self.serial)

    # ------------------------------------------------------------------ step
    def step(self, n: int = 1) -> None:
        """Advance ``n`` time steps."""
        require(isinstance(n, (int, np.integer)) and n >= 0, f"step count {n!r} is invalid: give an integer >= 0")
        n = int(n)
        wl = self.walls
        lo_idx, hi_idx, cyl = area_tables(wl)
        done = 0
        resume = False
        while done < n:
            a = self._kernel_args()
            # grain growth since the build used up part of the Verlet skin (set_radii without a rebuild)
            k, need = _advance(n - done, resume, self._dt, self.mat.local_damping, self.skin - 2.0 * self._grown, *a[:10],
                               *a[10:34], *a[34:40], self.wref, wl.target, wl.vmax, wl.gain, self.kref,
                               lo_idx, hi_idx, cyl, self.params, self.gravity, self.fext, self.wforce, self.wstiff,
                               self.wcount, self.serial)
            done += k
            self.nsteps += k
            resume = False
            del a                       # drop references to the old lists before rebuilding (peak memory)
            if need:
                self._rebuild()
                resume = True
        if not np.all(np.isfinite(self.p.x)):
            raise ConvergenceError(f"positions became non-finite at step {self.nsteps}: reduce dt (now {self._dt:.3e} s)")

    # ------------------------------------------------------------ contacts
    def _active(self) -> np.ndarray:
        P = self.pairs
        return np.flatnonzero((P.delta > 0) | (P.bond == BOND_INTACT))

    @property
    def contacts(self) -> Contacts:
        """Active particle–particle contacts (copies), sorted by (i, j)."""
        P = self.pairs
        idx = self._active()
        i, j = P.i[idx], P.j[idx]
        branch = self.p.x[j] - self.p.x[i]
        dist = np.linalg.norm(branch, axis=1)
        normal = branch / np.maximum(dist, 1e-300)[:, None]
        force = P.fvec[idx]
        ft = force + P.fn[idx, None] * normal
        if self.with_bonds:
            ft -= P.bfn[idx, None] * normal + P.bfs[idx, : self.dim]
        return Contacts(i=i.copy(), j=j.copy(), normal=normal, branch=branch, overlap=P.delta[idx].copy(),
                        u_ch=P.u_ch[idx].copy(), fn=P.fn[idx].copy(), ft=ft, force=force.copy(),
                        kn=kn_pair(self.p.r[i], self.p.r[j], self.dim, self.mat.E_c, self.mat.thickness, self.mat.kn),
                        bond=P.bond[idx].copy(), state=P.state[idx].copy(), index=idx)

    @property
    def wall_contacts(self) -> dict:
        """Active particle–wall contacts: particle, wall index, overlap, normal force, force on particle,
        chemical overlap, and ``index`` (rows for :meth:`add_wall_u_ch`, valid until the next rebuild)."""
        W = self.wc
        idx = np.flatnonzero(W.delta > 0)
        return {"particle": W.p[idx].copy(), "wall": W.w[idx].copy(), "overlap": W.delta[idx].copy(),
                "fn": W.fn[idx].copy(), "force": W.fvec[idx].copy(), "u_ch": W.u_ch[idx].copy(), "index": idx}

    def _check_aligned(self, values, name, index=None, cols=None):
        if index is None:
            index = self._active()
        a = np.asarray(values, dtype=float)
        shape = (index.size,) if cols is None else (index.size, cols)
        if a.ndim == 0 and cols is None:
            a = np.full(index.size, float(a))
        require(a.shape == shape, f"{name} has shape {a.shape}: give {shape}, one row per contact of sim.contacts")
        require(bool(np.all(np.isfinite(a))), f"{name} contains NaN or inf: give finite values")
        return index, a

    def set_u_ch(self, u_ch, index=None) -> None:
        """Set the chemical overlap (Eq. 19) of the contacts of ``sim.contacts`` (same order)."""
        idx, a = self._check_aligned(u_ch, "u_ch", index)
        require(bool(np.all(a >= 0)), f"u_ch {a.min():.3e} m is negative: give u_ch >= 0")
        self.pairs.u_ch[idx] = a
        self._eval_forces()

    def add_u_ch(self, du, index=None) -> None:
        """Add Δu_ch (m) to the contacts of ``sim.contacts`` (same order); forces update at once."""
        idx, a = self._check_aligned(du, "du_ch", index)
        self.pairs.u_ch[idx] = np.maximum(self.pairs.u_ch[idx] + a, 0.0)
        self._eval_forces()

    def add_wall_u_ch(self, du, index=None) -> None:
        """Add Δu_ch (m) to the particle–wall contacts of ``sim.wall_contacts`` (same order, or its
        ``index``); clipped at 0; forces update at once."""
        W = self.wc
        if index is None:
            index = np.flatnonzero(W.delta > 0)
        idx, a = self._check_aligned(du, "wall du_ch", np.asarray(index, dtype=np.int64))
        W.u_ch[idx] = np.maximum(W.u_ch[idx] + a, 0.0)
        self._eval_forces()

    def add_contact_state_columns(self, n_state: int) -> None:
        """Grow the per-contact float state to ``n_state`` columns (new columns 0; existing kept)."""
        require(isinstance(n_state, (int, np.integer)) and n_state >= 0,
                f"n_contact_state {n_state!r} is invalid: give an integer >= 0")
        if n_state <= self.n_state:
            return
        st = np.zeros((len(self.pairs.i), int(n_state)))
        st[:, : self.n_state] = self.pairs.state
        self.n_state = int(n_state)
        self.pairs.state = st

    def set_contact_state(self, state, index=None) -> None:
        """Set the per-contact float state (M, n_contact_state) of ``sim.contacts``."""
        idx, a = self._check_aligned(state, "contact state", index, cols=self.n_state)
        self.pairs.state[idx] = a

    def bond(self, max_gap: float = 0.0) -> int:
        """Install parallel bonds (Eq. 18) on every pair with gap <= ``max_gap``; returns the number of new bonds."""
        require(math.isfinite(max_gap) and max_gap >= 0, f"max_gap {max_gap!r} is invalid: give a gap >= 0 m")
        self._enable_bonds()
        P = self.pairs
        sel = (P.delta > -max_gap) & (P.bond == 0)
        P.bond[sel] = BOND_INTACT
        P.bfn[sel] = 0.0
        P.bfs[sel] = 0.0
        P.barea[sel] = 0.0
        self._eval_forces()
        return int(sel.sum())

    def _enable_bonds(self) -> None:
        if not self.with_bonds:
            self.with_bonds = True
            m = len(self.pairs.i)
            self.pairs.bfn = np.zeros(m)
            nrot = 1 if self.dim == 2 else 3
            self.pairs.bfs = np.zeros((m, self.dim + nrot))     # shear force, then the bond moment
            self.pairs.barea = np.zeros(m)
            self.pairs.cvec = np.zeros((m, 2 * nrot))           # n × f, then the bond moment on i

    def set_bond_areas(self, area, index=None) -> int:
        """Parallel bonds (Eq. 18) of cross-section ``area`` [m²] on the contacts of ``sim.contacts``
        (same order, or their ``index``): a contact with area > 0 and no bond gets an intact bond with
        zero initial force (a stress-free cement); an intact bond gets the new area (its force is kept:
        Eq. 18 is incremental); area 0 leaves a contact as it is, broken bonds stay broken.
        Returns the number of new bonds. (``sim.bond`` bonds use A from λ·min(r_i, r_j) instead.)"""
        idx, a = self._check_aligned(area, "bond area", None if index is None else np.asarray(index, np.int64))
        require(bool(np.all(a >= 0)), f"bond area {a.min():.3e} m2 is negative: give areas >= 0")
        self._enable_bonds()
        P = self.pairs
        on = a > 0
        new = idx[on & (P.bond[idx] == 0)]
        grow = idx[on & (P.bond[idx] != 2)]
        P.bond[new] = BOND_INTACT
        P.bfn[new] = 0.0
        P.bfs[new] = 0.0
        P.barea[grow] = a[on & (P.bond[idx] != 2)]
        self._eval_forces()
        return int(new.size)

    def bond_areas(self) -> np.ndarray:
        """Cross-section [m²] of the intact bond of each contact of ``sim.contacts`` (0: none)."""
        P = self.pairs
        idx = self._active()
        if not self.with_bonds:
            return np.zeros(idx.size)
        return np.where(P.bond[idx] == BOND_INTACT, P.barea[idx], 0.0)

    @property
    def n_bonds(self) -> int:
        return int(np.sum(self.pairs.bond == BOND_INTACT))

    # --------------------------------------------------------------- radii
    def set_radii(self, new_radii, compensate: bool = True) -> None:
        """Change radii (masses and inertia follow) and rebuild the neighbour list.

        Grain growth with ``compensate`` skips the rebuild while the growth since the last one is
        below GROWTH_SKIN of the skin; the Verlet check of :meth:`step` then uses the skin left.

        With ``compensate`` (grain growth by reprecipitation) each existing contact
        gets the fictitious extra overlap in its chemical overlap so its force does
        not jump: u_ch' = δ' − (δ − u_ch) k_n/k_n' (= u_ch + Δr_i + Δr_j when k_n is
        unchanged); tangential springs are rescaled by k_s/k_s'. Wall contacts alike.
        Without ``compensate`` (pack generation by radius expansion) overlaps and
        forces simply follow the new radii.
        """
        r_new = np.asarray(new_radii, dtype=float)
        require(r_new.shape == (self.n,), f"new radii have shape {r_new.shape}: give one radius per particle ({self.n})")
        require(bool(np.all(np.isfinite(r_new))), "new radii contain NaN or inf: give finite radii")
        k = int(np.argmin(r_new))
        require(r_new[k] > 0, f"radius {r_new[k]:.3e} m of particle {k} is not positive: give radii > 0")
        r_old = self.p.r.copy()
        if compensate:
            d, E, th, kl = self.dim, self.mat.E_c, self.mat.thickness, self.mat.kn
            P = self.pairs
            act = self._active()
            i, j = P.i[act], P.j[act]
            kn0 = kn_pair(r_old[i], r_old[j], d, E, th, kl)
            kn1 = kn_pair(r_new[i], r_new[j], d, E, th, kl)
            d0 = P.delta[act]
            d1 = d0 + (r_new[i] - r_old[i]) + (r_new[j] - r_old[j])
            mech = np.maximum(d0 - P.u_ch[act], 0.0)
            P.u_ch[act] = np.where(mech > 0, d1 - mech * kn0 / kn1, P.u_ch[act] + d1 - d0)
            P.us[act] *= (kn0 / kn1)[:, None]
            W = self.wc
            wa = np.flatnonzero(W.delta > 0)
            pw = W.p[wa]
            k0 = kn_wall(r_old[pw], d, E, th, kl)
            k1 = kn_wall(r_new[pw], d, E, th, kl)
            dd0 = W.delta[wa]
            dd1 = dd0 + r_new[pw] - r_old[pw]
            wm = np.maximum(dd0 - W.u_ch[wa], 0.0)
            W.u_ch[wa] = np.where(wm > 0, dd1 - wm * k0 / k1, W.u_ch[wa] + dd1 - dd0)
            W.us[wa] *= (k0 / k1)[:, None]
        growth = max(float(np.max(r_new - r_old)), 0.0) if r_new.size else 0.0
        self.p.r[:] = r_new
        self._update_mass()
        self._vmax_auto()
        # the Verlet check of step() with the skin the growth leaves: a pair or wall missing from the
        # lists needs a particle (or wall) to have moved skin/2 - growth since the build
        grown = self._grown + growth
        left = 0.5 * self.skin - grown
        moved = float(np.sqrt(np.max(np.sum((self.p.x - self.xref) ** 2, axis=1)))) if self.n else 0.0
        drift = float(np.max(np.abs(self.walls.pos - self.wref))) if self.walls.n else 0.0
        if compensate and grown <= GROWTH_SKIN * self.skin and moved < left and drift < left:
            self._grown = grown         # the neighbour lists still hold every pair that can touch
        else:
            self._rebuild()
        self._eval_forces()

    def scale_radii(self, factor: float) -> None:
        """Multiply all radii by ``factor`` without u_ch compensation (radius expansion for packing)."""
        require(isinstance(factor, (int, float, np.floating)) and math.isfinite(factor) and factor > 0,
                f"radius factor {factor!r} is invalid: give a positive finite factor")
        self.set_radii(self.p.r * float(factor), compensate=False)

    def set_positions(self, x, wall_positions=None, rebuild: bool = True) -> None:
        """Move particles (e.g. Eq. 19 displacements) and optionally the walls (``wall_positions``:
        one entry per wall, as ``walls.pos``: plane coordinate or cylinder radius); history kept.

        With ``rebuild`` (default) the neighbour list is rebuilt and forces re-evaluated. With
        ``rebuild=False`` the stored overlaps stay those of the old configuration until the next
        :meth:`set_radii`, :meth:`step` or rebuild (e.g. so that ``set_radii(compensate=True)``
        compensates the pre-move overlaps, with at most one rebuild); the Verlet displacement check
        of :meth:`step` covers the move.
        """
        x = np.asarray(x, dtype=float)
        require(x.shape == self.p.x.shape, f"positions have shape {x.shape}: give {self.p.x.shape}")
        require(bool(np.all(np.isfinite(x))), "positions contain NaN or inf: give finite coordinates")
        wl = self.walls
        pos_old = wl.pos.copy()
        if wall_positions is not None:
            wp = np.asarray(wall_positions, dtype=float)
            require(wp.shape == (wl.n,), f"wall positions have shape {wp.shape}: give one per wall ({wl.n})")
            require(bool(np.all(np.isfinite(wp))), "wall positions contain NaN or inf: give finite positions")
            wl.pos[:] = wp
            lo, hi = wl.bounds()
            if not bool(np.all(hi > lo)):
                wl.pos[:] = pos_old
                raise InputError("wall positions give an empty sample (hi <= lo): keep the walls apart")
        out = np.flatnonzero(~wl.inside(x))
        if out.size:
            wl.pos[:] = pos_old
        require(out.size == 0, f"particle {out[0] if out.size else 0} would be outside the walls: keep centres inside")
        self.p.x[:] = x
        if rebuild:
            self._rebuild()
            self._eval_forces()

    # --------------------------------------------------------------- walls
    def set_servo(self, wall, target_stress: float, vmax: float | None = None) -> None:
        """Servo ``wall`` (name like ``"z+"`` or index) to a compressive normal stress [Pa]."""
        k = self.walls.index(wall)
        require(self.walls.kind[k] == KIND_PLANE, f"wall {self.walls.names[k]!r} is the cylinder: only planar walls can be servoed")
        self.walls.target[k] = check_servo_target(target_stress)
        if vmax is not None:
            require(math.isfinite(vmax) and vmax > 0, f"servo vmax {vmax!r} is invalid: give a velocity > 0 m/s")
            if self._vmax_user is None:
                self._vmax_user = np.full(self.walls.n, np.nan)
            self._vmax_user[k] = float(vmax)
            self.walls.vmax[k] = float(vmax)

    def clear_servo(self, wall=None) -> None:
        """Stop servoing one wall (or all) and hold it (velocity 0)."""
        ks = range(self.walls.n) if wall is None else [self.walls.index(wall)]
        for k in ks:
            self.walls.target[k] = np.nan
            self.walls.vel[k] = 0.0

    def set_wall_velocity(self, wall, velocity: float) -> None:
        """Move a (non-servoed) planar wall at a constant velocity along its axis [m/s]."""
        k = self.walls.index(wall)
        require(math.isfinite(velocity), f"wall velocity {velocity!r} is not finite: give a finite velocity")
        require(self.walls.kind[k] == KIND_PLANE, "the cylinder wall is fixed: move the platens instead")
        self.walls.target[k] = np.nan
        self.walls.vel[k] = float(velocity)

    def set_loading(self, mode: str, stress: float) -> None:
        """Loading mode: ``"oedometric"`` (= ``"uniaxial_strain"``: lateral walls and bottom fixed,
        top wall of the last axis servoed) or ``"isotropic"`` (all planar walls servoed)."""
        modes = ("oedometric", "uniaxial_strain", "isotropic")
        require(mode in modes, f"unknown loading mode {mode!r}: use one of {', '.join(modes)}")
        stress = check_servo_target(stress)
        self.clear_servo()
        if mode == "isotropic":
            require(self.walls.geometry == "box", "isotropic loading needs a box: use 'oedometric' in a cylinder")
            for k in range(self.walls.n):
                self.set_servo(k, stress)
        else:
            top = f"{'xyz'[self.dim - 1]}+"
            self.set_servo(top, stress)

    def set_top_force(self, total_force: float, particles=None, weights=None) -> np.ndarray:
        """Table 3 loading (paper: "Loading Applied on the Top Particles"): a fixed total force
        [N] along −(last axis) on the top particles instead of the top wall's stress servo.

        Default particles: the top layer, every grain that is the topmost one somewhere over the
        top face (:func:`top_layer`), each with the share of the force of the width (2-D) or area
        (3-D) of the face it covers, so the load is a uniform pressure σ = F/A on the free
        surface; ``particles`` (engine indices) with ``weights`` (default equal) set it by hand.
        The top wall stops being servoed and is moved up out of reach (2 r_max + skin), and
        :meth:`box` takes the sample top as the share-weighted mean top (centre + radius) of the
        loaded grains: porosity and strain are measured below that surface. Oedometric only
        (fixed lateral walls: a lateral servo would take its area from the moved wall).
        ``total_force = 0`` removes the load (the wall stays where it is). Returns the loaded
        particles."""
        require(isinstance(total_force, (int, float, np.floating)) and math.isfinite(total_force)
                and total_force >= 0, f"total force {total_force!r} N is invalid: give a force >= 0 N")
        wl = self.walls
        a = self.dim - 1
        top = wl.index(f"{'xyz'[a]}+")
        other = np.delete(wl.target, top)
        require(not np.any(other > 0), "top-particle loading needs fixed lateral walls: use oedometric loading "
                "(no other wall servoed)")
        self.fext[:] = 0.0
        if total_force == 0:
            self.top_loaded, self.top_weight = np.zeros(0, np.int64), np.zeros(0)
            self._eval_forces()
            return self.top_loaded
        if particles is None:
            p, w = top_layer(self.p.x, self.p.r, wl)
        else:
            p = np.asarray(particles, dtype=np.int64)
            require(p.size > 0 and np.unique(p).size == p.size, "top particles are empty or repeated: give "
                    "distinct particle indices")
            w = np.ones(p.size) if weights is None else np.asarray(weights, dtype=float)
            require(w.shape == p.shape and bool(np.all(w > 0)), "top-particle weights must be positive, one "
                    "per particle")
        require(p.min() >= 0 and p.max() < self.n, f"top particles out of range: give indices 0..{self.n - 1}")
        w = w / w.sum()
        self.fext[p, a] = -float(total_force) * w
        self.top_loaded, self.top_weight = p, w
        self.clear_servo(top)
        pos = wl.pos.copy()
        pos[top] += 2.0 * float(self.p.r.max()) + self.skin
        self.set_positions(self.p.x.copy(), wall_positions=pos)
        return p

    @property
    def top_force(self) -> float:
        """Total applied external force on the top particles [N] (0: servo or no load)."""
        return float(-self.fext[:, self.dim - 1].sum())

    def wall_stress(self) -> dict:
        """Compressive normal stress on each wall [Pa], by name (2-D: force / (length × thickness))."""
        lo_idx, hi_idx, cyl = area_tables(self.walls)
        wl = self.walls
        return {wl.names[k]: float(self.wforce[k] / wall_area(k, wl.kind, wl.axis, wl.pos, lo_idx, hi_idx, cyl,
                                                             self.dim, self.mat.thickness))
                for k in range(wl.n)}

    def wall_forces(self) -> dict:
        """Total force the particles exert on each wall (vector, N), by name."""
        out = {name: np.zeros(self.dim) for name in self.walls.names}
        W = self.wc
        tot = np.zeros((self.walls.n, self.dim))
        np.add.at(tot, W.w, -W.fvec)
        for k, name in enumerate(self.walls.names):
            out[name] = tot[k]
        return out

    def box(self):
        """(lo, hi) sample bounds from the wall positions; under top-particle loading
        (:meth:`set_top_force`) the top is the mean top (centre + radius) of the loaded particles."""
        lo, hi = self.walls.bounds()
        if self.top_loaded.size:
            p = self.top_loaded
            hi[self.dim - 1] = float(np.dot(self.top_weight, self.p.x[p, self.dim - 1] + self.p.r[p]))
        return lo, hi

    def strain(self) -> np.ndarray:
        """Compressive strain per axis, (L0 − L)/L0, relative to :meth:`set_strain_reference`."""
        lo, hi = self.box()
        L0 = self._ref_hi - self._ref_lo
        return (L0 - (hi - lo)) / L0

    def set_strain_reference(self) -> None:
        lo, hi = self.box()
        self._ref_lo, self._ref_hi = lo.copy(), hi.copy()

    # -------------------------------------------------------------- energy
    def kinetic_energy(self) -> float:
        p = self.p
        return float(0.5 * np.sum(p.m * np.sum(p.v ** 2, axis=1)) + 0.5 * np.sum(p.inertia * np.sum(p.w ** 2, axis=1)))

    def elastic_energy(self) -> float:
        """Energy stored in normal and tangential contact springs (particles and walls)."""
        P, W = self.pairs, self.wc
        kn = kn_pair(self.p.r[P.i], self.p.r[P.j], self.dim, self.mat.E_c, self.mat.thickness, self.mat.kn)
        mech = np.maximum(P.delta - P.u_ch, 0.0) * (P.delta > 0)
        e = 0.5 * np.sum(kn * mech ** 2) + 0.5 * np.sum(kn / self.mat.kappa * np.sum(P.us ** 2, axis=1))
        kw = kn_wall(self.p.r[W.p], self.dim, self.mat.E_c, self.mat.thickness, self.mat.kn)
        wm = np.maximum(W.delta - W.u_ch, 0.0) * (W.delta > 0)
        e += 0.5 * np.sum(kw * wm ** 2) + 0.5 * np.sum(kw / self.mat.kappa * np.sum(W.us ** 2, axis=1))
        return float(e)

    # --------------------------------------------------------------- relax
    def unbalanced_ratio(self) -> float:
        """Mean |net force on particles| / mean |contact force| (PFC unbalanced-force ratio)."""
        net = np.linalg.norm(self.p.f, axis=1).mean()
        P, W = self.pairs, self.wc
        act = (P.delta > 0) | (P.bond == BOND_INTACT)
        cf = np.concatenate([np.linalg.norm(P.fvec[act], axis=1), W.fn[W.delta > 0]])
        cf = cf[cf > 0]
        if cf.size == 0:
            return 0.0 if net == 0 else math.inf
        return float(net / cf.mean())

    def stress_error(self) -> float:
        """Max relative deviation |σ − σ_t|/σ_t over servoed walls (0 if none)."""
        s = self.wall_stress()
        err = 0.0
        for k, name in enumerate(self.walls.names):
            tg = self.walls.target[k]
            if tg > 0:
                err = max(err, abs(s[name] - tg) / tg)
        return err

    def rearrangement_stress(self) -> float:
        """Stress [Pa] at which a contact's elastic overlap is REARRANGE_STRAIN of the mean radius.

        Per time step a grain moves about (net force / contact stiffness), i.e. a fraction of its
        elastic overlap, and that overlap scales with the stress (δ/r ≈ σ/E_c). A pack that must
        rearrange (re-jam after unloading, yield under a servo) by a fraction of a grain radius
        therefore needs ~E_c/σ steps: at 10-100 kPa against E_c = 1e10 Pa that is 1e5-1e6 steps.
        At this stress rearrangement takes ~1e3-1e4 steps (measured on tiny packs)."""
        rb = float(np.mean(self.p.r))
        thick = self.mat.thickness if self.dim == 2 else 1.0
        return REARRANGE_STRAIN * self.kref * rb / ((2.0 * rb) ** (self.dim - 1) * thick)

    def relax(self, tol: float = 1e-4, stress_tol: float = 5e-3, max_steps: int = 200_000, **options) -> RelaxResult:
        """Step until unbalanced ratio < ``tol`` and every servo stress is within ``stress_tol``.

        Low servo stress (below :meth:`rearrangement_stress`: 10 MPa in 2-D, 7.9 MPa in 3-D at
        E_c = 1e10 Pa): if a direct relaxation has not converged within 1/20 of ``max_steps``, the
        servo targets are raised to the rearrangement stress, where the pack re-jams within a few
        thousand steps, and brought back to the requested targets in half-decades, relaxing at
        each (a jammed frictional pack unloads almost elastically, so each stage is short); the
        result is an equilibrium at the requested targets. The final stage gets the remaining
        steps; the message says the detour was taken.

        The detour loads the pack above the requested stress, so it is part of the mechanical
        history: ``result.via_stress`` says it was taken; ``rearrange=False`` forbids it (e.g. to
        re-equilibrate during a compaction run, where an overload would compact the sample).

        Options: ``check_every`` (steps between checks, 100), ``on_fail``: ``"raise"``
        (default, :class:`~chemcompact_core.errors.ConvergenceError`) or ``"return"``
        (a :class:`RelaxResult` with ``converged=False``), ``rearrange`` (True).
        """
        for k in options:
            require(k in RELAX_OPTIONS, f"unknown relax option {k!r}: use one of {', '.join(RELAX_OPTIONS)}")
        on_fail = options.get("on_fail", "raise")
        require(on_fail in ("raise", "return"), f"on_fail {on_fail!r} is unknown: use 'raise' or 'return'")
        every = int(options.get("check_every", 100))
        require(every >= 1, f"check_every {every} is not positive: give >= 1")
        for name, v in (("tol", tol), ("stress_tol", stress_tol)):
            require(isinstance(v, (int, float, np.floating)) and math.isfinite(v) and v > 0,
                    f"relax {name} {v!r} is invalid: give a positive tolerance")
        require(isinstance(max_steps, (int, np.integer)) and max_steps >= 1,
                f"max_steps {max_steps!r} is invalid: give an integer >= 1")
        max_steps = int(max_steps)
        target = self.walls.target.copy()
        servoed = target > 0
        s_r = self.rearrangement_stress()
        via = ""
        if (options.get("rearrange", True) and servoed.any() and float(target[servoed].max()) < s_r
                and max_steps >= 20 * every):
            res = self._relax_steps(tol, stress_tol, max_steps // 20, every)
            if not res.converged:
                # stress continuation: re-jam at the rearrangement stress, unload in half-decades
                factor = s_r / float(target[servoed].max())
                stages = np.geomspace(factor, 1.0, int(math.ceil(2 * math.log10(factor))) + 1)[:-1]
                done = res.steps
                try:
                    for f in stages:
                        self.walls.target[servoed] = target[servoed] * f
                        budget = (max_steps - done) // (len(stages) + 1)
                        done += self._relax_steps(tol, stress_tol, max(budget, every), every).steps
                finally:
                    self.walls.target[:] = target
                res = self._relax_steps(tol, stress_tol, max(max_steps - done, every), every)
                res.steps += done
                res.via_stress = s_r
                via = f", after a direct try and loading via {s_r:.3g} Pa (rearrangement stress)"
        else:
            res = self._relax_steps(tol, stress_tol, max_steps, every)
        if res.converged:
            if via:
                res.message = f"converged{via}"
            return res
        res.message = (f"relax did not converge in {res.steps} steps{via} (unbalanced ratio {res.ratio:.2e} vs tol "
                       f"{tol:.0e}, stress error {res.stress_error:.2e} vs {stress_tol:.0e}): raise max_steps or loosen tol")
        if on_fail == "raise":
            raise ConvergenceError(res.message)
        return res

    def _relax_steps(self, tol, stress_tol, max_steps, every) -> RelaxResult:
        """Step in blocks of ``every`` until converged (see :meth:`relax`) or ``max_steps`` are done."""
        done = 0
        ratio = self.unbalanced_ratio()
        serr = self.stress_error()
        while True:
            if ratio < tol and serr < stress_tol and done > 0:
                return RelaxResult(True, done, ratio, serr, "converged")
            if done >= max_steps:
                return RelaxResult(False, done, ratio, serr, "not converged")
            k = min(every, max_steps - done)
            self.step(k)
            done += k
            ratio = self.unbalanced_ratio()
            serr = self.stress_error()

    # ---------------------------------------------------------- state io
    def state_dict(self) -> dict:
        """The whole engine state as a plain dict of numpy arrays (copies), the keys of the
        checkpoint file (:mod:`dem.checkpoint`): :meth:`from_state_dict` / :meth:`restore` of it
        continue stepping bit-identically."""
        d = {}
        for k, a in self.p.arrays().items():
            d["p_" + k] = a
        for k, a in self.pairs.arrays().items():
            d["c_" + k] = a
        for k, a in self.wc.arrays().items():
            d["wc_" + k] = a
        d.update(self.walls.arrays())
        d.update(material=self.mat.as_array(), params=self.params, gravity=self.gravity, fext=self.fext,
                 top_loaded=self.top_loaded, top_weight=self.top_weight, ids=self.ids, csr_offs=self.csr_offs,
                 csr_entries=self.csr_entries, woffs=self.woffs, xref=self.xref, wref=self.wref,
                 wforce=self.wforce, wstiff=self.wstiff, wcount=self.wcount, ref_lo=self._ref_lo, ref_hi=self._ref_hi,
                 scalars=np.array([self._dt, self.skin, self.dt_safety, self._time_base, self.kref]),
                 grown=np.array(self._grown),
                 counters=np.array([self.nsteps, self._steps_base, self.n_rebuilds, self.n_state,
                                    int(self.with_bonds), int(self.mass_scaling), int(self.serial)], dtype=np.int64),
                 servo_vmax=np.array(np.nan if self._servo_vmax is None else float(self._servo_vmax)),
                 vmax_user=np.full(self.walls.n, np.nan) if self._vmax_user is None else self._vmax_user)
        return {k: np.array(a, copy=True) for k, a in d.items()}

    @classmethod
    def from_state_dict(cls, state: dict) -> Simulation:
        """A Simulation holding ``state`` (a :meth:`state_dict`, or the dict a checkpoint file holds)."""
        sim = cls.__new__(cls)
        sim.restore(state)
        return sim

    def restore(self, state: dict) -> None:
        """Overwrite this Simulation with ``state`` (a :meth:`state_dict`); the arrays are copied.
        Keys of states written before the applied top force, the input order (``ids``) or grain
        growth between rebuilds take their neutral values; other keys (e.g. a driver's) are ignored."""
        d = state
        missing = [k for k in STATE_KEYS if k not in d]
        require(not missing, f"engine state lacks {', '.join(missing)}: give a dict from Simulation.state_dict")
        a = {}
        a["p"] = Particles(**{k[2:]: d[k].copy() for k in d if k.startswith("p_")})
        a["pairs"] = PairStore(**{k[2:]: d[k].copy() for k in d if k.startswith("c_")})
        a["wc"] = WallStore(**{k[3:]: d[k].copy() for k in d if k.startswith("wc_")})
        a["walls"] = Walls.from_arrays(d)
        a["mat"] = Material.from_array(d["material"])
        a["params"] = pack_params(a["mat"])  # derived from the material; older states lack the linear k_n slot
        require(np.array_equal(a["params"][:d["params"].size], d["params"]),
                "engine state holds kernel parameters that differ from its material: re-save it with this code")
        n = a["p"].n
        a["gravity"] = d["gravity"].copy()
        a["fext"] = d["fext"].copy() if "fext" in d else np.zeros((n, 3))
        a["top_loaded"] = d["top_loaded"].astype(np.int64) if "top_loaded" in d else np.zeros(0, np.int64)
        a["top_weight"] = d["top_weight"].copy() if "top_weight" in d else np.zeros(0)
        a["ids"] = d["ids"].copy() if "ids" in d else np.arange(n, dtype=np.int64)
        for k in ("csr_offs", "csr_entries", "woffs", "xref", "wref", "wforce", "wstiff", "wcount"):
            a[k] = d[k].copy()
        a["_ref_lo"] = d["ref_lo"].copy()
        a["_ref_hi"] = d["ref_hi"].copy()
        a["_dt"], a["skin"], a["dt_safety"], a["_time_base"], a["kref"] = (float(v) for v in d["scalars"])
        a["_grown"] = float(d["grown"]) if "grown" in d else 0.0     # radius growth since the last rebuild
        c = [int(v) for v in d["counters"]]
        a["nsteps"], a["_steps_base"], a["n_rebuilds"], a["n_state"] = c[:4]
        a["with_bonds"], a["mass_scaling"], a["serial"] = bool(c[4]), bool(c[5]), bool(c[6])
        vm = float(d["servo_vmax"])
        a["_servo_vmax"] = None if np.isnan(vm) else vm
        a["_vmax_user"] = None if np.all(np.isnan(d["vmax_user"])) else d["vmax_user"].copy()
        a["_chunk"] = np.zeros(min(_int.NCHUNK, n))
        self.__dict__.clear()
        self.__dict__.update(a)

    def save(self, path) -> None:
        """Write the full state to ``path`` (.npz, atomic); see :mod:`dem.checkpoint`."""
        checkpoint.write(path, self.state_dict())

    @classmethod
    def load(cls, path) -> Simulation:
        """Read a checkpoint written by :meth:`save`; stepping continues bit-identically."""
        d = checkpoint.read(path)
        try:
            return cls.from_state_dict(d)
        except InputError as exc:
            raise InputError(f"{path}: {exc}") from None
