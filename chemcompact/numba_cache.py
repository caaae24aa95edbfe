"""Drop Numba's on-disk cache when any source file of the project changed.

Numba's cache (``cache=True``) is keyed on each kernel's own file: a kernel that inlines a helper
from another file keeps its cached machine code when only the helper changed, and such stale code
can crash the interpreter (a segmentation fault, seen after an edit in ``dem/``). ``make setup``
clears the cache whenever a source changed; this does the same for any other way in (a direct
``chemcompact`` call, a script, a notebook). It runs once per process, when :mod:`chemcompact` is
first imported -- before any kernel is called, since ``dem`` and ``porescale`` import it first --
and costs one ``stat`` per source file.

The stamp (paths, sizes and modification times of every ``.py`` file of ``dem``, ``porescale`` and
``chemcompact``) is kept in ``chemcompact/__pycache__/numba-sources.stamp``. A missing stamp is
written without clearing (a fresh checkout has no cache to distrust); a different one clears every
``.nbi`` / ``.nbc`` file of the three packages first. Unwritable folders (an installed package
without write access) are left alone. Set ``CHEMCOMPACT_KEEP_NUMBA_CACHE=1`` to skip the check.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

PACKAGES = ("dem", "porescale", "chemcompact")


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
    stamp_file = root / "chemcompact" / "__pycache__" / "numba-sources.stamp"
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
