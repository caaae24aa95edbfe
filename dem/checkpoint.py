"""The DEM checkpoint file: one engine state dict in one ``.npz``, with a format name and version.

The state dict is :meth:`dem.simulation.Simulation.state_dict` (numpy arrays and scalars
only): particles (x, v, ω, last forces/torques, radii, masses, inertia, material ids, ``ids``
= input index of each particle), material, options, the neighbour list with all contact
history, the CSR order, wall contacts with history, walls with servo state, the neighbour-build
references (they fix the rebuild schedule), time bookkeeping and step counter. This module only
writes and reads the file: :func:`write` adds the format name and version and writes
atomically; :func:`read` checks them and returns the dict (keys beyond the engine's, e.g. a
compaction driver's, pass through). Arrays come back exactly, so ``run(2n)`` and
``run(n); save; load; run(n)`` give identical arrays (``np.array_equal``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from chemcompact_core.atomic import atomic_path
from chemcompact_core.errors import DamagedFileError, InputError, require

__all__ = ["FORMAT", "VERSION", "read", "write"]

FORMAT = "chemcompact-dem-checkpoint"
VERSION = 1
_HEADER = ("format", "version")


def write(path, state: dict) -> Path:
    """Write the state dict ``state`` to ``path`` (.npz) atomically and return the path."""
    path = Path(path)
    for k in _HEADER:
        require(k not in state, f"state dict has a key {k!r}, which the file header uses: rename that entry")
    d = {"format": np.array(FORMAT), "version": np.array(VERSION)}
    d.update(state)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, **d)
    return path


def read(path) -> dict:
    """Read a file written by :func:`write`: the state dict (without the header), checked for
    format and version."""
    path = Path(path)
    require(path.exists(), f"checkpoint {path} does not exist: give the path of a file written by Simulation.save")
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is bad input
        raise InputError(f"{path} is not a DEM checkpoint ({exc.__class__.__name__}): give a file written by Simulation.save") from None
    with data:
        require("format" in data and str(data["format"]) == FORMAT,
                f"{path} is not a DEM checkpoint: give a file written by Simulation.save")
        v = int(data["version"])
        require(v == VERSION, f"{path} has checkpoint version {v}, this code reads {VERSION}: re-save it with this version")
        try:
            return {k: data[k] for k in data.files if k not in _HEADER}
        except Exception as exc:  # noqa: BLE001 - an array that cannot be read whole: a damaged file
            raise DamagedFileError(f"checkpoint {path} is damaged ({exc.__class__.__name__}): delete it and "
                                   "save it again") from None
