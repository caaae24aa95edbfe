"""Checkpoint and restart of a compaction run: the engine's state and the driver's in one
``.npz`` (format ``chemcompact-compaction-checkpoint``), so a resumed run reproduces the
uninterrupted one bit for bit. The last two are kept (``run.ckpt.npz`` and ``run.ckpt.prev.npz``):
a resume whose newest file is damaged goes on from the previous one, to the same results."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from chemcompact_core.errors import DamagedFileError, InputError, OutputError
from chemcompact_core.npz import NpzFormat, read_npz
from dem import checkpoint as _engine_file
from dem.compaction.settings import CompactionSettings
from dem.compaction.state import INT_FIELDS, SCALAR_FIELDS, DriverState
from dem.simulation import Simulation

__all__ = ["CKPT_FORMAT", "CKPT_NPZ", "CKPT_VERSION", "LEGACY_GROWTH_MODE", "has_checkpoint", "load_checkpoint",
           "previous_checkpoint", "read_checkpoint", "read_latest_checkpoint", "resume_simulation",
           "save_checkpoint"]

CKPT_FORMAT = "chemcompact-compaction-checkpoint"
CKPT_VERSION = 1
LEGACY_GROWTH_MODE = "sphere"   # growth of a checkpoint whose settings do not record growth_mode
CKPT_NPZ = NpzFormat(what="compaction checkpoint", writer="compact(checkpoint=...)", tag=CKPT_FORMAT,
                     version=CKPT_VERSION, format_key="cc_format", version_key="cc_version",
                     required=("cc_scalars", "cc_ints", "cc_wall_keys", "cc_wall_C", "cc_de_prev", "cc_settings"))


def previous_checkpoint(path) -> Path:
    """Where the checkpoint before the newest one at ``path`` is kept: ``run.ckpt.npz`` ->
    ``run.ckpt.prev.npz``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def save_checkpoint(path: Path, sim, st: DriverState, s: CompactionSettings) -> None:
    """Engine state (:meth:`Simulation.state_dict`) and driver state into one ``.npz`` at ``path``,
    written atomically by the engine's file format (:func:`dem.checkpoint.write`); the file it
    replaces becomes :func:`previous_checkpoint`, so the last two checkpoints are kept."""
    path = Path(path)
    if path.exists():
        try:
            os.replace(path, previous_checkpoint(path))
        except OSError as exc:
            raise OutputError(previous_checkpoint(path), exc) from None
    d = sim.state_dict()
    d.update(st.arrays())
    d["cc_format"] = np.array(CKPT_FORMAT)
    d["cc_version"] = np.array(CKPT_VERSION)
    d["cc_settings"] = np.array(json.dumps(s.physics_key(), sort_keys=True, default=str))
    _engine_file.write(path, d)


def resume_simulation(checkpoint, log=None):
    """Read a compaction checkpoint (the previous one where it is damaged:
    :func:`read_latest_checkpoint`): returns (sim, state) where state is a dict of the driver
    state (step, time, C_pore, budget terms, ...) and ``state['settings']`` the physics settings."""
    state, st, key, _ = read_latest_checkpoint(checkpoint, log)
    sim = Simulation.from_state_dict(state)
    out = {k: getattr(st, k) for k in SCALAR_FIELDS + INT_FIELDS}
    out.update(wall_keys=st.wall_keys, wall_C=st.wall_C, settings=key)
    return sim, out


def read_checkpoint(path: Path):
    """(engine state dict, DriverState, physics settings) from a file written by
    :func:`save_checkpoint`; a one-line InputError for anything else (chemcompact_core.npz)."""
    d = read_npz(path, CKPT_NPZ, keys=lambda k: k.startswith("cc_"))
    state = _engine_file.read(path)
    key = json.loads(str(d["cc_settings"]))
    key.setdefault("growth_mode", LEGACY_GROWTH_MODE)   # a file that does not record it grew as "sphere"
    return state, DriverState.from_arrays(d), key


def read_latest_checkpoint(path, log=None):
    """(engine state dict, DriverState, physics settings, the file read) of the newest whole checkpoint:
    ``path``, or :func:`previous_checkpoint` where ``path`` is damaged or missing (``log`` gets one
    line saying so); a one-line DamagedFileError where no whole one is left."""
    path = Path(path)
    prev = previous_checkpoint(path)
    damaged = []
    for p in (path, prev):
        if not p.exists():
            continue
        try:
            out = read_checkpoint(p)
        except DamagedFileError:
            damaged.append(p)
            continue
        if p != path and log is not None:
            why = f"checkpoint {path} is damaged" if damaged else f"checkpoint {path} is missing"
            log(f"{why}: resuming from the previous one, {p.name}")
        return (*out, p)
    if not damaged:
        raise InputError(f"checkpoint {path} does not exist: give the path of a file written by compact(checkpoint=...)")
    names = " and ".join(str(p) for p in damaged)
    raise DamagedFileError(f"checkpoint {names} {'is' if len(damaged) == 1 else 'are'} damaged: delete "
                           f"{'it' if len(damaged) == 1 else 'them'} to rerun the compaction from its start (to the same "
                           "results)")


def has_checkpoint(path) -> bool:
    """Whether ``path`` or its :func:`previous_checkpoint` exists (a run to resume)."""
    return Path(path).exists() or previous_checkpoint(path).exists()


def load_checkpoint(path: Path):
    """(sim, DriverState, physics settings) from a file written by :func:`save_checkpoint`."""
    state, st, key = read_checkpoint(path)
    return Simulation.from_state_dict(state), st, key
