"""Stale Numba caches are dropped when a source file changes (chemcompact_core.numba_cache)."""

import os

from chemcompact_core import numba_cache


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
    sources again: nothing removed; one edited helper (any package): every cache file of the
    packages goes, since a kernel elsewhere may have inlined it."""
    _tree(tmp_path)
    assert numba_cache.check(tmp_path) == 0 and len(_caches(tmp_path)) == 2 * len(numba_cache.PACKAGES)
    assert (tmp_path / "chemcompact_core" / "__pycache__" / "numba-sources.stamp").exists()
    assert numba_cache.check(tmp_path) == 0 and len(_caches(tmp_path)) == 2 * len(numba_cache.PACKAGES)
    (tmp_path / "porescale" / "mod.py").write_text("x = 2  # edited\n")
    assert numba_cache.check(tmp_path) == 2 * len(numba_cache.PACKAGES) and _caches(tmp_path) == []
    assert numba_cache.check(tmp_path) == 0                      # the new stamp holds


def test_the_check_can_be_switched_off(tmp_path, monkeypatch):
    _tree(tmp_path)
    numba_cache.check(tmp_path)
    (tmp_path / "dem" / "mod.py").write_text("x = 3\n")
    monkeypatch.setenv("CHEMCOMPACT_KEEP_NUMBA_CACHE", "1")
    assert numba_cache.check(tmp_path) == 0 and len(_caches(tmp_path)) == 2 * len(numba_cache.PACKAGES)
    monkeypatch.delenv("CHEMCOMPACT_KEEP_NUMBA_CACHE")
    assert numba_cache.check(tmp_path) == 2 * len(numba_cache.PACKAGES)
    assert not os.environ.get("CHEMCOMPACT_KEEP_NUMBA_CACHE")


# ---- Numba's cache under processes that compile at the same time (numba_cache.guard_saves) ----------
_KERNEL = """
from numba import njit

@njit(cache=True)
def total(a, s):
    t = 0.0
    for i in range(a.shape[0]):
        t += a[i] * s
    return t
"""
_DTYPES = ("float64", "float32", "int64", "int32", "int16", "uint8")

_COMPILE = """
import sys, time
import numpy as np
import chemcompact                          # installs the guard
from numba.core import caching
slow = caching.IndexDataCacheFile._save_index
def slow_save_index(self, overloads):       # widen the window between reading and writing the index
    time.sleep(0.3)
    slow(self, overloads)
caching.IndexDataCacheFile._save_index = slow_save_index
sys.path.insert(0, sys.argv[1])
import kern
a = np.arange(10).astype(sys.argv[2])
while time.time() < float(sys.argv[3]):     # all processes compile and save at the same moment
    pass
print(kern.total(a, 2.0))
"""

_LOAD = """
import sys
import numpy as np
import chemcompact
sys.path.insert(0, sys.argv[1])
import kern
for dt in sys.argv[2].split(","):
    assert kern.total(np.arange(10).astype(dt), 2.0) == 90.0, dt
