"""The 3-D mesh size rule reached from a study: ``[permeability] stokes_grading`` (schema, adapters),
``StageSettings.stokes_grading`` on every Stokes k of a stage, and ``grading`` among the mesh keys of
the refinement study, the mesh helper process included."""

import numpy as np
import pytest

from chemcompact.adapters import stage_settings
from chemcompact.config import validate
from chemcompact_core.errors import InputError
from porescale.stage import StageSettings, stage_permeability
from porescale.stokes import converged_permeability, stokes_permeability
from porescale.stokes.permeability import mesh_job
from porescale.synthetic import random_pack

RES = 0.92         # finest level of the stage k (film levels 0.74 / 0.92)


def tiny_pack():
    """8 spheres, 40 % of them within 1 % of a radius of touching a neighbour (the pack of
    tests/test_poremesh_grading.py): near contacts that the uniform rule refines to w / n_gap."""
    return random_pack(8, dim=3, phi=0.5, seed=1, near_tangent=0.4, hydraulic_factor=1.0)


def test_key_accepted_refused_and_default_uniform():
    """The key reaches StageSettings; an unknown value is one line naming the choices; at its
    default the key is not in the permeability step's inputs (old study folders resume)."""
    assert stage_settings(validate({})).stokes_grading == "uniform"
    assert StageSettings().stokes_grading == "uniform"
    assert stage_settings(validate({"permeability": {"stokes_grading": "film"}})).stokes_grading == "film"
    with pytest.raises(InputError) as exc:
        validate({"permeability": {"stokes_grading": "coarse"}})
    msg = str(exc.value)
    assert "\n" not in msg and "stokes_grading" in msg and "'film'" in msg and "'uniform'" in msg
    assert "stokes_grading" not in validate({}).step_inputs("permeability").get("permeability", {})
    film = validate({"permeability": {"stokes_grading": "film"}})
    assert film.step_hash("permeability") != validate({}).step_hash("permeability")


def test_mesh_job_default_unchanged_and_checked():
    """No grading given: the mesher's keywords are those without the option (its default rule);
    a bad one is refused before any helper process sees it."""
    snap = tiny_pack()
    assert "grading" not in mesh_job(snap, 0, 1.0)[1]
    assert mesh_job(snap, 0, 1.0, grading="film")[1]["grading"] == "film"
    with pytest.raises(InputError, match="grading 'coarse' is unknown"):
        mesh_job(snap, 0, 1.0, grading="coarse")


def test_stage_film_k_fewer_unknowns_within_its_error():
    """A stage's Stokes k (each axis) with ``stokes_grading = "film"`` (two levels, for its error
    estimate) against the default rule's k at the same resolution: fewer unknowns, and k within the
    film k's own estimate. Measured (x / y / z): unknowns 6,159 / 5,977 / 5,879 against 9,617 /
    10,633 / 10,142 (-36 to -45 %), k +1.2 / -0.2 / +1.9 % with estimates 9.6 / 7.1 / 4.9 %."""
    snap = tiny_pack()
    u = stage_permeability(snap, StageSettings(network=False, stokes_resolution=RES, stokes_levels=1))
    f = stage_permeability(snap, StageSettings(network=False, stokes_resolution=RES, stokes_levels=2,
                                               stokes_grading="film"))
    for axis, ax in enumerate("xyz"):
        assert f.stokes[axis].mesh_stats["grading"] == "film" and u.stokes[axis].mesh_stats["grading"] == "uniform"
        assert f.stokes[axis].n_unknowns < 0.9 * u.stokes[axis].n_unknowns, ax
        k_u, k_f, err_f = u.row[f"k_stokes_{ax}_m2"], f.row[f"k_stokes_{ax}_m2"], f.row[f"k_stokes_err_{ax}"]
        assert np.isfinite(err_f) and 0 < err_f < 0.2, (ax, err_f)
        assert abs(k_f / k_u - 1) <= err_f, (ax, k_f / k_u - 1, err_f)
    # the default stage path (no grading passed on) is the explicit "uniform" rule, bit for bit
    assert stokes_permeability(snap, 0, resolution=RES, grading="uniform", keep_fields=False).k == u.row["k_stokes_x_m2"]


def test_refinement_study_helper_meshes_with_the_grading():
    """converged_permeability with overlap on: the helper process meshes the second level, and
    it meshes with the film rule (its mesh stats say so)."""
    snap = tiny_pack()
    film = converged_permeability(snap, 0, grading="film", start_resolution=0.74, max_levels=2, rtol=0.5,
                                  overlap=True)
    assert film["overlap"] and [s["grading"] for s in film["stats_levels"]] == ["film", "film"]
    assert len(film["n_unknowns"]) == 2 and film["n_unknowns"][1] > film["n_unknowns"][0]
