import pytest

from chemcompact.config import load_config, validate
from chemcompact_core.errors import InputError


def test_units_are_converted_to_si_and_suffixes_dropped():
    cfg = validate({"pack": {"d_lo_um": 160, "d_hi_um": 320}, "loading": {"stress_MPa": 20, "temperature_C": 300}})
    assert cfg["pack"]["d_lo"] == pytest.approx(160e-6)
    assert cfg["loading"]["stress"] == pytest.approx(2e7)
    assert cfg["loading"]["temperature"] == pytest.approx(573.15)
    assert cfg.was_given("loading", "stress") and not cfg.was_given("loading", "system")


def test_linear_stiffness_reaches_the_material():
    from chemcompact.adapters import material_from_config

    class _Pack:
        thickness = 1.0

    cfg = validate({"mechanics": {"stiffness": "linear", "normal_stiffness_N_per_m": 2.5e8}})
    assert cfg["mechanics"]["normal_stiffness"] == 2.5e8
    assert material_from_config(cfg, _Pack()).kn == 2.5e8
    assert material_from_config(validate({}), _Pack()).kn == 0.0          # default: deformability


@pytest.mark.parametrize("raw, match", [
    ({"pack": {"porosty": 0.2}}, r"unknown key \[pack\] porosty: did you mean 'porosity'"),
    ({"packs": {}}, r"unknown section \[packs\]"),
    ({"pack": {"porosity": 1.2}}, r"porosity = 1.2 is above the allowed range 0 < x <= 0.25"),
    ({"pack": {"porosity": 0.0}}, r"porosity = 0 is below the allowed range"),
    ({"pack": {"d_lo_um": -5.0}}, r"d_lo_um = -5 µm is below the allowed range 1 <= x <= 10000 µm"),
    ({"loading": {"stress_MPa": 0}}, r"stress_MPa = 0 MPa is below"),
    ({"loading": {"system": "half-open"}}, r"system = 'half-open' is not one of"),
    ({"loading": {"stress_MPa": "20"}}, r"wrong type"),
    ({"pack": {"d_lo_um": 300.0, "d_hi_um": 200.0}}, r"d_lo_um > d_hi_um"),
    ({"pack": {"distribution": "bimodal", "bimodal_volume_fractions": [0.5, 0.6]}}, r"do not sum to 1"),
    ({"mechanics": {"stiffness": "hertz"}}, r"stiffness = 'hertz' is not one of"),
    ({"mechanics": {"normal_stiffness_N_per_m": 1e8}},
     r"normal_stiffness_N_per_m is unused with stiffness = \"deformability\" \(it needs stiffness = \"linear\"\)"),
    ({"mechanics": {"stiffness": "linear", "contact_modulus_GPa": 5.0}}, r"contact_modulus_GPa is unused"),
    ({"mechanics": {"stiffness": "linear", "normal_stiffness_N_per_m": -1.0}}, r"normal_stiffness_N_per_m = -1 N/m is below"),
    # keys the chosen options ignore are reported, never silently dropped (d_lo_um/d_hi_um with bimodal)
    ({"pack": {"distribution": "bimodal", "d_lo_um": 160.0}},
     r"\[pack\] d_lo_um is unused with distribution = \"bimodal\" \(it needs distribution = \"linear\" or \"gaussian\"\)"),
    ({"pack": {"distribution": "uniform", "d_hi_um": 320.0}}, r"d_hi_um is unused with distribution = \"uniform\""),
    ({"pack": {"bimodal_d_um": [100.0, 200.0]}}, r"bimodal_d_um is unused with distribution = \"gaussian\""),
    ({"pack": {"dim": 3, "thickness_m": 0.5}}, r"thickness_m is unused with dim = 3"),
    ({"pack": {"dim": 3, "shape": "cylinder", "n_grains": 100}}, r"n_grains is unused with shape = \"cylinder\""),
    ({"pack": {"dim": 3}, "permeability": {"hydraulic_factor": 0.8}},
     r"\[permeability\] hydraulic_factor is unused with \[pack\] dim = 3"),
    ({"loading": {"system": "closed", "exchange_rate_per_s": 1e-4}}, r"exchange_rate_per_s is unused with system"),
    ({"loading": {"pore_diffusivity_m2_per_s": 1e-9}}, r"pore_diffusivity_m2_per_s is unused with pore_fluid"),
    ({"stages": {"spacing": "linear", "t_first_s": 10.0}}, r"t_first_s is unused with spacing = \"linear\""),
    ({"permeability": {"stokes": False, "stokes_resolution": 2.0}}, r"stokes_resolution is unused with stokes = false"),
    # physically informed bounds: key, unit as written, allowed range, and a hint
    ({"pack": {"porosity": 0.6}}, r"porosity = 0.6 is above the allowed range 0 < x <= 0.25: looser than random loose"),
    ({"pack": {"dim": 3, "porosity": 0.6}}, r"porosity = 0.6 is above the allowed range 0 < x <= 0.45"),
    ({"loading": {"stress_MPa": 20e6}}, r"stress_MPa = 2e\+07 MPa is above the allowed range 0 < x <= 1000 MPa: did you mean Pa\?"),
    ({"pack": {"n_grains": 5}}, r"n_grains = 5 is below the allowed range 10 <= x .*too few grains"),
    ({"pack": {"d_lo_um": 160e-6, "d_hi_um": 320e-6}}, r"d_lo_um = 0.00016 µm is below .*did you mean metres\?"),
    ({"stages": {"t_end_years": 3.15e9}}, r"t_end_years = 3.15e\+09 years is above .*did you mean seconds\?"),
    ({"loading": {"temperature_C": -10.0}}, r"temperature_C = -10 °C is below the allowed range x >= 0 °C: the pore water would freeze"),
    ({"pack": {"shape": "cylinder"}}, r"shape = \"cylinder\" needs dim = 3"),
    ({"permeability": {"stokes_stages": [0.5]}}, r"stokes_stages = \[0.5\] is not a list of integers"),
    ({"permeability": {"stokes_stages": [0, 9]}}, r"stokes_stages names stage 9, but the study has stages 0..4"),
])
def test_bad_config_gives_one_line_error_naming_the_key(raw, match):
    with pytest.raises(InputError, match=match) as err:
        validate(raw)
    assert "\n" not in str(err.value)


