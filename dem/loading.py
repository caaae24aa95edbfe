"""Loading and the sample region of a :class:`dem.simulation.Simulation`: wall servos, wall
velocities, the Table 3 top-particle force, wall stresses and forces, the sample box and strain."""

from __future__ import annotations

import math

import numpy as np

from chemcompact_core.errors import require

from .walls import KIND_PLANE, Walls, area_tables, check_servo_target, wall_area

__all__ = ["Loading", "top_layer"]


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


class Loading:
    """The loading and sample-region methods of :class:`dem.simulation.Simulation`."""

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
