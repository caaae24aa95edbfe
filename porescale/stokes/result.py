"""The outcome of one directional Stokes permeability solve."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .transfer import P2Field

__all__ = ["StokesResult", "factor_note"]


@dataclass
class StokesResult:
    """Outcome of one directional Stokes permeability solve (SI units)."""

    k: float                       # permeability [m^2]
    Q_in: float                    # volumetric flux in through the inlet [m^3/s] (2-D: x thickness)
    Q_out: float                   # flux out through the outlet [m^3/s]
    n_unknowns: int
    n_elements: int
    percolates: bool
    message: str
    axis: int
    mesh_stats: dict = field(default_factory=dict)
    wall_time: float = 0.0
    solver: str = ""
    hydraulic_factor: float = 1.0           # the grains the flow saw: radii x this factor
    # fields (None when the pore space does not percolate)
    points: np.ndarray | None = None        # (dim, n_nodes) mesh vertices [m]
    cells: np.ndarray | None = None         # (dim+1, n_cells)
    velocity: np.ndarray | None = None      # (n_nodes, dim) [m/s] at the vertices
    pressure: np.ndarray | None = None      # (n_nodes,) [Pa]
    # 3-D, on request: the P2-P1 field in the solver's scaled units, the next level's GMRES start
    solution: P2Field | None = None

    def __repr__(self) -> str:
        return (f"StokesResult(k={self.k:.6g} m^2, axis={self.axis}, hydraulic_factor={self.hydraulic_factor:g}, "
                f"percolates={self.percolates}, n_unknowns={self.n_unknowns}, flux_mismatch={self.flux_mismatch:.1e}, "
                f"solver={self.solver!r}, message={self.message!r})")

    @property
    def flux_mismatch(self) -> float:
        """|Q_in - Q_out| / |Q_out| (mass conservation check)."""
        return abs(self.Q_in - self.Q_out) / max(abs(self.Q_out), 1e-300)


def factor_note(hf) -> str:
    """Message clause when the flow did not see the radii as given (hydraulic factor != 1)."""
    return "" if hf == 1 else f"; grains at {hf:g} x radii (snapshot hydraulic_factor)"
