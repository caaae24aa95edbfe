"""Pore meshes built in a helper process, so that the next level's mesh overlaps this level's solve.

Why: :func:`porescale.stokes.converge.converged_permeability` runs its levels one after another, and
each level leaves a core idle much of the time: the OCC boolean, gmsh's 3-D Delaunay and
pyamg's set-up are serial, only the surface meshing, the assembly and the V-cycles use both
cores (1,000 spheres, five levels: 1,126 s CPU in 846 s wall on 2 cores). A helper process
that meshes level ``l + 1`` while level ``l`` solves fills the idle core.

The helper runs :func:`porescale.poremesh.build_pore_mesh` itself, on the same arguments, so
the mesh is the one an in-process call builds (bit for bit with one gmsh thread). It is a
plain ``python -m porescale.stokes.meshworker`` child talking over two pipes (pickled jobs and
results), not :mod:`multiprocessing`, whose start methods re-import the caller's main
script. Its temporary files (the cached pore solid) live in a directory that
:meth:`MeshWorker.close` removes, also when the child is killed in the middle of a mesh; a
caller killed outright (``kill -9``) closes the pipes, and the helper then removes the
directory and exits after its current mesh.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from multiprocessing.connection import Connection

from ..poremesh import build as mesh_build
from ..poremesh import build_pore_mesh, drop_solid_cache
from ..poremesh import parallel as mesh_parallel

__all__ = ["MeshWorker", "MeshWorkerError", "main"]


class MeshWorkerError(RuntimeError):
    """The helper process died (not an error of the mesh itself, which is re-raised as is)."""


class MeshWorker:
    """One helper process; ``submit`` a mesh, later take its ``result``, ``close`` at the end."""

    def __init__(self, mesh_threads: int = 1, mesh_workers: int | None = None):
        """``mesh_workers``: :data:`porescale.poremesh.parallel.MESH_WORKERS` in the helper (None: this
        process's value)."""
        workers = mesh_parallel.MESH_WORKERS if mesh_workers is None else mesh_workers
        self.tmp = tempfile.mkdtemp(prefix="chemcompact-mesh-")
        r_job, w_job = os.pipe()
        r_res, w_res = os.pipe()
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "porescale.stokes.meshworker", str(r_job), str(w_res), str(int(mesh_threads)), self.tmp,
             str(int(workers))],
            pass_fds=(r_job, w_res), env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
        os.close(r_job)
        os.close(w_res)
        self._jobs = Connection(w_job, readable=False)
        self._results = Connection(r_res, writable=False)
        self.pending = None

    def submit(self, key, *args, **kwargs):
        """Start ``build_pore_mesh(*args, **kwargs)`` in the helper; ``key`` names the job."""
        if self.pending is not None:
            raise RuntimeError("the mesh helper is busy: take the pending result first")
        self._jobs.send((args, kwargs))
        self.pending = key

    def result(self):
        """``(PoreMesh, wall [s], helper peak RSS [bytes])`` of the pending job; its error re-raised."""
        if self.pending is None:
            raise RuntimeError("no mesh was submitted to the helper")
        try:
            status, value, wall, peak = self._results.recv()
        except (EOFError, OSError) as exc:
            code = self.proc.poll()
            raise MeshWorkerError(f"the mesh helper process died (exit status {code})") from exc
        finally:
            self.pending = None
        if status == "error":
            raise value
        return value, wall, peak

    def close(self):
        """Stop the helper (killed if it is still meshing) and remove its temporary files."""
        try:
            if self.proc.poll() is None:
                if self.pending is None:
                    try:
                        self._jobs.send(None)
                        self.proc.wait(timeout=10)
                    except (OSError, subprocess.TimeoutExpired):
                        pass
                if self.proc.poll() is None:
                    self.proc.kill()
                    self.proc.wait()
        finally:
            for c in (self._jobs, self._results):
                c.close()
            shutil.rmtree(self.tmp, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _serve(r_job: int, w_res: int, mesh_threads: int, tmp: str, mesh_workers: int = 1):
    """The helper's loop: receive ``(args, kwargs)``, send ``(status, mesh or error, wall, peak)``."""
    import resource  # Unix only: the helper runs where os.pipe file descriptors can be passed
    tempfile.tempdir = tmp
    mesh_build.MESH_THREADS = mesh_threads           # read there by build_pore_mesh
    mesh_parallel.MESH_WORKERS = mesh_workers
    jobs, results = Connection(r_job, writable=False), Connection(w_res, readable=False)
    try:
        while True:
            try:
                job = jobs.recv()
            except EOFError:             # the caller is gone (ended, or killed)
                break
            if job is None:
                break
            t0 = time.perf_counter()
            try:
                out = ("ok", build_pore_mesh(*job[0], **job[1]))
            except Exception as exc:         # the caller re-raises it
                out = ("error", exc)
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
            try:
                results.send((*out, time.perf_counter() - t0, peak))
            except OSError:              # the caller is gone
                break
    finally:
        drop_solid_cache()
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv: list[str]) -> None:
    """The helper's entry: ``argv`` = job pipe, result pipe, gmsh threads, temporary directory[, mesh
    workers]."""
    _serve(int(argv[0]), int(argv[1]), int(argv[2]), argv[3], int(argv[4]) if len(argv) > 4 else 1)


if __name__ == "__main__":
    main(sys.argv[1:])
