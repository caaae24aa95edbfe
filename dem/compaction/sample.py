"""The sample the walls enclose: its region and volume, its porosity (exact, or tracked by the
pairwise solid volume between exact measurements in 3-D), the solid the porosity sees, strains."""

from __future__ import annotations

import math
import weakref

import numpy as np

from chemcompact_core import geometry as _geo
from chemcompact_core.geometry.prepared2d import PreparedRectUnion
from chemcompact_core.region import Region
from chemcompact_core.region import porosity as region_porosity
from dem.compaction.settings import CompactionSettings
from dem.compaction.state import DriverState
from dem.measure import simulation_region

__all__ = ["pair_solid", "sample_porosity", "sample_region", "seen_solid", "seen_solid_now", "strains",
           "tracked_porosity"]


def sample_region(sim) -> tuple[Region, float]:
    """The region inside the walls (box, or the cylinder of the cylinder wall;
    :func:`dem.measure.simulation_region`) and its volume (× t in 2-D)."""
    region = simulation_region(sim)
    return region, region.volume


def sample_porosity(sim, rel_tol: float = 1e-3) -> tuple[float, float]:
    """(porosity, sample volume) of the region inside the walls: exact union area in 2-D,
    union volume to ``rel_tol`` in 3-D (:func:`chemcompact_core.region.porosity`)."""
    region, vol = sample_region(sim)
    return float(region_porosity(sim.positions, sim.radii, region, rel_tol)), vol


def pair_solid(sim, c, r, r0=None) -> float:
    """Solid volume inside the sample to second order in the overlaps (3-D): Σ sphere volumes −
    Σ grain-grain lenses − Σ wall caps (the plane cap of depth = wall overlap, also on the
    cylinder). It neglects triple overlaps and the curvature of the cylinder wall, so only its
    changes between exact measurements are used (:func:`tracked_porosity`). With ``r0`` (the radii of
    the contact list ``c``) the grains have radii ``r`` at the same centres (growth)."""
    dr = np.zeros_like(r) if r0 is None else r - r0
    V = 4.0 / 3.0 * math.pi * float(np.sum(r ** 3))
    if len(c):
        d = (r[c.i] - dr[c.i]) + (r[c.j] - dr[c.j]) - c.overlap
        V -= float(np.sum(_geo.lens_volume(r[c.i], r[c.j], d)))
    wc = sim.wall_contacts
    p = wc["particle"]
    rp = r[p]
    h = np.clip(wc["overlap"] + dr[p], 0.0, 2.0 * rp)
    return V - math.pi / 3.0 * float(np.sum(h * h * (3.0 * rp - h)))


def seen_solid(sim, c):
    """r -> the solid volume the porosity sees with radii r at the current centres: the exact union
    area × t inside the box (2-D, as :func:`sample_porosity`), the pairwise volume (3-D, what the
    tracked porosity follows between exact measurements, :func:`tracked_porosity`)."""
    if sim.dim == 2:
        area, t = _union_area_at(sim), sim.mat.thickness
        return lambda r: t * area(r)
    r0 = sim.radii.copy()
    return lambda r: pair_solid(sim, c, r, r0)


#: per simulation, the 2-D union measure of its last centres and box (checked against them on use)
_MEASURES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _union_area_at(sim):
    """r -> exact union area (without the thickness) of the disks at the current centres inside
    the box: the 2-D measure of the porosity and of the growth. Its neighbour search is prepared once
    per centres and box (:class:`~chemcompact_core.geometry.prepared2d.PreparedRectUnion`, the same
    bits as :func:`~chemcompact_core.geometry.union_area_in_rect_at`): the porosity measure of a
    relaxed state and the growth iteration of the next step, at the same centres, share it."""
    region, _ = sample_region(sim)
    x = sim.positions
    memo = _MEASURES.get(sim)
    if (memo is not None and np.array_equal(memo[0], x) and np.array_equal(memo[1], region.lo)
            and np.array_equal(memo[2], region.hi)):
        return memo[3]
    area = PreparedRectUnion(x, region.lo, region.hi)
    _MEASURES[sim] = (x.copy(), region.lo.copy(), region.hi.copy(), area)
    return area


def _remember(sim, st: DriverState, solid: float) -> None:
    """Keep ``solid`` (seen_solid at sim.radii) with the state it was measured at."""
    lo, hi = sim.box()
    st.solid_memo = (sim.positions.copy(), sim.radii.copy(), np.concatenate([lo, hi, sim.walls.pos]), float(solid))


def seen_solid_now(sim, st: DriverState) -> float | None:
    """``seen_solid(sim, c)(sim.radii)`` where the last porosity measure (:func:`tracked_porosity`)
    saw the same centres, radii and box, to the bit (the same operations on the same numbers);
    None otherwise. The growth of a chemical step starts from the relaxed state that the porosity
    was measured at, so it need not measure it again."""
    memo = st.solid_memo
    if memo is None:
        return None
    x, r, box, solid = memo
    lo, hi = sim.box()
    same = (np.array_equal(x, sim.positions) and np.array_equal(r, sim.radii)
            and np.array_equal(box, np.concatenate([lo, hi, sim.walls.pos])))
    return solid if same else None


def tracked_porosity(sim, s: CompactionSettings, st: DriverState, c, force_exact: bool = False) -> tuple[float, float]:
    """(porosity, sample volume), updating the exact-measurement reference in ``st``.

    2-D: the exact union area every step (the measure of :func:`sample_porosity`, at fixed centres
    as :func:`seen_solid`, which the growth of the next step then starts from:
    :func:`seen_solid_now`). 3-D: the exact union volume (to porosity_rel_tol) costs
    more than the mechanics of a step, so between exact measurements the solid volume follows the
    increments of the pairwise volume (:func:`pair_solid`), V = V_exact,ref + V_pair − V_pair,ref;
    it is measured exactly again once the tracked porosity moved porosity_refresh from the last
    exact value (and always with ``force_exact`` or porosity_refresh = 0)."""
    st.solid_memo = None
    if sim.dim == 2:
        st.n_exact += 1
        region, vol = sample_region(sim)
        area = _union_area_at(sim)(sim.radii)
        _remember(sim, st, sim.mat.thickness * area)
        return 1.0 - area / region.content, vol
    if s.porosity_refresh <= 0:
        st.n_exact += 1
        return sample_porosity(sim, s.porosity_rel_tol)
    vol = sample_region(sim)[1]
    r = sim.radii
    vp = pair_solid(sim, c, r)
    _remember(sim, st, vp)
    if not force_exact and st.n_exact > 0:
        por = 1.0 - (st.solid_exact + vp - st.solid_pair) / vol
        if abs(por - st.porosity_exact) < s.porosity_refresh:
            return por, vol
    por, vol = sample_porosity(sim, s.porosity_rel_tol)
    st.solid_exact, st.solid_pair, st.porosity_exact = (1.0 - por) * vol, vp, por
    st.n_exact += 1
    return por, vol


def strains(sim) -> tuple[float, float]:
    """(volumetric, axial) strain of the sample since the strain reference (after loading)."""
    e = sim.strain()
    ev = 1.0 - float(np.prod(1.0 - e))
    return ev, float(e[-1])
