"""Conductance models of a network path: pure functions of one signature, in a registry.

Each model maps the fluid domains (:class:`porescale.domains.Domains`) to the conductance
``g`` (P,) [m^3/(s Pa)] of every flow path (``q = g dp``) and its equivalent local permeability
``k`` (P,) [m^2], called as ``model(dom, *, mu, axis, side_bc, eq28_2d)``; a model ignores the
keywords it does not need. :data:`CONDUCTANCE_MODELS` names them, the way OpenPNM's hydraulic
conductance models are chosen by name; :func:`porescale.network.path_conductance` runs one and
applies the mirror weights. The models are described in :mod:`porescale.network`.
"""

from __future__ import annotations

import numpy as np

from chemcompact_core.errors import require
from porescale.domains import Domains
from porescale.throats import calibrated_conductance

__all__ = ["CONDUCTANCE_MODELS", "DEFAULT_MODEL", "calibrated", "eq28", "hydraulic_radius",
           "local_permeability_eq28"]

DEFAULT_MODEL = "calibrated"


def local_permeability_eq28(dom: Domains, eq28_2d: str = "section") -> np.ndarray:
    """Path permeability (P,) from Eq. 28 of both domains, harmonic mean; 0 where A_v = 0."""
    require(eq28_2d in ("section", "literal"), f"eq28_2d {eq28_2d!r} is unknown: use 'section' or 'literal'")
    n = dom.porosity
    vv = dom.void_volume
    a, b = dom.pair[:, 0], dom.pair[:, 1]
    d0 = dom.d0
    if dom.dim == 2 and eq28_2d == "section":
        def kd(i):
            delta = vv[i] / dom.thickness / d0
            return n[i] * delta * delta / 96.0  # Eq. 26 with delta from the 2-D section of Eq. 27
    else:
        def kd(i):
            return n[i] * vv[i] / (24.0 * np.pi * d0)  # Eq. 28
    ka, kb = kd(a), kd(b)
    k = np.where(ka + kb > 0, 2.0 * ka * kb / np.maximum(ka + kb, 1e-300), 0.0)
    return np.where(dom.open_area > 0, k, 0.0)


def calibrated(dom: Domains, *, mu: float, axis: int = 0, side_bc: str = "free-slip", **_):
    """Stokes-calibrated pore body - throat - pore body conduits (:mod:`porescale.throats`)."""
    g = np.where(dom.open_area > 0, calibrated_conductance(dom, axis, mu, side_bc), 0.0)
    k = g * mu * dom.length / np.maximum(dom.facet_area, 1e-300)
    return g, k


def eq28(dom: Domains, *, mu: float, eq28_2d: str = "section", **_):
    """The paper's local permeability (Eq. 26-28), harmonic mean of the two domains, over the path."""
    k = local_permeability_eq28(dom, eq28_2d)
    g = k * dom.facet_area / (mu * dom.length)
    return g, k


def hydraulic_radius(dom: Domains, *, mu: float, **_):
    """Poiseuille throat of the facet's hydraulic radius, ``g = A_v R_h^2 / (alpha mu L)``."""
    g = np.where(dom.open_area > 0, dom.hyd_coeff / (mu * dom.length), 0.0)
    k = g * mu * dom.length / np.maximum(dom.facet_area, 1e-300)
    return g, k


CONDUCTANCE_MODELS = {"calibrated": calibrated, "eq28": eq28, "hydraulic_radius": hydraulic_radius}
