"""Checkpoint and restart of a compaction run: the engine's state and the driver's in one
``.npz`` (format ``chemcompact-compaction-checkpoint``), so a resumed run reproduces the
uninterrupted one bit for bit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from chemcompact_core.npz import NpzFormat, read_npz
from dem import checkpoint as _engine_file
from dem.compaction.settings import CompactionSettings
from dem.compaction.state import INT_FIELDS, SCALAR_FIELDS, DriverState
from dem.simulation import Simulation

__all__ = ["CKPT_FORMAT", "CKPT_NPZ", "CKPT_VERSION", "LEGACY_GROWTH_MODE", "load_checkpoint", "read_checkpoint",
           "resume_simulation", "save_checkpoint"]

CKPT_FORMAT = "chemcompact-compaction-checkpoint"
CKPT_VERSION = 1
LEGACY_GROWTH_MODE = "sphere"   # growth of a checkpoint whose settings do not record growth_mode
CKPT_NPZ = NpzFormat(what="compaction checkpoint", writer="compact(checkpoint=...)", tag=CKPT_FORMAT,
                     version=CKPT_VERSION, format_key="cc_format", version_key="cc_version",
                     required=("cc_scalars", "cc_ints", "cc_wall_keys", "cc_wall_C", "cc_de_prev", "cc_settings"))


def save_checkpoint(path: Path, sim, st: DriverState, s: CompactionSettings) -> None:
    """Engine state (:meth:`Simulation.state_dict`) and driver state into one ``.npz`` at ``path``,
    written atomically by the engine's file format (:func:`dem.checkpoint.write`)."""
    d = sim.state_dict()
    d.update(st.arrays())
    d["cc_format"] = np.array(CKPT_FORMAT)
    d["cc_version"] = np.array(CKPT_VERSION)
    d["cc_settings"] = np.array(json.dumps(s.physics_key(), sort_keys=True, default=str))
    _engine_file.write(path, d)


def resume_simulation(checkpoint):
    """Read a compaction checkpoint: returns (sim, state) where state is a dict of the driver
    state (step, time, C_pore, budget terms, ...) and ``state['settings']`` the physics settings."""
    sim, st, key = load_checkpoint(Path(checkpoint))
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


def load_checkpoint(path: Path):
    """(sim, DriverState, physics settings) from a file written by :func:`save_checkpoint`."""
    state, st, key = read_checkpoint(path)
    return Simulation.from_state_dict(state), st, key
