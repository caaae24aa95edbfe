"""Stale Numba caches are dropped when a source file changes (chemcompact.numba_cache)."""

import os

from chemcompact import numba_cache


def _tree(root):
    for pkg in numba_cache.PACKAGES:
        (root / pkg / "__pycache__").mkdir(parents=True)
        (root / pkg / "mod.py").write_text("x = 1\n")
        (root / pkg / "__pycache__" / "mod.kernel-1.py311.nbi").write_bytes(b"index")
        (root / pkg / "__pycache__" / "mod.kernel-1.py311.1.nbc").write_bytes(b"code")


def _caches(root):
    return sorted(p.name for pkg in numba_cache.PACKAGES for p in (root / pkg).rglob("*.nb[ic]"))


def test_a_fresh_tree_keeps_its_cache_and_an_edit_drops_all_of_it(tmp_path):
    """First sight: the stamp is written, nothing removed (a fresh checkout has nothing stale); the same
    sources again: nothing removed; one edited helper (any package): every cache file of the three
    packages goes, since a kernel elsewhere may have inlined it."""
    _tree(tmp_path)
    assert numba_cache.check(tmp_path) == 0 and len(_caches(tmp_path)) == 6
    assert (tmp_path / "chemcompact" / "__pycache__" / "numba-sources.stamp").exists()
    assert numba_cache.check(tmp_path) == 0 and len(_caches(tmp_path)) == 6
    (tmp_path / "porescale" / "mod.py").write_text("x = 2  # edited\n")
    assert numba_cache.check(tmp_path) == 6 and _caches(tmp_path) == []
    assert numba_cache.check(tmp_path) == 0                      # the new stamp holds


def test_the_check_can_be_switched_off(tmp_path, monkeypatch):
    _tree(tmp_path)
    numba_cache.check(tmp_path)
    (tmp_path / "dem" / "mod.py").write_text("x = 3\n")
    monkeypatch.setenv("CHEMCOMPACT_KEEP_NUMBA_CACHE", "1")
    assert numba_cache.check(tmp_path) == 0 and len(_caches(tmp_path)) == 6
    monkeypatch.delenv("CHEMCOMPACT_KEEP_NUMBA_CACHE")
    assert numba_cache.check(tmp_path) == 6
    assert not os.environ.get("CHEMCOMPACT_KEEP_NUMBA_CACHE")
