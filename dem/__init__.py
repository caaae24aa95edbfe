"""Discrete element model of granular rock with a pressure-solution contact law.

Disks in 2-D and spheres in 3-D with one API (Zheng & Elsworth 2012, sections 3.1-3.2): a pack
(:func:`generate_pack`, grain size distributions :class:`Gaussian` & co., Eq. 29), the engine
(:class:`Simulation` with :class:`Walls` and :class:`Material`; linear springs, slip, parallel
bonds) and the chemical compaction driver (:func:`compact` under :class:`CompactionSettings`,
Eq. 1-25). Public names are imported from their modules on first use.
"""

import chemcompact_core as _core  # noqa: F401,E402  (the Numba cache guard runs before any kernel of this package is compiled)
from chemcompact_core.lazy import lazy_exports

_EXPORTS = {
    "Pack": "dem.packing",
    "generate_pack": "dem.packing",
    "pack_from_config": "dem.packing",
    "Distribution": "dem.psd",
    "Uniform": "dem.psd",
    "Linear": "dem.psd",
    "Gaussian": "dem.psd",
    "Bimodal": "dem.psd",
    "RadiusList": "dem.psd",
    "make_distribution": "dem.psd",
    "distribution_from_diameters": "dem.psd",
    "Simulation": "dem.simulation",
    "Walls": "dem.walls",
    "Material": "dem.state",
    "QuartzParams": "dem.params",
    "load_params": "dem.params",
    "CompactionSettings": "dem.compaction",
    "CompactionResult": "dem.compaction",
    "compact": "dem.compaction",
    "resume_simulation": "dem.compaction",
    "run_twograin": "dem.twograin",
    "unconfined_compression": "dem.strength",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
