"""The worker process of :mod:`porescale.poremesh.parallel`: ``python -m porescale.poremesh.volume_worker``
reads one pickled job (:func:`porescale.poremesh.build.mesh_volumes` keywords) on stdin and writes
``("ok", result)`` or ``("error", exception)`` on stdout; no job (the caller ended) ends it quietly."""

from __future__ import annotations

import pickle
import sys

from .build import mesh_volumes

__all__ = ["main"]


def main() -> None:
    """Run one job from stdin (module docstring)."""
    data = sys.stdin.buffer.read()
    if not data:                      # the caller ended (or had no job for this worker)
        return
    job = pickle.loads(data)
    try:
        out = ("ok", mesh_volumes(**job))
    except Exception as exc:  # noqa: BLE001 -- the caller re-raises it
        out = ("error", exc)
    sys.stdout.buffer.write(pickle.dumps(out))
    sys.stdout.buffer.flush()


if __name__ == "__main__":
    main()
