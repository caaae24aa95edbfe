"""One writer per study folder: an advisory lock held for the whole of a folder-writing command.

Every command that writes into a study folder (``run``, ``pack``, ``compact``, ``permeability
--vtk`` into a study folder, ``plot``, and a sweep into its folder) holds an exclusive
``fcntl.flock`` on ``DIR/.chemcompact.lock`` from before it checks the folder's provenance until
it ends, so two commands never write one folder, and the check of the recorded config keys and
the record of a step never interleave with another command's. A second command is refused at
once with one line naming the holder (:class:`FolderInUse`; the CLI exits 2). The lock file holds
the holder's pid, host, command line and start time, and is removed when the command ends; the
kernel drops the lock with the process that holds it, so a file left by a killed command locks
nothing, and the next command takes it over.

The lock is re-entrant within one thread (``run_study`` holds it and calls ``claim_folder`` and
``make_plots``, which take it too); another thread or process is refused. Where the file system
has no ``flock`` (some NFS mounts), the command goes on with a warning; where nothing can be
written (a read-only or foreign folder), it goes on without one: the first write says why it fails.
"""

from __future__ import annotations

import errno
import json
import os
import socket
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from chemcompact_core.errors import ChemcompactError
from chemcompact.folder import Paths

try:
    import fcntl
except ImportError:           # not POSIX: no advisory locks
    fcntl = None

__all__ = ["LOCK_FILE", "FolderInUse", "command_line", "folder_lock", "lock_holder", "study_folder_of"]

LOCK_FILE = ".chemcompact.lock"

_HELD: dict[str, list] = {}   # resolved folder -> [thread id, depth, pid]
_GUARD = threading.Lock()
_NOT_WRITABLE = (errno.EROFS, errno.EACCES, errno.EPERM)


class FolderInUse(ChemcompactError):
    """Another command (process or thread) holds the study folder's lock."""


def command_line() -> str:
    """This process's command line as the user typed it (``chemcompact run ...``)."""
    argv = list(sys.argv) or ["python"]
    head = argv[0]
    if head == "-c":
        head = "python -c"
    elif Path(head).name in ("cli.py", "__main__.py", "chemcompact") and "chemcompact" in head:
        head = "chemcompact"
    else:
        head = Path(head).name or "python"
    return " ".join([head, *argv[1:]])


def study_folder_of(path: str | Path) -> Path | None:
    """The study folder ``path`` is in: itself or its nearest parent holding a ``provenance.json``
    or ``resolved_config.toml``; None outside any study folder."""
    p = Path(path).resolve()
    for d in (p, *p.parents):
        if Paths(d).provenance.is_file() or Paths(d).resolved_config.is_file():
            return d
    return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def lock_holder(root: str | Path, wait_s: float = 0.5) -> str:
    """Who holds ``root``'s lock, as text: ``pid 1234 (chemcompact run ...) since 03:12``.

    The holder writes its record just after it takes the lock, so an empty record, or one of a
    dead process on this host (a killed command's leftover), is read again for up to ``wait_s``."""
    path = Path(root) / LOCK_FILE
    here = socket.gethostname()
    rec = None
    for _ in range(max(1, int(wait_s / 0.02))):
        try:
            rec = json.loads(path.read_text())
            if rec.get("host") != here or _alive(int(rec["pid"])):
                break
        except (OSError, ValueError, KeyError, TypeError):
            pass
        rec = None
        time.sleep(0.02)
    if rec is None:
        return "another process"
    who = f"pid {rec['pid']}" + ("" if rec.get("host") == here else f" on {rec.get('host')}")
    cmd = str(rec.get("command", "?"))
    cmd = cmd if len(cmd) <= 80 else cmd[:77] + "..."
    since = time.localtime(float(rec.get("since", time.time())))
    fmt = "%H:%M" if since[:3] == time.localtime()[:3] else "%Y-%m-%d %H:%M"
    return f"{who} ({cmd}) since {time.strftime(fmt, since)}"


def _warn(log, message: str) -> None:
    (log or (lambda m: print(m, file=sys.stderr, flush=True)))(message)


def _acquire(root: Path, command: str | None, hint: str, log) -> int | None:
    """The descriptor of ``root``'s locked lock file with this process's record, or None where
    there is no lock to take (no flock, nothing writable); :class:`FolderInUse` if another holds it."""
    if fcntl is None:
        _warn(log, f"warning: no file locks on this system: nothing stops a second command writing {root}")
        return None
    path = root / LOCK_FILE
    while True:
        try:
            root.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            if exc.errno not in _NOT_WRITABLE:
                _warn(log, f"warning: cannot create {path} ({exc.strerror}): "
                           "nothing stops a second command writing this folder")
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise FolderInUse(f"{root} is in use by {lock_holder(root)}: {hint}") from None
        except OSError as exc:          # ENOLCK, EOPNOTSUPP: a file system without flock
            os.close(fd)
            _warn(log, f"warning: {root} cannot be locked ({exc.strerror}): "
                       "nothing stops a second command writing this folder")
            return None
        try:
            st, fst = os.stat(path), os.fstat(fd)
            if (st.st_ino, st.st_dev) == (fst.st_ino, fst.st_dev):
                break
        except FileNotFoundError:
            pass
        os.close(fd)                    # its last holder removed that file meanwhile: lock the new one
    record = {"pid": os.getpid(), "host": socket.gethostname(), "command": command or command_line(),
              "since": time.time()}
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(record).encode(), 0)
    except OSError:
        pass                            # a full disk: the lock holds all the same, unnamed
    return fd


@contextmanager
def folder_lock(root: str | Path, command: str | None = None, hint: str = "wait for it or give another --out",
                log=None):
    """Hold ``root``'s lock (creating the folder) for the ``with`` block; re-entrant in one thread.

    ``command`` is the holder's command line others are told (default: this process's); ``hint``
    ends the refusal's line; ``log`` gets the warning where the folder cannot be locked."""
    root = Path(root)
    key = str(root.resolve())
    me, pid = threading.get_ident(), os.getpid()
    with _GUARD:
        held = _HELD.get(key)
        mine = held is not None and held[0] == me and held[2] == pid
        if mine:
            held[1] += 1
    if mine:
        try:
            yield root
        finally:
            with _GUARD:
                held[1] -= 1
        return
    fd = _acquire(root, command, hint, log)
    with _GUARD:
        _HELD[key] = [me, 1, pid]
    try:
        yield root
    finally:
        with _GUARD:
            if _HELD.get(key, [None])[0] == me:
                del _HELD[key]
        if fd is not None:
            try:
                os.unlink(root / LOCK_FILE)   # still held: no other command can be holding it
            except OSError:
                pass
            os.close(fd)