def test_invalid_toml_file_is_reported(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[pack\nporosity = 0.2\n")
    with pytest.raises(InputError, match="invalid TOML"):
        load_config(bad)
    with pytest.raises(InputError, match="does not exist"):
        load_config(tmp_path / "missing.toml")


def test_3d_study_gets_the_3d_step_settings_unless_it_sets_its_own():
    from chemcompact.config import NUMERICS_3D

    two = validate({"pack": {"dim": 2}})
    three = validate({"pack": {"dim": 3}})
    assert two["numerics"]["chem_frac_overlap"] == 0.3 and two["numerics"]["chem_transient_fraction"] == 0.0
    for k, v in NUMERICS_3D.items():
        assert three["numerics"][k] == v
    own = validate({"pack": {"dim": 3}, "numerics": {"chem_frac_overlap": 0.4}})
    assert own["numerics"]["chem_frac_overlap"] == 0.4 and own["numerics"]["chem_relax_tol"] == 3e-3


def test_resolved_config_has_every_used_default_and_revalidates_to_the_same_hashes():
    from chemcompact.config import STEPS, dump_toml

    cfg = validate({"pack": {"distribution": "bimodal", "n_grains": 40}})
    r = cfg.resolved
    assert r["pack"]["bimodal_d_um"] == [100.0, 180.0] and r["pack"]["bimodal_volume_fractions"] == [0.3, 0.7]
    assert "d_lo_um" not in r["pack"] and "d_um" not in r["pack"]          # unused with bimodal: left out
    assert r["loading"]["stress_MPa"] == 20.0 and "pore_diffusivity_m2_per_s" not in r["loading"]
    import tomllib

    again = validate(tomllib.loads(dump_toml(r)))                        # the resolved file is a valid config
    assert again.resolved == r
    assert [again.step_hash(s) for s in STEPS] == [cfg.step_hash(s) for s in STEPS]


def test_step_hashes_change_only_with_the_keys_a_step_reads():
    base = validate({})
    temp = validate({"loading": {"temperature_C": 200.0}})
    assert base.step_hash("pack") == temp.step_hash("pack")
    assert base.step_hash("load") == temp.step_hash("load")               # loading reads stress and mode only
    assert base.step_hash("compact") != temp.step_hash("compact")
    stokes = validate({"permeability": {"stokes_resolution": 2.0}})
    assert stokes.step_hash("compact") == base.step_hash("compact") != validate({"pack": {"seed": 2}}).step_hash("compact")
    assert stokes.step_hash("permeability") != base.step_hash("permeability")
    assert validate({"output": {"vtk": False}}).step_hash("permeability") == base.step_hash("permeability")


def test_drop_unused_reports_what_a_template_merge_left_behind():
    from chemcompact.config import drop_unused

    raw, dropped = drop_unused({"pack": {"distribution": "uniform", "d_um": 180.0, "d_lo_um": 160.0, "d_hi_um": 320.0}})
    assert raw == {"pack": {"distribution": "uniform", "d_um": 180.0}}
    assert len(dropped) == 2 and all("unused with distribution" in d for d in dropped)


def test_key_listing_covers_the_schema_and_matches_the_docs():
    from pathlib import Path

    from chemcompact.config import SCHEMA, keys_markdown, keys_text

    text = keys_text()
    for sec, keys in SCHEMA.items():
        assert f"[{sec}]" in text
        for name, key in keys.items():
            assert key.help, f"[{sec}] {name} has no meaning"
            assert f"`[{sec}] {name}`" in keys_markdown()
    page = (Path(__file__).resolve().parents[1] / "docs" / "config.md").read_text()
    assert keys_markdown() in page, "docs/config.md key table is stale: paste `chemcompact keys --markdown` into it"


def test_a_key_added_later_leaves_old_study_folders_resumable_at_its_default():
    """``Key.later``: at its default (what studies did before the key existed) a later key is not in the
    step hashes, so a folder made before it resumes; set to anything else, it changes them."""
    from chemcompact.config import SCHEMA

    later = [(sec, k) for sec, keys in SCHEMA.items() for k, key in keys.items() if key.later]
    assert ("mechanics", "cementation") in later
    base = validate({})
    on = validate({"mechanics": {"cementation": True}})
    for sec, k in later:
        assert k not in base.step_inputs("permeability").get(sec, {}), (sec, k)
    assert on.step_inputs("compact")["mechanics"]["cementation"] is True
    assert on.step_hash("compact") != base.step_hash("compact")
    assert on.step_hash("pack") == base.step_hash("pack")
