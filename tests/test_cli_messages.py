"""What the command line tells a new user: the compile notice on a cold Numba cache, and the key
listing's 3-D defaults agreeing with the README and with what a 3-D study resolves to."""

import re
import tomllib
from pathlib import Path

import pytest

import chemcompact.cli as cli
import chemcompact.pipeline as pipeline
from chemcompact.config import validate
from chemcompact.schema import SCHEMA, keys_text

ROOT = Path(__file__).resolve().parent.parent

CONFIG = """[pack]
dim = 2
n_grains = 20
[stages]
t_end_years = 1.0
n_stages = 1
[permeability]
stokes = false
"""


@pytest.fixture
def pack_cmd(tmp_path, monkeypatch):
    """``chemcompact pack`` with the pack step replaced by a stub that logs where it starts."""
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(CONFIG)

    def fake_make_pack(cfg_, paths, log=print):
        log("PACK STEP STARTS")

    monkeypatch.setattr(pipeline, "make_pack", fake_make_pack)
    return ["pack", str(cfg), "--out", str(tmp_path / "out")]


@pytest.mark.parametrize("cold", [True, False])
def test_compile_notice_comes_before_the_first_kernel_only_on_a_cold_cache(pack_cmd, monkeypatch, capsys, cold):
    monkeypatch.setattr(cli, "numba_cache_cold", lambda: cold)
    assert cli.main(pack_cmd) == 0
    err = capsys.readouterr().err.splitlines()
    assert "PACK STEP STARTS" in err
    if cold:
        assert err.count(cli.COMPILE_MESSAGE) == 1
        assert err.index(cli.COMPILE_MESSAGE) < err.index("PACK STEP STARTS")
        assert "first run only" in cli.COMPILE_MESSAGE
    else:
        assert cli.COMPILE_MESSAGE not in err


def test_compile_notice_is_silent_with_quiet_and_after_a_bad_config(pack_cmd, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cli, "numba_cache_cold", lambda: True)
    assert cli.main(pack_cmd + ["-q"]) == 0
    assert cli.COMPILE_MESSAGE not in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[pack]\nn_grains = 0\n")
    assert cli.main(["pack", str(bad), "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err   # one line, no compile notice before it


def test_cold_cache_detector_looks_for_the_driver_kernel(tmp_path, monkeypatch):
    """Cold exactly when no ``stepping.advance-*.nbi`` lies in the package's __pycache__ (or NUMBA_CACHE_DIR)."""
    import importlib.util

    pkg = tmp_path / "dem"
    (pkg / "__pycache__").mkdir(parents=True)
    spec = importlib.util.spec_from_loader("dem", loader=None, is_package=True)
    spec.submodule_search_locations = [str(pkg)]
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: spec)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    (pkg / "__pycache__" / "stepping.advance-34.py311.nbi.lock").write_text("")
    assert cli.numba_cache_cold()
    (pkg / "__pycache__" / "stepping.advance-34.py311.nbi").write_text("")
    assert not cli.numba_cache_cold()
    (pkg / "__pycache__" / "stepping.advance-34.py311.nbi").unlink()
    cache = tmp_path / "cache" / "dem_0123"
    cache.mkdir(parents=True)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    assert cli.numba_cache_cold()
    (cache / "stepping.advance-34.py311.nbi").write_text("")
    assert not cli.numba_cache_cold()


def _listed_default(text: str, key: str) -> str:
    line = next(ln for ln in text.splitlines() if re.match(rf"\s+{key}\s", ln))
    return line.split()[2]


def test_keys_dim3_shape_default_agrees_with_the_readme_and_a_3d_study(capsys):
    """``keys --dim 3``, the README's config example and a resolved 3-D study name the same default shape."""
    readme = (ROOT / "README.md").read_text()
    block = next(b for b in re.findall(r"```toml\n(.*?)```", readme, re.S) if "[pack]" in b)
    readme_pack = tomllib.loads(block)["pack"]
    m = re.search(r'^shape = "(\w+)".*#.*default', block, re.M)
    assert m, "the README's config example states the default [pack] shape"
    resolved = validate({"pack": {"dim": 3}})["pack"]["shape"]
    assert readme_pack["shape"] == m.group(1) == SCHEMA["pack"]["shape"].default == resolved
    assert cli.main(["keys", "--dim", "3"]) == 0
    assert _listed_default(capsys.readouterr().out, "shape") == f'"{resolved}"'
    assert _listed_default(keys_text(3), "porosity") == "0.38"   # the 3-D default that does differ
    for doc in ("docs/model.md", "docs/stokes.md", "docs/crosscheck.md", "README.md"):
        text = (ROOT / doc).read_text()
        assert not re.search(r"cylinder[^.]{0,40}the default 3-D|default 3-D (pack|sample)", text), doc
