"""Unconfined compression (UCS) of a pack in a box: free sides, axial platen at a slow strain rate.

Procedure (on a copy; the simulation passed in is not changed):

1. servos off, every wall held; the lateral walls (every planar wall not normal to the last axis)
   move out at the loading strain rate until no grain touches them (a quasi-static release: a
   sudden one overshoots and breaks bonds), then by ``clearance`` box widths, so the sides are
   free (2-D: the x walls; 3-D: x, y);
2. ``settle_steps`` steps with the platens held: the pack expands sideways and the lateral
   stress locked in by the loading relaxes (an uncemented pack loses its strength here; a
   cemented one holds it by bond tension);
3. the top platen backs off at the loading rate until the axial stress left after step 2 fell to
   ``unload_fraction`` of its value (the test starts from an unloaded sample); a pack that shrank
   off the platens instead gets them seated on its extreme grains (touching, no force);
4. the top platen moves down at the axial strain rate ε̇ (bottom fixed); every ``sample_every``
   steps the axial stress σ = (F_top + F_bottom)/2 / (W0 t) (2-D; W0 the sample width before
   step 1, engineering stress; 3-D: / (W0x W0y)) and the strain (H0 − H)/H0 are recorded, H0
   the platen distance when loading starts; the peak is taken on the running mean of σ over
   ``smooth_strain`` of loading (2e-5: an uncemented pack shows single-sample spikes of up to
   0.15 MPa when a grain is caught between the platens, the running mean removes them);
5. it stops at ``max_strain`` or when σ fell below ``stop_fraction`` × peak at a strain beyond
   twice the peak's plus ``post_peak_strain`` (so that noise at the start of loading does not stop it).

Rate and settling (measured on a 30-grain 2-D pack compacted 12 chemical steps at 10 MPa, loaded
machine): with 5e-8 and 1.25e-8 strain per step (settle 20 000 steps) the uncemented peak is the same
(0.0133 MPa) and the cemented one within 8 % (0.42, 0.46 MPa at 0.2 % strain); 2e-7 per step with
2000 settling steps gave 0.10 and 1.0 MPa: the free sides had not finished collapsing and the pack
could not rearrange at that rate. Hence the defaults 5e-8 and 20 000.

Quasi-static check: the inertial number I = ε̇ d̄ √(ρ/σ_peak) is reported (≪ 1e-3 is
quasi-static; d̄ the mean grain diameter, ρ the grain density of the material).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from chemcompact_core.errors import require
from dem.walls import KIND_PLANE

__all__ = ["UCSResult", "unconfined_compression"]


@dataclass
class UCSResult:
    """Outcome of :func:`unconfined_compression` (SI)."""

    peak_stress: float        # Pa, largest axial stress (running mean over smooth_strain of loading)
    strain_at_peak: float     # -, axial strain there
    strain: np.ndarray        # -, the recorded axial strain
    stress: np.ndarray        # Pa, the recorded axial stress
    stress_smoothed: np.ndarray  # Pa, its running mean over smooth_strain (the peak is taken on it)
    strain_rate: float        # 1/s, platen strain rate
    inertial_number: float    # ε̇ d̄ √(ρ/σ_peak) (inf for σ_peak <= 0)
    n_bonds_initial: int      # intact bonds of the pack given
    n_bonds_start: int        # intact bonds when loading started (after the sides were freed)
    n_bonds_end: int
    stop_reason: str          # "max_strain" | "post_peak"
    residual_stress: float    # Pa, axial stress after freeing the sides, before the unloading (step 3)
    steps: int


def _stress(sim, top: str, bot: str, area: float, axis: int) -> float:
    f = sim.wall_forces()
    return 0.5 * (float(f[top][axis]) - float(f[bot][axis])) / area


def unconfined_compression(sim, strain_rate: float | None = None, max_strain: float = 0.01,
                           stop_fraction: float = 0.5, settle_steps: int = 20000, sample_every: int = 20,
                           clearance: float = 10.0, strain_per_step: float = 5e-8,
                           unload_fraction: float = 0.01, post_peak_strain: float = 5e-4,
                           smooth_strain: float = 2e-5) -> UCSResult:
    """UCS of the pack of ``sim`` (a box; see the module docstring). ``strain_rate`` [1/s]; None:
    ``strain_per_step`` of axial strain per time step (5e-8: 20 000 steps per 0.1 % of strain)."""
    require(sim.walls.geometry == "box", "unconfined compression needs a box sample: build the walls with Walls.box")
    require(0 < max_strain < 0.5, f"max_strain {max_strain!r} is outside (0, 0.5): use e.g. 0.01")
    require(0 <= stop_fraction < 1, f"stop_fraction {stop_fraction!r} is outside [0, 1): use e.g. 0.5")
    for name, v in (("settle_steps", settle_steps), ("sample_every", sample_every)):
        require(isinstance(v, (int, np.integer)) and v >= (0 if name == "settle_steps" else 1),
                f"{name} {v!r} is invalid: give a whole number of steps")
    s = copy.deepcopy(sim)
    n_init = int(s.n_bonds)
    wl = s.walls
    dim, ax = s.dim, s.dim - 1
    lo, hi = s.box()
    width = hi - lo
    area = float(np.prod(width[:ax])) * (s.mat.thickness if dim == 2 else 1.0)
    top, bot = f"{'xyz'[ax]}+", f"{'xyz'[ax]}-"
    s.clear_servo()
    rate = float(strain_per_step / s.dt) if strain_rate is None else float(strain_rate)
    require(math.isfinite(rate) and rate > 0, f"strain_rate {strain_rate!r} 1/s is not positive: give > 0")
    lateral = [k for k in range(wl.n) if int(wl.axis[k]) != ax]
    for k in range(wl.n):
        require(wl.kind[k] == KIND_PLANE, "unconfined compression needs planar walls only")
    # release the sides quasi-statically: lateral walls move out at the loading rate until free
    for k in lateral:
        s.set_wall_velocity(k, wl.side[k] * rate * width[int(wl.axis[k])])
    moved = 0
    while moved * strain_per_step < max_strain:
        s.step(int(sample_every))
        moved += int(sample_every)
        if not np.isin(lateral, s.wall_contacts["wall"]).any():
            break
    pos = wl.pos.copy()
    for k in lateral:
        wl.vel[k] = 0.0
        pos[k] += wl.side[k] * clearance * width[int(wl.axis[k])]
    s.set_positions(s.positions.copy(), wall_positions=pos)
    s.step(int(settle_steps))
    s0 = _stress(s, top, bot, area, ax)
    if s0 > 0:
        # unload: the platen backs off at the loading rate until the axial stress left is gone
        H = float(np.subtract(*s.box()[::-1])[ax])
        s.set_wall_velocity(top, rate * H)
        unload = 0
        while _stress(s, top, bot, area, ax) > unload_fraction * s0 and unload < max_strain / strain_per_step:
            s.step(int(sample_every))
            unload += int(sample_every)
        s.set_wall_velocity(top, 0.0)
    else:
        # the pack shrank off the platens: seat them on its extreme grains (touching, no force)
        x, r = s.positions, s.radii
        pos = wl.pos.copy()
        pos[wl.index(top)] = float(np.max(x[:, ax] + r))
        pos[wl.index(bot)] = float(np.min(x[:, ax] - r))
        s.set_positions(x.copy(), wall_positions=pos)
    lo, hi = s.box()
    H0 = float(hi[ax] - lo[ax])
    s.set_wall_velocity(top, -rate * H0)
    n0 = int(s.n_bonds)
    every = int(sample_every)
    w = max(1, round(smooth_strain / (strain_per_step if strain_rate is None else rate * s.dt) / every))
    eps, sig = [0.0], [_stress(s, top, bot, area, ax)]
    run = [sig[0]]
    peak, ipk, steps, reason = run[0], 0, 0, "max_strain"
    while True:
        s.step(every)
        steps += every
        lo, hi = s.box()
        e = (H0 - float(hi[ax] - lo[ax])) / H0
        eps.append(e)
        sig.append(_stress(s, top, bot, area, ax))
        v = float(np.mean(sig[-w:]))          # stress averaged over the last smooth_strain of loading
        run.append(v)
        if v > peak:
            peak, ipk = v, len(run) - 1
        if e >= max_strain:
            break
        if peak > 0 and v < stop_fraction * peak and e > 2.0 * eps[ipk] + post_peak_strain:
            reason = "post_peak"
            break
    d = 2.0 * float(np.mean(s.radii))
    inertial = rate * d * math.sqrt(s.mat.density / peak) if peak > 0 else math.inf
    return UCSResult(peak_stress=float(peak), strain_at_peak=float(eps[ipk]), strain=np.array(eps),
                     stress=np.array(sig), stress_smoothed=np.array(run), strain_rate=rate, inertial_number=inertial, n_bonds_initial=n_init, n_bonds_start=n0,
                     n_bonds_end=int(s.n_bonds), stop_reason=reason, steps=steps,
                     residual_stress=float(s0))
