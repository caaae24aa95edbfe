"""Drop Numba's on-disk cache when any source file of the project changed.

Numba's cache (``cache=True``) is keyed on each kernel's own file: a kernel that inlines a helper
from another file keeps its cached machine code when only the helper changed, and such stale code
can crash the interpreter (a segmentation fault, seen after an edit in ``dem/``). ``make setup``
clears the cache whenever a source changed; this does the same for any other way in (a direct
``chemcompact`` call, a script, a notebook). It runs once per process, when :mod:`chemcompact_core`
is first imported -- before any kernel is called, since ``dem``, ``porescale`` and ``chemcompact``
all import it first -- and costs one ``stat`` per source file.

The stamp (paths, sizes and modification times of every ``.py`` file of :data:`PACKAGES`) is kept
in ``chemcompact_core/__pycache__/numba-sources.stamp``. A missing stamp is
written without clearing (a fresh checkout has no cache to distrust); a different one clears every
``.nbi`` / ``.nbc`` file of those packages first. Unwritable folders (an installed package
without write access) are left alone. Set ``CHEMCOMPACT_KEEP_NUMBA_CACHE=1`` to skip the check.

:func:`guard_saves` closes a race in Numba's cache itself (numba 0.68 ``IndexDataCacheFile.save``):
two processes that compile the same kernel for different signatures at the same time (the test
workers, Dask workers of a sweep, a CLI run beside a notebook) each read the index, each pick the
first free data file ``...1.nbc``, and the last writer's index then names a file holding the other
signature's machine code. A later process loads that code for the wrong argument types: a
``TypeError`` ("can't unbox array") at best, a segmentation fault at worst (CI on 2026-12-24, three
test workers in a row in ``_slice_areas``). Saves are therefore serialised per index file by an
``flock`` and re-read the index inside the lock, each data file is written before the index that
names it, and a loaded entry whose signature is not the one asked for is ignored (compiled afresh).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.abc
import itertools
import os
import sys
from pathlib import Path

__all__ = ["PACKAGES", "check", "guard_saves", "source_stamp"]

PACKAGES = ("chemcompact_core", "dem", "porescale", "chemcompact")


def source_stamp(root: Path) -> str:
    """Hash of (relative path, size, mtime_ns) of every ``.py`` file of :data:`PACKAGES` under ``root``."""
    h = hashlib.sha1()
    for pkg in PACKAGES:
        for p in sorted((root / pkg).rglob("*.py")):
            st = p.stat()
            h.update(f"{p.relative_to(root)}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def check(root: Path | None = None) -> int:
    """Clear the stale cache under ``root`` (default: the folder holding the packages); returns the
    number of cache files removed (0 when the stamp matched, was missing, or could not be kept)."""
    if os.environ.get("CHEMCOMPACT_KEEP_NUMBA_CACHE"):
        return 0
    root = Path(__file__).resolve().parent.parent if root is None else Path(root)
    stamp_file = root / "chemcompact_core" / "__pycache__" / "numba-sources.stamp"
    try:
        new = source_stamp(root)
        old = stamp_file.read_text().strip() if stamp_file.exists() else None
        if old == new:
            return 0
        removed = 0
        if old is not None:
            for pkg in PACKAGES:
                for p in (root / pkg).rglob("*.nb[ic]"):
                    try:
                        p.unlink()
                        removed += 1
                    except FileNotFoundError:
                        pass
        stamp_file.parent.mkdir(exist_ok=True)
        tmp = stamp_file.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(new + "\n")
        os.replace(tmp, stamp_file)
        return removed
    except OSError:
        return 0


# --------------------------------------------------------------------------------------
# A race-free Numba cache (see the module docstring)
# --------------------------------------------------------------------------------------
@contextlib.contextmanager
def _locked(path: str):
    """An exclusive ``flock`` on ``path`` (created if missing); no lock where ``fcntl``, the lock file
    or locking itself is unavailable (then Numba's own, racy, behaviour: never an error)."""
    try:
        import fcntl
    except ImportError:          # not POSIX: Numba's own behaviour
        yield
        return
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:              # a folder Numba can write but we cannot lock in: Numba's own behaviour
        yield
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:          # a file system without locks (some NFS mounts)
            pass
        yield
    finally:
        os.close(fd)             # closing releases the lock


def _locked_save(self, key, data):
    """IndexDataCacheFile.save, serialised per index and writing the data before the index."""
    with _locked(self._index_path + ".lock"):
        overloads = self._load_index()          # re-read inside the lock: another process may have added
        name = overloads.get(key)
        if name is None:
            used = set(overloads.values())
            name = next(n for n in (self._data_name(i) for i in itertools.count(1)) if n not in used)
            self._save_data(name, data)         # the index never names a file not yet written
            overloads[key] = name
            self._save_index(overloads)
        else:
            self._save_data(name, data)


def _checked_load_overload(self, sig, target_context):
    """Cache._load_overload that ignores an entry compiled for another signature (an old race's)."""
    cres = _ORIGINAL_LOAD(self, sig, target_context)
    have = getattr(getattr(cres, "signature", None), "args", None)
    if cres is not None and have is not None:
        from numba.core import sigutils
        want, _ = sigutils.normalize_signature(sig)
        if tuple(have) != tuple(want):
            return None
    return cres


_ORIGINAL_LOAD = None


def _patch(caching) -> None:
    """Install the guard on Numba's caching module; a Numba without the methods it replaces (not
    0.68's layout) is left as it is (tests/test_numba_cache.py then fails and says so)."""
    global _ORIGINAL_LOAD
    idx, cache = getattr(caching, "IndexDataCacheFile", None), getattr(caching, "Cache", None)
    needed = ("save", "_load_index", "_save_index", "_save_data", "_data_name")
    if idx is None or cache is None or not all(hasattr(idx, m) for m in needed) \
            or not hasattr(cache, "_load_overload"):
        return
    if getattr(idx.save, "_chemcompact", False):
        return
    _locked_save._chemcompact = True
    _ORIGINAL_LOAD = caching.Cache._load_overload
    caching.IndexDataCacheFile.save = _locked_save
    caching.Cache._load_overload = _checked_load_overload


class _PatchOnImport(importlib.abc.MetaPathFinder):
    """Patches ``numba.core.caching`` right after it is first imported (``import chemcompact_core`` does
    not import Numba: the command line's start-up stays fast)."""

    def find_spec(self, name, path=None, target=None):
        if name != "numba.core.caching":
            return None
        sys.meta_path.remove(self)
        import importlib.util
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_and_patch(module):
            exec_module(module)
            _patch(module)

        spec.loader.exec_module = exec_and_patch
        return spec


def guard_saves() -> None:
    """Make Numba's on-disk cache safe for processes that compile at the same time (idempotent)."""
    if "numba.core.caching" in sys.modules:
        _patch(sys.modules["numba.core.caching"])
    elif not any(isinstance(f, _PatchOnImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _PatchOnImport())
