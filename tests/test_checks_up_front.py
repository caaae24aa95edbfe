"""Every value is checked before any work: non-finite numbers (config and command line), stages out
of range, the Stokes window against the expected sample and the Stokes memory against the machine."""

import math
import re

import numpy as np
import pytest

from chemcompact import checks
from chemcompact.cli import main
from chemcompact.config import load_config, validate
from chemcompact.pipeline import STOKES_COST, check_study
from chemcompact.schema import SCHEMA
from chemcompact_core.errors import InputError

FLOAT_KEYS = [(sec, name) for sec, keys in SCHEMA.items() for name, key in keys.items()
              if key.kind is float or (key.kind is list and key.item is float)]

SMALL_CYLINDER = """[pack]
dim = 3
shape = "cylinder"
cylinder_radius_mm = 0.6
cylinder_height_mm = 1.2

[stages]
n_stages = 2
t_end_years = 1.0

[permeability]
stokes_resolution = 1.0
"""


def _error(capsys) -> str:
    """The one ``error:`` line the command printed (other stderr lines are progress messages)."""
    lines = [s for s in capsys.readouterr().err.splitlines() if s.startswith("error:")]
    assert len(lines) == 1, lines
    return lines[0]


def _write(tmp_path, text, name="study.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_every_float_key_is_covered():
    assert len(FLOAT_KEYS) > 30 and ("loading", "temperature_C") in FLOAT_KEYS
    assert {sec for sec, _ in FLOAT_KEYS} == set(SCHEMA) - {"output"}    # [output] holds only switches


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("sec, name", FLOAT_KEYS, ids=[f"{s}.{n}" for s, n in FLOAT_KEYS])
def test_a_non_finite_number_is_refused_with_its_key(sec, name, value):
    given = [value] if SCHEMA[sec][name].kind is list else value
    with pytest.raises(InputError, match=rf"\[{sec}\] {name} = {value!r}.* is not a finite number: give "):
        validate({sec: {name: given}})


def test_the_message_names_the_unit_and_an_example():
    with pytest.raises(InputError) as exc:
        validate({"loading": {"temperature_C": math.nan}})
    assert str(exc.value).endswith("[loading] temperature_C = nan °C is not a finite number: "
                                   "give a temperature in °C, e.g. 300")
    with pytest.raises(InputError, match=r"d_lo_um = nan µm is not a finite number: give a length in µm, e.g. 160"):
        validate({"pack": {"d_lo_um": math.nan}})


def test_nan_written_in_toml_is_refused_at_load(tmp_path):
    with pytest.raises(InputError, match=r"\[permeability\] stokes_resolution = nan is not a finite number"):
        load_config(_write(tmp_path, "[permeability]\nstokes_resolution = nan\n"))


@pytest.mark.parametrize("flag", ["--stokes-resolution"])
@pytest.mark.parametrize("value", ["nan", "inf"])
def test_command_line_numbers_of_a_study_are_refused(tmp_path, capsys, flag, value):
    cfg = _write(tmp_path, "[stages]\nn_stages = 2\n")
    assert main(["run", str(cfg), "--out", str(tmp_path / "out"), flag, value]) == 2
    err = _error(capsys)
    assert err.startswith(f"error: {flag} ([permeability] stokes_resolution) = {value} is not a finite number")
    assert "\n" not in err and not (tmp_path / "out" / "pack.npz").exists()


@pytest.mark.parametrize("args, match", [
    (["--resolution", "inf"], r"--resolution \(\[permeability\] stokes_resolution\) = inf is not a finite number"),
    (["--hydraulic-factor", "nan"], r"--hydraulic-factor \(\[permeability\] hydraulic_factor\) = nan is not a finite"),
    (["--hydraulic-factor", "1.5"], r"hydraulic_factor\) = 1.5 is above the allowed range"),
])
def test_command_line_numbers_of_permeability_are_refused(tmp_path, capsys, args, match):
    from porescale.snapshot import Snapshot, write_snapshot

    rng = np.random.default_rng(0)
    snap = Snapshot(rng.uniform(0.1, 0.9, (20, 2)), np.full(20, 0.05), np.zeros(2), np.ones(2))
    write_snapshot(tmp_path / "stage_0000.npz", snap)
    assert main(["permeability", str(tmp_path / "stage_0000.npz"), *args]) == 2
    err = _error(capsys)
    assert re.search(match, err), err


def test_stokes_stages_beyond_the_study_are_refused(tmp_path, capsys):
    with pytest.raises(InputError, match=r"stokes_stages names stage 5, but the study has stages 0..4 "
                                         r"\(\[stages\] n_stages = 4\): give stages from 0 to 4"):
        validate({"permeability": {"stokes_stages": [0, 5]}})
    cfg = _write(tmp_path, "[stages]\nn_stages = 4\n")
    assert main(["run", str(cfg), "--out", str(tmp_path / "out"), "--stokes-stages", "0,5"]) == 2
    err = _error(capsys)
    assert err == ("error: --stokes-stages 0,5: stage 5 is not a stage of this study, which has stages 0..4 "
                   "([stages] n_stages = 4): give stages from 0 to 4")
    assert validate({"permeability": {"stokes_stages": [0, 4]}})["permeability"]["stokes_stages"] == [0, 4]


def test_an_explicit_window_too_large_for_the_sample_is_refused_before_packing(tmp_path, capsys):
    cfg = _write(tmp_path, SMALL_CYLINDER + "stokes_window_grains = 500\n")
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--out", str(out)]) == 2
    err = _error(capsys)
    assert err.startswith("error: [permeability] stokes_window_grains = 500: the cylinder's inscribed square prism "
                          "holds only ~63 grain centres"), err
    assert "give [permeability] stokes_window_grains below 63" in err
    assert not (out / "pack.npz").exists() and not (out / "provenance.json").exists()


def test_the_default_window_adapts_to_a_small_sample_and_says_so(tmp_path):
    cfg = load_config(_write(tmp_path, SMALL_CYLINDER))
    lines = []
    check_study(cfg, lines.append)
    assert cfg["permeability"]["stokes_window_grains"] == 31                 # half of the ~63 the prism holds
    assert cfg.resolved["permeability"]["stokes_window_grains"] == 31        # recorded in resolved_config.toml
    assert any("default window of 500: the window takes 31 grains ([permeability] stokes_window_grains" in s
               for s in lines), lines


def test_the_default_window_of_a_large_enough_sample_is_unchanged(tmp_path):
    cfg = load_config(_write(tmp_path, SMALL_CYLINDER.replace("0.6", "2.0").replace("1.2", "4.0")))
    lines = []
    check_study(cfg, lines.append)
    assert cfg["permeability"]["stokes_window_grains"] == 500 and not any("window" in s for s in lines)


def test_the_expected_sample_is_the_pack_the_config_draws(tmp_path):
    cfg = load_config(_write(tmp_path, SMALL_CYLINDER))
    s = checks.expected_sample(cfg)
    assert s["n"] == 100 and s["capacity"] == 63          # the built pack: 100 grains, 65 in the prism


def test_the_stokes_memory_is_compared_with_the_machine(tmp_path, monkeypatch, capsys):
    cfg_file = _write(tmp_path, "[stages]\nn_stages = 2\n")
    cfg = load_config(cfg_file)
    need = checks.stokes_memory_estimate(cfg, STOKES_COST)
    assert need > 0
    monkeypatch.setattr(checks, "machine_memory", lambda: 0.5 * need)
    out = tmp_path / "out"
    assert main(["run", str(cfg_file), "--out", str(out)]) == 2
    err = _error(capsys)
    assert err.startswith("error: the Stokes solve needs ~")
    assert "lower [permeability] stokes_resolution" in err and not (out / "pack.npz").exists()
    monkeypatch.setattr(checks, "machine_memory", lambda: 1.5 * need)   # above half: a warning, no refusal
    lines = []
    check_study(load_config(cfg_file), lines.append)
    assert any(s.startswith("warning: the Stokes solve needs ~") for s in lines), lines
    monkeypatch.setattr(checks, "machine_memory", lambda: 3.0 * need)
    lines = []
    check_study(load_config(cfg_file), lines.append)
    assert lines == []
    check_study(validate({"stages": {"n_stages": 2}, "permeability": {"stokes": False}}), lines.append)
    monkeypatch.setattr(checks, "machine_memory", lambda: 0.5 * need)
    check_study(validate({"stages": {"n_stages": 2}, "permeability": {"stokes": False}}), lines.append)
    assert lines == []                                              # no Stokes: no memory check
