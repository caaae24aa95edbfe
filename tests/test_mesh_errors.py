"""A pore space gmsh cannot mesh is one line, and costs the stage only that axis's Stokes k.

gmsh raises a bare ``Exception`` ("PLC Error: A segment and a facet intersect at point ...",
"Invalid boundary mesh (overlapping facets) ...") on some windows of deeply compacted 3-D packs;
here the mesher is made to fail the same way on a tiny 2-D pack, so the test takes seconds."""

import math

import gmsh
import numpy as np
import pytest

from chemcompact_core.errors import MeshError
from porescale.poremesh import build_pore_mesh
from porescale.snapshot import Snapshot
from porescale.stage import StageSettings, stage_permeability
from porescale.synthetic import random_pack

GMSH_WORDS = "PLC Error:  A segment and a facet intersect at point (1.2e-4,3.4e-4,5.6e-4).\n  Segment: [12,34] #-1 (0)"


@pytest.fixture
def failing_mesher(monkeypatch):
    def generate(dim=3):
        raise Exception(GMSH_WORDS)  # noqa: TRY002 - what gmsh raises
    monkeypatch.setattr(gmsh.model.mesh, "generate", generate)


def _snapshot() -> Snapshot:
    return random_pack(20, dim=2, phi=0.5, r0=4e-5, seed=3)


def test_a_mesher_failure_is_one_line_with_gmshs_words_and_the_fix(failing_mesher):
    with pytest.raises(MeshError) as info:
        snap = _snapshot()
        build_pore_mesh(snap.centers, snap.radii, snap.lo, snap.hi, axis=0, resolution=1.0)
    msg = str(info.value)
    assert "\n" not in msg
    assert "PLC Error:  A segment and a facet intersect" in msg and "stokes_resolution" in msg


def test_the_stage_keeps_its_network_k_and_marks_the_stokes_k_not_solved(failing_mesher):
    out = stage_permeability(_snapshot(), StageSettings(stokes=True, stokes_resolution=1.0, stokes_levels=1))
    for a in "xy":
        assert math.isnan(out.row[f"k_stokes_{a}_m2"]) and math.isnan(out.row[f"k_stokes_err_{a}"])
        assert out.row[f"k_cal_{a}_m2"] > 0 and np.isfinite(out.row[f"k_eq28_{a}_m2"])
        assert any(m.startswith(f"stokes {a}: not solved: gmsh could not mesh") for m in out.messages)
    assert out.stokes == {}
