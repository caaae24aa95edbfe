"""Versioned ``.npz`` files: one writer and one reader for every file format of the code.

A format is an :class:`NpzFormat`: the name of the file kind for messages (``what``), what
writes it (``writer``), and optionally a format tag and an integer version stored under
``format_key`` / ``version_key`` and the keys a file must hold. :func:`write_npz` writes
atomically (:mod:`chemcompact_core.atomic`: a crash never leaves a half-written file);
:func:`read_npz` loads every array and raises a one-line
:class:`~chemcompact_core.errors.InputError` that names the file, the problem and the fix for a
missing, truncated, corrupt, foreign or wrong-version file, or one that lacks a key (a
:class:`~chemcompact_core.errors.DamagedFileError` for a truncated or corrupt one).
"""

from __future__ import annotations

import os
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from chemcompact_core.atomic import atomic_path
from chemcompact_core.errors import DamagedFileError, InputError

__all__ = ["NpzFormat", "write_npz", "read_npz"]


@dataclass(frozen=True)
class NpzFormat:
    """One ``.npz`` file format.

    ``what``: the file kind in messages (``"chemcompact snapshot"``); ``writer``: what writes it
    (``"write_snapshot"``); ``tag`` / ``version``: the values stored under ``format_key`` /
    ``version_key`` (``None``: the format stores none and the reader checks none); ``required``:
    keys every file holds.
    """

    what: str
    writer: str
    tag: str | None = None
    version: int | None = None
    required: tuple = ()
    format_key: str = "format"
    version_key: str = "version"


def write_npz(path: str | os.PathLike, fmt: NpzFormat, arrays: dict) -> Path:
    """Write ``arrays`` (name -> array) atomically to exactly ``path`` (uncompressed ``np.savez``),
    after the format tag and version of ``fmt`` where it has them; returns the path."""
    path = Path(path)
    d = {}
    if fmt.tag is not None:
        d[fmt.format_key] = np.array(fmt.tag)
    if fmt.version is not None:
        d[fmt.version_key] = np.array(fmt.version)
    d.update(arrays)
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **d)
    return path


def read_npz(path: str | os.PathLike, fmt: NpzFormat, keys=None) -> dict:
    """Every array of the ``.npz`` at ``path`` (or those whose name passes ``keys(name)``), checked
    against ``fmt``: the file exists and is a whole npz, its tag and version are ``fmt``'s and it
    holds the ``required`` keys; otherwise a one-line :class:`InputError`."""
    path = Path(path)
    fix = f"give a file written by {fmt.writer}"
    if not path.is_file():
        raise InputError(f"{fmt.what} file {path} does not exist: give the path of a file written by {fmt.writer}")
    try:
        with np.load(path, allow_pickle=False) as z:
            files = list(z.files)
            if fmt.tag is not None and (fmt.format_key not in files or str(z[fmt.format_key]) != fmt.tag):
                raise InputError(f"{path} is not a {fmt.what}: {fix}")
            if fmt.version is not None:
                v = int(z[fmt.version_key]) if fmt.version_key in files else None
                if v != fmt.version:
                    raise InputError(f"{path} has {fmt.what} version {v}, this code reads {fmt.version}: "
                                     f"delete it and rerun {fmt.writer} with this version")
            missing = [k for k in fmt.required if k not in files]
            if missing:
                raise InputError(f"{path} lacks {', '.join(missing)}: it is not a {fmt.what} written by "
                                 f"{fmt.writer}; delete it and rerun")
            want = files if keys is None else [k for k in files if keys(k)]
            return {k: z[k] for k in want}
    except InputError:
        raise
    except (zipfile.BadZipFile, zlib.error, OSError, ValueError, EOFError, KeyError) as exc:
        raise DamagedFileError(f"{path} is not a {fmt.what} ({exc.__class__.__name__}: truncated, corrupt or "
                         f"not an npz): delete it and rerun, or {fix}") from None
