import pytest

from chemcompact.config import load_config, validate
from chemcompact.errors import InputError


def test_units_are_converted_to_si_and_suffixes_dropped():
    cfg = validate({"pack": {"d_lo_um": 160, "d_hi_um": 320}, "loading": {"stress_MPa": 20, "temperature_C": 300}})
    assert cfg["pack"]["d_lo"] == pytest.approx(160e-6)
    assert cfg["loading"]["stress"] == pytest.approx(2e7)
    assert cfg["loading"]["temperature"] == pytest.approx(573.15)
    assert cfg.was_given("loading", "stress") and not cfg.was_given("loading", "system")


def test_linear_stiffness_reaches_the_material():
    from chemcompact.pipeline import material_from_config

    class _Pack:
        thickness = 1.0

    cfg = validate({"mechanics": {"stiffness": "linear", "normal_stiffness_N_per_m": 2.5e8}})
    assert cfg["mechanics"]["normal_stiffness"] == 2.5e8
    assert material_from_config(cfg, _Pack()).kn == 2.5e8
    assert material_from_config(validate({}), _Pack()).kn == 0.0          # default: deformability


@pytest.mark.parametrize("raw, match", [
    ({"pack": {"porosty": 0.2}}, r"unknown key \[pack\] porosty: did you mean 'porosity'"),
    ({"packs": {}}, r"unknown section \[packs\]"),
    ({"pack": {"porosity": 1.2}}, r"porosity = 1.2 is above its maximum"),
    ({"pack": {"porosity": 0.0}}, r"porosity = 0.0 is below its minimum"),
    ({"pack": {"d_lo_um": -5.0}}, r"d_lo_um = -5.0 is below its minimum"),
    ({"loading": {"stress_MPa": 0}}, r"stress_MPa = 0.0 is below"),
    ({"loading": {"system": "half-open"}}, r"system = 'half-open' is not one of"),
    ({"loading": {"stress_MPa": "20"}}, r"wrong type"),
    ({"pack": {"d_lo_um": 300.0, "d_hi_um": 200.0}}, r"d_lo_um > d_hi_um"),
    ({"pack": {"distribution": "bimodal", "bimodal_volume_fractions": [0.5, 0.6]}}, r"do not sum to 1"),
    ({"mechanics": {"stiffness": "hertz"}}, r"stiffness = 'hertz' is not one of"),
    ({"mechanics": {"normal_stiffness_N_per_m": 1e8}}, r"normal_stiffness_N_per_m needs stiffness = \"linear\""),
    ({"mechanics": {"stiffness": "linear", "contact_modulus_GPa": 5.0}}, r"contact_modulus_GPa is unused"),
    ({"mechanics": {"stiffness": "linear", "normal_stiffness_N_per_m": -1.0}}, r"normal_stiffness_N_per_m = -1.0 is below"),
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