print(sum(kern.total.stats.cache_hits.values()), sum(kern.total.stats.cache_misses.values()))
"""


def _run(code, *args, timeout=120):
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parent.parent
    env = dict(os.environ, PYTHONPATH=str(root), CHEMCOMPACT_KEEP_NUMBA_CACHE="1")
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=root)


def _index(tmp_path):
    import pickle
    (idx,) = (tmp_path / "__pycache__").glob("kern.total-*.nbi")
    with open(idx, "rb") as f:
        pickle.load(f)
        _, overloads = pickle.loads(f.read())
    return idx, overloads


def test_processes_compiling_one_kernel_at_once_keep_every_signature_apart(tmp_path):
    """Six processes compile one kernel for six dtypes and save at the same moment (each sleeps 0.3 s
    between reading the index and writing it). Numba 0.68 alone: each picks data file 1 and the index
    keeps one or two entries, one of them naming another dtype's code (measured: "can't unbox array",
    and a segmentation fault in CI). Guarded: six entries, six files, and a fresh process loads all
    six from the cache (no compile) with the right sums."""
    import time
    import subprocess
    import sys
    (tmp_path / "kern.py").write_text(_KERNEL)
    start = time.time() + 8.0
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root, CHEMCOMPACT_KEEP_NUMBA_CACHE="1")
    procs = [subprocess.Popen([sys.executable, "-c", _COMPILE, str(tmp_path), dt, str(start)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for dt in _DTYPES]
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0 and out.strip() == "90.0", err
    _, overloads = _index(tmp_path)
    assert len(overloads) == len(_DTYPES) and len(set(overloads.values())) == len(_DTYPES)
    r = _run(_LOAD, tmp_path, ",".join(_DTYPES))
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(len(_DTYPES)), "0"]          # six cache hits, nothing compiled


def test_an_index_entry_naming_another_signatures_code_is_recompiled(tmp_path):
    """The state an unguarded race leaves (two keys' data files swapped): the guarded load notices
    that the code was compiled for another signature, compiles afresh, and gets the right sums."""
    import pickle
    (tmp_path / "kern.py").write_text(_KERNEL)
    assert _run(_LOAD, tmp_path, "float64,int16").returncode == 0
    idx, overloads = _index(tmp_path)
    (k1, n1), (k2, n2) = overloads.items()
    with open(idx, "rb") as f:
        version = pickle.load(f)
        stamp, _ = pickle.loads(f.read())
    with open(idx, "wb") as f:
        pickle.dump(version, f, protocol=-1)
        f.write(pickle.dumps((stamp, {k1: n2, k2: n1}), protocol=-1))
    r = _run(_LOAD, tmp_path, "float64,int16")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["0", "2"]                       # both ignored and compiled


def test_importing_chemcompact_does_not_import_numba_and_numba_is_guarded_once_imported():
    r = _run("import sys, chemcompact; a = 'numba' in sys.modules; from numba.core import caching; "
             "print(a, getattr(caching.IndexDataCacheFile.save, '_chemcompact', False))")
    assert r.returncode == 0 and r.stdout.split() == ["False", "True"], r.stderr


def test_a_file_system_without_locks_saves_as_numba_does(tmp_path, monkeypatch):
    """Where the lock cannot be taken (some NFS mounts: flock raises) or its file cannot be made, the
    save goes on unlocked (Numba's own behaviour) instead of failing the compile."""
    import fcntl

    def no_lock(fd, op):
        raise OSError(37, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_lock)
    with numba_cache._locked(str(tmp_path / "x.nbi.lock")):
        pass
    with numba_cache._locked(str(tmp_path / "missing" / "x.nbi.lock")):
        pass


_PAIRS = """
import numpy as np
from dem.neighbors import build_pairs_serial
x = np.random.default_rng(1).random((200, 2)); r = np.full(200, 0.02)
print(len(build_pairs_serial(x, r, 0.01)[0]))
"""
_GENERATOR_FIRE = """
import numpy as np
from dem.packing.kernels import fire_relax
n = 50
x = np.random.default_rng(1).random((n, 2)) * 10.0
it, conv, nc, fsum, omax = fire_relax(x, np.ones(n), np.ones(n), np.zeros(2), np.full(2, 10.0), False,
                                      np.zeros(2), 0.0, 1.0, 0.3, 1e-6, 1e-3, 1000)
print(int(conv), nc)
"""


def test_the_generator_fire_loop_compiled_over_cached_neighbour_kernels_loads_in_a_new_process(tmp_path):
    """The pack generator's FIRE kernel calls the neighbour build, compiled here in a process that
    loaded the neighbour kernels from the cache (a user who ran the DEM before generating a pack).
    With a ``parallel=True`` kernel below the neighbour build, Numba 0.68 saves it without that
    kernel's code and the next process that loads it crashes (segmentation fault, exit -11). The
    three processes must all succeed, the last two with the same converged relaxation."""
    import subprocess
    import sys
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root, CHEMCOMPACT_KEEP_NUMBA_CACHE="1", NUMBA_CACHE_DIR=str(tmp_path))

    def run(code):
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, f"exit {r.returncode}: {r.stderr[-2000:]}"
        return r.stdout.split()

    pairs = run(_PAIRS)                       # neighbour kernels compiled and cached
    first = run(_GENERATOR_FIRE)              # FIRE compiled over the cached neighbour kernels
    assert run(_GENERATOR_FIRE) == first      # ... and loaded from the cache
    assert first[0] == "1" and int(first[1]) > 0 and int(pairs[0]) > 0
