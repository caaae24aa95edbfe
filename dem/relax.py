"""Quasi-static relaxation of a :class:`dem.simulation.Simulation`: step until the unbalanced force
ratio and the servo stresses are within tolerance, through a higher stress when a low-stress
pack must rearrange (see :meth:`Relaxation.relax`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from chemcompact_core.errors import ConvergenceError, require

from .state import BOND_INTACT

__all__ = ["REARRANGE_STRAIN", "RELAX_OPTIONS", "RELAX_SCHEMES", "RelaxResult", "Relaxation"]

RELAX_OPTIONS = ("check_every", "fresh_factors", "on_fail", "rearrange", "scheme")
RELAX_SCHEMES = ("damped", "fire", "implicit", "implicit-reuse")   # relax(scheme=...): locally damped dynamics,
# FIRE (dem.fire), or linear solves of the contact network's tangent stiffness finished by FIRE (dem.implicit;
# "implicit-reuse": the LU factors kept between relaxations)
# Servo targets whose contact strain (overlap / radius, ~σ/E_c) is below REARRANGE_STRAIN relax by way of
# a higher stress when a direct relaxation stalls (see Relaxation.relax).
REARRANGE_STRAIN = 1e-3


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


class Relaxation:
    """The relaxation methods of :class:`dem.simulation.Simulation`."""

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
        (a :class:`RelaxResult` with ``converged=False``), ``rearrange`` (True), ``scheme``:
        ``"damped"`` (default: the material's local damping, checks every ``check_every`` steps) or
        ``"fire"`` (:mod:`dem.fire`: FIRE mixing and adaptive step on the same contact rows,
        the criterion checked in the kernel every ``check_every`` steps) or ``"implicit"``
        (:mod:`dem.implicit`: sparse solves of the tangent stiffness of the contact network, applied
        through the contact law, then FIRE steps; the solves count as iterations in ``steps``) or
        ``"implicit-reuse"`` (the same, with the LU factors kept from one relaxation to the next and
        made again where a step with them fails; ``fresh_factors=True`` drops the kept ones first);
        all stop on the same criterion.
        """
        for k in options:
            require(k in RELAX_OPTIONS, f"unknown relax option {k!r}: use one of {', '.join(RELAX_OPTIONS)}")
        on_fail = options.get("on_fail", "raise")
        require(on_fail in ("raise", "return"), f"on_fail {on_fail!r} is unknown: use 'raise' or 'return'")
        scheme = options.get("scheme", "damped")
        require(scheme in RELAX_SCHEMES, f"relax scheme {scheme!r} is unknown: use one of {', '.join(RELAX_SCHEMES)}")
        every = int(options.get("check_every", 100))
        if options.get("fresh_factors", False):
            self.implicit_factors = None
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
            res = self._relax_steps(tol, stress_tol, max_steps // 20, every, scheme)
            if not res.converged:
                # stress continuation: re-jam at the rearrangement stress, unload in half-decades
                factor = s_r / float(target[servoed].max())
                stages = np.geomspace(factor, 1.0, int(math.ceil(2 * math.log10(factor))) + 1)[:-1]
                done = res.steps
                try:
                    for f in stages:
                        self.walls.target[servoed] = target[servoed] * f
                        budget = (max_steps - done) // (len(stages) + 1)
                        done += self._relax_steps(tol, stress_tol, max(budget, every), every, scheme).steps
                finally:
                    self.walls.target[:] = target
                res = self._relax_steps(tol, stress_tol, max(max_steps - done, every), every, scheme)
                res.steps += done
                res.via_stress = s_r
                via = f", after a direct try and loading via {s_r:.3g} Pa (rearrangement stress)"
        else:
            res = self._relax_steps(tol, stress_tol, max_steps, every, scheme)
        if res.converged:
            if via:
                res.message = f"converged{via}"
            return res
        res.message = (f"relax did not converge in {res.steps} steps{via} (unbalanced ratio {res.ratio:.2e} vs tol "
                       f"{tol:.0e}, stress error {res.stress_error:.2e} vs {stress_tol:.0e}): raise max_steps or loosen tol")
        if on_fail == "raise":
            raise ConvergenceError(res.message)
        return res

    def _relax_steps(self, tol, stress_tol, max_steps, every, scheme="damped") -> RelaxResult:
        """Step in blocks of ``every`` until converged (see :meth:`relax`) or ``max_steps`` are done."""
        if scheme == "fire":
            done, conv, ratio, serr = self.fire_relax(tol, stress_tol, max_steps, every)
            return RelaxResult(conv, done, ratio, serr, "converged" if conv else "not converged")
        if scheme in ("implicit", "implicit-reuse"):
            from .implicit import implicit_relax

            done, conv, solves, made = implicit_relax(self, tol, stress_tol, max_steps, every,
                                                      reuse=scheme == "implicit-reuse")
            self.implicit_solves = getattr(self, "implicit_solves", 0) + solves
            self.implicit_factorizations = getattr(self, "implicit_factorizations", 0) + made
            return RelaxResult(conv, done, self.unbalanced_ratio(), self.stress_error(),
                               "converged" if conv else "not converged")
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
