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

The class is composed of its parts: construction, stepping, contacts and radii here; loading
and the sample region in :mod:`dem.loading`, relaxation in :mod:`dem.relax`, the state dict and
checkpoint file in :mod:`dem.state_io`; the compiled driver (:func:`dem.stepping.advance`)
returns to Python only when the Verlet list must be rebuilt, at a fixed point of the step, so
restarts are bit-identical.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from chemcompact_core.errors import ConvergenceError, InputError, require

from . import integrate as _int
from . import neighbors as _nb
from .contact.layout import (
    CEMENTATION_STATE_COLUMNS,
    CHEMISTRY_STATE_COLUMNS,
    pack_params,
    state_columns,
)
from .contact.stiffness import kn_pair_array, kn_wall_array
from .fire import FireSteps, fire_state
from .loading import Loading, top_layer
from .relax import REARRANGE_STRAIN, RELAX_OPTIONS, Relaxation, RelaxResult
from .state import (
    BOND_INTACT,
    Contacts,
    Material,
    PairStore,
    Particles,
    WallStore,
    mass_inertia,
)
from .state_io import STATE_KEYS, StateIO
from .stepping import advance, forces_now
from .walls import Walls, area_tables

__all__ = [
    "CEMENTATION_STATE_COLUMNS",
    "CHEMISTRY_STATE_COLUMNS",
    "GROWTH_SKIN",
    "OPTIONS",
    "REARRANGE_STRAIN",
    "RELAX_OPTIONS",
    "STATE_KEYS",
    "RelaxResult",
    "Simulation",
    "top_layer",
]

OPTIONS = ("serial", "sort", "skin", "dt_safety", "contact_state", "n_contact_state", "gravity", "mass_scaling",
           "servo_gain", "servo_vmax")
GROWTH_SKIN = 0.1   # set_radii(compensate=True) rebuilds once grain growth since the last build exceeds this × skin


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


class Simulation(Loading, Relaxation, FireSteps, StateIO):
    """DEM of disks (2-D) or spheres (3-D) between rigid walls.

    Parameters: ``particles`` (:class:`~dem.state.Particles`, ``(positions, radii)``
    or a dict), ``walls`` (:class:`~dem.walls.Walls`), ``material``
    (:class:`~dem.state.Material` or dict), ``dt`` (None: automatic critical step).
    Options: ``serial`` (plain loops instead of threads; default: N < 1000; results
    are identical), ``sort`` (hold the particles in cell order for memory locality,
    default False; then particle k of every array is input particle ``ids[k]``), ``skin`` (Verlet skin, default 0.25 r_min), ``dt_safety`` (0.2),
    ``contact_state`` (the users of the per-contact float state beyond the contact sub-models,
    e.g. ``("chemistry",)`` or ``("cementation",)``: the Simulation holds the columns they need,
    :func:`dem.contact.layout.state_columns`; default none), ``n_contact_state`` (a column count
    instead of ``contact_state``; kept for one release),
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
        n_cols = int(options.get("n_contact_state", 0))
        require(n_cols >= 0, f"n_contact_state {n_cols} is negative: give >= 0")
        self.n_state = max(n_cols, state_columns(options.get("contact_state", ())))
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
        self.fire = fire_state(dt)      # FIRE relaxation state [dt, a, positive steps] (dem.fire)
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
        self.kref = float(kn_wall_array(np.mean(self.p.r), self.dim, self.mat.E_c, self.mat.thickness, self.mat.kn))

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
        forces_now(*self._kernel_args(), self.params, self.gravity, self.fext, self.wforce, self.wstiff, self.wcount,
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
            k, need = advance(n - done, resume, self._dt, self.mat.local_damping, self.skin - 2.0 * self._grown, *a[:10],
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
                        kn=kn_pair_array(self.p.r[i], self.p.r[j], self.dim, self.mat.E_c, self.mat.thickness, self.mat.kn),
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

    def add_u_ch(self, du, index=None, evaluate: bool = True) -> None:
        """Add Δu_ch (m) to the contacts of ``sim.contacts`` (same order); forces update at once.
        ``evaluate=False`` leaves the forces to the caller's next evaluation (e.g. ``set_radii``,
        which evaluates them at the new radii): one contact pass instead of two."""
        idx, a = self._check_aligned(du, "du_ch", index)
        self.pairs.u_ch[idx] = np.maximum(self.pairs.u_ch[idx] + a, 0.0)
        if evaluate:
            self._eval_forces()

    def add_wall_u_ch(self, du, index=None, evaluate: bool = True) -> None:
        """Add Δu_ch (m) to the particle–wall contacts of ``sim.wall_contacts`` (same order, or its
        ``index``); clipped at 0; forces update at once (``evaluate=False``: see :meth:`add_u_ch`)."""
        W = self.wc
        if index is None:
            index = np.flatnonzero(W.delta > 0)
        idx, a = self._check_aligned(du, "wall du_ch", np.asarray(index, dtype=np.int64))
        W.u_ch[idx] = np.maximum(W.u_ch[idx] + a, 0.0)
        if evaluate:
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
            kn0 = kn_pair_array(r_old[i], r_old[j], d, E, th, kl)
            kn1 = kn_pair_array(r_new[i], r_new[j], d, E, th, kl)
            d0 = P.delta[act]
            d1 = d0 + (r_new[i] - r_old[i]) + (r_new[j] - r_old[j])
            mech = np.maximum(d0 - P.u_ch[act], 0.0)
            P.u_ch[act] = np.where(mech > 0, d1 - mech * kn0 / kn1, P.u_ch[act] + d1 - d0)
            P.us[act] *= (kn0 / kn1)[:, None]
            W = self.wc
            wa = np.flatnonzero(W.delta > 0)
            pw = W.p[wa]
            k0 = kn_wall_array(r_old[pw], d, E, th, kl)
            k1 = kn_wall_array(r_new[pw], d, E, th, kl)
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
    # -------------------------------------------------------------- energy
    def kinetic_energy(self) -> float:
        p = self.p
        return float(0.5 * np.sum(p.m * np.sum(p.v ** 2, axis=1)) + 0.5 * np.sum(p.inertia * np.sum(p.w ** 2, axis=1)))

    def elastic_energy(self) -> float:
        """Energy stored in normal and tangential contact springs (particles and walls)."""
        P, W = self.pairs, self.wc
        kn = kn_pair_array(self.p.r[P.i], self.p.r[P.j], self.dim, self.mat.E_c, self.mat.thickness, self.mat.kn)
        mech = np.maximum(P.delta - P.u_ch, 0.0) * (P.delta > 0)
        e = 0.5 * np.sum(kn * mech ** 2) + 0.5 * np.sum(kn / self.mat.kappa * np.sum(P.us ** 2, axis=1))
        kw = kn_wall_array(self.p.r[W.p], self.dim, self.mat.E_c, self.mat.thickness, self.mat.kn)
        wm = np.maximum(W.delta - W.u_ch, 0.0) * (W.delta > 0)
        e += 0.5 * np.sum(kw * wm ** 2) + 0.5 * np.sum(kw / self.mat.kappa * np.sum(W.us ** 2, axis=1))
        return float(e)

    # --------------------------------------------------------------- relax
